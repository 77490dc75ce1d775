"""scenes.geometry and scenes.box2d: unit checks, property tests, and the devkit as oracle."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenes.box2d import box2d_from_camera_corners, clip_polygon_to_rect, convex_hull
from scenes.geometry import (box_corners, invert_rigid, matrix_to_quaternion, points_in_boxes, project_points,
                             quaternion_to_matrix, quaternion_yaw, rotz, transform_matrix, yaw_to_quaternion)
from scenes.structures import Boxes3D

pyquaternion = pytest.importorskip("pyquaternion")
unit = st.floats(-1, 1, allow_nan=False)


@given(st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_matrix_round_trip_and_pyquaternion(q):
    q = np.array(q)
    r = quaternion_to_matrix(q)
    np.testing.assert_allclose(r, pyquaternion.Quaternion(q).rotation_matrix, atol=1e-12)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    q2 = matrix_to_quaternion(r)
    np.testing.assert_allclose(quaternion_to_matrix(q2), r, atol=1e-12)
    assert q2[0] >= 0


def test_matrix_to_quaternion_near_180_degrees():
    for axis in np.eye(3):
        r = pyquaternion.Quaternion(axis=axis, angle=np.pi - 1e-9).rotation_matrix
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(r)), r, atol=1e-9)


@given(st.floats(-10, 10))
def test_yaw_quaternion_round_trip(yaw):
    assert abs(np.angle(np.exp(1j * (quaternion_yaw(yaw_to_quaternion(yaw)) - yaw)))) < 1e-9


def test_transform_inverse():
    rng = np.random.default_rng(0)
    t = transform_matrix(rng.normal(size=3), matrix_to_quaternion(rotz(0.7)))
    np.testing.assert_allclose(invert_rigid(t) @ t, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(transform_matrix(t[:3, 3], t[:3, :3], inverse=True), invert_rigid(t), atol=1e-12)


def test_box_corners_equal_devkit():
    from nuscenes.utils.data_classes import Box
    rng = np.random.default_rng(1)
    for _ in range(20):
        c, wlh, yaw = rng.normal(size=3) * 10, rng.uniform(0.3, 8, 3), rng.uniform(-4, 4)
        ref = Box(c, wlh, pyquaternion.Quaternion(axis=[0, 0, 1], angle=yaw)).corners().T
        np.testing.assert_allclose(box_corners(c, wlh, yaw)[0], ref, atol=1e-9)


def test_points_in_boxes_equals_dense_reference():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-20, 20, (5000, 3)) * [1, 1, 0.2]
    boxes = Boxes3D.create(rng.uniform(-15, 15, (30, 3)) * [1, 1, 0.1], rng.uniform(0.5, 8, (30, 3)),
                           rng.uniform(-np.pi, np.pi, 30), np.zeros(30))
    ours = points_in_boxes(pts, boxes.centers, boxes.sizes, boxes.yaws)
    # dense reference: rotate every point into every box frame
    d = pts[:, None, :] - boxes.centers[None]
    c, s = np.cos(boxes.yaws), np.sin(boxes.yaws)
    lx, ly = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
    ref = (np.abs(lx) <= boxes.sizes[:, 1] / 2) & (np.abs(ly) <= boxes.sizes[:, 0] / 2) & \
          (np.abs(d[..., 2]) <= boxes.sizes[:, 2] / 2)
    assert ref.sum() > 100
    np.testing.assert_array_equal(ours, ref)


def test_points_in_boxes_agrees_with_devkit():
    from nuscenes.utils.data_classes import Box
    from nuscenes.utils.geometry_utils import points_in_box
    rng = np.random.default_rng(3)
    pts = rng.uniform(-6, 6, (3000, 3))
    for _ in range(10):
        c, wlh, yaw = rng.normal(size=3), rng.uniform(1, 6, 3), rng.uniform(-4, 4)
        ref = points_in_box(Box(c, wlh, pyquaternion.Quaternion(axis=[0, 0, 1], angle=yaw)), pts.T)
        np.testing.assert_array_equal(points_in_boxes(pts, c[None], wlh[None], [yaw])[:, 0], ref)


@settings(max_examples=200, deadline=None)
# subnormal coordinates make shapely itself wrong (GEOS precision), and projections never produce them
@given(st.lists(st.tuples(st.floats(-3000, 5000, allow_subnormal=False), st.floats(-3000, 4000, allow_subnormal=False)),
                min_size=3, max_size=8))
def test_box2d_clip_equals_shapely(coords):
    """The devkit's post_process_coords rule (convex hull ∩ canvas, bounds) against shapely itself."""
    shapely = pytest.importorskip("shapely.geometry")
    hull_ref = shapely.MultiPoint(coords).convex_hull
    canvas = shapely.box(0, 0, 1600, 900)
    ours = clip_polygon_to_rect(convex_hull(np.array(coords)), 0, 0, 1600, 900)
    inter = hull_ref.intersection(canvas) if hull_ref.geom_type == "Polygon" else None
    if inter is None or inter.is_empty or inter.area < 1e-6:
        return
    ref = np.array(inter.exterior.coords)
    np.testing.assert_allclose([ours[:, 0].min(), ours[:, 1].min(), ours[:, 0].max(), ours[:, 1].max()],
                               [ref[:, 0].min(), ref[:, 1].min(), ref[:, 0].max(), ref[:, 1].max()], atol=1e-6)


def test_box2d_behind_camera_and_near_clip():
    k = np.array([[1000.0, 0, 800], [0, 1000, 450], [0, 0, 1]])
    behind = box_corners([0, 0, -5], [2, 4, 2], 0)[0]
    assert box2d_from_camera_corners(behind, k, 1600, 900) is None
    # fully in front: both rules agree
    front = box_corners([0.5, 0.2, 10], [1, 2, 1], 0.3)[0]
    np.testing.assert_allclose(box2d_from_camera_corners(front, k, 1600, 900),
                               box2d_from_camera_corners(front, k, 1600, 900, near_clip=0.1))
    # straddling the camera plane: the devkit drops the corners behind, so its box covers only the far
    # face; clipping the edges at the near plane adds the near cross-section and so contains it
    straddle = box_corners([0.3, 0.1, 0.5], [1, 1, 2], 0.3)[0]
    devkit = box2d_from_camera_corners(straddle, k, 1600, 900)
    clipped = box2d_from_camera_corners(straddle, k, 1600, 900, near_clip=0.1)
    assert (clipped[:2] <= devkit[:2] + 1e-9).all() and (clipped[2:] >= devkit[2:] - 1e-9).all()
    assert (clipped[2:] - clipped[:2]).prod() > (devkit[2:] - devkit[:2]).prod()


@given(st.floats(0.5, 60), st.floats(-1, 1), st.floats(-1, 1), st.floats(1.01, 5))
def test_projection_is_invariant_along_the_ray(depth, a, b, scale):
    k = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    l2i = np.eye(4)
    l2i[:3, :3] = k
    p = np.array([[a * depth, b * depth, depth]])
    uv1, d1, _ = project_points(p, l2i, 640, 480)
    uv2, d2, _ = project_points(p * scale, l2i, 640, 480)
    np.testing.assert_allclose(uv1, uv2, rtol=1e-9, atol=1e-9)
    assert np.isclose(d2[0], d1[0] * scale)
    _, _, v = project_points(-p, l2i, 640, 480)
    assert not v[0]


def test_boxes3d_container():
    rng = np.random.default_rng(4)
    b = Boxes3D.create(rng.normal(size=(5, 3)), rng.uniform(1, 3, (5, 3)), rng.uniform(-3, 3, 5), [0, 1, 2, 3, 4],
                       velocities=rng.normal(size=(5, 2)), tokens=list("abcde"))
    assert len(b[1:3]) == 2 and list(b[[4, 0]].tokens) == ["e", "a"] and len(b[b.labels > 2]) == 2
    assert len(Boxes3D.concat([b, b[:2]])) == 7
    assert b.corners().shape == (5, 8, 3) and b.bev_polygons().shape == (5, 4, 2)
    t = transform_matrix([3, -2, 1], matrix_to_quaternion(rotz(1.1)))
    back = b.transform(t).transform(invert_rigid(t))
    np.testing.assert_allclose(back.centers, b.centers, atol=1e-12)
    np.testing.assert_allclose(np.cos(back.yaws - b.yaws), 1, atol=1e-12)
    np.testing.assert_allclose(back.velocities, b.velocities, atol=1e-12)
    # transformed corners are the corners of the transformed boxes
    moved = b.corners().reshape(-1, 3) @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(b.transform(t).corners().reshape(-1, 3), moved, atol=1e-9)
    with pytest.raises(ValueError, match="labels"):
        Boxes3D.create(np.zeros((1, 3)), np.ones((1, 3)), [0], [10])
