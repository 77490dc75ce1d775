"""What weak training may see on a held-out slice of the training scenes: box AP and PLA point agreement.

Schedules, learning rates and thresholds are chosen on held-out *training* scenes, never on val, and
without ground-truth masks. Two measures need only what training already reads:

- **box AP** (COCO, in percent) of the detections against the weak 2D boxes (projected 3D boxes kept by
  the LiDAR visibility rule of :mod:`seg2d.data`), at the model's input scale;
- **point agreement**: at every labelled PLA point (LiDAR-refined foreground 1 / background 0) of a weak
  box, whether the mask of the best same-class detection with IoU >= 0.5 says the same (probability > 0.5).
  A box without such a detection counts its points as predicted background. "matched" restricts the
  mean to boxes that have a detection, so mask quality and detection recall can be read apart.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from .coco_eval import CocoAccumulator
from .data import TrainImage
from .layers import sample_at_pixels
from .model import LWSISModel, RawPrediction
from .targets import batch_images

__all__ = ["MATCH_IOU", "weak_metrics"]

MATCH_IOU = 0.5


def _box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[K, 4] x [N, 4] xyxy -> [K, N] IoU."""
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=2)
    area = lambda x: (x[:, 2] - x[:, 0]).clamp(min=0) * (x[:, 3] - x[:, 1]).clamp(min=0)  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None] - inter).clamp(min=1e-9)


def _point_hits(item: TrainImage, raw: RawPrediction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per labelled point of the image: (label, predicted foreground?, its box has a matched detection?)."""
    labels = torch.from_numpy(item.point_labels)  # [K, S]
    k = labels.shape[0]
    pred = torch.zeros(labels.shape, dtype=torch.bool)
    matched = torch.zeros(k, dtype=torch.bool)
    det = raw.detections
    if k and len(det.scores):
        iou = _box_iou(torch.from_numpy(item.boxes), det.boxes)  # [K, N]
        same = torch.from_numpy(item.labels)[:, None] == det.classes[None, :]
        # Detections are sorted best first: the first qualifying one is the best-scoring match.
        ok = (iou >= MATCH_IOU) & same
        matched = ok.any(dim=1)
        best = ok.to(torch.int8).argmax(dim=1)  # [K]
        coords = torch.from_numpy(item.point_coords)  # [K, S, 2]
        probs = sample_at_pixels(raw.mask_probs[best][:, None], coords, raw.mask_stride)[:, 0]  # [K, S]
        pred = (probs > 0.5) & matched[:, None]
    use = labels >= 0
    return (labels[use].numpy(), pred[use].numpy(), matched[:, None].expand_as(labels)[use].numpy())


@torch.no_grad()
def weak_metrics(model: LWSISModel, items: Sequence[TrainImage], batch_size: int = 4) -> dict:
    """Box AP / AP50 against the weak boxes and PLA point agreement (all, positives, negatives, matched)."""
    model.eval()
    acc = CocoAccumulator(iou_type="bbox")
    lab_all, pred_all, match_all = [], [], []
    for i in range(0, len(items), batch_size):
        chunk = items[i : i + batch_size]
        batch, sizes = batch_images([it.image for it in chunk])
        for item, raw in zip(chunk, model.predict(batch, sizes)):
            h, w = item.image.shape[:2]
            image_id = acc.add_image(w, h)
            acc.add_gt_boxes(image_id, item.boxes, item.labels)
            d = raw.detections
            acc.add_box_predictions(image_id, d.boxes.tolist(), d.classes.tolist(), d.scores.tolist())
            lab, pred, match = _point_hits(item, raw)
            lab_all.append(lab), pred_all.append(pred), match_all.append(match)
    box = acc.evaluate()
    lab, pred, match = (np.concatenate(x) if x else np.zeros(0) for x in (lab_all, pred_all, match_all))
    right = (pred == (lab > 0.5))
    mean = lambda m: round(100.0 * float(right[m].mean()), 2) if m.any() else None  # noqa: E731
    everything = np.ones(len(lab), dtype=bool)
    return {"box_AP": box["AP"], "box_AP50": box["AP50"], "box_per_class": box["per_class"],
            "point_agreement": mean(everything), "point_agreement_pos": mean(lab > 0.5),
            "point_agreement_neg": mean(lab < 0.5), "point_agreement_matched": mean(match.astype(bool)),
            "matched_point_share": round(100.0 * float(match.mean()), 2) if len(match) else None,
            "images": len(items), "boxes": int(sum(len(it.boxes) for it in items)), "points": int(len(lab))}
