"""PLA on the real nuScenes keyframe: points inside 3D boxes, projected by scenes.geometry, become positives."""
from __future__ import annotations

import numpy as np
import pytest

from scenes.box2d import boxes_to_image
from scenes.geometry import points_in_boxes, project_points
from scenes.sample_json import load_sample_json
from seg2d.config import PLAConfig
from seg2d.pla import pla_labels, visible_points


@pytest.fixture(scope="module")
def labelled(real_sample_dir):
    sample, _ = load_sample_json(real_sample_dir)
    inside = points_in_boxes(sample.points, sample.boxes.centers, sample.boxes.sizes, sample.boxes.yaws)
    out = {}
    for name, cam in sample.cameras.items():
        uv, depth, _ = project_points(sample.points, sample.lidar2img(name), cam.width, cam.height)
        b2d, vis = boxes_to_image(sample.boxes.centers, sample.boxes.sizes, sample.boxes.yaws, sample.lidar2cam(name),
                                  cam.intrinsic, cam.width, cam.height)
        idx = np.flatnonzero(vis)
        pla = pla_labels(uv, depth, sample.points[:, :3], inside[:, idx], b2d[idx], (cam.height, cam.width),
                         PLAConfig(), np.random.default_rng(0))
        out[name] = (uv, depth, inside[:, idx], b2d[idx], (cam.height, cam.width), pla)
    return out


def _members(coords, uv_subset):
    """Whether every coordinate row is one of the points' projections (exact, they are copies)."""
    keys = {tuple(p) for p in np.round(uv_subset.astype(np.float32), 3)}
    return all(tuple(c) in keys for c in np.round(coords, 3))


def test_points_inside_3d_boxes_become_positives(labelled):
    n_instances_with_pos = 0
    for name, (uv, depth, inside, b2d, hw, pla) in labelled.items():
        for k in range(len(b2d)):
            in_k = inside[:, k] & pla.refined
            pos = pla.point_coords[k][pla.point_labels[k] == 1]
            if in_k.any():
                n_instances_with_pos += 1
                assert len(pos) == 50, (name, k)
                assert _members(pos, uv[in_k]), f"{name} box {k}: a positive is not a point of its 3D box"
            else:
                assert len(pos) == 0
            neg = pla.point_coords[k][pla.point_labels[k] == 0]
            out_k = ~inside[:, k] & pla.refined
            if len(neg):
                assert _members(neg, uv[out_k]), f"{name} box {k}: a negative lies in its 3D box"
                x1, y1, x2, y2 = b2d[k]
                assert ((neg[:, 0] >= x1) & (neg[:, 0] <= x2) & (neg[:, 1] >= y1) & (neg[:, 1] <= y2)).all()
    assert n_instances_with_pos >= 55  # 63 of the 84 visible boxes carry at least one refined LiDAR point


def test_refinement_on_real_data_removes_only_points_behind_nearer_ones(labelled):
    removed_total, visible_total, fg_kept, fg_visible = 0, 0, 0, 0
    for name, (uv, depth, inside, b2d, hw, pla) in labelled.items():
        vis = visible_points(uv, depth, hw, 1.0)
        removed = vis & ~pla.refined
        removed_total += removed.sum()
        visible_total += vis.sum()
        fg = vis & inside.any(axis=1)
        fg_kept += (fg & pla.refined).sum()
        fg_visible += fg.sum()
        # every removed point has a point at least 25 % nearer within one window (30 px) of it
        r = np.flatnonzero(removed)
        v = np.flatnonzero(vis)
        close = np.abs(uv[r, None, :] - uv[None, v, :]).max(axis=2) < 30
        nearer = depth[None, v] * 1.25 <= depth[r, None]
        assert (close & nearer).any(axis=1).all(), name
    assert 0.03 < removed_total / visible_total < 0.25
    assert fg_kept / fg_visible > 0.85  # object points are mostly the near ones, and stay
