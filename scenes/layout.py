"""The point and score-map layouts, defined once (docs/CONVENTIONS.md, "Points" and "Score maps").

Every package that builds, stores or reads points or score maps takes its field names and channel counts
from here: ``painting`` (the paint op, its kernels and the painted store), ``seg2d`` (the score maps it
produces) and ``det3d`` (its input channel count). No other module writes 5, 11 or 16 for a channel count.
"""
from __future__ import annotations

from typing import Sequence

from scenes.classes import DETECTION_CLASSES

# A nuScenes .pcd.bin: float32 per point, in this order (the ring is replaced by time_lag in memory).
FILE_FIELDS: tuple[str, ...] = ("x", "y", "z", "intensity", "ring")
FILE_DIMS = len(FILE_FIELDS)

# Raw points in memory (Sample.points): float32 [N, RAW_DIMS].
RAW_FIELDS: tuple[str, ...] = ("x", "y", "z", "intensity", "time_lag")
RAW_DIMS = len(RAW_FIELDS)

# A score map's channels: background first, then the detection classes (float [NUM_SCORE_CHANNELS, h, w]).
SCORE_CHANNELS: tuple[str, ...] = ("background",) + DETECTION_CLASSES
NUM_SCORE_CHANNELS = len(SCORE_CHANNELS)

# Painted points: the raw channels bit for bit, then the scores (float32 [N, PAINTED_DIMS]).
PAINTED_FIELDS: tuple[str, ...] = RAW_FIELDS + SCORE_CHANNELS
PAINTED_DIMS = len(PAINTED_FIELDS)
SCORES_START = RAW_DIMS     # painted[:, SCORES_START:] are the scores


def layout_of(fields: Sequence[str]) -> str:
    """``"raw"`` or ``"painted"`` for a known field list (e.g. a painted store manifest's ``channels``), else
    ValueError naming what was expected."""
    fields = tuple(fields)
    if fields == RAW_FIELDS:
        return "raw"
    if fields == PAINTED_FIELDS:
        return "painted"
    raise ValueError(f"unknown point layout {list(fields)}; expected {list(RAW_FIELDS)} (raw) or "
                     f"{list(PAINTED_FIELDS)} (painted)")


__all__ = ["FILE_FIELDS", "FILE_DIMS", "RAW_FIELDS", "RAW_DIMS", "SCORE_CHANNELS", "NUM_SCORE_CHANNELS",
           "PAINTED_FIELDS", "PAINTED_DIMS", "SCORES_START", "layout_of"]
