"""Global augmentations applied to a cloud and its boxes together: flip, rotation, scale, translation.

All four are similarity transforms of the xy plane (plus a z shift), so a draw composes them into one
3x3 linear map and an offset, applied to the points in one pass (fused with the point shuffle) and to
the boxes: centres mapped, sizes scaled, yaw = heading of the mapped length axis, velocities mapped (a
scaled world moves proportionally faster).
"""
from __future__ import annotations

import dataclasses

import numba
import numpy as np

from det3d.config import AugmentConfig
from scenes.structures import Boxes3D


def flip_matrix(axis: str) -> np.ndarray:
    """``'x'``: mirror across the x axis (y -> -y); ``'y'``: across the y axis (x -> -x)."""
    if axis not in ("x", "y"):
        raise ValueError(f"flip axis must be 'x' or 'y', got {axis!r}")
    return np.diag([1.0, -1.0, 1.0]) if axis == "x" else np.diag([-1.0, 1.0, 1.0])


def rotation_matrix(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform_boxes(boxes: Boxes3D, linear: np.ndarray, offset) -> Boxes3D:
    """Boxes under p -> linear @ p + offset, ``linear`` = scale * (rotation about z, maybe mirrored)."""
    lin = np.asarray(linear, np.float64)
    factor = float(np.hypot(lin[0, 0], lin[1, 0]))   # a similarity: every column has the scale as norm
    heading = np.stack([np.cos(boxes.yaws), np.sin(boxes.yaws)], axis=1) @ lin[:2, :2].T
    return dataclasses.replace(
        boxes, centers=boxes.centers @ lin.T + np.asarray(offset, np.float64), sizes=boxes.sizes * factor,
        yaws=np.arctan2(heading[:, 1], heading[:, 0]), velocities=boxes.velocities @ lin[:2, :2].T)


@numba.njit(cache=True)
def _transform_kernel(points, order, lin, off, out):
    c = points.shape[1]
    for i in range(len(order)):
        j = order[i]
        x, y, z = float(points[j, 0]), float(points[j, 1]), float(points[j, 2])
        for a in range(3):
            out[i, a] = lin[a, 0] * x + lin[a, 1] * y + lin[a, 2] * z + off[a]
        for ch in range(3, c):
            out[i, ch] = points[j, ch]


def transform_points(points: np.ndarray, linear: np.ndarray, offset, order: np.ndarray | None = None) -> np.ndarray:
    """Points (rows ``order`` if given) with xyz mapped (in float64); other channels copied unchanged.

    One numba pass: the numpy version (gather, float64 copy, matmul, cast) took ~190 ms on a 10-sweep
    cloud, more than a training step of the benchmark model."""
    pts = np.ascontiguousarray(points)
    idx = np.arange(len(pts), dtype=np.int64) if order is None else np.asarray(order, np.int64)
    out = np.empty((len(idx), pts.shape[1]), pts.dtype)
    _transform_kernel(pts, idx, np.ascontiguousarray(linear, np.float64), np.asarray(offset, np.float64).reshape(3), out)
    return out


def apply(points, boxes, linear, offset, order=None) -> tuple[np.ndarray, Boxes3D]:
    return transform_points(points, linear, offset, order), transform_boxes(boxes, linear, offset)


def flip(points, boxes, axis: str):
    return apply(points, boxes, flip_matrix(axis), np.zeros(3))


def rotate(points, boxes, angle: float):
    return apply(points, boxes, rotation_matrix(angle), np.zeros(3))


def scale(points, boxes, factor: float):
    return apply(points, boxes, np.eye(3) * factor, np.zeros(3))


def translate(points, boxes, offset):
    return apply(points, boxes, np.eye(3), offset)


def draw_global_transform(cfg: AugmentConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """CenterPoint's order: flip x, flip y, rotation, scale, translation, as one (linear, offset).

    Every draw happens whether or not a transform is enabled, so the random stream does not depend on
    the configuration."""
    fx, fy = rng.random(2) < 0.5
    angle = rng.uniform(*cfg.rotation)
    factor = rng.uniform(*cfg.scale)
    offset = rng.normal(0.0, 1.0, 3) * cfg.translation_std
    lin = np.eye(3)
    if cfg.flip_x and fx:
        lin = flip_matrix("x") @ lin
    if cfg.flip_y and fy:
        lin = flip_matrix("y") @ lin
    lin = factor * (rotation_matrix(angle) @ lin)
    return lin, offset


def random_global_transform(points: np.ndarray, boxes: Boxes3D, cfg: AugmentConfig, rng: np.random.Generator,
                            shuffle: bool = False) -> tuple[np.ndarray, Boxes3D]:
    """Draw and apply a global transform; ``shuffle`` also permutes the points (in the same pass)."""
    lin, offset = draw_global_transform(cfg, rng)
    order = rng.permutation(len(points)) if shuffle else None
    return apply(points, boxes, lin, offset, order)
