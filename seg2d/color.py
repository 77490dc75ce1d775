"""sRGB -> CIE L*a*b* (D65) in torch, for BoxInst's colour affinity.

Same constants as skimage.color.rgb2lab (which the reference code calls on the CPU): sRGB gamma decode,
the sRGB -> XYZ matrix, the D65 white point and the CIE f(t) with its linear toe.
"""
from __future__ import annotations

import torch

__all__ = ["rgb_to_lab"]

_RGB_TO_XYZ = (
    (0.412453, 0.357580, 0.180423),
    (0.212671, 0.715160, 0.072169),
    (0.019334, 0.119193, 0.950227),
)
_WHITE_D65 = (0.95047, 1.0, 1.08883)


def rgb_to_lab(rgb: torch.Tensor) -> torch.Tensor:
    """[..., 3, H, W] RGB in [0, 255] -> [..., 3, H, W] Lab (L in [0, 100], a and b roughly [-128, 127])."""
    c = (rgb.to(torch.float32) / 255.0).clamp(0.0, 1.0)
    linear = torch.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)
    m = torch.tensor(_RGB_TO_XYZ, dtype=linear.dtype, device=linear.device)
    xyz = torch.einsum("ij,...jhw->...ihw", m, linear)
    white = torch.tensor(_WHITE_D65, dtype=linear.dtype, device=linear.device).reshape(3, 1, 1)
    t = xyz / white
    f = torch.where(t > 0.008856, t.clamp(min=1e-12) ** (1.0 / 3.0), 7.787 * t + 16.0 / 116.0)
    fx, fy, fz = f.unbind(dim=-3)
    lab = torch.stack((116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)), dim=-3)
    return lab
