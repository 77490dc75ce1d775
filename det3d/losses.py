"""CenterPoint's losses as sums and counts, so the caller can normalise over the global batch.

CenterPoint's focal loss on the clamped sigmoid: positives ``(1 - p)^2 log p`` at the peak cells,
negatives ``(1 - y)^4 p^2 log(1 - p)`` over every cell; the loss is ``-(pos + neg) / max(num_objects, 1)``.
Regression: L1 between the predictions gathered at the peak cells and the targets, per channel, masked
where a target is unknown (nan velocity), normalised by that channel's number of valid targets and
weighted by the code weights.
"""
from __future__ import annotations

import torch

PROB_EPS = 1e-4  # CenterPoint clamps the sigmoid to [1e-4, 1 - 1e-4]


def clamped_sigmoid(logits: torch.Tensor) -> torch.Tensor:
    return torch.sigmoid(logits).clamp(PROB_EPS, 1 - PROB_EPS)


def gather_cells(maps: torch.Tensor, ind: torch.Tensor) -> torch.Tensor:
    """[B, C, H, W] maps at flat cells ind [B, M] -> [B, M, C]."""
    b, c = maps.shape[:2]
    flat = maps.reshape(b, c, -1)                                    # [B, C, H*W]
    return flat.gather(2, ind[:, None, :].expand(b, c, ind.shape[1])).transpose(1, 2)


def focal_loss_sums(prob: torch.Tensor, target: torch.Tensor, ind: torch.Tensor, mask: torch.Tensor,
                    cat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Returns (-(pos + neg) summed over the batch, number of objects).

    prob, target [B, C, H, W]; ind, cat [B, M] long; mask [B, M] bool.
    """
    neg = (torch.log(1 - prob) * prob.pow(2) * (1 - target).pow(4)).sum()
    b, c, h, w = prob.shape
    pos_prob = prob.reshape(b, -1).gather(1, cat * (h * w) + ind)     # [B, M]
    m = mask.to(prob.dtype)
    pos = (torch.log(pos_prob) * (1 - pos_prob).pow(2) * m).sum()
    return -(pos + neg), m.sum()


def reg_l1_sums(pred: torch.Tensor, ind: torch.Tensor, target: torch.Tensor, valid: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel L1 sums and valid counts. pred [B, R, H, W]; ind [B, M]; target, valid [B, M, R]."""
    p = gather_cells(pred, ind)                                      # [B, M, R]
    v = valid.to(p.dtype)
    l1 = (torch.abs(p - target) * v).sum(dim=(0, 1))                 # [R]
    return l1, v.sum(dim=(0, 1))
