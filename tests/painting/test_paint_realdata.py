"""Painting the real nuScenes keyframe (tests/data/nuscenes_sample) with box-shaped score maps from its devkit 2D boxes.

Aggregation (stated precisely): a 3D box is *visible* when the devkit exported a 2D box for it in some camera
(matched by class, projected centre and depth), and *unoccluded* when none of its 2D boxes overlaps a nearer
2D box of another class — there the box-shaped maps themselves give another class, whatever the painter
does. For every visible, unoccluded box, >= 90 % of its points that a camera sees must carry its class (per
box); over the points of all visible boxes pooled, >= 90 % (an object's points behind a nearer object's
rectangle count as errors there).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from painting.metrics import gt_channels, per_box_accuracy
from painting.paint import paint_detailed
from painting.preview import CLASS_COLOURS
from painting.sources import ScoreMapWriter
from painting.views import CameraView, views_from_sample
from scenes.geometry import intrinsic_to_4x4, invert_rigid, project_points

REPO = Path(__file__).resolve().parents[2]


def _overlap(a, b) -> bool:
    return not (a[2] < b[0] or b[2] < a[0] or a[3] < b[1] or b[3] < a[1])


@pytest.fixture(scope="module")
def boxes_info(real_boxes):
    sample, cam_boxes, _ = real_boxes
    visible = np.zeros(len(sample.boxes), bool)
    occluded = np.zeros(len(sample.boxes), bool)
    for name, cam in sample.cameras.items():
        uv, depth, _ = project_points(sample.boxes.centers, sample.lidar2img(name), cam.width, cam.height)
        for b in cam_boxes[name]:
            cand = np.flatnonzero(sample.boxes.labels == b.label)
            j = cand[np.argmin(np.linalg.norm(uv[cand] - b.center_2d, axis=1) + np.abs(depth[cand] - b.depth))]
            visible[j] = True
            occluded[j] |= any(o.label != b.label and o.depth < b.depth and _overlap(o.bbox_xyxy, b.bbox_xyxy)
                               for o in cam_boxes[name])
    _, inside = gt_channels(sample.points, sample.boxes)
    return visible, visible & ~occluded, inside


def _accuracy(sample, views, boxes_info, **kw):
    visible, clean, inside = boxes_info
    res = paint_detailed(sample.points, views, **kw)
    frac, count = per_box_accuracy(res.painted, inside, sample.boxes.labels)
    vis, cln = visible & (count > 0), clean & (count > 0)
    pooled = float((frac[vis] * count[vis]).sum() / count[vis].sum())
    return frac[cln], pooled, res


def test_points_inside_each_visible_box_get_its_class(real_boxes, boxes_info):
    sample, _, maps = real_boxes
    per_box, pooled, _ = _accuracy(sample, views_from_sample(sample, maps), boxes_info)
    assert len(per_box) >= 30                      # 37 unoccluded visible boxes with seen points
    assert per_box.min() >= 0.9, np.sort(per_box)[:5]
    assert pooled >= 0.9, pooled


def test_stride4_maps_pass_too(real_boxes, boxes_info):
    sample, _, maps = real_boxes
    coarse = {}
    for n, m in maps.items():   # block-average the full-resolution one-hot maps by 4 x 4
        h, w = m.shape[1] // 4 * 4, m.shape[2] // 4 * 4
        coarse[n] = m[:, :h, :w].astype(np.float32).reshape(11, h // 4, 4, w // 4, 4).mean(axis=(2, 4))
    views = [CameraView(n, sample.lidar2img(n), c.width, c.height, coarse[n]) for n, c in sample.cameras.items()]
    per_box, pooled, _ = _accuracy(sample, views, boxes_info)
    assert per_box.min() >= 0.9 and pooled >= 0.9


def test_ignoring_the_ego_motion_fails_the_check(real_boxes, boxes_info):
    """Negative control: LiDAR-time ego pose for the camera (the classic bug) breaks the per-box criterion."""
    sample, _, maps = real_boxes
    views = [CameraView(n, intrinsic_to_4x4(c.intrinsic) @ invert_rigid(c.sensor2ego) @ sample.lidar2ego,
                        c.width, c.height, maps[n]) for n, c in sample.cameras.items()]
    per_box, _, _ = _accuracy(sample, views, boxes_info)
    assert per_box.min() < 0.9


def test_occlusion_filter_raises_the_pooled_accuracy(real_boxes, boxes_info):
    sample, _, maps = real_boxes
    views = views_from_sample(sample, maps)
    _, off, _ = _accuracy(sample, views, boxes_info)
    per_box, on, res = _accuracy(sample, views, boxes_info, occlusion=True)
    assert on > off + 0.01, (off, on)
    assert per_box.min() >= 0.9
    assert res.occluded_by.any()


def test_no_point_behind_a_camera_is_painted(real_boxes):
    sample, _, maps = real_boxes
    res = paint_detailed(sample.points, views_from_sample(sample, maps))
    behind_all = np.ones(len(sample.points), bool)
    for v, (name, cam) in enumerate(sample.cameras.items()):
        m = sample.lidar2img(name)
        p = sample.points[:, :3].astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        bit = (res.seen_by >> v) & 1 == 1
        assert (p[bit, 2] > 1.0 - 1e-4).all()
        with np.errstate(divide="ignore", invalid="ignore"):
            naive = p[:, :2] / p[:, 2:3]
        mirrored = (p[:, 2] < 0) & (naive[:, 0] >= 0) & (naive[:, 0] < cam.width) & (naive[:, 1] >= 0) \
            & (naive[:, 1] < cam.height)
        assert mirrored.sum() > 100 and not bit[mirrored].any()
        behind_all &= p[:, 2] <= 1.0
    assert behind_all.sum() > 100
    assert (res.painted[behind_all, 5:] == 0).all()


def test_paint_dataset_preview_of_the_real_sample(real_boxes, real_sample_dir, tmp_path):
    sample, _, maps = real_boxes
    writer = ScoreMapWriter(tmp_path / "scores", {"kind": "devkit_camera_boxes"})
    writer.write_sample(sample, maps)
    png = tmp_path / "preview.png"
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "paint_dataset.py"), "--data", str(real_sample_dir),
                           "--scores", str(tmp_path / "scores"), "--out", str(tmp_path / "store"), "--preview", str(png),
                           "--quiet"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["painted"] == 1 and summary["preview"] == str(png)
    img = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
    assert img.shape == (2 * 450 + 28, 3 * 800, 3)
    tiles = img[:900].reshape(2, 450, 3, 800, 3)
    for cls in (1, 2, 6, 10):   # car, truck, pedestrian and barrier points are drawn in their colours
        assert (img[:900] == CLASS_COLOURS[cls]).all(axis=-1).sum() > 20, cls
    front = tiles[0, :, 1]      # CAM_FRONT tile: the truck ahead
    assert (front == CLASS_COLOURS[2]).all(axis=-1).sum() > 500
