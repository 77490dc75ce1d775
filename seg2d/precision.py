"""Compute precision of the segmenter: fp32, or bf16 autocast where the hardware has bf16 matrix units.

On a CPU with AMX (or AVX512-BF16) a dense 3x3 convolution runs an order of magnitude faster in bf16 than
in fp32; on a CPU without them bf16 is emulated and slower. "auto" therefore reads the CPU flags and falls
back to fp32. Only the network runs under autocast: the losses, the targets and the mask head's
parameters stay fp32 (``seg2d.model`` casts the network outputs back).
"""
from __future__ import annotations

import contextlib
import functools
from pathlib import Path

import torch

__all__ = ["autocast", "cpu_has_bf16_units", "resolve_dtype"]

_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


@functools.lru_cache(maxsize=1)
def cpu_has_bf16_units() -> bool:
    """Whether /proc/cpuinfo lists AMX-BF16 or AVX512-BF16 (False where it cannot be read)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    flags = set()
    for line in text.splitlines():
        if line.startswith("flags"):
            flags.update(line.split(":", 1)[1].split())
            break
    return any(f in flags for f in _BF16_FLAGS)


def resolve_dtype(precision: str, device: torch.device | str) -> torch.dtype:
    """The network's compute dtype for a ``compute.precision`` value on ``device``."""
    device_type = torch.device(device).type
    if precision == "fp32":
        return torch.float32
    if precision == "bf16":
        return torch.bfloat16
    if precision == "auto":
        fast = cpu_has_bf16_units() if device_type == "cpu" else device_type == "cuda"
        return torch.bfloat16 if fast else torch.float32
    raise ValueError(f"unknown precision {precision!r} (fp32, bf16 or auto)")


def autocast(dtype: torch.dtype, device_type: str) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device_type`` when ``dtype`` is bf16, else a no-op context."""
    if dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(device_type, dtype=dtype)
