"""A BatchNorm whose statistics span the whole global batch (process-group set-up and collectives are
:mod:`trainbase.distributed`, shared with seg2d).

Why the custom BatchNorm: the DDP check demands that W processes on B/W samples each train exactly
like one process on B. Per-process BatchNorm sees different statistics, and torch's SyncBatchNorm
refuses CPU tensors, so :class:`GlobalBatchNorm` all-reduces sum, sum of squares and count through
:func:`trainbase.distributed.differentiable_sum` (its backward all-reduces the gradient).
With one process it is plain ``F.batch_norm``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from trainbase.distributed import differentiable_sum, world_size

__all__ = ["GlobalBatchNorm"]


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
        c = self.num_features
        dims = [0] + list(range(2, x.dim()))
        count = torch.tensor([x.numel() / c], dtype=x.dtype, device=x.device)
        stats = differentiable_sum(torch.cat([x.sum(dims), (x * x).sum(dims), count]))   # [2C + 1]
        n = stats[-1]
        mean = stats[:c] / n
        var = (stats[c:2 * c] / n - mean * mean).clamp_min(0)
        with torch.no_grad():
            self.running_mean.mul_(1 - self.momentum).add_(self.momentum * mean.detach())
            self.running_var.mul_(1 - self.momentum).add_(self.momentum * var.detach() * n / (n - 1).clamp_min(1))
        shape = [1, c] + [1] * (x.dim() - 2)
        scale = (self.weight / torch.sqrt(var + self.eps)).view(shape)
        return (x - mean.view(shape)) * scale + self.bias.view(shape)
