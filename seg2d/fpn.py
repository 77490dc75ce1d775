"""Feature pyramid over C3..C5, with optional P6/P7 (FCOS style: P6 from P5, P7 from relu(P6)) and an optional
P2 from C2 (stride 4, for the mask branch only)."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["FPN"]


class FPN(nn.Module):
    """Returns {"p3", ..., f"p{top_level}"} with ``channels`` channels each, at strides 8 .. 2**top_level
    (and "p2" at stride 4 when ``with_p2``)."""

    def __init__(
        self, in_channels: dict[str, int], channels: int = 64, top_level: int = 5, with_p2: bool = False
    ) -> None:
        super().__init__()
        if top_level not in (5, 6, 7):
            raise ValueError(f"top_level must be 5, 6 or 7, got {top_level}")
        self.top_level = top_level
        self.with_p2 = with_p2
        levels = ("c2", "c3", "c4", "c5") if with_p2 else ("c3", "c4", "c5")
        self.lateral = nn.ModuleDict({k: nn.Conv2d(in_channels[k], channels, 1) for k in levels})
        self.output = nn.ModuleDict({k: nn.Conv2d(channels, channels, 3, padding=1) for k in levels})
        self.p6 = nn.Conv2d(channels, channels, 3, 2, 1) if top_level >= 6 else None
        self.p7 = nn.Conv2d(channels, channels, 3, 2, 1) if top_level >= 7 else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_uniform_(m.weight, a=1)
                nn.init.zeros_(m.bias)

    def forward(self, feats: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        lat5 = self.lateral["c5"](feats["c5"])
        lat4 = self.lateral["c4"](feats["c4"])
        lat3 = self.lateral["c3"](feats["c3"])
        # Nearest upsampling to the exact lateral size: robust to inputs not divisible by 32.
        top4 = lat4 + F.interpolate(lat5, size=lat4.shape[-2:], mode="nearest")
        top3 = lat3 + F.interpolate(top4, size=lat3.shape[-2:], mode="nearest")
        out = {
            "p3": self.output["c3"](top3),  # [B, C, H/8, W/8]
            "p4": self.output["c4"](top4),
            "p5": self.output["c5"](lat5),
        }
        if self.with_p2:
            lat2 = self.lateral["c2"](feats["c2"])
            out["p2"] = self.output["c2"](lat2 + F.interpolate(top3, size=lat2.shape[-2:], mode="nearest"))
        if self.p6 is not None:
            out["p6"] = self.p6(out["p5"])
        if self.p7 is not None:
            out["p7"] = self.p7(F.relu(out["p6"]))
        return out
