"""torch.distributed helpers: process-group set-up from torchrun's environment, global sums, and a
BatchNorm whose statistics span the whole global batch.

Why the custom BatchNorm: the DDP check demands that W processes on B/W samples each train exactly
like one process on B. Per-process BatchNorm sees different statistics, and torch's SyncBatchNorm
refuses CPU tensors, so :class:`GlobalBatchNorm` all-reduces sum, sum of squares and count through
``torch.distributed.nn.functional.all_reduce`` (differentiable: its backward all-reduces the gradient).
With one process it is plain ``F.batch_norm``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str) -> DistInfo:
    """Join the process group torchrun describes (RANK/WORLD_SIZE env), gloo on CPU and NCCL on CUDA."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo", rank=rank, world_size=world)
    return DistInfo(rank=rank, world_size=world, local_rank=local)


def world_size() -> int:
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def global_sum(t: torch.Tensor) -> torch.Tensor:
    """Sum of a (non-differentiable) tensor over all processes; identity when not distributed."""
    if world_size() == 1:
        return t
    t = t.detach().clone()
    dist.all_reduce(t)
    return t


def barrier() -> None:
    if world_size() > 1:
        dist.barrier()


class GlobalBatchNorm(nn.Module):
    """BatchNorm over dim 1 of [N, C] (sparse features) or [B, C, H, W] (BEV) inputs, global-batch stats."""

    # eps as CenterPoint; momentum 0.1 (PyTorch's default) rather than CenterPoint's 0.01: with 0.01 the
    # running statistics of a short run (the overfit check: ~100 steps) are still far from the batch
    # statistics, and eval-mode outputs are garbage.
    def __init__(self, num_features: int, eps: float = 1e-3, momentum: float = 0.1):
        super().__init__()
        self.num_features, self.eps, self.momentum = num_features, eps, momentum
        self.weight = nn.Parameter(torch.ones(num_features))
        self.bias = nn.Parameter(torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or world_size() == 1:
            return F.batch_norm(x, self.running_mean, self.running_var, self.weight, self.bias,
                                self.training, self.momentum, self.eps)
        from torch.distributed.nn.functional import all_reduce
        c = self.num_features
        dims = [0] + list(range(2, x.dim()))
        count = torch.tensor([x.numel() / c], dtype=x.dtype, device=x.device)
        stats = all_reduce(torch.cat([x.sum(dims), (x * x).sum(dims), count]))   # [2C + 1]
        n = stats[-1]
        mean = stats[:c] / n
        var = (stats[c:2 * c] / n - mean * mean).clamp_min(0)
        with torch.no_grad():
            self.running_mean.mul_(1 - self.momentum).add_(self.momentum * mean.detach())
            self.running_var.mul_(1 - self.momentum).add_(self.momentum * var.detach() * n / (n - 1).clamp_min(1))
        shape = [1, c] + [1] * (x.dim() - 2)
        scale = (self.weight / torch.sqrt(var + self.eps)).view(shape)
        return (x - mean.view(shape)) * scale + self.bias.view(shape)
