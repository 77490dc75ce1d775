"""Hard voxelization and the mean voxel feature encoder (VFE), one O(N) numba pass; the decorated points
of the learned (pointnet) VFE.

Semantics are those of the usual hard voxelizer (SECOND/mmdet3d): points are visited in input order;
a voxel is created by its first point, voxels beyond ``max_voxels`` (in order of creation) are never
created, and a voxel keeps only its first ``max_points`` points. Shuffling the points first (training)
therefore keeps a random subset. The mean VFE is the per-voxel mean of every channel of the kept points.

The voxel lookup is an open-addressing hash table sized to the cloud, not a dense grid, so it costs the
same for CenterPoint's 1440 x 1440 x 40 grid as for a pillar grid (a numpy sort-based version was 10x
slower: three argsorts of the cloud).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class Voxels:
    """One cloud's voxels. ``coords`` [V, 3] int32 (z, y, x) grid cells, spconv's order;
    ``features`` [V, C] float32 mean of the kept points; ``num_points`` [V] kept points per voxel.
    For the learned (pointnet) VFE also the kept points: ``point_features`` [P, C + 6] float32 (the point's
    channels, its x, y, z offsets to the voxel's point mean, then to the voxel centre) and ``point_voxel`` [P]
    int64, the voxel each belongs to; None for the mean VFE."""

    coords: np.ndarray
    features: np.ndarray
    num_points: np.ndarray
    point_features: np.ndarray | None = None
    point_voxel: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.coords)


@numba.njit(cache=True)
def _voxelize_kernel(points, lo, vs, grid, max_points, max_voxels, voxel_of_point, coords, sums, counts):
    n, c = points.shape
    size = 1
    while size < 2 * max_voxels + 2:   # at most max_voxels keys are ever inserted: load <= 1/2
        size *= 2
    mask = size - 1
    table_key = np.full(size, -1, np.int64)
    table_val = np.empty(size, np.int64)
    nv = 0
    for i in range(n):
        cx = int(np.floor((points[i, 0] - lo[0]) / vs[0]))
        cy = int(np.floor((points[i, 1] - lo[1]) / vs[1]))
        cz = int(np.floor((points[i, 2] - lo[2]) / vs[2]))
        if cx < 0 or cy < 0 or cz < 0 or cx >= grid[0] or cy >= grid[1] or cz >= grid[2]:
            continue
        key = (cz * grid[1] + cy) * grid[0] + cx
        h = (key * 0x9E3779B1) & mask
        while table_key[h] != -1 and table_key[h] != key:
            h = (h + 1) & mask
        if table_key[h] == -1:
            if nv >= max_voxels:
                continue          # not inserted: later points of this cell are dropped too
            table_key[h] = key
            table_val[h] = nv
            coords[nv, 0], coords[nv, 1], coords[nv, 2] = cz, cy, cx
            nv += 1
        v = table_val[h]
        if counts[v] >= max_points:
            continue
        counts[v] += 1
        voxel_of_point[i] = v
        for ch in range(c):
            sums[v, ch] += points[i, ch]
    return nv


def assign_voxels(points: np.ndarray, point_range, voxel_size, max_points: int, max_voxels: int):
    """Run the kernel. Returns (voxel_of_point [N] int64, -1 = dropped; coords [V, 3] int32 (z, y, x);
    feature sums [V, C] float64; kept counts [V] int64); voxel ids are in order of creation."""
    pts = np.ascontiguousarray(points, dtype=np.float32)
    lo = np.asarray(point_range[:3], np.float64)
    vs = np.asarray(voxel_size, np.float64)
    grid = np.round((np.asarray(point_range[3:], np.float64) - lo) / vs).astype(np.int64)
    cap = int(min(len(pts), max_voxels))
    voxel_of_point = np.full(len(pts), -1, np.int64)
    coords = np.empty((cap, 3), np.int32)
    sums = np.zeros((cap, pts.shape[1]), np.float64)
    counts = np.zeros(cap, np.int64)
    nv = _voxelize_kernel(pts, lo, vs, grid, int(max_points), cap, voxel_of_point, coords, sums, counts) if len(pts) else 0
    return voxel_of_point, coords[:nv], sums[:nv], counts[:nv]


def voxelize(features: np.ndarray, point_range, voxel_size, max_points: int, max_voxels: int,
             with_points: bool = False) -> Voxels:
    """Voxelize a cloud whose first three columns are x, y, z; every column is averaged (mean VFE).
    ``with_points`` also returns the kept points' features for the pointnet VFE (:func:`point_features`)."""
    vop, coords, sums, counts = assign_voxels(features, point_range, voxel_size, max_points, max_voxels)
    means = sums / counts[:, None]
    vox = Voxels(coords=coords, features=means.astype(np.float32), num_points=counts)
    if not with_points:
        return vox
    pf, pv = point_features(features, vop, coords, means, point_range, voxel_size)
    return Voxels(coords=coords, features=vox.features, num_points=counts, point_features=pf, point_voxel=pv)


def point_features(points: np.ndarray, voxel_of_point: np.ndarray, coords: np.ndarray, means: np.ndarray,
                   point_range, voxel_size) -> tuple[np.ndarray, np.ndarray]:
    """PointPillars' decorated points, for every kept point (``voxel_of_point >= 0``), sorted by voxel (stable,
    so in input order within a voxel; the pointnet VFE pools contiguous segments):
    [channels..., x - mean_x, y - mean_y, z - mean_z, x - centre_x, y - centre_y, z - centre_z] and its voxel.
    The offsets are what lets a max over points see where in the voxel (how high) each point lies."""
    kept = np.flatnonzero(voxel_of_point >= 0)
    kept = kept[np.argsort(voxel_of_point[kept], kind="stable")]
    v = voxel_of_point[kept]
    xyz = points[kept, :3].astype(np.float64)
    lo, vs = np.asarray(point_range[:3], np.float64), np.asarray(voxel_size, np.float64)
    centres = (coords[v][:, ::-1].astype(np.float64) + 0.5) * vs + lo       # coords are (z, y, x)
    feats = np.concatenate([points[kept], (xyz - means[v, :3]).astype(np.float32),
                            (xyz - centres).astype(np.float32)], axis=1)
    return np.ascontiguousarray(feats, dtype=np.float32), v.astype(np.int64)
