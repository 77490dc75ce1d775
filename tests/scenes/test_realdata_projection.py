"""The projection chain on a real nuScenes keyframe that no one here made."""
from __future__ import annotations

import json

import numpy as np
import pytest

from scenes.box2d import boxes_to_image
from scenes.geometry import intrinsic_to_4x4, invert_rigid, points_in_boxes, project_points
from scenes.sample_json import load_sample_json


@pytest.fixture(scope="module")
def real(real_sample_dir):
    return load_sample_json(real_sample_dir)


def _match_and_measure(sample, cam_boxes, lidar_time_pose: bool = False):
    """Per devkit 2D box: our 2D box's mean |coordinate error| and the in-box point fraction."""
    inside = points_in_boxes(sample.points, sample.boxes.centers, sample.boxes.sizes, sample.boxes.yaws)
    errors, fractions = [], []
    for name, cam in sample.cameras.items():
        if lidar_time_pose:  # the classic bug: ignore the ego motion between the two timestamps
            l2c = invert_rigid(cam.sensor2ego) @ sample.lidar2ego
        else:
            l2c = sample.lidar2cam(name)
        l2i = intrinsic_to_4x4(cam.intrinsic) @ l2c
        ours, _ = boxes_to_image(sample.boxes.centers, sample.boxes.sizes, sample.boxes.yaws, l2c, cam.intrinsic,
                                 cam.width, cam.height)
        centre_uv, centre_depth, _ = project_points(sample.boxes.centers, l2i, cam.width, cam.height)
        for cb in cam_boxes[name]:
            cand = np.flatnonzero(sample.boxes.labels == cb.label)
            cost = np.linalg.norm(centre_uv[cand] - cb.center_2d, axis=1) + np.abs(centre_depth[cand] - cb.depth)
            j = cand[np.argmin(cost)]
            errors.append(np.abs(ours[j] - cb.bbox_xyxy).mean())
            uv, _, valid = project_points(sample.points[inside[:, j]], l2i, cam.width, cam.height)
            if valid.any():
                b = ours[j]
                hit = (uv[:, 0] >= b[0]) & (uv[:, 0] <= b[2]) & (uv[:, 1] >= b[1]) & (uv[:, 1] <= b[3])
                fractions.append(hit[valid].mean())
    return np.array(errors), np.array(fractions)


def test_lidar2cam_chain_equals_the_exported_one(real, real_sample_dir):
    sample, _ = real
    meta = json.loads((real_sample_dir / "sample.json").read_text())
    for name in sample.cameras:
        np.testing.assert_allclose(sample.lidar2cam(name), meta["cameras"][name]["lidar2cam"], atol=1e-6)


def test_projected_boxes_reproduce_devkit_camera_boxes(real):
    sample, cam_boxes = real
    errors, fractions = _match_and_measure(sample, cam_boxes)
    assert len(errors) == 84
    assert np.median(errors) <= 2.0, f"median 2D box error {np.median(errors):.2f} px"
    # every visible box: >= 95 % of the LiDAR points inside it land inside its 2D box
    assert len(fractions) > 40 and fractions.min() >= 0.95


def test_lidar_time_pose_measurably_worsens_the_projection(real):
    sample, cam_boxes = real
    good, _ = _match_and_measure(sample, cam_boxes)
    bad, _ = _match_and_measure(sample, cam_boxes, lidar_time_pose=True)
    assert np.median(bad) > np.median(good) + 1.0, (np.median(good), np.median(bad))


def test_no_point_behind_a_camera_is_valid(real):
    sample, _ = real
    for name, cam in sample.cameras.items():
        uv, depth, valid = project_points(sample.points, sample.lidar2img(name), cam.width, cam.height)
        assert valid.sum() > 500
        assert (depth[valid] > 0).all()
        # points behind the camera that a projection without the depth test would paint into the image
        p = sample.points[:, :3].astype(np.float64) @ sample.lidar2img(name)[:3, :3].T + sample.lidar2img(name)[:3, 3]
        naive = p[:, :2] / p[:, 2:3]
        mirrored = (depth < 0) & (naive[:, 0] >= 0) & (naive[:, 0] < cam.width) & (naive[:, 1] >= 0) & (naive[:, 1] < cam.height)
        assert mirrored.sum() > 100 and not valid[mirrored].any()
