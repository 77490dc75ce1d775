"""Small building blocks shared by the seg2d modules.

Coordinate convention used throughout seg2d: continuous pixel coordinates (x right, y down) with the
centre of pixel (r, c) at (c, r), the OpenCV convention ``scenes.geometry.project_points`` uses, so the
pixel a point falls in is floor(uv + 0.5). Cell i of a stride-s map sits at pixel i * s + s // 2 (the FCOS
locations of AdelaiDet). The stride-4 mask maps follow it exactly: the box bitmasks and the image validity
are sampled at pixels 4k + 2, and ``aligned_bilinear`` x4 puts mask cell k back on pixel 4k + 2.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "FrozenBatchNorm2d",
    "Scale",
    "aligned_bilinear",
    "make_norm",
    "sample_at_pixels",
    "unfold_wo_center",
]


class FrozenBatchNorm2d(nn.Module):
    """BatchNorm with fixed statistics and affine parameters (for pretrained backbones, tiny batches)."""

    def __init__(self, num_features: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("weight", torch.ones(num_features))
        self.register_buffer("bias", torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = self.weight * (self.running_var + self.eps).rsqrt()
        shift = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + shift[None, :, None, None]


def make_norm(kind: str, channels: int) -> nn.Module:
    """Normalisation layer by name: "bn", "frozen_bn", "gn" (32 groups, fewer if channels demand) or "none"."""
    if kind == "bn":
        return nn.BatchNorm2d(channels)
    if kind == "frozen_bn":
        return FrozenBatchNorm2d(channels)
    if kind == "gn":
        groups = 32
        while channels % groups:
            groups //= 2
        return nn.GroupNorm(groups, channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}")


class Scale(nn.Module):
    """A learnable scalar (FCOS uses one per FPN level on the regression output)."""

    def __init__(self, init_value: float = 1.0) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.tensor(float(init_value)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.scale


def aligned_bilinear(x: torch.Tensor, factor: int) -> torch.Tensor:
    """Upsample [N, C, H, W] by an integer factor so that output cell k stays centred on input cell k // factor.

    Plain bilinear interpolation shifts the grid by half a cell; this pads by one replicated row/column,
    interpolates with aligned corners and shifts by factor // 2 (AdelaiDet's scheme), which keeps stride-8
    mask logits registered with the stride-4 bitmasks and the image.
    """
    if factor == 1:
        return x
    h, w = x.shape[-2:]
    x = F.pad(x, (0, 1, 0, 1), mode="replicate")
    oh, ow = factor * h + 1, factor * w + 1
    x = F.interpolate(x, size=(oh, ow), mode="bilinear", align_corners=True)
    x = F.pad(x, (factor // 2, 0, factor // 2, 0), mode="replicate")
    return x[:, :, : oh - 1, : ow - 1]


def sample_at_pixels(fmap: torch.Tensor, points: torch.Tensor, stride: float) -> torch.Tensor:
    """Bilinearly sample a feature map at continuous image-pixel positions.

    Args:
        fmap: [N, C, Hf, Wf] map of the given stride over the (padded) image.
        points: [N, P, 2] (x, y) in image pixels.
        stride: image pixels per feature cell.
    Returns:
        [N, C, P] sampled values (border values outside the map).
    """
    hf, wf = fmap.shape[-2:]
    cell = (points - float(int(stride) // 2)) / stride  # continuous cell index, cell i at i*s + s//2
    norm = points.new_tensor([max(wf - 1, 1), max(hf - 1, 1)])
    grid = cell / norm * 2.0 - 1.0  # [N, P, 2]
    out = F.grid_sample(fmap, grid[:, :, None, :], mode="bilinear", padding_mode="border", align_corners=True)
    return out[..., 0]  # [N, C, P]


def unfold_wo_center(x: torch.Tensor, kernel_size: int, dilation: int) -> torch.Tensor:
    """The kernel_size**2 - 1 dilated neighbours of every pixel: [N, C, H, W] -> [N, C, K*K-1, H, W].

    Neighbour order is row-major over the kernel with the centre left out (as F.unfold would give).
    Zero-padded at the border; callers mask the padded neighbours out with an unfolded validity map.
    Built from shifted slices of one padded copy, which is several times faster than F.unfold (im2col)
    forward and backward on CPU.
    """
    h, w = x.shape[-2:]
    pad = dilation * (kernel_size // 2)
    xp = F.pad(x, (pad, pad, pad, pad))
    centre = kernel_size // 2
    shifted = [
        xp[:, :, i * dilation : i * dilation + h, j * dilation : j * dilation + w]
        for i in range(kernel_size)
        for j in range(kernel_size)
        if not (i == centre and j == centre)
    ]
    return torch.stack(shifted, dim=2)
