"""Fixed vocabulary of the nuScenes detection metric (devkit 1.2.0, ``eval/detection``).

These are facts of the benchmark, not settings: the class and attribute names a results file may
use, the five true-positive metrics, and the per-class rules the devkit hard-codes in its
evaluation loop (which TP metrics a class skips, and the orientation period of barriers).
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping

# The 10 detection classes, in the devkit's order; ids 0..9 (docs/CONVENTIONS.md) follow it.
DETECTION_NAMES: tuple[str, ...] = (
    "car", "truck", "bus", "trailer", "construction_vehicle",
    "pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier",
)
DETECTION_ID: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(DETECTION_NAMES)})

# The 8 attributes; a box without an attribute stores the empty string (id -1 in our arrays).
ATTRIBUTE_NAMES: tuple[str, ...] = (
    "pedestrian.moving", "pedestrian.sitting_lying_down", "pedestrian.standing",
    "cycle.with_rider", "cycle.without_rider",
    "vehicle.moving", "vehicle.parked", "vehicle.stopped",
)
ATTRIBUTE_ID: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(ATTRIBUTE_NAMES)})
NO_ATTRIBUTE: int = -1

# The TP metrics, in the order the devkit reports them.
TP_METRICS: tuple[str, ...] = ("trans_err", "scale_err", "orient_err", "vel_err", "attr_err")

# The devkit's short names for the mean TP errors (mATE, ...), used in printed tables.
TP_METRIC_SHORT: Mapping[str, str] = MappingProxyType({
    "trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE", "attr_err": "mAAE",
})

# TP metrics that are undefined for a class and reported as nan (then ignored by the nan-mean):
# a cone has no heading, velocity or attribute; a barrier has no velocity or attribute.
TP_METRIC_EXCLUSIONS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "traffic_cone": ("attr_err", "vel_err", "orient_err"),
    "barrier": ("attr_err", "vel_err"),
})

# A barrier's heading is only defined up to 180 degrees; every other class uses the full circle.
ORIENTATION_PERIOD: Mapping[str, float] = MappingProxyType({"barrier": math.pi})
DEFAULT_ORIENTATION_PERIOD: float = 2.0 * math.pi

# GT bicycles and motorcycles whose centre lies in a bicycle rack are not evaluated.
BIKE_RACK_CLASSES: tuple[str, ...] = ("bicycle", "motorcycle")
BIKE_RACK_CATEGORY: str = "static_object.bicycle_rack"

# Number of recall points of the interpolated curves (0 %, 1 %, ..., 100 %).
N_RECALL_POINTS: int = 101
