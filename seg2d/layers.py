"""Small building blocks shared by the seg2d modules.

Coordinate convention used throughout seg2d: continuous pixel coordinates (x right, y down) with the
centre of pixel (r, c) at (c, r), the OpenCV convention ``scenes.geometry.project_points`` uses, so the
pixel a point falls in is floor(uv + 0.5). Cell i of a stride-s map sits at pixel i * s + s // 2 (the FCOS
locations of AdelaiDet). Every map follows it exactly: the box bitmasks and the image validity are sampled
at pixels 4k + 2, and :func:`upsample_cells` moves values between strides on that grid (stride-8 cell j at
pixel 8j + 4 lands between stride-4 cells 2j and 2j + 1, at pixels 8j + 2 and 8j + 6).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "FrozenBatchNorm2d",
    "Scale",
    "cell_interp_matrix",
    "gather_rows",
    "make_norm",
    "sample_at_pixels",
    "unfold_wo_center",
    "upsample_cells",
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


def cell_interp_matrix(n_in: int, n_out: int, in_stride: int, out_stride: int) -> torch.Tensor:
    """[n_out, n_in] linear-interpolation weights from a stride-``in_stride`` cell grid to a stride-``out_stride`` one.

    Output cell k sits at pixel k * out_stride + out_stride // 2, which is continuous input cell
    (k * out_stride + out_stride // 2 - in_stride // 2) / in_stride; positions beyond the first / last
    input cell take its value (replicate border). Each row sums to 1.
    """
    k = torch.arange(n_out, dtype=torch.float64)
    t = ((k * out_stride + out_stride // 2 - in_stride // 2) / in_stride).clamp(0, max(n_in - 1, 0))
    i0 = t.floor().clamp(max=max(n_in - 2, 0)).long()
    frac = t - i0
    mat = torch.zeros(n_out, n_in, dtype=torch.float64)
    rows = torch.arange(n_out)
    mat[rows, i0] = 1.0 - frac
    mat[rows, (i0 + 1).clamp(max=n_in - 1)] += frac
    return mat


def upsample_cells(
    x: torch.Tensor, in_stride: int, out_stride: int, out_hw: tuple[int, int] | None = None
) -> torch.Tensor:
    """Bilinearly resample [..., H, W] cell maps from ``in_stride`` to ``out_stride`` on the s // 2 grid.

    The output is ``out_hw`` cells (default H * in_stride / out_stride by W * ...). Written as two small
    matrix products: exact for any integer strides (AdelaiDet's aligned bilinear is exact only when the
    output stride is 1: x2 from stride 8 to 4 puts the value of pixel 8j + 2 into cell 2j, a 2 px shift),
    deterministic, differentiable, and bf16-friendly under autocast.
    """
    if in_stride == out_stride and (out_hw is None or tuple(out_hw) == tuple(x.shape[-2:])):
        return x
    h, w = x.shape[-2:]
    if out_hw is None:
        if in_stride % out_stride:
            raise ValueError(f"pass out_hw when {in_stride} is not a multiple of {out_stride}")
        f = in_stride // out_stride
        out_hw = (h * f, w * f)
    a_h = cell_interp_matrix(h, out_hw[0], in_stride, out_stride).to(x.device, x.dtype)
    a_w = cell_interp_matrix(w, out_hw[1], in_stride, out_stride).to(x.device, x.dtype)
    return a_h @ x @ a_w.T  # [..., Ho, Wo]


def gather_rows(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[index]`` along dim 0, with a deterministic backward.

    Autograd's backward of ``x[index]`` accumulates rows with an index_put that is not bitwise
    reproducible on a multi-threaded CPU when ``index`` repeats (many proposals share one image), which
    made two same-seed trainings drift apart after a few iterations. A one-hot matrix product has the
    same value and a reproducible backward (a plain matrix product again).
    """
    onehot = torch.zeros(index.shape[0], x.shape[0], dtype=x.dtype, device=x.device)
    onehot[torch.arange(index.shape[0], device=x.device), index] = 1.0
    return (onehot @ x.reshape(x.shape[0], -1)).reshape(index.shape[0], *x.shape[1:])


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
