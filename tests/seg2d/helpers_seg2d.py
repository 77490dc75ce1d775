"""Tiny models and weakly labelled batches shared by the seg2d model and inference tests."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from seg2d.config_io import load_config
from seg2d.model import build_model
from seg2d.pla import pla_labels
from seg2d.targets import ImageTargets, batch_images

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "seg2d"
TINY = [
    "backbone.depth=10", "backbone.width=8", "fpn.channels=16", "fcos.num_convs=1",
    "condinst.mask_branch_channels=16", "condinst.mask_branch_convs=2",
]


def tiny_config(variant: str = "lwsis", extra: tuple[str, ...] = ()):
    return load_config(CONFIGS / f"{variant}.yaml", [*TINY, *extra])


def tiny_model(variant: str = "lwsis", extra: tuple[str, ...] = (), seed: int = 0):
    torch.manual_seed(seed)
    return build_model(tiny_config(variant, extra))


def scene(seed: int = 0, hw: tuple[int, int] = (96, 128)):
    """Images with flat-coloured boxes on grey, and their boxes, classes and PLA labels from fake LiDAR."""
    rng = np.random.default_rng(seed)
    h, w = hw
    boxes = np.array([[10, 12, 50, 60], [70, 30, 118, 80]], np.float32)
    classes = np.array([0, 5])
    images, targets = [], []
    cfg = tiny_config()
    for _ in range(2):
        im = np.full((h, w, 3), 128, np.uint8)
        for (x1, y1, x2, y2), col in zip(boxes.astype(int), [(200, 40, 40), (40, 40, 200)]):
            im[y1 + 4 : y2 - 4, x1 + 4 : x2 - 4] = col
        im = np.clip(im + rng.integers(-3, 4, im.shape), 0, 255).astype(np.uint8)
        n = 600
        uv = rng.uniform(0, [w - 1, h - 1], (n, 2))
        depth = rng.uniform(5, 20, n)
        inside = np.full(n, -1)
        for k, (x1, y1, x2, y2) in enumerate(boxes):
            core = (uv[:, 0] > x1 + 6) & (uv[:, 0] < x2 - 6) & (uv[:, 1] > y1 + 6) & (uv[:, 1] < y2 - 6)
            inside[core] = k
        xyz = np.c_[uv / 10.0, depth]
        pla = pla_labels(uv, depth, xyz, inside, boxes, hw, cfg.pla, rng)
        images.append(im)
        targets.append(ImageTargets.from_arrays(boxes, classes, pla))
    batch, sizes = batch_images(images)
    return images, batch, sizes, targets


# A training schedule that runs in seconds on the tiny world (160 x 90 model input).
TINY_TRAIN = [
    "input.scale=0.5", "train.batch_size=2", "train.iterations=4", "train.warmup_iters=1",
    "train.checkpoint_interval=2", "train.log_interval=1", "train.lr=0.001",
    "boxinst.warmup_iters=2", "pla.warmup_iters=2", "gcr.warmup_iters=2",
]


def tiny_train_config(variant: str = "lwsis", extra: tuple[str, ...] = ()):
    return tiny_config(variant, (*TINY_TRAIN, *extra))
