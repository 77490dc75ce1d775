"""The three FCOS losses, as plain functions of tensors (summed; callers normalise)."""
from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["giou_loss", "sigmoid_focal_loss"]


def sigmoid_focal_loss(
    logits: torch.Tensor, targets: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0
) -> torch.Tensor:
    """Summed focal loss, -alpha_t (1 - p_t)^gamma log p_t, over every element (Lin et al. 2017).

    ``alpha`` weighs the positives and 1 - alpha the negatives; alpha < 0 disables the weighting.
    """
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = p * targets + (1 - p) * (1 - targets)
    loss = ce * (1 - p_t) ** gamma
    if alpha >= 0:
        loss = loss * (alpha * targets + (1 - alpha) * (1 - targets))
    return loss.sum()


def giou_loss(
    pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None, eps: float = 1e-7
) -> torch.Tensor:
    """Summed (weighted) 1 - GIoU between two sets of ltrb distances [N, 4] measured from the same locations.

    Both boxes share the anchor point, so intersection and enclosing widths are sums of per-side minima and
    maxima. FCOS weights each location by its centerness target.
    """
    pl, pt, pr, pb = pred.unbind(dim=1)
    tl, tt, tr, tb = target.unbind(dim=1)
    pred_area = (pl + pr) * (pt + pb)
    target_area = (tl + tr) * (tt + tb)
    inter = (torch.minimum(pl, tl) + torch.minimum(pr, tr)) * (torch.minimum(pt, tt) + torch.minimum(pb, tb))
    enclose = (torch.maximum(pl, tl) + torch.maximum(pr, tr)) * (torch.maximum(pt, tt) + torch.maximum(pb, tb))
    union = pred_area + target_area - inter
    iou = inter / union.clamp(min=eps)
    giou = iou - (enclose - union) / enclose.clamp(min=eps)
    loss = 1.0 - giou
    if weight is not None:
        loss = loss * weight
    return loss.sum()
