"""The one place that knows spconv 2.3.8's CPU quirks (det3d/README.md lists them).

Everything in det3d that builds a sparse conv goes through :func:`sparse_conv` / :func:`subm_conv`, and
importing this module installs the CPU shim, so no other file has to know about either quirk.

1. Backward calls ``torch.cuda.current_stream()`` through ``spconv.pytorch.cppcore.get_current_stream``,
   which raises on a CPU-only torch (upstream: traveller59/spconv issue #366). The CPU kernels ignore the
   stream, so on a machine without CUDA we rebind that function to return stream 0 in every spconv module
   that imported it by name.
2. In eval mode spconv fuses bias and activation into the conv, and the CPU path asserts
   ``features.is_cuda`` ("cpu don't support act and bias"). Our sparse convs are therefore always
   ``bias=False`` followed by BatchNorm, which also is what CenterPoint's sparse blocks do.
3. Found here (not reported upstream): with more than one torch intra-op thread, the CPU gather-GEMM-
   scatter of ``ops.indice_conv`` / ``ops.indice_conv_backward`` intermittently returns wrong sums
   (``SpconvOps.scatter_add_cpu`` races: errors of the order of the values themselves, see
   tests/det3d/test_det3d_model.py). The CPU path therefore runs those two ops with one intra-op
   thread; the rest of the model keeps its threads. With one thread they are also deterministic, which
   exact resume needs. (spconv's CPU convs are effectively single-threaded anyway.)
"""
from __future__ import annotations

import functools
import warnings

import torch
import spconv.pytorch as spconv
import spconv.pytorch.cppcore as _cppcore
import spconv.pytorch.hash as _hash
import spconv.pytorch.ops as _ops

_PATCHED = False
# spconv 2.3.8 indexes with a list in SparseConvTensor.dense(); torch warns on every call (harmless here)
warnings.filterwarnings("ignore", message="Using a non-tuple sequence for multidimensional indexing",
                        category=UserWarning, module="spconv")


def _cpu_stream() -> int:
    return 0


def _one_thread_on_cpu(fn):
    """Run ``fn`` with one torch intra-op thread when its features are on the CPU (quirk 3)."""
    @functools.wraps(fn)
    def wrapper(features, *args, **kwargs):
        n = torch.get_num_threads()
        if features.is_cuda or n == 1:
            return fn(features, *args, **kwargs)
        torch.set_num_threads(1)
        try:
            return fn(features, *args, **kwargs)
        finally:
            torch.set_num_threads(n)
    wrapper.__wrapped_for_cpu__ = True
    return wrapper


def install_cpu_shims() -> bool:
    """Patch spconv for CPU use (idempotent): quirk 1 when CUDA is unavailable, quirk 3 always (it
    only acts on CPU tensors). Returns whether the CUDA-less stream patch is in place."""
    global _PATCHED
    if not _PATCHED:
        for name in ("indice_conv", "indice_conv_backward"):
            fn = getattr(_ops, name)
            if not getattr(fn, "__wrapped_for_cpu__", False):
                setattr(_ops, name, _one_thread_on_cpu(fn))
        if not torch.cuda.is_available():
            for mod in (_cppcore, _ops, _hash):  # each did ``from cppcore import get_current_stream``
                mod.get_current_stream = _cpu_stream
        _PATCHED = True
    return _ops.get_current_stream is _cpu_stream


def subm_conv(in_ch: int, out_ch: int, kernel: int | tuple[int, int, int] = 3, indice_key: str | None = None):
    """Submanifold 3D conv, bias-free (quirk 2): follow it with a norm layer."""
    return spconv.SubMConv3d(in_ch, out_ch, kernel, padding=_same_padding(kernel), bias=False,
                             indice_key=indice_key)


def sparse_conv(in_ch: int, out_ch: int, kernel, stride, padding, indice_key: str | None = None):
    """Regular (output-dilating) strided sparse 3D conv, bias-free (quirk 2)."""
    return spconv.SparseConv3d(in_ch, out_ch, kernel, stride=stride, padding=padding, bias=False,
                               indice_key=indice_key)


def _same_padding(kernel) -> int | tuple[int, ...]:
    if isinstance(kernel, int):
        return kernel // 2
    return tuple(k // 2 for k in kernel)


install_cpu_shims()
