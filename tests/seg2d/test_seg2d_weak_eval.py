"""seg2d.weak_eval: box AP against the weak boxes and PLA point agreement, on hand-made predictions."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from seg2d.data import TrainImage
from seg2d.fcos_postprocess import Detections
from seg2d.model import RawPrediction
from seg2d.weak_eval import weak_metrics

H, W = 64, 96


def _item() -> TrainImage:
    boxes = np.array([[8, 8, 40, 40], [50, 20, 90, 60]], np.float32)
    # Per box: 2 foreground points at its centre, 2 background points in its corners, 1 unlabelled.
    pc = np.array([[[24, 24], [22, 26], [9, 9], [39, 39], [30, 30]],
                   [[70, 40], [72, 42], [51, 21], [89, 59], [60, 30]]], np.float32)
    pl = np.array([[1, 1, 0, 0, -1], [1, 1, 0, 0, -1]], np.float32)
    return TrainImage(image=np.zeros((H, W, 3), np.uint8), boxes=boxes, labels=np.array([2, 5]), point_coords=pc,
                      point_labels=pl, gcr_coords=np.zeros((2, 0, 2), np.float32),
                      gcr_xyz=np.zeros((2, 0, 3), np.float32), gcr_valid=np.zeros((2, 0), bool))


class _Fixed:
    """A stand-in model whose predict returns the given detections and stride-4 masks."""

    def __init__(self, boxes, classes, masks):
        self.boxes, self.classes, self.masks = boxes, classes, masks

    def eval(self):
        return self

    def predict(self, batch, sizes):
        n = len(self.boxes)
        det = Detections(torch.tensor(self.boxes, dtype=torch.float32).reshape(-1, 4),
                         torch.linspace(0.9, 0.5, n), torch.tensor(self.classes, dtype=torch.long),
                         torch.zeros(n, 2), torch.zeros(n, dtype=torch.long), torch.zeros(n, 1))
        return [RawPrediction(det, self.masks, sizes[0], 4)]


def _core_masks(boxes, shrink=6.0):
    """Stride-4 masks that are 1 on cells whose pixel (4k + 2) lies in the box shrunk by ``shrink``."""
    ys = torch.arange(H // 4) * 4.0 + 2
    xs = torch.arange(W // 4) * 4.0 + 2
    out = []
    for x1, y1, x2, y2 in boxes:
        iy = (ys >= y1 + shrink) & (ys <= y2 - shrink)
        ix = (xs >= x1 + shrink) & (xs <= x2 - shrink)
        out.append((iy[:, None] & ix[None]).float())
    return torch.stack(out) if out else torch.zeros(0, H // 4, W // 4)


def test_perfect_predictions_score_100():
    item = _item()
    m = weak_metrics(_Fixed(item.boxes.tolist(), [2, 5], _core_masks(item.boxes)), [item])
    assert m["box_AP"] == pytest.approx(100.0) and m["points"] == 8
    assert m["point_agreement"] == 100.0 and m["matched_point_share"] == 100.0


def test_wrong_class_or_missing_detection_counts_points_as_background():
    item = _item()
    # The second box is detected with the wrong class: its 2 positives are misses, its negatives hits.
    m = weak_metrics(_Fixed(item.boxes.tolist(), [2, 7], _core_masks(item.boxes)), [item])
    assert m["point_agreement"] == pytest.approx(100.0 * 6 / 8)
    assert m["point_agreement_pos"] == 50.0 and m["point_agreement_neg"] == 100.0
    assert m["point_agreement_matched"] == 100.0 and m["matched_point_share"] == 50.0
    none = weak_metrics(_Fixed([], [], _core_masks([])), [item])
    assert none["box_AP"] == 0.0 and none["point_agreement_pos"] == 0.0 and none["point_agreement_neg"] == 100.0


def test_a_mask_filling_the_box_loses_the_corner_negatives():
    item = _item()
    full = _core_masks(item.boxes, shrink=-4.0)  # covers the whole box, corners included
    m = weak_metrics(_Fixed(item.boxes.tolist(), [2, 5], full), [item])
    assert m["point_agreement_pos"] == 100.0 and m["point_agreement_neg"] == 0.0
