"""Painting accuracy against ground-truth 3D boxes (diagnostics, tests, docs/PAINTING.md numbers).

The ground-truth channel of a point is 1 + the class of the box that contains it (the first, if boxes
overlap), else 0 (background). "Seen" means painted by at least one camera (scores sum > 0).
"""
from __future__ import annotations

import numpy as np

from scenes.layout import SCORE_CHANNELS, SCORES_START
from scenes.geometry import points_in_boxes
from scenes.structures import Boxes3D


def gt_channels(points: np.ndarray, boxes: Boxes3D) -> tuple[np.ndarray, np.ndarray]:
    """([N] ground-truth channel per point, [N, M] point-in-box matrix)."""
    inside = points_in_boxes(points[:, :3], boxes.centers, boxes.sizes, boxes.yaws)
    gt = np.zeros(len(points), np.int64)
    any_in = inside.any(axis=1)
    if any_in.any():  # argmax over a frame without boxes has no axis to reduce
        gt[any_in] = 1 + boxes.labels[inside[any_in].argmax(axis=1)]
    return gt, inside


def painting_accuracy(painted: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """Point-level agreement of the argmax channel with ``gt`` over the seen points.

    fg_seen: fraction of object points seen; fg_recall: seen object points painted their class;
    fg_precision: seen points painted a class that are that class's; bg_bleed: seen background points
    painted some class; per-class recall as ``recall/<class>``.
    """
    seen, pred = seen_and_argmax(painted)
    fg = gt > 0
    out = {"points": float(len(gt)), "seen": float(seen.mean()) if len(gt) else 0.0, "fg_points": float(fg.sum()),
           **point_agreement(gt, pred, seen)}
    for k in range(1, len(SCORE_CHANNELS)):
        m = seen & (gt == k)
        if m.any():
            out[f"recall/{SCORE_CHANNELS[k]}"] = _ratio((m & (pred == k)).sum(), m.sum())
    return out


def seen_and_argmax(painted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([N] seen by a camera, [N] argmax channel, -1 where unseen) of painted points."""
    scores = painted[:, SCORES_START:]
    seen = scores.sum(axis=1) > 0
    return seen, np.where(seen, scores.argmax(axis=1), -1)


def point_agreement(gt: np.ndarray, pred: np.ndarray, seen: np.ndarray) -> dict[str, float]:
    """fg_seen, fg_recall, fg_precision and bg_bleed (:func:`painting_accuracy`) of per-point channels; nan
    where a ratio has no points."""
    fg = gt > 0
    return {"fg_seen": _ratio((fg & seen).sum(), fg.sum()),
            "fg_recall": _ratio((fg & seen & (pred == gt)).sum(), (fg & seen).sum()),
            "fg_precision": _ratio((seen & (pred > 0) & (pred == gt)).sum(), (seen & (pred > 0)).sum()),
            "bg_bleed": _ratio((~fg & seen & (pred > 0)).sum(), (~fg & seen).sum())}


def per_box_accuracy(painted: np.ndarray, inside: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per box: (fraction of its seen points whose argmax is its class (nan if none seen), seen count)."""
    scores = painted[:, SCORES_START:]
    seen = scores.sum(axis=1) > 0
    pred = scores.argmax(axis=1)
    frac = np.full(inside.shape[1], np.nan)
    count = np.zeros(inside.shape[1], np.int64)
    for j in range(inside.shape[1]):
        m = inside[:, j] & seen
        count[j] = m.sum()
        if count[j]:
            frac[j] = (pred[m] == labels[j] + 1).mean()
    return frac, count


def _ratio(a, b) -> float:
    return float(a) / float(b) if b else float("nan")


def sweep_gt_channels(points: np.ndarray, boxes: Boxes3D) -> np.ndarray:
    """[N] ground-truth channel per point with each box moved back to the point's sweep time.

    A point with time lag tau was measured at t_key - tau, when an object of velocity v (keyframe LiDAR
    frame, nan counted as 0) stood at centre - v * tau: this is the object's own point at that time.
    """
    gt = np.zeros(len(points), np.int64)
    vel = np.nan_to_num(boxes.velocities)
    for lag in np.unique(points[:, 4]):
        sel = np.flatnonzero(points[:, 4] == lag)
        centers = boxes.centers.copy()
        centers[:, :2] -= vel * float(lag)
        inside = points_in_boxes(points[sel, :3], centers, boxes.sizes, boxes.yaws)
        hit = inside.any(axis=1)
        gt[sel[hit]] = 1 + boxes.labels[inside[hit].argmax(axis=1)]
    return gt


def moving_mask(points: np.ndarray, boxes: Boxes3D, min_speed: float = 1.0) -> np.ndarray:
    """[N] points that belong (at their own sweep time) to a box moving faster than ``min_speed`` m/s."""
    vel = np.nan_to_num(boxes.velocities)
    fast = np.linalg.norm(vel, axis=1) > min_speed
    out = np.zeros(len(points), bool)
    if not fast.any():
        return out
    for lag in np.unique(points[:, 4]):
        sel = np.flatnonzero(points[:, 4] == lag)
        centers = boxes.centers[fast].copy()
        centers[:, :2] -= vel[fast] * float(lag)
        out[sel] = points_in_boxes(points[sel, :3], centers, boxes.sizes[fast], boxes.yaws[fast]).any(axis=1)
    return out


BLEED_SOURCES: tuple[str, ...] = ("reference", "near", "far")
_REFERENCE, _NEAR, _FAR = range(len(BLEED_SOURCES))


def same_points(reference: np.ndarray, painted: np.ndarray) -> bool:
    """Whether two painted clouds hold the same points in the same order (their x, y, z): two stores painted
    from one split with the same sweeps and near-range cut, whatever their score sources."""
    return reference.shape == painted.shape and np.array_equal(reference[:, :3], painted[:, :3])


def bleed_sources(painted: np.ndarray, gt: np.ndarray, boxes: Boxes3D, margin: float = 1.0,
                  reference: np.ndarray | None = None) -> np.ndarray:
    """[N] where each bleeding point comes from: index into ``BLEED_SOURCES``, -1 for a point that does not bleed.

    A point bleeds when it lies outside every GT box (``gt`` 0), is seen, and its top score is a foreground
    class. Its source is the first that applies:
      reference: ``reference`` (the same points painted by another source, e.g. the GT masks) also paints it a
          foreground class, so painting itself puts it there (the LiDAR-camera parallax behind an object's edge,
          the ground under its silhouette), not the masks;
      near: it lies within ``margin`` metres of a GT box (every box grown by ``margin`` on each side): a mask
          that overshoots an object's outline;
      far: anywhere else, more than ``margin`` from every object in 3D: a mask where there is no object (a road
          patch), or one reaching past an object's outline in the image onto what stands behind it (a building
          face); the split does not tell these two apart.
    """
    if reference is not None and reference.shape != painted.shape:
        raise ValueError(f"reference has shape {reference.shape}, painted {painted.shape}: not the same points")
    seen, pred = seen_and_argmax(painted)
    out = np.full(len(painted), -1, np.int8)
    bleeding = np.flatnonzero((gt == 0) & seen & (pred > 0))
    rest = bleeding
    if reference is not None:
        ref_seen, ref_pred = seen_and_argmax(reference[bleeding])
        by_ref = ref_seen & (ref_pred > 0)
        out[bleeding[by_ref]] = _REFERENCE
        rest = bleeding[~by_ref]
    grown = boxes.sizes + 2.0 * margin
    near = points_in_boxes(painted[rest, :3], boxes.centers, grown, boxes.yaws).any(axis=1)
    out[rest] = np.where(near, _NEAR, _FAR)
    return out
