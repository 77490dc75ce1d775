"""Throughput measurements of the segmenter (training and inference images per second), for the benchmark.

Each measurement runs a few untimed warm-up steps first (allocator, oneDNN primitive caches) and then
times whole steps with ``time.perf_counter``. ``reference_gflops`` times a fixed float32 matrix product in
the same process, so that numbers taken on a busy shared machine can be compared with an idle one.
"""
from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from .config import Seg2DConfig
from .data import TrainImage, collate
from .inference import SegmenterScoreSource
from .model import build_model
from .schedule import batch_plan, build_optimizer

__all__ = ["conv_reference_gflops", "inference_speed", "reference_gflops", "training_speed"]


def reference_gflops(size: int = 512, repeats: int = 20) -> float:
    """GFLOP/s of repeated [size x size] @ [size x size] float32 products (the machine's current pace)."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(size, size, generator=g), torch.rand(size, size, generator=g)
    a @ b
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2.0 * size**3 * repeats / (time.perf_counter() - t0) / 1e9


def conv_reference_gflops(dtype: torch.dtype = torch.float32, channels_last: bool = True, repeats: int = 8) -> float:
    """GFLOP/s of a dense 3x3 convolution (2 x 128 x 96 x 160, 128 -> 128 channels) in ``dtype``: the rate the
    machine's convolution kernels reach (on AMX, bf16 runs an order of magnitude above fp32)."""
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 128, 96, 160, generator=g).to(dtype)
    w = torch.rand(128, 128, 3, 3, generator=g).to(dtype)
    if channels_last:
        x, w = x.contiguous(memory_format=torch.channels_last), w.contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        for _ in range(2):
            torch.nn.functional.conv2d(x, w, padding=1)
        t0 = time.perf_counter()
        for _ in range(repeats):
            torch.nn.functional.conv2d(x, w, padding=1)
    return 2.0 * 2 * 128 * 128 * 9 * 96 * 160 * repeats / (time.perf_counter() - t0) / 1e9


def _forward_flops(model, batch, sizes, targets, iteration: int, generators) -> float:
    """FLOPs of one training forward (convolutions and matrix products, torch's FlopCounterMode)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        model(batch, sizes, targets, iteration=iteration, generator=generators)
    return float(counter.get_total_flops())


def training_speed(cfg: Seg2DConfig, images: Sequence[TrainImage], steps: int = 10, warmup: int = 2,
                   first_iteration: int = 10_000) -> dict:
    """Training images/s of ``cfg`` (forward, backward, optimizer step) on batches drawn from ``images``.

    Iterations start past every loss warm-up (``first_iteration``) so the timed steps run all the losses.
    ``effective_gflops`` counts a step as 3x its forward FLOPs (forward + backward, the usual estimate; it
    overstates the work where parts of the trunk are frozen), so it is comparable across models.
    """
    tc = cfg.train
    torch.manual_seed(tc.seed)
    model = build_model(cfg).train()  # build_model applies the config's CPU numerics
    optimizer = build_optimizer(model, tc)
    times = []
    for k in range(warmup + steps):
        plan = batch_plan(tc.seed, first_iteration + k, len(images), tc.batch_size, tc.hflip_prob)
        batch, sizes, targets = collate([images[i] for i in plan.indices], plan.flips)
        t0 = time.perf_counter()
        losses = model(batch, sizes, targets, iteration=first_iteration + k, generator=plan.generators)
        optimizer.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        optimizer.step()
        if k >= warmup:
            times.append(time.perf_counter() - t0)
    step = float(np.median(times))
    plan = batch_plan(tc.seed, first_iteration, len(images), tc.batch_size, tc.hflip_prob)
    batch, sizes, targets = collate([images[i] for i in plan.indices], plan.flips)
    fwd = _forward_flops(model, batch, sizes, targets, first_iteration, plan.generators)
    return {"s_per_step": step, "images_per_s": tc.batch_size / step, "steps": steps,
            "input_hw": list(images[0].image.shape[:2]), "forward_gflop_per_step": fwd / 1e9,
            "effective_gflops": 3.0 * fwd / 1e9 / step}


def inference_speed(cfg: Seg2DConfig, frames: Sequence[np.ndarray], model=None, batch_size: int = 2,
                    warmup: int = 1) -> dict:
    """Inference images/s (full-resolution images in, instances with full-resolution masks out), and the
    same for score maps (what painting calls). ``model``: trained weights; default the initial ones."""
    if model is None:
        torch.manual_seed(cfg.train.seed)
        model = build_model(cfg)
    source = SegmenterScoreSource(model.eval(), input_scale=cfg.input.scale, batch_size=batch_size)
    source.instances(list(frames[: batch_size * warmup]))
    t0 = time.perf_counter()
    n_dets = sum(len(inst.scores) for inst in source.instances(list(frames)))
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    source.score_maps(list(frames))
    wall_maps = time.perf_counter() - t0
    return {"images_per_s": len(frames) / wall, "score_maps_images_per_s": len(frames) / wall_maps,
            "images": len(frames), "image_hw": list(frames[0].shape[:2]), "detections_per_image": n_dets / len(frames)}
