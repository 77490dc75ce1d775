"""BoxInst's box-supervised mask losses: projection (dice of axis max-projections) and colour pairwise.

All maps live at the mask output stride (4): cell k of such a map sits on image pixel 4k + 2, which is
where the box bitmask and the image validity mask are sampled (see :mod:`seg2d.layers`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .color import rgb_to_lab
from .layers import unfold_wo_center

__all__ = [
    "box_bitmasks",
    "color_similarity",
    "dice_loss",
    "pairwise_loss_map",
    "pairwise_loss",
    "pairwise_weights",
    "projection_loss",
]


def box_bitmasks(boxes: torch.Tensor, mask_hw: tuple[int, int], stride: int = 4) -> torch.Tensor:
    """[K, 4] xyxy pixel boxes -> [K, Hm, Wm] {0, 1}: 1 where the cell's sample pixel centre is in the box.

    Cell k samples pixel k * stride + stride // 2 (the reference rasterises the box at full resolution and
    takes every stride-th pixel from stride // 2); a pixel belongs to the box when its centre does.
    """
    hm, wm = mask_hw
    ys = torch.arange(hm, device=boxes.device, dtype=torch.float32) * stride + stride // 2
    xs = torch.arange(wm, device=boxes.device, dtype=torch.float32) * stride + stride // 2
    b = boxes.to(torch.float32)
    in_y = (ys[None] >= b[:, 1:2]) & (ys[None] <= b[:, 3:4])  # [K, Hm]
    in_x = (xs[None] >= b[:, 0:1]) & (xs[None] <= b[:, 2:3])  # [K, Wm]
    return (in_y[:, :, None] & in_x[:, None, :]).to(torch.float32)


def dice_loss(x: torch.Tensor, target: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """Per-row 1 - 2 sum(x t) / (sum(x^2) + sum(t^2) + eps) of [N, ...] -> [N]."""
    x = x.flatten(1)
    target = target.flatten(1)
    inter = (x * target).sum(dim=1)
    union = (x * x).sum(dim=1) + (target * target).sum(dim=1) + eps
    return 1.0 - 2.0 * inter / union


def projection_loss(
    mask_probs: torch.Tensor, bitmasks: torch.Tensor, normaliser: torch.Tensor | float | None = None
) -> torch.Tensor:
    """Mean over instances of dice(max_y) + dice(max_x) between mask probabilities and box bitmasks.

    Args:
        mask_probs: [P, Hm, Wm] sigmoid of the mask logits.
        bitmasks: [P, Hm, Wm] box bitmask of each instance's ground-truth box.
        normaliser: divide the sum by this instead of P (DDP: the mean P over workers).
    """
    loss_x = dice_loss(mask_probs.max(dim=1).values, bitmasks.max(dim=1).values)  # projection onto x
    loss_y = dice_loss(mask_probs.max(dim=2).values, bitmasks.max(dim=2).values)  # projection onto y
    if normaliser is None:
        return (loss_x + loss_y).mean()
    return (loss_x + loss_y).sum() / normaliser


def color_similarity(
    image: torch.Tensor, valid: torch.Tensor, stride: int = 4, kernel_size: int = 3, dilation: int = 2
) -> torch.Tensor:
    """exp(-||Lab_i - Lab_j|| / 2) between every stride-4 cell and its 8 dilated neighbours.

    Args:
        image: [3, H, W] RGB in [0, 255] (padded; H and W multiples of stride).
        valid: [H, W] 1 on real pixels, 0 on padding.
    Returns:
        [K*K-1, H/stride, W/stride]; 0 where the neighbour is padding or off the image.
    """
    small = F.avg_pool2d(image[None].to(torch.float32), kernel_size=stride, stride=stride)  # [1, 3, Hm, Wm]
    lab = rgb_to_lab(small)
    neighbours = unfold_wo_center(lab, kernel_size, dilation)  # [1, 3, 8, Hm, Wm]
    sim = torch.exp(-torch.norm(lab[:, :, None] - neighbours, dim=1) * 0.5)  # [1, 8, Hm, Wm]
    start = stride // 2
    valid_small = valid[start::stride, start::stride].to(torch.float32)[None, None]
    valid_nb = unfold_wo_center(valid_small, kernel_size, dilation)[:, 0]  # [1, 8, Hm, Wm]
    return (sim * valid_nb)[0]


def pairwise_loss_map(mask_logits: torch.Tensor, kernel_size: int = 3, dilation: int = 2) -> torch.Tensor:
    """-log(p_i p_j + (1 - p_i)(1 - p_j)) for every cell i and neighbour j: [P, Hm, Wm] -> [P, 8, Hm, Wm].

    Computed in log space (logsumexp of the "both foreground" and "both background" log-probabilities)
    so that confident logits do not underflow.
    """
    x = mask_logits[:, None]  # [P, 1, Hm, Wm]
    log_fg = F.logsigmoid(x)
    log_bg = F.logsigmoid(-x)
    fg_nb = unfold_wo_center(log_fg, kernel_size, dilation)[:, 0]  # [P, 8, Hm, Wm]
    bg_nb = unfold_wo_center(log_bg, kernel_size, dilation)[:, 0]
    log_same = torch.logaddexp(log_fg + fg_nb, log_bg + bg_nb)
    return -log_same


def pairwise_loss(
    mask_logits: torch.Tensor,
    similarity: torch.Tensor,
    bitmasks: torch.Tensor,
    color_thresh: float = 0.3,
    kernel_size: int = 3,
    dilation: int = 2,
    normaliser: torch.Tensor | float | None = None,
) -> torch.Tensor:
    """Mean pairwise loss over the edges whose colour similarity >= threshold and whose centre is in the box.

    Args:
        mask_logits: [P, Hm, Wm].
        similarity: [P, 8, Hm, Wm] colour similarity of each instance's image.
        bitmasks: [P, Hm, Wm] box bitmask of each instance's ground-truth box.
        normaliser: divide by this instead of the number of edges (DDP: the mean count over workers).
    """
    losses = pairwise_loss_map(mask_logits, kernel_size, dilation)
    weights = pairwise_weights(similarity, bitmasks, color_thresh)
    if normaliser is None:
        normaliser = weights.sum().clamp(min=1.0)
    return (losses * weights).sum() / normaliser


def pairwise_weights(similarity: torch.Tensor, bitmasks: torch.Tensor, color_thresh: float = 0.3) -> torch.Tensor:
    """[P, 8, Hm, Wm] 0/1: the edges the pairwise loss counts (similar colour, centre inside the box)."""
    return (similarity >= color_thresh).to(similarity.dtype) * bitmasks[:, None]
