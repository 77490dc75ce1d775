"""GT sampling (SECOND/CenterPoint): a database of ground-truth objects and their points, pasted into
training clouds.

The database is built from the training split only and stores *every* point channel, so objects cut
from painted clouds stay painted when pasted. Objects are pasted where they were seen (LiDAR frame of
their source sample), never overlapping (in BEV) an existing box or another pasted one; scene points
inside a pasted box are removed first, so the pasted object is not mixed with what was there.

Each entry records its object's instance (track), so sampling can be sized to the world: per-class counts
capped by the number of distinct instances, instances drawn before entries, and a cap on how often one
instance appears in a frame (:func:`derived_sample_counts`, :func:`draw_candidates`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numba
import numpy as np

from det3d.nms import bev_intersections
from scenes.classes import NUM_CLASSES
from scenes.errors import DataError
from scenes.fileio import atomic_save, atomic_write_json
from scenes.geometry import points_in_boxes
from scenes.structures import Boxes3D

DB_FORMAT = 2   # 2: instance tokens per entry
_BOX_FIELDS = ("centers", "sizes", "yaws", "velocities", "labels", "num_lidar_pts")


@dataclass(frozen=True)
class GTDatabase:
    """K objects. points [P, C] float32 in their source LiDAR frame; object k owns
    points[offsets[k]:offsets[k+1]]; boxes [K] (tokens: their sample_annotation tokens); source_tokens [K]
    sample tokens; instance_tokens [K] the nuScenes instance (object track) of each entry."""

    points: np.ndarray
    offsets: np.ndarray
    boxes: Boxes3D
    source_tokens: np.ndarray
    instance_tokens: np.ndarray

    def __len__(self) -> int:
        return len(self.boxes)

    @cached_property
    def instance_ids(self) -> np.ndarray:
        """[K] int64: entry -> dense instance id (ids follow the sorted instance tokens)."""
        return np.unique(self.instance_tokens.astype(str), return_inverse=True)[1].astype(np.int64).reshape(-1)

    @cached_property
    def instance_lookup(self) -> dict[str, int]:
        """Instance token -> dense id."""
        return {t: int(i) for t, i in zip(self.instance_tokens, self.instance_ids)}

    @cached_property
    def instance_entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(order, start, count, label): entries ``order[start[i]:start[i] + count[i]]`` are instance i's, and
        ``label[i]`` is its class (of its first entry)."""
        order = np.argsort(self.instance_ids, kind="stable")
        count = np.bincount(self.instance_ids, minlength=len(self.instance_lookup))
        start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        return order, start, count, self.boxes.labels[order[start]] if len(order) else np.zeros(0, np.int64)

    def distinct_instances(self) -> np.ndarray:
        """[NUM_CLASSES] distinct instances per class."""
        return np.bincount(self.instance_entries[3], minlength=NUM_CLASSES)[:NUM_CLASSES]

    @property
    def channels(self) -> int:
        return self.points.shape[1]

    def object_points(self, k: np.ndarray) -> np.ndarray:
        """Concatenated points of objects ``k``."""
        parts = [self.points[self.offsets[i]:self.offsets[i + 1]] for i in np.asarray(k, np.int64)]
        return np.concatenate(parts) if parts else np.zeros((0, self.channels), np.float32)

    def save(self, folder: str | Path, meta: dict | None = None) -> None:
        """Write atomically; ``meta.json`` goes last and marks the database complete."""
        folder = Path(folder)
        _save(folder / "points.npy", np.save, np.ascontiguousarray(self.points))
        _save(folder / "offsets.npy", np.save, self.offsets)
        _save(folder / "boxes.npz", np.savez, tokens=self.source_tokens.astype(str),
              annotations=self.boxes.tokens.astype(str), instances=self.instance_tokens.astype(str),
              **{f: getattr(self.boxes, f) for f in _BOX_FIELDS})
        atomic_write_json(folder / "meta.json", {"format": DB_FORMAT, "objects": len(self), "channels": self.channels,
                                                 **(meta or {})}, indent=1)

    @staticmethod
    def load(folder: str | Path) -> "GTDatabase":
        folder = Path(folder)
        meta = folder / "meta.json"
        if not meta.is_file():
            raise DataError(meta, "meta.json", "GT database missing or incomplete (no meta.json)")
        info = json.loads(meta.read_text())
        if info.get("format") != DB_FORMAT:
            raise DataError(meta, "format", f"expected GT database format {DB_FORMAT}, got {info.get('format')}")
        pts = np.load(folder / "points.npy", mmap_mode="r")        # shared by data workers via the page cache
        b = np.load(folder / "boxes.npz")
        boxes = Boxes3D.create(b["centers"], b["sizes"], b["yaws"], b["labels"], velocities=b["velocities"],
                               num_lidar_pts=b["num_lidar_pts"], tokens=b["annotations"].astype(object))
        return GTDatabase(points=pts, offsets=np.load(folder / "offsets.npy"), boxes=boxes,
                          source_tokens=b["tokens"].astype(object), instance_tokens=b["instances"].astype(object))

    @staticmethod
    def read_meta(folder: str | Path) -> dict | None:
        meta = Path(folder) / "meta.json"
        return json.loads(meta.read_text()) if meta.is_file() else None


def _save(path: Path, fn, *args, **kwargs) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:   # a file object: numpy would append a suffix to a .tmp name
            fn(fh, *args, **kwargs)
    atomic_save(path, write)


def build_database(samples: Iterable[tuple[str, np.ndarray, Boxes3D]], min_points: int = 5,
                   instance_of: Mapping[str, str] | None = None) -> GTDatabase:
    """Collect every box with at least ``min_points`` points of its cloud, with all their channels.

    ``samples`` yields (sample token, points [N, C], boxes) of the *training* split. ``instance_of`` maps a
    sample_annotation token to its instance token; an annotation it does not know (or no map) is its own
    instance, which makes every entry distinct.
    """
    pts, counts, boxes, tokens = [], [], [], []
    channels = None
    for token, points, bx in samples:
        channels = points.shape[1] if channels is None else channels
        if points.shape[1] != channels:
            raise DataError(None, f"points[{token}]", f"has {points.shape[1]} channels, earlier samples {channels}")
        if not len(bx):
            continue
        inside = points_in_boxes(points[:, :3], bx.centers, bx.sizes, bx.yaws)    # [N, M]
        n = inside.sum(axis=0)
        for j in np.flatnonzero(n >= min_points):
            pts.append(points[inside[:, j]])
            counts.append(int(n[j]))
        keep = n >= min_points
        boxes.append(bx[keep])
        tokens += [token] * int(keep.sum())
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    kept = Boxes3D.concat(boxes)
    kept = Boxes3D.create(kept.centers, kept.sizes, kept.yaws, kept.labels, velocities=kept.velocities,
                          num_lidar_pts=np.asarray(counts, np.int64), tokens=kept.tokens)
    lookup = instance_of or {}
    instances = [lookup.get(a) or f"{s}/{a}/{k}" for k, (s, a) in enumerate(zip(tokens, kept.tokens))]
    allp = np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, channels or 0), np.float32)
    return GTDatabase(points=allp, offsets=offsets, boxes=kept, source_tokens=np.asarray(tokens, dtype=object),
                      instance_tokens=np.asarray(instances, dtype=object))


def derived_sample_counts(counts: tuple[int, ...], db: GTDatabase, instance_fraction: float) -> tuple[int, ...]:
    """Per class min(counts[c], floor(instance_fraction * distinct instances of c)); ``counts`` unchanged for 0."""
    if instance_fraction <= 0:
        return tuple(counts)
    cap = np.floor(instance_fraction * db.distinct_instances() + 1e-9).astype(np.int64)
    return tuple(int(min(c, m)) for c, m in zip(counts, cap))


def draw_candidates(boxes: Boxes3D, db: GTDatabase, counts: tuple[int, ...], rng: np.random.Generator,
                    max_repeats: int = 0, present_instances: Sequence[str] = ()) -> np.ndarray:
    """Database entries to try pasting: per class its shortfall ``counts[c] - (boxes of c)``.

    ``max_repeats`` 0: entries uniformly without replacement (CenterPoint). Otherwise instances are drawn
    uniformly, each at most ``max_repeats`` times less its appearances among ``present_instances`` (the frame's
    own objects' instance tokens), and each drawn instance contributes one of its entries at random.
    """
    have = np.bincount(boxes.labels, minlength=NUM_CLASSES)[:NUM_CLASSES]
    need = np.maximum(np.asarray(counts) - have, 0)
    if max_repeats == 0:
        parts = [rng.choice(pool, size=min(int(need[c]), len(pool)), replace=False)
                 for c in range(NUM_CLASSES) if need[c] and len(pool := np.flatnonzero(db.boxes.labels == c))]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)
    order, start, count, label = db.instance_entries
    seen = np.array([db.instance_lookup.get(t, -1) for t in present_instances], np.int64)
    allowed = max_repeats - np.bincount(seen[seen >= 0], minlength=len(count))
    parts = []
    for c in np.flatnonzero(need):
        inst = np.flatnonzero((label == c) & (allowed > 0))
        slots = np.repeat(inst, allowed[inst])                    # instance i appears allowed[i] times
        if len(slots):
            parts.append(rng.choice(slots, size=min(int(need[c]), len(slots)), replace=False))
    if not parts:
        return np.zeros(0, np.int64)
    chosen = np.concatenate(parts)
    pick = (rng.random(len(chosen)) * count[chosen]).astype(np.int64)   # one entry of each drawn instance
    return order[start[chosen] + pick]


def sample_ground_truth(points: np.ndarray, boxes: Boxes3D, db: GTDatabase, counts: tuple[int, ...],
                        rng: np.random.Generator, max_repeats: int = 0,
                        present_instances: Sequence[str] = ()) -> tuple[np.ndarray, Boxes3D]:
    """Paste database objects until each class reaches ``counts[class]`` (collisions permitting); the draw is
    :func:`draw_candidates`'s."""
    if db.channels != points.shape[1]:
        raise DataError(None, "gt_database", f"holds {db.channels}-channel points, the cloud has {points.shape[1]}")
    cand = draw_candidates(boxes, db, counts, rng, max_repeats, present_instances)
    if not len(cand):
        return points, boxes
    cb = db.boxes[cand]
    allb = Boxes3D.concat([boxes, cb])
    inter, _, _ = bev_intersections(cb.centers, cb.sizes, cb.yaws, allb.centers, allb.sizes, allb.yaws)
    hit = inter > 1e-9                                              # [K, N_existing + K]
    ne = len(boxes)
    accepted = np.zeros(len(cand), bool)
    for k in range(len(cand)):                                      # greedy over the (few) candidates
        if hit[k, :ne].any() or (hit[k, ne:] & accepted).any():
            continue
        accepted[k] = True
    if not accepted.any():
        return points, boxes
    acc = cb[accepted]
    inside = points_in_any_box(points, acc)
    new_points = np.concatenate([points[~inside], db.object_points(cand[accepted]).astype(points.dtype)])
    return new_points, Boxes3D.concat([boxes, acc])


@numba.njit(cache=True)
def _inside_any_kernel(points, centers, half_lwh, cos_y, sin_y, radius2, out):
    for i in range(points.shape[0]):
        for j in range(centers.shape[0]):
            dx = points[i, 0] - centers[j, 0]
            dy = points[i, 1] - centers[j, 1]
            if dx * dx + dy * dy > radius2[j] or abs(points[i, 2] - centers[j, 2]) > half_lwh[j, 2]:
                continue
            if abs(dx * cos_y[j] + dy * sin_y[j]) <= half_lwh[j, 0] and abs(-dx * sin_y[j] + dy * cos_y[j]) <= half_lwh[j, 1]:
                out[i] = True
                break


def points_in_any_box(points: np.ndarray, boxes: Boxes3D) -> np.ndarray:
    """[N] bool, ``scenes.geometry.points_in_boxes(...).any(axis=1)`` without the [N, M] matrix (the same
    test, in float64 on the points as given): the matrix and its reduction cost ~60 ms per 10-sweep cloud."""
    half = np.ascontiguousarray(boxes.sizes[:, [1, 0, 2]] / 2)
    out = np.zeros(len(points), np.bool_)
    if len(points) and len(boxes):
        _inside_any_kernel(np.ascontiguousarray(points), np.ascontiguousarray(boxes.centers), half,
                           np.cos(boxes.yaws), np.sin(boxes.yaws),
                           (half[:, 0] ** 2 + half[:, 1] ** 2) * (1 + 1e-9), out)
    return out
