"""Settings of the nuScenes detection metric: a frozen, self-validating config.

``DetectionEvalConfig`` carries the same eight fields as the devkit's ``DetectionConfig`` and
serialises to the same dict, so the ``cfg`` block of our metrics summary equals the devkit's.
``CVPR_2019`` holds the official ``detection_cvpr_2019`` values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import yaml

from det3d.eval.constants import DETECTION_NAMES
from scenes.config import ConfigError


def _cvpr_2019_ranges() -> dict[str, int]:
    # Evaluation radius (m, ego xy distance) per class, from the devkit's detection_cvpr_2019.json.
    return {
        "car": 50, "truck": 50, "bus": 50, "trailer": 50, "construction_vehicle": 50,
        "pedestrian": 40, "motorcycle": 40, "bicycle": 40, "traffic_cone": 30, "barrier": 30,
    }


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class DetectionEvalConfig:
    """The detection metric's settings. All invariants are checked at construction.

    ``class_range`` keeps its key order: that order is the class order of every table and mean,
    as the devkit iterates ``class_range.keys()``.
    """

    class_range: Mapping[str, float] = field(default_factory=_cvpr_2019_ranges)
    dist_fcn: str = "center_distance"
    dist_ths: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    dist_th_tp: float = 2.0
    min_recall: float = 0.1
    min_precision: float = 0.1
    max_boxes_per_sample: int = 500
    mean_ap_weight: float = 5

    def __post_init__(self) -> None:
        cr = self.class_range
        if not isinstance(cr, Mapping):
            raise ConfigError("class_range", f"expected a mapping class name -> metres, got {type(cr).__name__}")
        if set(cr) != set(DETECTION_NAMES):
            missing = sorted(set(DETECTION_NAMES) - set(cr))
            extra = sorted(set(cr) - set(DETECTION_NAMES))
            raise ConfigError("class_range", f"must name exactly the 10 detection classes "
                              f"(missing {missing}, unknown {extra})")
        for name, r in cr.items():
            if not _is_real(r) or r <= 0:
                raise ConfigError(f"class_range.{name}", f"must be a positive finite number, got {r!r}")
        # Immutable view; the dict is copied so the caller cannot mutate it behind our back.
        object.__setattr__(self, "class_range", MappingProxyType(dict(cr)))

        if self.dist_fcn != "center_distance":
            raise ConfigError("dist_fcn", f"only 'center_distance' is defined, got {self.dist_fcn!r}")

        ths = self.dist_ths
        if isinstance(ths, (str, bytes)) or not hasattr(ths, "__iter__"):
            raise ConfigError("dist_ths", f"expected a list of positive numbers, got {ths!r}")
        ths = tuple(ths)
        if len(ths) == 0 or not all(_is_real(t) and t > 0 for t in ths):
            raise ConfigError("dist_ths", f"expected a non-empty list of positive finite numbers, got {list(ths)!r}")
        if len(set(ths)) != len(ths):
            raise ConfigError("dist_ths", f"thresholds must be distinct, got {list(ths)!r}")
        # Floats, so that the summary's per-threshold keys read "1.0" and not "1".
        object.__setattr__(self, "dist_ths", tuple(float(t) for t in ths))

        if not _is_real(self.dist_th_tp) or float(self.dist_th_tp) not in self.dist_ths:
            raise ConfigError("dist_th_tp", f"must be one of dist_ths {list(self.dist_ths)}, got {self.dist_th_tp!r}")
        object.__setattr__(self, "dist_th_tp", float(self.dist_th_tp))

        if not _is_real(self.min_recall) or not 0 <= self.min_recall <= 1:
            raise ConfigError("min_recall", f"must lie in [0, 1], got {self.min_recall!r}")
        if not _is_real(self.min_precision) or not 0 <= self.min_precision < 1:
            raise ConfigError("min_precision", f"must lie in [0, 1), got {self.min_precision!r}")
        mb = self.max_boxes_per_sample
        if not isinstance(mb, int) or isinstance(mb, bool) or mb < 1:
            raise ConfigError("max_boxes_per_sample", f"must be a positive integer, got {mb!r}")
        if not _is_real(self.mean_ap_weight) or self.mean_ap_weight < 0:
            raise ConfigError("mean_ap_weight", f"must be a non-negative number, got {self.mean_ap_weight!r}")

    @property
    def class_names(self) -> tuple[str, ...]:
        """Classes in evaluation order (the key order of ``class_range``)."""
        return tuple(self.class_range)

    def serialize(self) -> dict[str, Any]:
        """The devkit's ``DetectionConfig.serialize()`` dict (the ``cfg`` block of metrics_summary.json)."""
        return {
            "class_range": dict(self.class_range),
            "dist_fcn": self.dist_fcn,
            "dist_ths": list(self.dist_ths),
            "dist_th_tp": self.dist_th_tp,
            "min_recall": self.min_recall,
            "min_precision": self.min_precision,
            "max_boxes_per_sample": self.max_boxes_per_sample,
            "mean_ap_weight": self.mean_ap_weight,
        }

    @classmethod
    def from_dict(cls, content: Mapping[str, Any]) -> "DetectionEvalConfig":
        """Build from a dict (devkit JSON or our YAML). Missing keys take the cvpr_2019 value."""
        if not isinstance(content, Mapping):
            raise ConfigError("detection eval config", f"expected a mapping, got {type(content).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(content) - known)
        if unknown:
            raise ConfigError(unknown[0], f"unknown key (known: {sorted(known)})")
        return cls(**dict(content))

    @classmethod
    def from_yaml(cls, path: str | Path) -> "DetectionEvalConfig":
        """Load a YAML (or JSON, which YAML reads) file; errors name the file and the key."""
        with open(path, encoding="utf-8") as f:
            content = yaml.safe_load(f)
        try:
            return cls.from_dict({} if content is None else content)
        except ConfigError as e:
            raise ConfigError(e.key, e.problem, path) from None


# The official configuration (devkit detection_cvpr_2019.json).
CVPR_2019 = DetectionEvalConfig()
