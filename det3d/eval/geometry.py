"""Vectorised box geometry the metric needs: quaternion yaw, angle differences, point-in-box.

No pyquaternion: quaternions are (N, 4) float arrays in [w, x, y, z] order, as nuScenes stores them.
Where the devkit's result depends on a convention (normalisation, which box corners define the
box axes, the wrap of angle differences), we follow the devkit's convention so that results agree.
"""

from __future__ import annotations

import numpy as np

# pyquaternion treats a quaternion as unit when |1 - |q|^2| < 1e-14 and only normalises otherwise.
_UNIT_TOLERANCE = 1e-14


def normalise_quaternions(q: np.ndarray) -> np.ndarray:
    """Unit quaternions as pyquaternion's ``_normalise`` makes them; the zero quaternion stays zero.

    q: (N, 4) [w, x, y, z]  ->  (N, 4)
    """
    q = np.asarray(q, dtype=np.float64)
    sq = np.einsum("ij,ij->i", q, q)  # (N,) squared norms
    norm = np.sqrt(sq)
    rescale = (np.abs(1.0 - sq) >= _UNIT_TOLERANCE) & (norm > 0)
    return np.where(rescale[:, None], q / np.where(norm > 0, norm, 1.0)[:, None], q)


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of (normalised) quaternions.

    q: (N, 4) [w, x, y, z]  ->  (N, 3, 3); a zero quaternion gives the zero matrix, as in pyquaternion.
    """
    w, x, y, z = normalise_quaternions(q).T  # each (N,)
    r = np.empty((w.shape[0], 3, 3))
    r[:, 0, 0] = w * w + x * x - y * y - z * z
    r[:, 0, 1] = 2.0 * (x * y - w * z)
    r[:, 0, 2] = 2.0 * (x * z + w * y)
    r[:, 1, 0] = 2.0 * (x * y + w * z)
    r[:, 1, 1] = w * w - x * x + y * y - z * z
    r[:, 1, 2] = 2.0 * (y * z - w * x)
    r[:, 2, 0] = 2.0 * (x * z - w * y)
    r[:, 2, 1] = 2.0 * (y * z + w * x)
    r[:, 2, 2] = w * w - x * x - y * y + z * z
    return r


def quaternion_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw of the box's x axis projected on the xy plane, like the devkit's ``quaternion_yaw``.

    The devkit rotates [1, 0, 0] and takes arctan2 of its (y, x). Those are the first column of the
    rotation matrix; both entries scale with |q|^2, so arctan2 does not need the normalisation.
    q: (N, 4) [w, x, y, z]  ->  (N,) radians in [-pi, pi]
    """
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (x * y + w * z), w * w + x * x - y * y - z * z)


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by ``yaw`` about +z.  yaw: (N,)  ->  (N, 4) [w, x, y, z]."""
    yaw = np.asarray(yaw, dtype=np.float64)
    q = np.zeros((yaw.shape[0], 4))
    q[:, 0] = np.cos(yaw / 2.0)
    q[:, 3] = np.sin(yaw / 2.0)
    return q


def angle_diff(x: np.ndarray, y: np.ndarray, period: np.ndarray | float) -> np.ndarray:
    """Signed smallest difference x - y modulo ``period``, as the devkit's ``angle_diff``.

    np.mod follows Python's float % (result takes the divisor's sign), which the devkit uses.
    x, y: (N,); period: scalar or (N,)  ->  (N,) in [-period/2, period/2), shifted below pi.
    """
    period = np.asarray(period, dtype=np.float64)
    diff = np.mod(x - y + period / 2, period) - period / 2
    # Only reachable for periods above 2*pi; kept so that any period behaves like the devkit's.
    return np.where(diff > np.pi, diff - 2 * np.pi, diff)


def points_in_boxes(points: np.ndarray, centers: np.ndarray, sizes: np.ndarray,
                    rotations: np.ndarray) -> np.ndarray:
    """Whether point i lies in box i (faces included), by the devkit's corner test.

    The devkit's ``points_in_box`` takes corner 0 (+l/2, +w/2, +h/2 in the box frame) as origin and
    the edges to corners 4, 1 and 3 as axes, and keeps a point whose projection on each axis lies
    within [0, |axis|^2]. That is a full 3D test (height included), which we reproduce.
    points, centers, sizes (w, l, h): (N, 3); rotations: (N, 4) [w, x, y, z]  ->  (N,) bool
    """
    points = np.asarray(points, dtype=np.float64)
    w, l, h = np.asarray(sizes, dtype=np.float64).T  # each (N,)
    rot = rotation_matrices(rotations)  # (N, 3, 3)
    # Box-frame corners used by the test: 0 = (+l, +w, +h)/2, 4 = (-l, +w, +h)/2,
    # 1 = (+l, -w, +h)/2, 3 = (+l, +w, -h)/2.
    local = np.stack([
        np.stack([l / 2, w / 2, h / 2], axis=-1),
        np.stack([-l / 2, w / 2, h / 2], axis=-1),
        np.stack([l / 2, -w / 2, h / 2], axis=-1),
        np.stack([l / 2, w / 2, -h / 2], axis=-1),
    ], axis=1)  # (N, 4, 3)
    corners = np.einsum("nij,nkj->nki", rot, local) + np.asarray(centers, dtype=np.float64)[:, None, :]  # (N, 4, 3)
    p1 = corners[:, 0]
    axes = corners[:, 1:] - p1[:, None, :]  # (N, 3, 3): rows i, j, k
    v = points - p1  # (N, 3)
    proj = np.einsum("nkj,nj->nk", axes, v)  # (N, 3)
    length2 = np.einsum("nkj,nkj->nk", axes, axes)  # (N, 3)
    return np.all((proj >= 0) & (proj <= length2), axis=1)
