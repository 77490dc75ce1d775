"""The PLA point loss and label propagation (model side, torch).

The data loader stores ``store_points`` labelled points per instance (:mod:`seg2d.pla`); every iteration
draws ``train_points`` of them, optionally propagates their labels to similar-looking neighbours (paper
Eq. 6), samples the instance's mask logits there and applies BCE.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .layers import sample_at_pixels

__all__ = ["point_loss", "propagate_labels", "sample_point_logits", "subsample_points"]


def subsample_points(
    coords: torch.Tensor, labels: torch.Tensor, num: int, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw num/2 positives and num/2 negatives per instance from the stored points.

    Args:
        coords: [K, S, 2]; labels: [K, S] in {1, 0, -1}.
    Returns:
        coords [K, num, 2] and labels [K, num]; a slot that found no point of its label is -1 (ignored).
    """
    k, s = labels.shape
    half = num // 2
    out_c, out_l = [], []
    for value in (1.0, 0.0):
        # Random keys in [0, 1) for members, >= 2 for the rest: the smallest keys are random members.
        # Draw on the generator's device (a CPU generator may drive a CUDA model), then move.
        dev = generator.device if generator is not None else labels.device
        keys = torch.rand((k, s), generator=generator, device=dev).to(labels.device) + 2.0 * (labels != value)
        idx = keys.topk(min(half, s), dim=1, largest=False).indices  # [K, half]
        lab = labels.gather(1, idx)
        out_c.append(coords.gather(1, idx[..., None].expand(-1, -1, 2)))
        out_l.append(torch.where(lab == value, lab, torch.full_like(lab, -1.0)))
    return torch.cat(out_c, 1), torch.cat(out_l, 1)


def propagate_labels(
    features: torch.Tensor,
    feat_stride: int,
    coords: torch.Tensor,
    labels: torch.Tensor,
    boxes: torch.Tensor,
    image_hw: tuple[int, int],
    spacing: float = 4.0,
    radius: int = 1,
    tau: float = 0.9,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Label propagation (LWSIS Eq. 6): neighbours that look like a labelled point inherit its label.

    The neighbours of a labelled point are the (2 radius + 1)^2 - 1 positions ``spacing`` pixels apart
    around it (one mask cell at stride 4). A neighbour receives the point's label when the cosine
    similarity of the detached backbone features there exceeds tau and it lies in the instance's box and
    the image; otherwise it is -1.

    Args:
        features: [C, Hf, Wf] backbone (P3) features of the image, detached.
        coords: [K, S, 2] labelled points; labels: [K, S]; boxes: [K, 4] xyxy.
    Returns:
        coords [K, S * (1 + M), 2] and labels, the originals first.
    """
    k, s, _ = coords.shape
    r = torch.arange(-radius, radius + 1, device=coords.device, dtype=coords.dtype) * spacing
    oy, ox = torch.meshgrid(r, r, indexing="ij")
    offsets = torch.stack((ox.reshape(-1), oy.reshape(-1)), dim=1)
    offsets = offsets[(offsets != 0).any(dim=1)]  # [M, 2]
    m = offsets.shape[0]
    nb = coords[:, :, None, :] + offsets[None, None]  # [K, S, M, 2]
    if k == 0 or s == 0:
        # Same widths as the non-empty case, so images without boxes concatenate with the others.
        return torch.cat((coords, nb.reshape(k, s * m, 2)), 1), torch.cat((labels, labels.new_full((k, s * m), -1.0)), 1)
    with torch.no_grad():
        fmap = features.detach()[None]
        pts = torch.cat((coords, nb.reshape(k, s * m, 2)), dim=1).reshape(1, -1, 2)
        f = F.normalize(sample_at_pixels(fmap, pts, feat_stride)[0], dim=0).T  # [K*S*(1+M), C]
        f = f.reshape(k, s * (1 + m), -1)
        f_src, f_nb = f[:, :s], f[:, s:].reshape(k, s, m, -1)
        sim = (f_src[:, :, None] * f_nb).sum(dim=-1)  # [K, S, M]
    h, w = image_hw
    inside = ((nb[..., 0] >= boxes[:, None, None, 0]) & (nb[..., 0] <= boxes[:, None, None, 2])
              & (nb[..., 1] >= boxes[:, None, None, 1]) & (nb[..., 1] <= boxes[:, None, None, 3])
              & (nb[..., 0] >= -0.5) & (nb[..., 0] < w - 0.5) & (nb[..., 1] >= -0.5) & (nb[..., 1] < h - 0.5))
    accept = (sim > tau) & inside & (labels[:, :, None] >= 0)
    nb_labels = torch.where(accept, labels[:, :, None].expand(-1, -1, m), torch.full_like(sim, -1.0))
    return torch.cat((coords, nb.reshape(k, s * m, 2)), 1), torch.cat((labels, nb_labels.reshape(k, s * m)), 1)


def sample_point_logits(mask_logits: torch.Tensor, coords: torch.Tensor, mask_stride: int = 4) -> torch.Tensor:
    """Bilinearly sample [P, 1, Hm, Wm] stride-4 mask logits at [P, S, 2] image pixels -> [P, S]."""
    return sample_at_pixels(mask_logits, coords, mask_stride)[:, 0]


def point_loss(
    point_logits: torch.Tensor, labels: torch.Tensor, normaliser: torch.Tensor | float | None = None
) -> torch.Tensor:
    """Mean BCE-with-logits over the labelled (label >= 0) points; an exact, graph-connected 0 if none.

    ``normaliser`` replaces the number of labelled points (DDP: the mean count over workers).
    """
    valid = labels >= 0
    if not valid.any():
        return point_logits.sum() * 0.0
    bce = F.binary_cross_entropy_with_logits(point_logits[valid], labels[valid].to(point_logits.dtype),
                                             reduction="sum")
    return bce / (valid.sum() if normaliser is None else normaliser)
