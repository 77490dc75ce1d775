"""What changes from one training iteration to the next: the learning rate, the images, the random draws.

Each is a pure function of (config, seed, iteration), never of the state of a random stream, so a run
resumed from a checkpoint at iteration t continues exactly as the uninterrupted run would, and a DDP run
draws for each image of the global batch what a single process would draw for it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .train_config import TrainConfig

__all__ = ["BatchPlan", "batch_plan", "build_optimizer", "lr_at", "set_lr"]


def lr_at(cfg: TrainConfig, iteration: int) -> float:
    """Learning rate of ``iteration`` (0-based): linear warm-up, then cosine or step decay."""
    if iteration < cfg.warmup_iters:
        alpha = iteration / cfg.warmup_iters
        factor = cfg.warmup_factor * (1.0 - alpha) + alpha
    else:
        factor = 1.0
    if cfg.schedule == "cosine":
        t = min(iteration / cfg.iterations, 1.0)
        decay = cfg.min_lr_factor + (1.0 - cfg.min_lr_factor) * 0.5 * (1.0 + math.cos(math.pi * t))
    else:
        decay = cfg.gamma ** sum(iteration >= s for s in cfg.steps)
    return cfg.lr * factor * decay


def set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    for group in optimizer.param_groups:
        group["lr"] = lr


def build_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """SGD with momentum or AdamW; no weight decay on norms, biases and the FCOS scales (1-d tensors)."""
    decay, no_decay = [], []
    for p in model.parameters():
        if p.requires_grad:
            (no_decay if p.ndim <= 1 else decay).append(p)
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=cfg.lr, momentum=cfg.momentum)
    return torch.optim.AdamW(groups, lr=cfg.lr)


@dataclass(frozen=True)
class BatchPlan:
    """The part of a global batch one worker trains on."""

    indices: list[int]  # dataset positions
    flips: list[bool]
    generators: list[torch.Generator]  # per image: the point draw inside the model


def batch_plan(seed: int, iteration: int, num_images: int, batch_size: int, hflip_prob: float,
               rank: int = 0, world_size: int = 1) -> BatchPlan:
    """Images, flips and per-image generators of ``iteration`` for worker ``rank`` of ``world_size``.

    Epoch e visits the images in the order of a permutation seeded by (seed, e); global batch t holds
    positions t * B ... t * B + B - 1 of that endless sequence, and worker r takes the r-th contiguous
    slice of B / world_size images.
    """
    if batch_size % world_size:
        raise ValueError(f"train.batch_size {batch_size} must be a multiple of the {world_size} DDP workers")
    per = batch_size // world_size
    slots = range(rank * per, (rank + 1) * per)
    indices, flips, gens = [], [], []
    flip_draw = np.random.default_rng([seed, iteration, 1]).random(batch_size)
    perms: dict[int, np.ndarray] = {}
    for j in slots:
        pos = iteration * batch_size + j
        epoch, offset = divmod(pos, num_images)
        if epoch not in perms:
            perms[epoch] = np.random.default_rng([seed, epoch, 0]).permutation(num_images)
        indices.append(int(perms[epoch][offset]))
        flips.append(bool(flip_draw[j] < hflip_prob))
        g = torch.Generator()
        g.manual_seed(int(np.random.default_rng([seed, iteration, 2, j]).integers(0, 2**62)))
        gens.append(g)
    return BatchPlan(indices, flips, gens)
