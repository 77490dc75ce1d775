"""Struct-of-arrays containers for the boxes the detection metric reads.

``DetectionBoxes`` holds GT or predicted boxes of many samples in the global frame, the content of
the devkit's ``EvalBoxes`` of ``DetectionBox``. Row order is meaningful and kept by every
operation: for predictions it is the devkit's ``EvalBoxes.all`` order (samples in results-file
order, boxes in file order), which decides ties in score; for GT it is the annotation order of each
sample, which decides ties in distance. ``GroundTruth`` bundles the GT with what the filters need
per sample: the ego position and the bicycle-rack boxes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from det3d.eval.constants import ATTRIBUTE_ID, ATTRIBUTE_NAMES, DETECTION_ID, DETECTION_NAMES, NO_ATTRIBUTE

# (name, dtype, trailing shape) of every per-box array of DetectionBoxes.
_BOX_FIELDS: tuple[tuple[str, type, tuple[int, ...]], ...] = (
    ("sample_idx", np.int64, ()),
    ("translation", np.float64, (3,)),
    ("size", np.float64, (3,)),
    ("rotation", np.float64, (4,)),
    ("velocity", np.float64, (2,)),
    ("label", np.int64, ()),
    ("score", np.float64, ()),
    ("attribute", np.int64, ()),
    ("num_pts", np.int64, ()),
)
_RACK_FIELDS = _BOX_FIELDS[:4]


def _freeze(obj: Any, spec: Sequence[tuple[str, type, tuple[int, ...]]], what: str) -> None:
    """Cast every field to its dtype, check shapes and sample indices, make the arrays read-only."""
    tokens = tuple(obj.sample_tokens)
    object.__setattr__(obj, "sample_tokens", tokens)
    if len(set(tokens)) != len(tokens):
        raise ValueError(f"{what}: sample_tokens must be unique")
    n = None
    for name, dtype, shape in spec:
        arr = np.array(getattr(obj, name), dtype=dtype, copy=True)
        if arr.size == 0:
            arr = arr.reshape((0,) + shape)
        if n is None:
            n = arr.shape[0] if arr.ndim else -1
        if arr.shape != (n,) + shape:
            raise ValueError(f"{what}.{name}: expected shape {(n,) + shape}, got {arr.shape}")
        arr.flags.writeable = False
        object.__setattr__(obj, name, arr)
    idx = obj.sample_idx
    if idx.size and (idx.min() < 0 or idx.max() >= len(tokens)):
        raise ValueError(f"{what}.sample_idx: must index sample_tokens (0..{len(tokens) - 1})")


@dataclass(frozen=True, eq=False)
class DetectionBoxes:
    """N boxes over the samples ``sample_tokens``; global frame.

    velocity may be nan (GT without a neighbouring annotation, as the devkit's ``box_velocity``
    gives it); every other float must be finite and every size positive.
    """

    sample_tokens: tuple[str, ...]  # (S,) the sample index space
    sample_idx: np.ndarray  # (N,) int64, index into sample_tokens
    translation: np.ndarray  # (N, 3) float64, box centre, global frame, metres
    size: np.ndarray  # (N, 3) float64, w l h, metres
    rotation: np.ndarray  # (N, 4) float64, quaternion w x y z, global frame
    velocity: np.ndarray  # (N, 2) float64, vx vy, m/s, may be nan
    label: np.ndarray  # (N,) int64, index into DETECTION_NAMES
    score: np.ndarray  # (N,) float64, detection score; -1 for GT
    attribute: np.ndarray  # (N,) int64, index into ATTRIBUTE_NAMES; -1 = no attribute
    num_pts: np.ndarray  # (N,) int64, lidar + radar points in the GT box; -1 for predictions

    def __post_init__(self) -> None:
        _freeze(self, _BOX_FIELDS, "DetectionBoxes")
        for name in ("translation", "size", "rotation", "score"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"DetectionBoxes.{name}: must be finite")
        if np.any(self.size <= 0):
            raise ValueError("DetectionBoxes.size: must be > 0")
        if np.any((self.label < 0) | (self.label >= len(DETECTION_NAMES))):
            raise ValueError("DetectionBoxes.label: must index DETECTION_NAMES")
        if np.any((self.attribute < NO_ATTRIBUTE) | (self.attribute >= len(ATTRIBUTE_NAMES))):
            raise ValueError("DetectionBoxes.attribute: must index ATTRIBUTE_NAMES or be -1")

    def __len__(self) -> int:
        return int(self.sample_idx.shape[0])

    @classmethod
    def empty(cls, sample_tokens: Sequence[str]) -> "DetectionBoxes":
        """No boxes over the given samples."""
        return cls(sample_tokens, *[np.zeros((0,) + shape, dtype) for _, dtype, shape in _BOX_FIELDS])

    def select(self, keep: np.ndarray) -> "DetectionBoxes":
        """The rows picked by a boolean mask (N,) or an index array, same sample index space."""
        keep = np.asarray(keep)
        if keep.dtype == bool and keep.shape != (len(self),):
            raise ValueError(f"select: mask of shape {keep.shape} for {len(self)} boxes")
        # One index array for all fields: cheaper than applying a boolean mask ten times.
        idx = np.flatnonzero(keep) if keep.dtype == bool else keep
        return DetectionBoxes(self.sample_tokens, *[getattr(self, f).take(idx, axis=0) for f, _, _ in _BOX_FIELDS])

    def reindexed(self, sample_tokens: Sequence[str]) -> "DetectionBoxes":
        """The same rows, in the same order, indexed into another sample list (it must cover ours)."""
        pos = {t: i for i, t in enumerate(sample_tokens)}
        missing = [t for t in self.sample_tokens if t not in pos]
        if missing:
            raise ValueError(f"reindexed: sample {missing[0]!r} is not in the target sample list")
        remap = np.array([pos[t] for t in self.sample_tokens], dtype=np.int64)
        arrays = [getattr(self, f) for f, _, _ in _BOX_FIELDS]
        arrays[0] = remap[self.sample_idx] if len(self) else arrays[0]
        return DetectionBoxes(tuple(sample_tokens), *arrays)

    @property
    def detection_names(self) -> list[str]:
        return [DETECTION_NAMES[i] for i in self.label]

    @property
    def attribute_names(self) -> list[str]:
        return ["" if i == NO_ATTRIBUTE else ATTRIBUTE_NAMES[i] for i in self.attribute]

    @classmethod
    def from_devkit(cls, content: Mapping[str, Sequence[Mapping[str, Any]]],
                    sample_tokens: Sequence[str] | None = None) -> "DetectionBoxes":
        """From the devkit's serialised ``EvalBoxes`` ({sample_token: [box dict, ...]}).

        Rows follow the dict's order, like ``EvalBoxes.all``. ``sample_tokens`` (default: the dict's
        keys) fixes the sample index space and must contain every key. Missing ``detection_score``
        and ``num_pts`` take the devkit's defaults (-1).
        """
        tokens = tuple(content) if sample_tokens is None else tuple(sample_tokens)
        pos = {t: i for i, t in enumerate(tokens)}
        rows = [(pos[tok], box) for tok, boxes in content.items() for box in boxes]
        if not rows:
            return cls.empty(tokens)
        return cls(
            tokens,
            sample_idx=[r[0] for r in rows],
            translation=[b["translation"] for _, b in rows],
            size=[b["size"] for _, b in rows],
            rotation=[b["rotation"] for _, b in rows],
            velocity=[b["velocity"] for _, b in rows],
            label=[DETECTION_ID[b["detection_name"]] for _, b in rows],
            score=[float(b.get("detection_score", -1.0)) for _, b in rows],
            attribute=[ATTRIBUTE_ID[b["attribute_name"]] if b["attribute_name"] else NO_ATTRIBUTE
                       for _, b in rows],
            num_pts=[int(b.get("num_pts", -1)) for _, b in rows],
        )

    def to_devkit(self, ego_xyz: np.ndarray | None = None,
                  sample_order: Iterable[str] | None = None) -> dict[str, list[dict[str, Any]]]:
        """The devkit's serialised ``EvalBoxes``: {sample_token: [box dict, ...]} over all samples.

        With ``ego_xyz`` (S, 3), ``ego_translation`` is box minus ego position, as the devkit's
        ``add_center_dist`` sets it; otherwise (0, 0, 0), the devkit's default.
        """
        out: dict[str, list[dict[str, Any]]] = {t: [] for t in (sample_order or self.sample_tokens)}
        names, attrs = self.detection_names, self.attribute_names
        for i in range(len(self)):
            s = int(self.sample_idx[i])
            t = self.translation[i].tolist()
            ego = (0.0, 0.0, 0.0) if ego_xyz is None else tuple(t[k] - float(ego_xyz[s][k]) for k in range(3))
            out[self.sample_tokens[s]].append({
                "sample_token": self.sample_tokens[s],
                "translation": tuple(t),
                "size": tuple(self.size[i].tolist()),
                "rotation": tuple(self.rotation[i].tolist()),
                "velocity": tuple(self.velocity[i].tolist()),
                "ego_translation": ego,
                "num_pts": int(self.num_pts[i]),
                "detection_name": names[i],
                "detection_score": float(self.score[i]),
                "attribute_name": attrs[i],
            })
        return out


@dataclass(frozen=True, eq=False)
class RackBoxes:
    """Bicycle-rack boxes (category ``static_object.bicycle_rack``) of many samples, global frame."""

    sample_tokens: tuple[str, ...]  # (S,)
    sample_idx: np.ndarray  # (R,) int64
    translation: np.ndarray  # (R, 3) float64
    size: np.ndarray  # (R, 3) float64, w l h
    rotation: np.ndarray  # (R, 4) float64, w x y z

    def __post_init__(self) -> None:
        _freeze(self, _RACK_FIELDS, "RackBoxes")
        for name in ("translation", "size", "rotation"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"RackBoxes.{name}: must be finite")

    def __len__(self) -> int:
        return int(self.sample_idx.shape[0])

    @classmethod
    def empty(cls, sample_tokens: Sequence[str]) -> "RackBoxes":
        return cls(sample_tokens, *[np.zeros((0,) + shape, dtype) for _, dtype, shape in _RACK_FIELDS])


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """What the metric needs from a dataset split: GT boxes, ego positions and bicycle racks.

    ``boxes`` is the devkit's ``load_gt`` output (unfiltered); ``ego_xyz`` is the ego translation
    of each sample's LIDAR_TOP sample_data; ``racks`` all bicycle-rack annotations of each sample.
    """

    boxes: DetectionBoxes
    ego_xyz: np.ndarray  # (S, 3) float64, aligned with boxes.sample_tokens
    racks: RackBoxes

    def __post_init__(self) -> None:
        ego = np.array(self.ego_xyz, dtype=np.float64, copy=True).reshape(-1, 3)
        if ego.shape[0] != len(self.boxes.sample_tokens):
            raise ValueError(f"GroundTruth.ego_xyz: expected ({len(self.boxes.sample_tokens)}, 3), got {ego.shape}")
        if not np.all(np.isfinite(ego)):
            raise ValueError("GroundTruth.ego_xyz: must be finite")
        ego.flags.writeable = False
        object.__setattr__(self, "ego_xyz", ego)
        if self.racks.sample_tokens != self.boxes.sample_tokens:
            raise ValueError("GroundTruth.racks: must use the same sample_tokens as boxes")

    @property
    def sample_tokens(self) -> tuple[str, ...]:
        return self.boxes.sample_tokens
