"""Rigid transforms, quaternions, box corners, points-in-boxes and camera projection.

Conventions (docs/CONVENTIONS.md): quaternions are [w, x, y, z]; boxes have size [w, l, h] and a yaw about +z of
the length axis measured from +x; 4x4 matrices map column vectors (p' = T @ p).
"""
from __future__ import annotations

import numba
import numpy as np

# ----------------------------------------------------------------------------------------- rotations


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz quaternions -> [..., 3, 3] rotation matrices. Normalises first, as pyquaternion does."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], axis=-1)
    return r.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """[..., 3, 3] rotation matrices -> [..., 4] unit wxyz quaternions with w >= 0.

    Uses the largest-diagonal branch per matrix for numerical stability near 180-degree rotations.
    """
    r = np.asarray(r, dtype=np.float64)
    m = r.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)  # [K, 4]
    branch = np.argmax(diag, axis=1)
    q = np.empty((len(m), 4))
    for b in range(4):  # four closed-form branches, each vectorised over its matrices
        s = branch == b
        if not s.any():
            continue
        a = m[s]
        if b == 0:
            t = np.sqrt(1.0 + tr[s]) * 2
            q[s] = np.stack([0.25 * t, (a[:, 2, 1] - a[:, 1, 2]) / t, (a[:, 0, 2] - a[:, 2, 0]) / t,
                             (a[:, 1, 0] - a[:, 0, 1]) / t], axis=1)
        else:
            i, j, k = {1: (0, 1, 2), 2: (1, 2, 0), 3: (2, 0, 1)}[b]
            t = np.sqrt(1.0 + a[:, i, i] - a[:, j, j] - a[:, k, k]) * 2
            qq = np.empty((len(a), 4))
            qq[:, 0] = (a[:, k, j] - a[:, j, k]) / t
            qq[:, 1 + i] = 0.25 * t
            qq[:, 1 + j] = (a[:, j, i] + a[:, i, j]) / t
            qq[:, 1 + k] = (a[:, k, i] + a[:, i, k]) / t
            q[s] = qq
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(r.shape[:-2] + (4,))


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """[...] yaw about +z -> [..., 4] wxyz quaternions."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)


def quaternion_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw of [..., 4] quaternions: the heading of the rotated +x axis in the xy plane (the devkit's rule)."""
    r = quaternion_to_matrix(q)
    return np.arctan2(r[..., 1, 0], r[..., 0, 0])


def matrix_yaw(r: np.ndarray) -> np.ndarray:
    """Yaw of [..., 3, 3] (or 4x4) rotations: the heading of the rotated +x axis."""
    r = np.asarray(r)
    return np.arctan2(r[..., 1, 0], r[..., 0, 0])


def rotz(yaw: np.ndarray) -> np.ndarray:
    """[...] yaw -> [..., 3, 3] rotations about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(np.shape(yaw) + (3, 3))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi

# ---------------------------------------------------------------------------------------- transforms


def transform_matrix(translation, rotation, inverse: bool = False) -> np.ndarray:
    """4x4 rigid transform from a translation [3] and a rotation (wxyz quaternion [4] or matrix [3, 3]).

    ``inverse=True`` gives the inverse transform, as the devkit's ``transform_matrix`` does.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    rot = quaternion_to_matrix(rot) if rot.shape == (4,) else rot
    t = np.asarray(translation, dtype=np.float64)
    out = np.eye(4)
    if inverse:
        out[:3, :3] = rot.T
        out[:3, 3] = -rot.T @ t
    else:
        out[:3, :3] = rot
        out[:3, 3] = t
    return out


def invert_rigid(t: np.ndarray) -> np.ndarray:
    """Inverse of [..., 4, 4] rigid transforms (rotation transposed, no general matrix inverse)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ t[..., :3, 3:])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def transform_points(t: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to [N, 3] points. Computes in float64 and returns the input's float dtype."""
    xyz = np.asarray(xyz)
    out = xyz.astype(np.float64) @ t[:3, :3].T + t[:3, 3]
    return out.astype(xyz.dtype if np.issubdtype(xyz.dtype, np.floating) else np.float64, copy=False)

# ------------------------------------------------------------------------------------------- boxes

# Unit corners in the devkit's order: the four of the front face (+l/2) first, then the rear face.
_UNIT_CORNERS = 0.5 * np.array([
    [1, 1, 1, 1, -1, -1, -1, -1],   # along length
    [1, -1, -1, 1, 1, -1, -1, 1],   # along width
    [1, 1, -1, -1, 1, 1, -1, -1],   # along height
], dtype=np.float64).T  # [8, 3]


def box_corners(centers: np.ndarray, sizes_wlh: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """[N, 8, 3] box corners in the devkit's order (front face 0-3, rear face 4-7; 0,1,4,5 on top)."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    wlh = np.asarray(sizes_wlh, dtype=np.float64).reshape(-1, 3)
    lwh = wlh[:, [1, 0, 2]]
    local = _UNIT_CORNERS[None] * lwh[:, None, :]                    # [N, 8, 3]
    rot = rotz(np.asarray(yaws, dtype=np.float64).reshape(-1))       # [N, 3, 3]
    return np.einsum("nij,nkj->nki", rot, local) + centers[:, None, :]


def bev_corners(centers: np.ndarray, sizes_wlh: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """[N, 4, 2] counter-clockwise BEV footprints (front-right, front-left, rear-left, rear-right)."""
    corners = box_corners(centers, sizes_wlh, yaws)
    return corners[:, [1, 0, 4, 5], :2]


@numba.njit(cache=True, parallel=False, fastmath=False)
def _points_in_boxes_kernel(xyz, centers, half_lwh, cos_y, sin_y, radius2, out):
    n, m = xyz.shape[0], centers.shape[0]
    for i in range(n):
        for j in range(m):
            dx = xyz[i, 0] - centers[j, 0]
            dy = xyz[i, 1] - centers[j, 1]
            if dx * dx + dy * dy > radius2[j]:
                continue
            dz = xyz[i, 2] - centers[j, 2]
            if abs(dz) > half_lwh[j, 2]:
                continue
            lx = dx * cos_y[j] + dy * sin_y[j]
            ly = -dx * sin_y[j] + dy * cos_y[j]
            if abs(lx) <= half_lwh[j, 0] and abs(ly) <= half_lwh[j, 1]:
                out[i, j] = True


def points_in_boxes(xyz: np.ndarray, centers: np.ndarray, sizes_wlh: np.ndarray, yaws: np.ndarray,
                    scale: float = 1.0) -> np.ndarray:
    """[N, M] bool: point i lies inside (or on the surface of) box j. ``scale`` inflates every box.

    A numba kernel with a bounding-circle early-out: ~100x faster than the dense numpy version on a
    350k-point, 70-box frame, and no [N, M, 3] temporaries.
    """
    xyz = np.ascontiguousarray(np.asarray(xyz)[:, :3], dtype=np.float64)
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    wlh = np.asarray(sizes_wlh, dtype=np.float64).reshape(-1, 3) * scale
    half_lwh = np.ascontiguousarray(wlh[:, [1, 0, 2]] / 2)
    yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
    radius2 = (half_lwh[:, 0] ** 2 + half_lwh[:, 1] ** 2) * (1 + 1e-9)
    out = np.zeros((len(xyz), len(centers)), dtype=np.bool_)
    if len(xyz) and len(centers):
        _points_in_boxes_kernel(xyz, centers, half_lwh, np.cos(yaws), np.sin(yaws), radius2, out)
    return out


def count_points_in_boxes(xyz, centers, sizes_wlh, yaws) -> np.ndarray:
    """[M] number of points inside each box."""
    return points_in_boxes(xyz, centers, sizes_wlh, yaws).sum(axis=0)

# -------------------------------------------------------------------------------------- projection


def intrinsic_to_4x4(k: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = k
    return out


def project_points(xyz: np.ndarray, lidar2img: np.ndarray, width: int, height: int,
                   min_depth: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project [N, 3] points through a 4x4 ``lidar2img`` (intrinsic @ lidar2cam).

    Returns ``uv`` [N, 2] continuous pixel coordinates (OpenCV convention: the centre of pixel (r, c)
    is at (c, r)), ``depth`` [N] camera-frame z, and ``valid`` [N]: depth > ``min_depth`` and the pixel
    ``floor(uv + 0.5)`` lies inside the image. Points behind the camera are never valid.
    """
    xyz = np.asarray(xyz, dtype=np.float64)[:, :3]
    p = xyz @ lidar2img[:3, :3].T + lidar2img[:3, 3]              # [N, 3]
    depth = p[:, 2]
    in_front = depth > min_depth
    safe = np.where(in_front, depth, 1.0)
    uv = p[:, :2] / safe[:, None]
    pix = np.floor(uv + 0.5)
    valid = in_front & (pix[:, 0] >= 0) & (pix[:, 0] < width) & (pix[:, 1] >= 0) & (pix[:, 1] < height)
    return uv, depth, valid


def pixel_index(uv: np.ndarray) -> np.ndarray:
    """[N, 2] continuous (u, v) -> [N, 2] integer (col, row) of the pixel each falls in."""
    return np.floor(np.asarray(uv) + 0.5).astype(np.int64)
