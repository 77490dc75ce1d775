"""The 10 nuScenes detection classes and the devkit's mapping from the 23 nuScenes categories."""
from __future__ import annotations

import numpy as np

# The devkit's order (docs/CONVENTIONS.md); label ids 0..9 follow it.
DETECTION_CLASSES: tuple[str, ...] = (
    "car", "truck", "bus", "trailer", "construction_vehicle",
    "pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier",
)
NUM_CLASSES = len(DETECTION_CLASSES)
CLASS_TO_ID: dict[str, int] = {name: i for i, name in enumerate(DETECTION_CLASSES)}
# The score-map channels (background first, then these classes) are defined in scenes.layout.

# Mean box size (w, l, h) in metres of each class over the nuScenes v1.0 training annotations, in the order
# above: the class-size prior that PointPillars/SECOND-style nuScenes configurations use as anchors. Only
# priors use it (seg2d.depth_gate's depth extent of an instance); nothing is fitted to it.
MEAN_SIZE_WLH: tuple[tuple[float, float, float], ...] = (
    (1.95, 4.61, 1.72),    # car
    (2.46, 6.74, 2.73),    # truck
    (2.94, 11.19, 3.47),   # bus
    (2.87, 12.01, 3.82),   # trailer
    (2.73, 6.38, 3.13),    # construction_vehicle
    (0.66, 0.73, 1.76),    # pedestrian
    (0.76, 2.10, 1.44),    # motorcycle
    (0.60, 1.68, 1.27),    # bicycle
    (0.40, 0.40, 1.06),    # traffic_cone
    (2.49, 0.49, 0.98),    # barrier
)


def depth_allowance(margin: float) -> np.ndarray:
    """[NUM_CLASSES] metres a point of an object may lie from the object's median depth, seen from any side:
    half the class's mean ground-plane box diagonal (``MEAN_SIZE_WLH``), plus ``margin`` (the depth gate's
    rule: ``seg2d.depth_gate``, ``painting.sources.OracleSource``)."""
    wlh = np.asarray(MEAN_SIZE_WLH, np.float32)
    return (np.float32(0.5) * np.hypot(wlh[:, 0], wlh[:, 1]) + np.float32(margin)).astype(np.float32)

# nuScenes category -> detection class, exactly the devkit's `category_to_detection_name`. Categories not
# listed (animals, personal mobility, strollers, wheelchairs, debris, bicycle racks, ...) have no class.
CATEGORY_TO_DETECTION: dict[str, str] = {
    "movable_object.barrier": "barrier",
    "vehicle.bicycle": "bicycle",
    "vehicle.bus.bendy": "bus",
    "vehicle.bus.rigid": "bus",
    "vehicle.car": "car",
    "vehicle.construction": "construction_vehicle",
    "vehicle.motorcycle": "motorcycle",
    "human.pedestrian.adult": "pedestrian",
    "human.pedestrian.child": "pedestrian",
    "human.pedestrian.construction_worker": "pedestrian",
    "human.pedestrian.police_officer": "pedestrian",
    "movable_object.trafficcone": "traffic_cone",
    "vehicle.trailer": "trailer",
    "vehicle.truck": "truck",
}

# The 23 categories of nuScenes v1.0 (the `category` table), in the official order.
NUSCENES_CATEGORIES: tuple[str, ...] = (
    "human.pedestrian.adult", "human.pedestrian.child", "human.pedestrian.wheelchair",
    "human.pedestrian.stroller", "human.pedestrian.personal_mobility", "human.pedestrian.police_officer",
    "human.pedestrian.construction_worker", "animal", "vehicle.car", "vehicle.motorcycle", "vehicle.bicycle",
    "vehicle.bus.bendy", "vehicle.bus.rigid", "vehicle.truck", "vehicle.construction",
    "vehicle.emergency.ambulance", "vehicle.emergency.police", "vehicle.trailer", "movable_object.barrier",
    "movable_object.trafficcone", "movable_object.pushable_pullable", "movable_object.debris",
    "static_object.bicycle_rack",
)

# The 8 attributes of nuScenes v1.0 (the `attribute` table).
NUSCENES_ATTRIBUTES: tuple[str, ...] = (
    "vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
    "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving",
)

BICYCLE_RACK = "static_object.bicycle_rack"


def category_to_detection_name(category: str) -> str | None:
    """The detection class of a nuScenes category, or None if it has none (the devkit's rule)."""
    return CATEGORY_TO_DETECTION.get(category)
