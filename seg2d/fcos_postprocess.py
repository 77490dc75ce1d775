"""FCOS decoding, class-aware NMS and the optional cross-class suppression painting may apply (torch only:
torchvision is not a dependency)."""
from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from .fcos import FCOSOutputs

__all__ = ["Detections", "batched_nms", "box_iou", "cross_class_keep", "decode_detections", "nms", "painting_keep"]


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise IoU of xyxy boxes [N, 4] x [M, 4] -> [N, M]."""
    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=2)
    return inter / (area_a[:, None] + area_b[None] - inter).clamp(min=1e-9)


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou_thresh: float) -> torch.Tensor:
    """Greedy NMS; returns kept indices sorted by decreasing score.

    Greedy NMS keeps box i iff no kept box ranked above it overlaps it by more than the threshold. That
    is a fixed point of ``keep = ~(suppress^T @ keep)`` over the score-ordered upper-triangular overlap
    matrix; iterating from "keep all" settles box i by iteration i at the latest and usually in a handful
    of matrix products, instead of a Python loop over boxes.
    """
    if boxes.numel() == 0:
        return torch.zeros(0, dtype=torch.long, device=boxes.device)
    order = scores.argsort(descending=True)
    b = boxes[order]
    return order[_greedy_keep(torch.triu(box_iou(b, b) > iou_thresh, diagonal=1))]


def _greedy_keep(suppress: torch.Tensor) -> torch.Tensor:
    """[N] bool kept by greedy suppression over score-ordered boxes; ``suppress[j, i]`` (upper triangular):
    box j, ranked above i, suppresses it if kept (see :func:`nms`)."""
    overlap = suppress.to(torch.float32)
    keep = torch.ones(len(overlap), dtype=torch.bool, device=overlap.device)
    for _ in range(len(overlap)):
        new_keep = (keep.to(torch.float32) @ overlap) == 0
        if torch.equal(new_keep, keep):
            break
        keep = new_keep
    return keep


def batched_nms(boxes: torch.Tensor, scores: torch.Tensor, classes: torch.Tensor, iou_thresh: float) -> torch.Tensor:
    """Class-aware NMS: each class on its own (boxes of different classes never suppress each other).

    Returns kept indices sorted by decreasing score. Per class the overlap matrices are n_c^2 instead of
    (sum n_c)^2, which matters with FCOS's up to 1000 candidates per level.
    """
    if boxes.numel() == 0:
        return torch.zeros(0, dtype=torch.long, device=boxes.device)
    kept = []
    for c in classes.unique():
        idx = (classes == c).nonzero(as_tuple=True)[0]
        kept.append(idx[nms(boxes[idx], scores[idx], iou_thresh)])
    kept = torch.cat(kept)
    return kept[scores[kept].argsort(descending=True, stable=True)]


@dataclass
class Detections:
    """One image's detections after NMS, highest score first."""

    boxes: torch.Tensor  # [N, 4] xyxy pixels, clipped to the image
    scores: torch.Tensor  # [N] sqrt(cls prob * centerness)
    classes: torch.Tensor  # [N] class ids
    locations: torch.Tensor  # [N, 2] the FCOS location that produced it
    levels: torch.Tensor  # [N] its FPN level index
    params: torch.Tensor  # [N, P] its dynamic mask head parameters

    def select(self, keep: torch.Tensor) -> "Detections":
        """The detections where the [N] bool mask ``keep`` holds (order kept)."""
        return Detections(*(getattr(self, f.name)[keep] for f in fields(self)))


def cross_class_keep(dets: Detections, iou_thresh: float) -> torch.Tensor:
    """[N] bool: the detections greedy suppression across classes keeps at ``iou_thresh`` (>= 1: all of them).

    Decoding's NMS is class-aware, so one object can come out as two detections of different classes (a
    truck also detected as a trailer). For painting that puts a second class's score on the object's points;
    this drops a detection when a kept, higher-scoring detection of another class overlaps its box by more
    than ``iou_thresh``. Detections of one class never suppress each other here (decoding's NMS did that at
    its own threshold: crowds of one class stay). Applied after a score threshold it gives the same set as
    before it (a detection is only ever suppressed by a higher-scoring one).
    """
    n = len(dets.scores)
    keep = torch.ones(n, dtype=torch.bool, device=dets.scores.device)
    if iou_thresh >= 1.0 or n == 0:
        return keep
    order = dets.scores.argsort(descending=True)
    b, c = dets.boxes[order], dets.classes[order]
    suppress = (box_iou(b, b) > iou_thresh) & (c[:, None] != c[None, :])  # [j, i]
    keep[order] = _greedy_keep(torch.triu(suppress, diagonal=1))
    return keep


def painting_keep(dets: Detections, min_score: float = 0.0, cross_class_iou: float = 1.0) -> torch.Tensor:
    """[N] bool: the detections painting keeps, those scoring >= ``min_score`` that cross-class suppression at
    ``cross_class_iou`` then keeps (:func:`cross_class_keep`; 1: off). One definition for the model's
    prediction and for sweeps that filter one unfiltered prediction many ways."""
    keep = dets.scores >= min_score
    if cross_class_iou < 1.0:
        keep[keep.clone()] = cross_class_keep(dets.select(keep), cross_class_iou)
    return keep


def decode_detections(
    out: FCOSOutputs,
    image_sizes: list[tuple[int, int]],
    score_thresh: float = 0.05,
    pre_nms_topk: int = 1000,
    nms_thresh: float = 0.6,
    max_detections: int = 100,
) -> list[Detections]:
    """Threshold on the class probability, rank by class prob * centerness, NMS per class (FCOS inference)."""
    results = []
    cls_prob = out.cls_logits.sigmoid()  # [B, L, C]
    ctr_prob = out.ctrness.sigmoid()  # [B, L]
    for b, (h, w) in enumerate(image_sizes):
        cand = cls_prob[b] > score_thresh  # [L, C]
        ranked = (cls_prob[b] * ctr_prob[b][:, None])[cand]  # [M]
        loc_idx, cls_idx = cand.nonzero(as_tuple=True)
        # Top-k per level, as FCOS does, so a large P3 cannot crowd out the coarse levels.
        keep_parts = []
        for level in out.loc_levels.unique():
            sel = (out.loc_levels[loc_idx] == level).nonzero(as_tuple=True)[0]
            if len(sel) > pre_nms_topk:
                sel = sel[ranked[sel].topk(pre_nms_topk).indices]
            keep_parts.append(sel)
        sel = torch.cat(keep_parts) if keep_parts else loc_idx.new_zeros(0)
        loc_idx, cls_idx, ranked = loc_idx[sel], cls_idx[sel], ranked[sel]
        loc = out.locations[loc_idx]
        dist = out.reg[b, loc_idx] * out.loc_strides[loc_idx, None]
        boxes = torch.cat((loc - dist[:, :2], loc + dist[:, 2:]), dim=1)
        boxes[:, 0::2] = boxes[:, 0::2].clamp(0, w)
        boxes[:, 1::2] = boxes[:, 1::2].clamp(0, h)
        valid = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        idx = valid.nonzero(as_tuple=True)[0]
        kept = idx[batched_nms(boxes[idx], ranked[idx], cls_idx[idx], nms_thresh)][:max_detections]
        results.append(
            Detections(
                boxes=boxes[kept],
                scores=ranked[kept].sqrt(),
                classes=cls_idx[kept],
                locations=loc[kept],
                levels=out.loc_levels[loc_idx[kept]],
                params=out.params[b, loc_idx[kept]],
            )
        )
    return results
