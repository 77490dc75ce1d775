"""ResNet backbone (C3, C4, C5) with torchvision's module names, so torchvision checkpoints load by name.

The default is a narrow ResNet-18 (width 32) that trains from scratch on CPU; ``width=64`` with depth 18,
34 or 50 is exactly torchvision's resnet18/34/50 trunk (v1.5: the stride sits on the 3x3 conv).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import torch
from torch import nn

from .layers import make_norm

__all__ = ["ResNetBackbone", "load_torchvision_state_dict"]

_BLOCKS = {10: (1, 1, 1, 1), 18: (2, 2, 2, 2), 34: (3, 4, 6, 3), 50: (3, 4, 6, 3)}


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, in_ch: int, width: int, stride: int, norm: str) -> None:
        super().__init__()
        out_ch = width * self.expansion
        self.conv1 = nn.Conv2d(in_ch, width, 3, stride, 1, bias=False)
        self.bn1 = make_norm(norm, width)
        self.conv2 = nn.Conv2d(width, out_ch, 3, 1, 1, bias=False)
        self.bn2 = make_norm(norm, out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(in_ch, out_ch, stride, norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, in_ch: int, width: int, stride: int, norm: str) -> None:
        super().__init__()
        out_ch = width * self.expansion
        self.conv1 = nn.Conv2d(in_ch, width, 1, bias=False)
        self.bn1 = make_norm(norm, width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = make_norm(norm, width)
        self.conv3 = nn.Conv2d(width, out_ch, 1, bias=False)
        self.bn3 = make_norm(norm, out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(in_ch, out_ch, stride, norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


def _downsample(in_ch: int, out_ch: int, stride: int, norm: str) -> nn.Module | None:
    if stride == 1 and in_ch == out_ch:
        return None
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), make_norm(norm, out_ch))


class ResNetBackbone(nn.Module):
    """ResNet trunk returning {"c2", "c3", "c4", "c5"} at strides 4, 8, 16, 32."""

    pixel_mean = (123.675, 116.28, 103.53)  # torchvision's ImageNet statistics (RGB, 0..255)
    pixel_std = (58.395, 57.12, 57.375)

    def __init__(self, depth: int = 18, width: int = 32, norm: str = "gn") -> None:
        super().__init__()
        if depth not in _BLOCKS:
            raise ValueError(f"unsupported ResNet depth {depth}")
        block = Bottleneck if depth == 50 else BasicBlock
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = make_norm(norm, width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        in_ch = width
        stages = []
        for i, n_blocks in enumerate(_BLOCKS[depth]):
            stage_width = width * 2**i
            blocks = []
            for b in range(n_blocks):
                blocks.append(block(in_ch, stage_width, 2 if (b == 0 and i > 0) else 1, norm))
                in_ch = stage_width * block.expansion
            stages.append(nn.Sequential(*blocks))
        self.layer1, self.layer2, self.layer3, self.layer4 = stages
        self.out_channels = {f"c{i + 2}": width * 2**i * block.expansion for i in range(4)}
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, (nn.BatchNorm2d, nn.GroupNorm)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        # Zero-init the last norm of each residual branch: every block starts as identity, which is what
        # makes from-scratch training of a deep-ish trunk stable at the small batches we run on CPU.
        for m in self.modules():
            last = getattr(m, "bn3", None) if isinstance(m, Bottleneck) else getattr(m, "bn2", None)
            if isinstance(m, (BasicBlock, Bottleneck)) and isinstance(last, (nn.BatchNorm2d, nn.GroupNorm)):
                nn.init.zeros_(last.weight)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))  # [B, w, H/4, W/4]
        c2 = self.layer1(x)
        c3 = self.layer2(c2)  # [B, 2w*e, H/8, W/8]
        c4 = self.layer3(c3)  # [B, 4w*e, H/16, W/16]
        c5 = self.layer4(c4)  # [B, 8w*e, H/32, W/32]
        return {"c2": c2, "c3": c3, "c4": c4, "c5": c5}


def load_torchvision_state_dict(
    backbone: ResNetBackbone, source: str | Path | Mapping[str, torch.Tensor]
) -> list[str]:
    """Load a torchvision resnet18/34/50 state dict (a file saved with torch.save, or a mapping).

    Module names match torchvision's, so the mapping is by name; the classifier (fc.*) is dropped, and
    ``num_batches_tracked`` is dropped where the backbone uses frozen BN. Every backbone tensor must be
    present with the same shape: a depth or width mismatch is an error that names the first bad key.
    Returns the loaded keys.
    """
    if any(isinstance(m, nn.GroupNorm) for m in backbone.modules()):
        raise ValueError("torchvision weights carry BatchNorm statistics: build the backbone with bn or frozen_bn")
    if isinstance(source, (str, Path)):
        state = torch.load(source, map_location="cpu", weights_only=True)
    else:
        state = dict(source)
    own = backbone.state_dict()
    mapped: dict[str, torch.Tensor] = {}
    for key, tensor in state.items():
        if key.startswith("fc."):
            continue
        if key not in own:
            if key.endswith("num_batches_tracked"):
                continue
            raise KeyError(f"torchvision key {key!r} has no counterpart in this backbone (wrong depth?)")
        if tuple(own[key].shape) != tuple(tensor.shape):
            raise ValueError(
                f"shape mismatch at {key!r}: checkpoint {tuple(tensor.shape)} vs backbone {tuple(own[key].shape)}"
            )
        mapped[key] = tensor
    missing = [k for k in own if k not in mapped and not k.endswith("num_batches_tracked")]
    if missing:
        raise KeyError(f"checkpoint lacks backbone key {missing[0]!r} ({len(missing)} missing)")
    backbone.load_state_dict(mapped, strict=False)
    return sorted(mapped)
