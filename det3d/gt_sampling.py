"""GT sampling (SECOND/CenterPoint): a database of ground-truth objects and their points, pasted into
training clouds.

The database is built from the training split only and stores *every* point channel, so objects cut
from painted clouds stay painted when pasted. Objects are pasted where they were seen (LiDAR frame of
their source sample), never overlapping (in BEV) an existing box or another pasted one; scene points
inside a pasted box are removed first, so the pasted object is not mixed with what was there.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numba
import numpy as np

from det3d.nms import bev_intersections
from scenes.classes import NUM_CLASSES
from scenes.errors import DataError
from scenes.fileio import atomic_save, atomic_write_json
from scenes.geometry import points_in_boxes
from scenes.structures import Boxes3D

DB_FORMAT = 1
_BOX_FIELDS = ("centers", "sizes", "yaws", "velocities", "labels", "num_lidar_pts")


@dataclass(frozen=True)
class GTDatabase:
    """K objects. points [P, C] float32 in their source LiDAR frame; object k owns
    points[offsets[k]:offsets[k+1]]; boxes [K]; source_tokens [K] sample tokens."""

    points: np.ndarray
    offsets: np.ndarray
    boxes: Boxes3D
    source_tokens: np.ndarray

    def __len__(self) -> int:
        return len(self.boxes)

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
                               num_lidar_pts=b["num_lidar_pts"])
        return GTDatabase(points=pts, offsets=np.load(folder / "offsets.npy"), boxes=boxes,
                          source_tokens=b["tokens"].astype(object))

    @staticmethod
    def read_meta(folder: str | Path) -> dict | None:
        meta = Path(folder) / "meta.json"
        return json.loads(meta.read_text()) if meta.is_file() else None


def _save(path: Path, fn, *args, **kwargs) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:   # a file object: numpy would append a suffix to a .tmp name
            fn(fh, *args, **kwargs)
    atomic_save(path, write)


def build_database(samples: Iterable[tuple[str, np.ndarray, Boxes3D]], min_points: int = 5) -> GTDatabase:
    """Collect every box with at least ``min_points`` points of its cloud, with all their channels.

    ``samples`` yields (sample token, points [N, C], boxes) of the *training* split.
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
                          num_lidar_pts=np.asarray(counts, np.int64))
    allp = np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, channels or 0), np.float32)
    return GTDatabase(points=allp, offsets=offsets, boxes=kept, source_tokens=np.asarray(tokens, dtype=object))


def sample_ground_truth(points: np.ndarray, boxes: Boxes3D, db: GTDatabase, counts: tuple[int, ...],
                        rng: np.random.Generator) -> tuple[np.ndarray, Boxes3D]:
    """Paste database objects until each class reaches ``counts[class]`` (collisions permitting)."""
    if db.channels != points.shape[1]:
        raise DataError(None, "gt_database", f"holds {db.channels}-channel points, the cloud has {points.shape[1]}")
    cand = []
    for c in range(NUM_CLASSES):
        need = counts[c] - int((boxes.labels == c).sum())
        pool = np.flatnonzero(db.boxes.labels == c)
        if need > 0 and len(pool):
            cand.append(rng.choice(pool, size=min(need, len(pool)), replace=False))
    if not cand:
        return points, boxes
    cand = np.concatenate(cand)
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
