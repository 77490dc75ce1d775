"""CenterHead: a shared conv, then per task group a heatmap branch and the regression branches
(offset, z, log size, sin/cos yaw, velocity). It computes its own loss (focal + weighted L1).

The loss is normalised by the number of objects of the *global* batch and scaled by the world size, so
that DDP's gradient averaging over W processes reproduces one process on the whole batch exactly.
"""
from __future__ import annotations

import torch
from torch import nn

from det3d.config import REG_CHANNELS, HeadConfig
from det3d.distributed import GlobalBatchNorm
from det3d.losses import clamped_sigmoid, focal_loss_sums, reg_l1_sums
from det3d.structures import BatchTargets, TaskPrediction
from trainbase.distributed import global_sum, world_size

# regression branches and their widths, in the REG_CHANNELS order
REG_BRANCHES = (("offset", 2), ("z", 1), ("size", 3), ("rot", 2), ("vel", 2))


def _branch(cin: int, mid: int, cout: int, convs: int, final_kernel: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for _ in range(convs - 1):
        layers += [nn.Conv2d(cin, mid, 3, padding=1, bias=False), GlobalBatchNorm(mid), nn.ReLU(inplace=True)]
        cin = mid
    layers.append(nn.Conv2d(cin, cout, final_kernel, padding=final_kernel // 2, bias=True))
    return nn.Sequential(*layers)


class TaskHead(nn.Module):
    """CenterPoint's SepHead: separate branches (``head_convs`` convs each) per output group."""

    def __init__(self, cin: int, num_classes: int, cfg: HeadConfig):
        super().__init__()
        k = cfg.final_kernel
        self.heatmap = _branch(cin, cfg.head_channels, num_classes, cfg.head_convs, k)
        nn.init.constant_(self.heatmap[-1].bias, cfg.hm_bias)   # prior ~0.1: stable early focal loss
        self.regs = nn.ModuleList([_branch(cin, cfg.head_channels, n, cfg.head_convs, k) for _, n in REG_BRANCHES])

    def forward(self, x: torch.Tensor) -> TaskPrediction:
        return TaskPrediction(heatmap=self.heatmap(x), regression=torch.cat([r(x) for r in self.regs], dim=1))


class FusedHeads(nn.Module):
    """All tasks' branches when each is a single conv (``head_convs=1``): one conv whose output channels
    are the concatenation of every branch's. Mathematically the same as separate convs, but one large
    conv instead of 6 x 6 small ones, which on CPU is several times faster."""

    def __init__(self, cin: int, cfg: HeadConfig):
        super().__init__()
        self.splits = [len(t) + REG_CHANNELS for t in cfg.tasks]
        self.conv = nn.Conv2d(cin, sum(self.splits), cfg.final_kernel, padding=cfg.final_kernel // 2, bias=True)
        with torch.no_grad():
            start = 0
            for t, n in zip(cfg.tasks, self.splits):
                self.conv.bias[start:start + len(t)] = cfg.hm_bias
                start += n

    def forward(self, x: torch.Tensor) -> list[TaskPrediction]:
        out = []
        for part, n in zip(torch.split(self.conv(x), self.splits, dim=1), self.splits):
            out.append(TaskPrediction(heatmap=part[:, :n - REG_CHANNELS], regression=part[:, n - REG_CHANNELS:]))
        return out


class CenterHead(nn.Module):
    def __init__(self, in_channels: int, cfg: HeadConfig):
        super().__init__()
        self.cfg = cfg
        self.shared = nn.Sequential(nn.Conv2d(in_channels, cfg.share_channels, 3, padding=1, bias=False),
                                    GlobalBatchNorm(cfg.share_channels), nn.ReLU(inplace=True))
        if cfg.head_convs == 1:
            self.fused = FusedHeads(cfg.share_channels, cfg)
        else:
            self.tasks = nn.ModuleList([TaskHead(cfg.share_channels, len(t), cfg) for t in cfg.tasks])
        self.register_buffer("code_weights", torch.tensor(cfg.code_weights, dtype=torch.float32), persistent=False)

    def forward(self, x: torch.Tensor) -> list[TaskPrediction]:
        """BEV features [B, C, H, W] -> one prediction per task."""
        x = self.shared(x)
        if self.cfg.head_convs == 1:
            return self.fused(x)
        return [t(x) for t in self.tasks]

    def loss(self, preds: list[TaskPrediction], targets: list[BatchTargets]) -> dict[str, torch.Tensor]:
        """Total ``loss`` = sum over tasks of (heatmap + reg_weight * regression), plus per-task parts."""
        scale = float(world_size())
        out: dict[str, torch.Tensor] = {}
        total = preds[0].heatmap.new_zeros(())
        for t, (p, tg) in enumerate(zip(preds, targets)):
            focal, npos = focal_loss_sums(clamped_sigmoid(p.heatmap), tg.heatmap, tg.ind, tg.mask, tg.cat)
            hm = focal * scale / global_sum(npos).clamp_min(1.0)
            l1, nvalid = reg_l1_sums(p.regression, tg.ind, tg.reg, tg.reg_mask)
            per_channel = l1 * scale / global_sum(nvalid).clamp_min(1.0)
            loc = (per_channel * self.code_weights).sum()
            total = total + hm + self.cfg.reg_weight * loc
            out[f"hm_{t}"], out[f"loc_{t}"] = hm.detach(), loc.detach()
        out["loss"] = total
        return out
