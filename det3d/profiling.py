"""Where a detector training step's time goes on the CPU: spconv's parts, measured with cProfile.

Used by scripts/bench_det3d.py (``--profile-step``; docs/BENCHMARKS.md, "Where the step goes").
"""
from __future__ import annotations

import cProfile
import pstats
import time

import spconv.pytorch as spconv

from det3d.model import CenterPoint
from det3d.structures import DetBatch

SPCONV_PARTS = {"get_indice_pairs": "rulebook (get_indice_pairs)", "gather_cpu": "gathers (gather_cpu)",
                "scatter_add_cpu": "scatter-adds (scatter_add_cpu)", "mm": "GEMMs (torch.mm)",
                "run_backward": "autograd engine, own time (dense backward kernels)"}


def step_profile(model: CenterPoint, batch: DetBatch) -> dict:
    """One training step under cProfile: seconds of spconv's CPU parts and the GEMMs, and the sparse
    encoder's forward FLOPs (2 x rulebook pairs x C_in x C_out per layer, read from the cached rulebooks)."""
    sparse = [m for m in model.encoder.modules() if isinstance(m, (spconv.SubMConv3d, spconv.SparseConv3d))]
    seen = {}

    def keep(module, inputs, out):
        pairs = out.indice_dict.get(module.indice_key)
        # a 1x1x1 conv is one plain GEMM over the voxels, with no rulebook
        seen[module] = inputs[0].features.new_tensor([len(inputs[0].features)]) if pairs is None else pairs.indice_pair_num
    hooks = [m.register_forward_hook(keep) for m in sparse]
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    model.loss(batch)["loss"].backward()
    prof.disable()
    wall = time.perf_counter() - t0
    for h in hooks:
        h.remove()
    model.zero_grad()
    parts = {name: 0.0 for name in SPCONV_PARTS.values()}
    for (_, _, fn), row in pstats.Stats(prof).stats.items():
        for key, name in SPCONV_PARTS.items():
            # builtins read "<built-in method torch.mm>", the engine "<method 'run_backward' of ...>"
            if fn.endswith(f".{key}>") or fn.startswith(f"<method '{key}' "):
                parts[name] += row[2]                           # tottime
    # forward + backward of a conv is about 3x its forward FLOPs (output, input and weight gradients)
    gflop = 3e-9 * sum(2.0 * float(seen[m].sum()) * m.in_channels * m.out_channels for m in sparse if m in seen)
    sparse_s = sum(v for k, v in parts.items() if k != SPCONV_PARTS["run_backward"])
    return {"step_s": wall, "parts_s": parts, "encoder_gflop_fwd_bwd": gflop,
            "encoder_gemm_gflop_per_s": gflop / max(parts[SPCONV_PARTS["mm"]], 1e-9),
            "encoder_gflop_per_s": gflop / max(sparse_s, 1e-9)}


__all__ = ["SPCONV_PARTS", "step_profile"]
