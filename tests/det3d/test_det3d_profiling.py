"""det3d.profiling (scripts/bench_det3d.py --profile-step): one training step's time split into spconv's CPU
parts, and the sparse encoder's FLOPs counted from its own rulebooks."""
import torch

from det3d.config import config_from_dict
from det3d.model import CenterPoint
from det3d.profiling import SPCONV_PARTS, step_profile
from det3d_testlib import SMALL_CFG
from test_det3d_model import _batch


def test_step_profile_splits_the_step_and_counts_the_encoder_flops():
    cfg = config_from_dict({**SMALL_CFG, "points": {"channels": 5, "nsweeps": 1}})
    torch.manual_seed(0)
    model = CenterPoint(cfg)
    batch = _batch(cfg, painted=False)
    prof = step_profile(model, batch)
    parts = prof["parts_s"]
    assert set(parts) == set(SPCONV_PARTS.values())
    for key in ("get_indice_pairs", "gather_cpu", "scatter_add_cpu", "mm"):
        assert parts[SPCONV_PARTS[key]] > 0, key       # each part was found in the profile
    assert sum(parts.values()) <= prof["step_s"]
    # the stem is a 3x3x3 SubM conv: its centre offset alone pairs every voxel with itself
    stem = next(m for m in model.encoder.modules() if hasattr(m, "indice_key"))
    floor = 3 * 2 * len(batch.features) * stem.in_channels * stem.out_channels / 1e9
    assert prof["encoder_gflop_fwd_bwd"] > floor
    assert prof["encoder_gemm_gflop_per_s"] > prof["encoder_gflop_per_s"] > 0
    assert all(p.grad is None or not p.grad.any() for p in model.parameters()), "the profiled step leaves no gradients"
