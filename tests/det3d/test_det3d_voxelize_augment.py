"""Voxelization against a plain-Python reference; global augmentations keep points in their boxes."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from det3d.augment import flip, random_global_transform, rotate, scale, translate
from det3d.config import AugmentConfig
from det3d.voxelize import voxelize
from det3d_testlib import points_inside
from scenes.geometry import points_in_boxes
from scenes.structures import Boxes3D


def _reference(points, point_range, voxel_size, max_points, max_voxels):
    """Hard voxelization by the book: visit points in order, dict of cells."""
    cells, sums, counts = {}, [], []
    for p in points:
        c = tuple(int(math.floor((float(p[a]) - point_range[a]) / voxel_size[a])) for a in range(3))
        n = [round((point_range[a + 3] - point_range[a]) / voxel_size[a]) for a in range(3)]
        if not all(0 <= c[a] < n[a] for a in range(3)):
            continue
        if c not in cells:
            if len(cells) >= max_voxels:
                continue
            cells[c] = len(cells)
            sums.append(np.zeros(len(p)))
            counts.append(0)
        v = cells[c]
        if counts[v] < max_points:
            counts[v] += 1
            sums[v] += p
    coords = np.array([[c[2], c[1], c[0]] for c in cells], np.int32).reshape(-1, 3)
    feats = np.array([s / n for s, n in zip(sums, counts)]).reshape(-1, points.shape[1])
    return coords, feats, np.array(counts)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 31), max_points=st.integers(1, 6), max_voxels=st.integers(1, 400),
       channels=st.sampled_from([5, 16]))
def test_voxelize_matches_reference(seed, max_points, max_voxels, channels):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 1500))
    pts = np.zeros((n, channels), np.float32)
    pts[:, :3] = rng.uniform([-6, -6, -3], [6, 6, 3], (n, 3))       # some outside the range below
    pts[: n // 3, :3] = np.round(pts[: n // 3, :3])                  # points on voxel borders
    pts[:, 3:] = rng.random((n, channels - 3))
    pr, vs = (-5.0, -4.0, -2.0, 5.0, 4.0, 2.0), (0.5, 0.5, 1.0)
    v = voxelize(pts, pr, vs, max_points, max_voxels)
    coords, feats, counts = _reference(pts, pr, vs, max_points, max_voxels)
    np.testing.assert_array_equal(v.coords, coords)
    np.testing.assert_array_equal(v.num_points, counts)
    np.testing.assert_allclose(v.features, feats, rtol=1e-5, atol=1e-6)
    assert v.features.dtype == np.float32 and v.coords.dtype == np.int32


def test_voxelize_pillars_and_empty():
    pts = np.array([[0.1, 0.1, -1.0, 10, 0], [0.15, 0.12, 2.0, 30, 0.05], [-0.1, 0.1, 0.0, 0, 0]], np.float32)
    v = voxelize(pts, (-1, -1, -3, 1, 1, 3), (0.2, 0.2, 6.0), 10, 100)
    assert v.coords.tolist() == [[0, 5, 5], [0, 5, 4]]
    np.testing.assert_allclose(v.features[0], [0.125, 0.11, 0.5, 20, 0.025], rtol=1e-6)
    e = voxelize(np.zeros((0, 5), np.float32), (-1, -1, -3, 1, 1, 3), (0.2, 0.2, 6.0), 10, 100)
    assert len(e) == 0 and e.features.shape == (0, 5)


def _scene(rng, n=12):
    centers = np.c_[rng.uniform(-30, 30, (n, 2)), rng.uniform(-1, 1, n)]
    boxes = Boxes3D.create(centers, rng.uniform(0.4, 6, (n, 3)), rng.uniform(-np.pi, np.pi, n), rng.integers(0, 10, n),
                           velocities=rng.normal(0, 3, (n, 2)))
    inside = points_inside(boxes, 30, rng)
    pts = np.zeros((len(inside) + 500, 16), np.float32)
    pts[: len(inside), :3] = inside
    pts[len(inside):, :3] = rng.uniform(-40, 40, (500, 3))
    pts[:, 3:] = rng.random((len(pts), 13))
    return pts, boxes


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_random_global_transform_keeps_points_in_their_boxes(seed):
    rng = np.random.default_rng(seed)
    pts, boxes = _scene(rng)
    before = points_in_boxes(pts[:, :3], boxes.centers, boxes.sizes, boxes.yaws)
    cfg = AugmentConfig(rotation=(-np.pi, np.pi), scale=(0.8, 1.25), translation_std=2.0)
    p2, b2 = random_global_transform(pts, boxes, cfg, np.random.default_rng(seed), shuffle=False)
    after = points_in_boxes(p2[:, :3], b2.centers, b2.sizes, b2.yaws)
    inner = before & points_in_boxes(pts[:, :3], boxes.centers, boxes.sizes * 0.999, boxes.yaws)
    assert (after[inner]).all()                                   # strictly inside stays inside
    assert not (after & ~points_in_boxes(pts[:, :3], boxes.centers, boxes.sizes * 1.001, boxes.yaws)).any()
    np.testing.assert_array_equal(p2[:, 3:], pts[:, 3:])          # painted channels untouched
    # distances between points scale by the drawn factor, speeds with them
    f = np.linalg.norm(p2[0, :3] - p2[1, :3]) / np.linalg.norm(pts[0, :3] - pts[1, :3])
    np.testing.assert_allclose(b2.sizes, boxes.sizes * f, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(b2.velocities, axis=1), np.linalg.norm(boxes.velocities, axis=1) * f,
                               rtol=1e-5)
    # shuffling permutes rows only
    p3, b3 = random_global_transform(pts, boxes, cfg, np.random.default_rng(seed), shuffle=True)
    np.testing.assert_allclose(np.sort(p3[:, 0]), np.sort(p2[:, 0]))
    np.testing.assert_allclose(b3.centers, b2.centers)


def test_individual_transforms_by_hand():
    pts = np.array([[1.0, 2.0, 0.5, 7, 0.1]], np.float32)
    b = Boxes3D.create([[1.0, 2.0, 0.5]], [[1, 2, 1]], [0.3], [0], velocities=[[1.0, 0.5]])
    p, bx = flip(pts, b, "x")
    assert p[0, :3].tolist() == [1, -2, 0.5] and bx.yaws[0] == pytest.approx(-0.3)
    assert bx.velocities[0].tolist() == pytest.approx([1.0, -0.5])
    p, bx = flip(pts, b, "y")
    assert p[0, :3].tolist() == [-1, 2, 0.5] and bx.yaws[0] == pytest.approx(np.pi - 0.3)
    assert bx.velocities[0].tolist() == pytest.approx([-1.0, 0.5])
    p, bx = rotate(pts, b, np.pi / 2)
    np.testing.assert_allclose(p[0, :3], [-2, 1, 0.5], atol=1e-6)
    assert bx.yaws[0] == pytest.approx(0.3 + np.pi / 2) and bx.velocities[0].tolist() == pytest.approx([-0.5, 1.0])
    p, bx = scale(pts, b, 2.0)
    assert p[0, :3].tolist() == [2, 4, 1] and bx.sizes[0].tolist() == pytest.approx([2, 4, 2]) and bx.yaws[0] == pytest.approx(0.3)
    p, bx = translate(pts, b, [1, 0, -1])
    assert p[0, :3].tolist() == [2, 2, -0.5] and bx.centers[0].tolist() == [2, 2, -0.5]
    assert p[0, 3:].tolist() == pytest.approx([7, 0.1])
