"""Predictions -> the nuScenes metric's boxes and the official results JSON (global frame, quaternions,
attributes). The metric's ground truth comes from :func:`det3d.eval.gt_loader.load_ground_truth`.

Attributes follow CenterPoint's nuScenes export: moving (speed > 0.2 m/s) vehicles are
``vehicle.moving`` and moving bikes ``cycle.with_rider``; a still pedestrian is ``pedestrian.standing``
and a still bus ``vehicle.stopped``; everything else takes its class's most frequent attribute in
nuScenes train (the table CenterPoint hard-codes). Cones and barriers have none (the metric skips
their attribute error).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from det3d.eval import DetectionBoxes, make_meta, write_results
from det3d.eval.constants import ATTRIBUTE_ID, NO_ATTRIBUTE
from det3d.inference import Prediction
from scenes.classes import DETECTION_CLASSES
from scenes.geometry import yaw_to_quaternion

MOVING_SPEED = 0.2  # m/s
DEFAULT_ATTRIBUTE = {
    "car": "vehicle.parked", "truck": "vehicle.parked", "bus": "vehicle.moving", "trailer": "vehicle.parked",
    "construction_vehicle": "vehicle.parked", "pedestrian": "pedestrian.moving",
    "motorcycle": "cycle.without_rider", "bicycle": "cycle.without_rider", "traffic_cone": "", "barrier": "",
}
_VEHICLES = ("car", "construction_vehicle", "bus", "truck", "trailer")


def attribute_ids(labels: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """[N] attribute ids (-1: none) from class ids and [N, 2] velocities, CenterPoint's rule."""
    moving = np.hypot(velocities[:, 0], velocities[:, 1]) > MOVING_SPEED
    out = np.empty(len(labels), np.int64)
    for i, (lab, mv) in enumerate(zip(labels, moving)):
        name = DETECTION_CLASSES[lab]
        attr = DEFAULT_ATTRIBUTE[name]
        if mv and name in _VEHICLES:
            attr = "vehicle.moving"
        elif mv and name in ("bicycle", "motorcycle"):
            attr = "cycle.with_rider"
        elif not mv and name == "pedestrian":
            attr = "pedestrian.standing"
        elif not mv and name == "bus":
            attr = "vehicle.stopped"
        out[i] = ATTRIBUTE_ID[attr] if attr else NO_ATTRIBUTE
    return out


def predictions_to_boxes(preds: Sequence[Prediction], sample_tokens: Sequence[str] | None = None) -> DetectionBoxes:
    """Predictions (LiDAR frame) -> the metric's global-frame boxes; samples in ``sample_tokens`` order."""
    tokens = tuple(sample_tokens) if sample_tokens is not None else tuple(p.token for p in preds)
    pos = {t: i for i, t in enumerate(tokens)}
    parts = [(pos[p.token], p.global_boxes()) for p in preds]
    if not any(len(b) for _, b in parts):
        return DetectionBoxes.empty(tokens)
    idx = np.concatenate([np.full(len(b), s, np.int64) for s, b in parts])
    cat = lambda f: np.concatenate([getattr(b, f) for _, b in parts])  # noqa: E731
    labels, vel = cat("labels"), cat("velocities")
    return DetectionBoxes(tokens, sample_idx=idx, translation=cat("centers"), size=cat("sizes"),
                          rotation=yaw_to_quaternion(cat("yaws")), velocity=vel, label=labels, score=cat("scores"),
                          attribute=attribute_ids(labels, vel), num_pts=np.full(len(idx), -1, np.int64))


def write_predictions(path: str | Path, preds: Sequence[Prediction], sample_tokens: Sequence[str],
                      painted: bool) -> DetectionBoxes:
    """The official results JSON (every sample present). A painted run declares ``use_camera``."""
    boxes = predictions_to_boxes(preds, sample_tokens)
    write_results(path, boxes, make_meta(use_camera=painted, use_lidar=True))
    return boxes
