"""CondInst mask branch: FPN features -> a few shared mask channels at the stride of its first level."""
from __future__ import annotations

import torch
from torch import nn

from .layers import make_norm, upsample_cells

__all__ = ["MaskBranch", "level_stride"]


def level_stride(level: str) -> int:
    """Stride of FPN level "pN": 2 ** N."""
    return 2 ** int(level[1:])


class MaskBranch(nn.Module):
    """Refine each input level, fuse at the first level's resolution, ``num_convs`` convs, project to 8 channels.

    ``in_levels=("p3",)`` is the plain "4 convs on P3" at stride 8; ("p3", "p4", "p5") is AdelaiDet's
    default. Starting at "p2" gives stride-4 mask features, so the dynamic head predicts stride-4 masks
    directly instead of upsampling stride-8 logits. Coarser levels are resampled onto the first level's
    cell grid with :func:`seg2d.layers.upsample_cells`.
    """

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
        self.stride = level_stride(self.in_levels[0])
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
        first = self.in_levels[0]
        x = self.refine[first](features[first])  # [B, C, H/s, W/s]
        for lv in self.in_levels[1:]:
            y = self.refine[lv](features[lv])
            x = x + upsample_cells(y, level_stride(lv), self.stride, x.shape[-2:])
        return self.tower(x)  # [B, out_channels, H/s, W/s]
