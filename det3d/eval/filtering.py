"""The devkit's box filters (``filter_eval_boxes``), vectorised; applied to GT and predictions alike.

A box is kept when all three hold, as in the devkit:
  1. its xy distance from the ego is strictly below its class range;
  2. it does not have zero points (GT stores lidar + radar points; predictions store -1);
  3. it is not a bicycle or motorcycle whose centre lies inside a bicycle rack of its sample.
Order is preserved, which matters: the matcher breaks ties by row order.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from det3d.eval.boxes import DetectionBoxes, RackBoxes
from det3d.eval.constants import BIKE_RACK_CLASSES, DETECTION_ID, DETECTION_NAMES
from det3d.eval.geometry import points_in_boxes


def ego_distance(boxes: DetectionBoxes, ego_xyz: np.ndarray) -> np.ndarray:
    """xy distance of each box centre from its sample's ego position.

    Computed as the devkit's ``EvalBox.ego_dist``: sqrt(sum(d**2)) with d = box - ego, which numpy
    sums element by element (no BLAS), hence plain rounding here.
    ego_xyz: (S, 3)  ->  (N,)
    """
    d = boxes.translation[:, :2] - np.asarray(ego_xyz, dtype=np.float64)[boxes.sample_idx, :2]  # (N, 2)
    sq = d ** 2
    return np.sqrt(sq[:, 0] + sq[:, 1])


def in_bike_rack(boxes: DetectionBoxes, racks: RackBoxes) -> np.ndarray:
    """Whether each bicycle/motorcycle box has its centre inside a rack of its own sample.

    Other classes are never flagged. Pairs are formed only within a sample, so the work is
    (cycle boxes) x (racks per sample), not (boxes) x (all racks).
    -> (N,) bool
    """
    flagged = np.zeros(len(boxes), dtype=bool)
    if len(racks) == 0 or len(boxes) == 0:
        return flagged
    if racks.sample_tokens != boxes.sample_tokens:
        raise ValueError("in_bike_rack: racks and boxes must share sample_tokens")
    cycle_ids = [DETECTION_ID[n] for n in BIKE_RACK_CLASSES]
    cyc = np.flatnonzero(np.isin(boxes.label, cycle_ids))  # (C,) candidate rows
    if cyc.size == 0:
        return flagged
    # Racks grouped by sample: order[start[s]:start[s] + count[s]] are the racks of sample s.
    n_samples = len(boxes.sample_tokens)
    order = np.argsort(racks.sample_idx, kind="stable")
    count = np.bincount(racks.sample_idx, minlength=n_samples)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    per_box = count[boxes.sample_idx[cyc]]  # (C,) racks to test per candidate
    box_of_pair = np.repeat(cyc, per_box)  # (M,)
    # Position of each pair within its box's rack run: 0..per_box-1.
    offset = np.arange(box_of_pair.size) - np.repeat(np.cumsum(per_box) - per_box, per_box)
    rack_of_pair = order[np.repeat(start[boxes.sample_idx[cyc]], per_box) + offset]  # (M,)
    inside = points_in_boxes(boxes.translation[box_of_pair], racks.translation[rack_of_pair],
                             racks.size[rack_of_pair], racks.rotation[rack_of_pair])  # (M,)
    flagged[box_of_pair[inside]] = True
    return flagged


def keep_mask(boxes: DetectionBoxes, ego_xyz: np.ndarray, racks: RackBoxes,
              class_range: Mapping[str, float]) -> np.ndarray:
    """The rows the devkit's ``filter_eval_boxes`` keeps.  -> (N,) bool"""
    max_dist = np.array([class_range[n] for n in DETECTION_NAMES], dtype=np.float64)  # (10,)
    keep = ego_distance(boxes, ego_xyz) < max_dist[boxes.label]
    keep &= boxes.num_pts != 0
    keep &= ~in_bike_rack(boxes, racks)
    return keep


def filter_boxes(boxes: DetectionBoxes, ego_xyz: np.ndarray, racks: RackBoxes,
                 class_range: Mapping[str, float]) -> DetectionBoxes:
    """The boxes ``filter_eval_boxes`` keeps, in their original order."""
    return boxes.select(keep_mask(boxes, ego_xyz, racks, class_range))
