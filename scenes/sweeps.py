"""Multi-sweep LiDAR: previous sweeps merged into the keyframe's LiDAR frame with ego-motion compensation.

Matches the devkit's ``LidarPointCloud.from_file_multisweep``: ``nsweeps`` counts the keyframe itself
(10 = the keyframe and 9 earlier sweeps, CenterPoint's setting); each sweep drops the points with
|x| < min_distance and |y| < min_distance in its own sensor frame (the devkit's square, not a disc);
it is moved sensor -> ego(t_sweep) -> global -> ego(t_key) -> keyframe sensor with one fused float64
matrix; time_lag = t_key - t_sweep in seconds. Output: float32 [N, 5] x, y, z, intensity, time_lag.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scenes.fileio import load_points, resolve_under
from scenes.geometry import invert_rigid
from scenes.index import DatasetIndex


def sweep_chain(index: DatasetIndex, lidar_ix: int, nsweeps: int) -> list[int]:
    """Indices of the keyframe sweep and up to ``nsweeps - 1`` previous ones, newest first."""
    chain = [lidar_ix]
    while len(chain) < nsweeps and index.lidar_prev[chain[-1]] >= 0:
        chain.append(int(index.lidar_prev[chain[-1]]))
    return chain


def sweep_path(index: DatasetIndex, lidar_ix: int) -> Path:
    source = Path(index.dataroot) / index.version / "sample_data.json"
    return resolve_under(index.dataroot, index.lidar_files[lidar_ix],
                         f"sample_data[{index.lidar_tokens[lidar_ix]}].filename", source)


def sweep_to_keyframe(index: DatasetIndex, key_ix: int, sweep_ix: int) -> np.ndarray:
    """4x4 from the sweep's sensor frame to the keyframe's sensor frame, through the global frame."""
    ref_from_global = invert_rigid(index.lidar_sensor2ego[key_ix]) @ invert_rigid(index.lidar_ego2global[key_ix])
    return ref_from_global @ index.lidar_ego2global[sweep_ix] @ index.lidar_sensor2ego[sweep_ix]


def merge_sweeps(index: DatasetIndex, lidar_ix: int, nsweeps: int = 10, min_distance: float = 1.0) -> np.ndarray:
    """The merged cloud of a keyframe (see the module docstring)."""
    if nsweeps < 1:
        raise ValueError(f"nsweeps must be >= 1, got {nsweeps}")
    ref_time = 1e-6 * index.lidar_timestamps[lidar_ix]
    parts = []
    for s in sweep_chain(index, lidar_ix, nsweeps):
        pts = load_points(sweep_path(index, s), allow_empty=s != lidar_ix)
        close = (np.abs(pts[:, 0]) < min_distance) & (np.abs(pts[:, 1]) < min_distance)
        pts = pts[~close]
        t = sweep_to_keyframe(index, lidar_ix, s)
        out = np.empty((len(pts), 5), np.float32)
        out[:, :3] = pts[:, :3].astype(np.float64) @ t[:3, :3].T + t[:3, 3]
        out[:, 3] = pts[:, 3]
        out[:, 4] = ref_time - 1e-6 * index.lidar_timestamps[s]
        parts.append(out)
    return np.concatenate(parts, axis=0)
