"""The nuScenes v1.0 table schema: which tables exist and which fields each record must carry."""
from __future__ import annotations

import math
from typing import Any

from scenes.errors import DataError

# table -> {field: expected python type(s)}. Lists of fixed length are checked in `check_record`.
TABLES: dict[str, dict[str, tuple[type, ...]]] = {
    "attribute": {"token": (str,), "name": (str,), "description": (str,)},
    "calibrated_sensor": {"token": (str,), "sensor_token": (str,), "translation": (list,),
                          "rotation": (list,), "camera_intrinsic": (list,)},
    "category": {"token": (str,), "name": (str,), "description": (str,)},
    "ego_pose": {"token": (str,), "timestamp": (int,), "rotation": (list,), "translation": (list,)},
    "instance": {"token": (str,), "category_token": (str,), "nbr_annotations": (int,),
                 "first_annotation_token": (str,), "last_annotation_token": (str,)},
    "log": {"token": (str,), "logfile": (str,), "vehicle": (str,), "date_captured": (str,), "location": (str,)},
    "map": {"token": (str,), "log_tokens": (list,), "category": (str,), "filename": (str,)},
    "sample": {"token": (str,), "timestamp": (int,), "prev": (str,), "next": (str,), "scene_token": (str,)},
    "sample_annotation": {"token": (str,), "sample_token": (str,), "instance_token": (str,),
                          "visibility_token": (str,), "attribute_tokens": (list,), "translation": (list,),
                          "size": (list,), "rotation": (list,), "prev": (str,), "next": (str,),
                          "num_lidar_pts": (int,), "num_radar_pts": (int,)},
    "sample_data": {"token": (str,), "sample_token": (str,), "ego_pose_token": (str,),
                    "calibrated_sensor_token": (str,), "timestamp": (int,), "fileformat": (str,),
                    "is_key_frame": (bool,), "height": (int,), "width": (int,), "filename": (str,),
                    "prev": (str,), "next": (str,)},
    "scene": {"token": (str,), "log_token": (str,), "nbr_samples": (int,), "first_sample_token": (str,),
              "last_sample_token": (str,), "name": (str,), "description": (str,)},
    "sensor": {"token": (str,), "channel": (str,), "modality": (str,)},
    "visibility": {"token": (str,), "level": (str,), "description": (str,)},
}

# Numeric vectors with a fixed length: (table, field) -> length.
VECTOR_LENGTHS: dict[tuple[str, str], int] = {
    ("calibrated_sensor", "translation"): 3, ("calibrated_sensor", "rotation"): 4,
    ("ego_pose", "translation"): 3, ("ego_pose", "rotation"): 4,
    ("sample_annotation", "translation"): 3, ("sample_annotation", "size"): 3,
    ("sample_annotation", "rotation"): 4,
}

# Token fields that point into another table: (table, field) -> target table. "" means "none" where the
# schema allows it (prev/next at a chain's end). List fields (attribute_tokens, log_tokens) hold tokens.
REFERENCES: dict[tuple[str, str], str] = {
    ("calibrated_sensor", "sensor_token"): "sensor",
    ("instance", "category_token"): "category",
    ("instance", "first_annotation_token"): "sample_annotation",
    ("instance", "last_annotation_token"): "sample_annotation",
    ("map", "log_tokens"): "log",
    ("sample", "scene_token"): "scene", ("sample", "prev"): "sample", ("sample", "next"): "sample",
    ("sample_annotation", "sample_token"): "sample", ("sample_annotation", "instance_token"): "instance",
    ("sample_annotation", "visibility_token"): "visibility",
    ("sample_annotation", "attribute_tokens"): "attribute",
    ("sample_annotation", "prev"): "sample_annotation", ("sample_annotation", "next"): "sample_annotation",
    ("sample_data", "sample_token"): "sample", ("sample_data", "ego_pose_token"): "ego_pose",
    ("sample_data", "calibrated_sensor_token"): "calibrated_sensor",
    ("sample_data", "prev"): "sample_data", ("sample_data", "next"): "sample_data",
    ("scene", "log_token"): "log", ("scene", "first_sample_token"): "sample", ("scene", "last_sample_token"): "sample",
}
# Fields where "" is not a dangling link: a chain's end, no visibility, an instance without annotations.
EMPTY_ALLOWED = frozenset({"prev", "next", "visibility_token", "first_annotation_token", "last_annotation_token"})

CAMERAS: tuple[str, ...] = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK",
                            "CAM_BACK_LEFT", "CAM_FRONT_LEFT")
LIDAR = "LIDAR_TOP"


def _finite_number(v: Any) -> bool:
    """A JSON number that is not NaN or infinite (Python's json accepts NaN and Infinity literals)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_record(table: str, record: Any, source: str) -> None:
    """Raise a DataError naming ``source`` (the table file) and the field when ``record`` is malformed."""
    if not isinstance(record, dict):
        raise DataError(source, table, f"records must be JSON objects, got {type(record).__name__}")
    token = record.get("token", "?")
    for name, types in TABLES[table].items():
        if name not in record:
            raise DataError(source, f"{table}[{token}].{name}", "missing field")
        value = record[name]
        ok = isinstance(value, types) and not (types == (int,) and isinstance(value, bool))
        if not ok:
            raise DataError(source, f"{table}[{token}].{name}",
                            f"expected {'/'.join(t.__name__ for t in types)}, got {type(value).__name__}")
        n = VECTOR_LENGTHS.get((table, name))
        if n is not None and (len(value) != n or not all(_finite_number(v) for v in value)):
            raise DataError(source, f"{table}[{token}].{name}", f"expected {n} numbers, all finite, got {value!r}")
    if table == "calibrated_sensor":
        k = record["camera_intrinsic"]
        if k and (len(k) != 3 or any(not isinstance(r, list) or len(r) != 3 for r in k)):
            raise DataError(source, f"calibrated_sensor[{token}].camera_intrinsic",
                            f"expected a 3x3 matrix (or [] for non-cameras), got {k!r}")
