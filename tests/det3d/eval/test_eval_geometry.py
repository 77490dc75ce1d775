"""Our quaternion / angle / point-in-box / norm code against pyquaternion and the devkit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nuscenes.eval.common.utils import angle_diff as dk_angle_diff
from nuscenes.eval.common.utils import quaternion_yaw as dk_quaternion_yaw
from nuscenes.utils.data_classes import Box
from nuscenes.utils.geometry_utils import points_in_box as dk_points_in_box
from pyquaternion import Quaternion

from det3d.eval.geometry import (
    angle_diff, normalise_quaternions, points_in_boxes, quaternion_yaw, rotation_matrices, yaw_to_quaternion,
)
from det3d.eval.xy_norm import sq_norms, sq_norms_matmul, sq_norms_vecdot, xy_norm


def _quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q[: n // 3] /= np.linalg.norm(q[: n // 3], axis=1, keepdims=True)  # unit
    q[n // 3: n // 2, 1:3] = 0.0  # yaw-only, not normalised
    q[n // 2: n // 2 + 4] = [[0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1], [1, 0, 0, 0]]  # half turns
    return q


def test_quaternion_yaw_equals_pyquaternion():
    q = _quats(np.random.default_rng(0), 3000)
    ref = np.array([dk_quaternion_yaw(Quaternion(x)) for x in q])
    ours = quaternion_yaw(q)
    # Yaw is defined modulo 2*pi: +pi and -pi are the same heading.
    diff = np.abs(np.angle(np.exp(1j * (ours - ref))))
    assert diff.max() < 1e-12


def test_zero_quaternion_yaw_is_zero_like_devkit():
    assert quaternion_yaw(np.zeros((1, 4)))[0] == dk_quaternion_yaw(Quaternion([0.0, 0.0, 0.0, 0.0])) == 0.0


def test_rotation_matrices_and_normalisation_equal_pyquaternion():
    q = _quats(np.random.default_rng(1), 500)
    ref = np.array([Quaternion(x).rotation_matrix for x in q])
    np.testing.assert_allclose(rotation_matrices(q), ref, rtol=0, atol=1e-14)
    refq = []
    for x in q:
        p = Quaternion(x)
        p._normalise()
        refq.append(p.elements)
    np.testing.assert_allclose(normalise_quaternions(q), np.array(refq), rtol=0, atol=1e-15)


def test_yaw_to_quaternion_round_trip():
    yaw = np.random.default_rng(2).uniform(-math.pi + 1e-6, math.pi - 1e-6, 200)
    np.testing.assert_allclose(quaternion_yaw(yaw_to_quaternion(yaw)), yaw, rtol=0, atol=1e-14)


@pytest.mark.parametrize("period", [math.pi, 2 * math.pi, 3 * math.pi])
def test_angle_diff_equals_devkit(period):
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-7, 7, 2000), rng.uniform(-7, 7, 2000)
    x[:5] = y[:5] + np.array([0.0, period / 2, -period / 2, period, math.pi])  # wrap points
    ref = np.array([dk_angle_diff(a, b, period) for a, b in zip(x.tolist(), y.tolist())])
    np.testing.assert_array_equal(angle_diff(x, y, period), ref)


def test_points_in_boxes_equals_devkit():
    """Random rotated boxes (with roll/pitch) and points around them, faces included."""
    rng = np.random.default_rng(4)
    n = 3000
    centers = rng.uniform(-50, 50, (n, 3))
    sizes = rng.uniform(0.5, 4, (n, 3))
    rot = _quats(rng, n)
    rot[np.linalg.norm(rot, axis=1) == 0] = [1, 0, 0, 0]
    pts = centers + rng.uniform(-1.5, 1.5, (n, 3))
    # Axis-aligned boxes with points exactly on a face: the devkit keeps them (<=).
    rot[:50] = [1, 0, 0, 0]
    pts[:50] = centers[:50] + np.stack([sizes[:50, 1] / 2, np.zeros(50), np.zeros(50)], axis=1)
    ref = np.array([dk_points_in_box(Box(c, s, Quaternion(r)), p[:, None])[0]
                    for c, s, r, p in zip(centers, sizes, rot, pts)])
    ours = points_in_boxes(pts, centers, sizes, rot)
    assert ref.sum() > 500 and ref[:50].all()
    np.testing.assert_array_equal(ours, ref)


def test_points_in_boxes_is_3d_like_devkit():
    """The devkit's rack test includes height: a point above the box is outside."""
    c, s, r = np.zeros((2, 3)), np.ones((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1))
    assert points_in_boxes(np.array([[0.2, 0.2, 0.2], [0.2, 0.2, 0.8]]), c, s, r).tolist() == [True, False]


def test_xy_norm_bit_equal_to_numpy_norm():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(20000, 2)) * rng.choice([0.01, 1, 100, 1e4], size=(20000, 1))
    ref = np.array([np.linalg.norm(v) for v in d])
    np.testing.assert_array_equal(xy_norm(d), ref)
    out = xy_norm(np.array([[np.nan, 1.0], [3.0, 4.0], [0.0, 0.0]]))
    assert math.isnan(out[0]) and out[1] == 5.0 and out[2] == 0.0


# Vectors whose squared norm rounds differently as a*a + b*b and as fma(b, b, a*a) or fma(a, a, b*b):
# numpy's dot gives one of them, and xy_norm must give the same one.
ROUNDING_PROBES = [(0.006150766787412871, 1.4937276875423495), (-9.208675188958662, -1.1754556553734063)]


@pytest.mark.parametrize("a,b", ROUNDING_PROBES)
def test_sq_norms_round_like_numpy_dot(a, b):
    v = np.array([a, b])
    assert sq_norms(v[None, :])[0] == v.dot(v)
    assert xy_norm(v[None, :])[0] == np.linalg.norm(v)


def test_sq_norms_non_contiguous_input_rounds_like_a_lone_vector():
    """A strided view (e.g. translation[:, :2]) gives what each row, copied out, gives."""
    rng = np.random.default_rng(6)
    t = rng.normal(size=(5000, 3)) * rng.choice([0.01, 1, 100, 1e4], size=(5000, 1))
    ref = np.array([t[i, :2].copy().dot(t[i, :2].copy()) for i in range(len(t))])
    np.testing.assert_array_equal(sq_norms(t[:, :2]), ref)
    np.testing.assert_array_equal(sq_norms(np.asfortranarray(t[:, :2])), ref)
    assert sq_norms(np.zeros((0, 2))).shape == (0,)


def test_sq_norms_matmul_and_vecdot_paths_agree():
    """numpy 1.26 takes the matmul path, numpy 2 the vecdot one: both must round like v.dot(v)."""
    rng = np.random.default_rng(7)
    d = np.ascontiguousarray(rng.normal(size=(5000, 2)) * rng.choice([0.01, 1, 100, 1e4], size=(5000, 1)))
    d[:2] = ROUNDING_PROBES
    ref = np.array([v.dot(v) for v in d])
    np.testing.assert_array_equal(sq_norms_matmul(d), ref)
    if hasattr(np, "vecdot"):
        np.testing.assert_array_equal(sq_norms_vecdot(d), ref)
