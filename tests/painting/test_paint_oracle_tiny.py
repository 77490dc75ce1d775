"""Oracle painting (ground-truth masks) of the tiny synthetic world: accuracy, occlusion filter, sweep-time error."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from painting.config import OcclusionConfig, PaintConfig
from painting.job import DatasetSpec, PaintJob, run_job
from painting.metrics import moving_mask, painting_accuracy, sweep_gt_channels
from painting.paint import paint_detailed
from painting.sources import OracleSource
from painting.store import PaintedStore
from painting.views import views_from_sample
from scenes import NuScenesReader
from scenes.errors import DataError
from scenes.synthetic import VAL_SPLIT, VERSION


@pytest.fixture(scope="module")
def painted_val(tiny_world_root):
    """Per val sample: (points, gt channel, moving mask, painted without / with the occlusion filter)."""
    spec = DatasetSpec(str(tiny_world_root), VERSION, VAL_SPLIT, nsweeps=10)
    dataset = spec.open()
    source = OracleSource(tiny_world_root, VERSION)
    out = []
    for token in dataset.tokens:
        s = dataset.load(token)
        views = views_from_sample(s, source.score_maps(s))
        out.append((s.points, sweep_gt_channels(s.points, s.boxes), moving_mask(s.points, s.boxes),
                    paint_detailed(s.points, views).painted, paint_detailed(s.points, views, occlusion=True).painted))
    return out


def _pool(painted_val, k: int, key=None):
    pts = np.concatenate([p[0] for p in painted_val])
    gt = np.concatenate([p[1] for p in painted_val])
    moving = np.concatenate([p[2] for p in painted_val])
    painted = np.concatenate([p[k] for p in painted_val])
    return pts, gt, moving, painted


def test_oracle_maps_are_one_hot_and_block_averaged(tiny_world_root):
    dataset = DatasetSpec(str(tiny_world_root), VERSION, VAL_SPLIT, nsweeps=1).open()
    sample = dataset.load(dataset.tokens[0])
    full = OracleSource(tiny_world_root, VERSION).score_maps(sample)
    coarse = OracleSource(tiny_world_root, VERSION, stride=4).score_maps(sample)
    fg_pixels = 0
    for name, cam in sample.cameras.items():
        m = full[name].astype(np.float32)
        assert m.shape == (11, cam.height, cam.width) and set(np.unique(m)) <= {0.0, 1.0}
        assert (m.sum(axis=0) == 1).all()
        fg_pixels += int((m[0] == 0).sum())
        c = coarse[name].astype(np.float32)
        assert c.shape == (11, -(-cam.height // 4), -(-cam.width // 4))
        np.testing.assert_allclose(c.sum(axis=0), 1.0, atol=2e-3)
        np.testing.assert_allclose(c[:, 0, 0], m[:, :4, :4].mean(axis=(1, 2)), atol=1e-3)
    assert fg_pixels > 1000


def test_oracle_painting_accuracy_on_keyframe_points(painted_val):
    pts, gt, _, painted = _pool(painted_val, 3)
    key = pts[:, 4] == 0
    acc = painting_accuracy(painted[key], gt[key])
    assert acc["fg_points"] > 1000
    assert acc["fg_seen"] > 0.99          # the 6 cameras cover the objects the LiDAR hits
    assert acc["fg_recall"] > 0.88        # measured 0.93: the rest is parallax at mask borders
    assert acc["bg_bleed"] < 0.12


def test_occlusion_filter_removes_wrong_paint_behind_objects(painted_val):
    pts, gt, _, off = _pool(painted_val, 3)
    _, _, _, on = _pool(painted_val, 4)
    key = pts[:, 4] == 0
    a, b = painting_accuracy(off[key], gt[key]), painting_accuracy(on[key], gt[key])
    assert b["fg_precision"] > a["fg_precision"] + 0.05      # measured 0.72 -> 0.83
    assert b["bg_bleed"] < 0.7 * a["bg_bleed"]               # measured 0.089 -> 0.045
    assert b["fg_seen"] > 0.75


def test_sweeps_of_moving_objects_carry_the_documented_time_error(painted_val):
    """Sweep points are painted with the keyframe images: moving objects' old sweeps land beside them."""
    pts, gt, moving, painted = _pool(painted_val, 3)
    scores = painted[:, 5:]
    ok = (scores.sum(axis=1) > 0) & (gt > 0)
    right = scores.argmax(axis=1) == gt

    def recall(sel):
        sel = sel & ok
        return right[sel].mean()
    key, old = pts[:, 4] == 0, pts[:, 4] >= 0.3
    assert (old & moving & ok).sum() > 500
    drop_moving = recall(key & moving) - recall(old & moving)
    drop_static = recall(key & ~moving) - recall(old & ~moving)
    assert drop_moving > 0.15 and drop_moving > drop_static + 0.1, (drop_moving, drop_static)


def test_oracle_job_writes_a_complete_store(tiny_world_root, tmp_path):
    spec = DatasetSpec(str(tiny_world_root), VERSION, VAL_SPLIT, nsweeps=10)
    cfg = PaintConfig(occlusion=OcclusionConfig(enabled=True))
    job = PaintJob(spec, str(tmp_path / "oracle"), cfg, functools.partial(OracleSource, str(tiny_world_root), VERSION),
                   progress=False)
    report = run_job(job)
    store = PaintedStore(tmp_path / "oracle", version=VERSION, split=VAL_SPLIT, nsweeps=10)
    assert report.painted == 3 and store.complete
    assert store.manifest["source"]["kind"] == "oracle" and store.manifest["paint"]["occlusion"]["enabled"]
    sample = spec.open().load(store.tokens[0])
    assert np.array_equal(store.load(store.tokens[0])[:, :5], sample.points)


def test_mask_depth_windows_known_answer():
    from painting.sources import mask_depth_windows
    from scenes.classes import CLASS_TO_ID, depth_allowance

    inst = np.full((4, 6), -1, np.int32)
    inst[:, :3] = 0                       # a car on the left
    inst[:2, 3:] = 1                      # a pedestrian top right, with only two points
    labels = np.array([CLASS_TO_ID["car"], CLASS_TO_ID["pedestrian"]])
    uv = np.array([[0, 0], [1, 1], [2, 2], [0.4, 3.4], [4, 0], [5, 1], [5, 3]], float)
    depth = np.array([10.0, 12.0, 30.0, 11.0, 5.0, 6.0, 50.0])
    win = mask_depth_windows(inst, labels, uv, depth, margin=1.0)
    a = depth_allowance(1.0)[CLASS_TO_ID["car"]]
    assert win.shape == (2, 4, 6) and win.dtype == np.float32
    np.testing.assert_allclose(win[:, 0, 0], [11.0 - a, 11.0 + a], rtol=1e-6)   # lower median of 10, 11, 12, 30
    assert (win[:, :, :3] == win[:, :1, :1]).all()
    assert (win[0, :, 3:] == 0).all() and np.isinf(win[1, :, 3:]).all()          # too few points; no instance
    empty = mask_depth_windows(np.full((2, 2), -1, np.int32), np.zeros(0, np.int64), uv[:0], depth[:0], 0.0)
    assert (empty[0] == 0).all() and np.isinf(empty[1]).all()


def test_the_oracle_under_the_depth_gate_refuses_points_behind_its_masks(tiny_world_root):
    """With a margin the oracle gives windows (and names the margin in its identity); painting with them
    refuses some points it painted without, and paints none it did not."""
    from painting.config import load_paint_config
    from painting.job import paint_sample
    from painting.paint import paint_with_config
    from painting.sources import OracleSource
    from painting.views import views_from_sample

    sample = NuScenesReader(tiny_world_root, VERSION, VAL_SPLIT, nsweeps=3)[0]
    plain, gated = OracleSource(tiny_world_root, VERSION), OracleSource(tiny_world_root, VERSION, depth_gate_margin=0.0)
    assert "depth_gate_margin" not in plain.describe() and gated.describe()["depth_gate_margin"] == 0.0
    maps, windows = gated.score_maps_and_depth_windows(sample)
    assert plain.score_maps_and_depth_windows(sample)[1] is None
    cfg = load_paint_config()
    base = paint_with_config(sample.points, views_from_sample(sample, plain.score_maps(sample)), cfg)
    res = paint_with_config(sample.points, views_from_sample(sample, maps, depth_windows=windows), cfg)
    assert res.gated_by.any() and not (res.seen_by & ~base.seen_by).any()
    assert np.array_equal(paint_sample(sample, gated, cfg), res.painted)
    with pytest.raises(DataError, match="stride 1"):
        OracleSource(tiny_world_root, VERSION, stride=4, depth_gate_margin=1.0)
