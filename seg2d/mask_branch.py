"""CondInst mask branch: FPN features -> a few shared mask channels at stride 8."""
from __future__ import annotations

import torch
from torch import nn

from .layers import aligned_bilinear, make_norm

__all__ = ["MaskBranch"]


class MaskBranch(nn.Module):
    """Refine each input level, fuse at P3 resolution, 4 convs, project to ``out_channels`` (8).

    With ``in_levels=("p3",)`` this is the plain "4 convs on P3"; ("p3", "p4", "p5") is AdelaiDet's
    default, the coarser levels upsampled to P3 with aligned bilinear.
    """

    stride = 8

    def __init__(
        self,
        in_channels: int,
        channels: int = 64,
        num_convs: int = 4,
        out_channels: int = 8,
        in_levels: tuple[str, ...] = ("p3",),
        norm: str = "gn",
    ) -> None:
        super().__init__()
        self.in_levels = tuple(in_levels)
        bias = norm == "none"
        self.refine = nn.ModuleDict(
            {
                lv: nn.Sequential(
                    nn.Conv2d(in_channels, channels, 3, padding=1, bias=bias), make_norm(norm, channels), nn.ReLU()
                )
                for lv in self.in_levels
            }
        )
        tower: list[nn.Module] = []
        for _ in range(num_convs):
            tower += [nn.Conv2d(channels, channels, 3, padding=1, bias=bias), make_norm(norm, channels), nn.ReLU()]
        tower.append(nn.Conv2d(channels, out_channels, 1))
        self.tower = nn.Sequential(*tower)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_uniform_(m.weight, a=1)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def forward(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        x = self.refine["p3"](features["p3"])  # [B, C, H/8, W/8]
        for lv in self.in_levels[1:]:
            y = self.refine[lv](features[lv])
            factor = x.shape[-1] // y.shape[-1]
            y = aligned_bilinear(y, factor)[:, :, : x.shape[-2], : x.shape[-1]]
            x = x + y
        return self.tower(x)  # [B, out_channels, H/8, W/8]
