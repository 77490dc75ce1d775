"""scenes.box2d.boxes_to_image: its cheap rejects never change a box, against the exact per-box path."""
from __future__ import annotations

import numpy as np
import pytest

from scenes.box2d import box2d_from_camera_corners, boxes_to_image
from scenes.geometry import box_corners, transform_points

K = np.array([[400.0, 0.0, 320.0], [0.0, 400.0, 180.0], [0.0, 0.0, 1.0]])
W, H = 640, 360


def _lidar2cam(rng: np.random.Generator) -> np.ndarray:
    yaw = rng.uniform(0, 2 * np.pi)
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    t = np.eye(4)
    t[:3, :3] = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0.0]]) @ rz    # LiDAR x forward -> camera z forward
    t[:3, 3] = rng.normal(0, 0.5, 3)
    return t


def _exact(centers, sizes, yaws, l2c, near_clip):
    cam = transform_points(l2c, box_corners(centers, sizes, yaws).reshape(-1, 3)).reshape(-1, 8, 3)
    out = np.full((len(cam), 4), np.nan)
    for i, corners in enumerate(cam):
        b = box2d_from_camera_corners(corners, K, W, H, near_clip) if (corners[:, 2] > 0).any() else None
        if b is not None:
            out[i] = b
    return out


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("near_clip", [None, 0.1, 1.0])
def test_rejects_keep_every_box_of_the_exact_path(seed, near_clip):
    rng = np.random.default_rng(seed)
    m = 300
    centers = rng.uniform([-40, -40, -3], [40, 40, 3], (m, 3))
    # some boxes straddle the image plane and the image edges: large ones, and some placed beside the camera
    centers[:40, :2] = rng.uniform(-3, 3, (40, 2))
    sizes = rng.uniform(0.3, 12.0, (m, 3))
    yaws = rng.uniform(-np.pi, np.pi, m)
    l2c = _lidar2cam(rng)
    boxes, visible = boxes_to_image(centers, sizes, yaws, l2c, K, W, H, near_clip=near_clip)
    exact = _exact(centers, sizes, yaws, l2c, near_clip)
    assert np.array_equal(boxes, exact, equal_nan=True)
    assert np.array_equal(visible, ~np.isnan(exact[:, 0]))
    assert 0 < visible.sum() < m

