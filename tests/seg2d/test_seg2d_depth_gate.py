"""seg2d.depth_gate: depth windows from an instance's keyframe LiDAR, on hand-made predictions (known answers)
and through the paint source on the tiny world."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from scenes.classes import CLASS_TO_ID, MEAN_SIZE_WLH
from seg2d.depth_gate import class_allowance, depth_windows, instance_quantiles, point_cells
from seg2d.fcos_postprocess import Detections
from seg2d.model import RawPrediction

CAR, PED = CLASS_TO_ID["car"], CLASS_TO_ID["pedestrian"]


def _raw(probs, scores, classes, image_size=(16, 16)):
    n = len(scores)
    det = Detections(torch.zeros(n, 4), torch.tensor(scores), torch.tensor(classes), torch.zeros(n, 2),
                     torch.zeros(n, dtype=torch.long), torch.zeros(n, 169))
    return RawPrediction(det, torch.tensor(np.asarray(probs, np.float32)), image_size, 4)


def _points_at_cells(cells_rc, depths, per_cell=1):
    """uv at the centres of mask cells (stride 4, model frame = image frame), with the given depths."""
    uv = np.array([(4 * c + 2, 4 * r + 2) for r, c in cells_rc for _ in range(per_cell)], np.float64)
    return uv, np.repeat(np.asarray(depths, np.float64), per_cell)


def test_class_allowance_is_half_the_mean_ground_diagonal_plus_the_margin():
    a = class_allowance(1.5)
    w, l, _ = MEAN_SIZE_WLH[CAR]
    assert a.shape == (len(MEAN_SIZE_WLH),) and abs(float(a[CAR]) - (0.5 * np.hypot(w, l) + 1.5)) < 1e-6
    assert float(a[CLASS_TO_ID["bus"]]) > float(a[CAR]) > float(a[PED])


def test_point_cells_follow_the_model_scale_and_stride():
    raw = _raw(np.zeros((1, 4, 4)), [0.9], [CAR], image_size=(16, 16))
    # a 32 x 32 image at model scale 0.5: image pixel (u, v) lands in cell floor((u + 0.5) * 0.5 / 4)
    cells = point_cells(np.array([[0.0, 0.0], [7.4, 0.0], [7.6, 0.0], [0.0, 31.0], [40.0, 40.0]]), (32, 32), raw)
    assert cells.tolist() == [0, 0, 1, 12, 15]   # the last one clipped into the grid


def test_instance_quantiles_are_medians_over_the_mask_and_nan_when_too_few():
    inside = torch.tensor([[True, True, True, False], [True, False, False, False]])
    d = torch.tensor([10.0, 12.0, 30.0, 99.0])
    med = instance_quantiles(inside, d, min_points=2)
    assert float(med[0]) == 12.0 and torch.isnan(med[1])
    assert torch.isnan(instance_quantiles(torch.zeros(2, 0, dtype=torch.bool), torch.zeros(0), 1)).all()


def test_windows_of_two_instances_on_known_points():
    probs = np.zeros((2, 4, 4), np.float32)
    probs[0, :, :2] = 0.9            # a car over the left half
    probs[1, :, 2:] = 0.8            # a pedestrian over the right half
    probs[1, 0, 0] = 0.95            # the pedestrian's mask also reaches one car cell, where it wins
    raw = _raw(probs, [0.9, 0.9], [CAR, PED])
    # car points at 20 m (one far outlier at 60 m), pedestrian points at 8 m
    uv, d = _points_at_cells([(1, 0), (1, 1), (2, 0), (3, 1), (0, 2), (1, 3), (2, 2)], [20, 20, 21, 60, 8, 8, 9])
    win = depth_windows(raw, uv, d, (16, 16), (16, 16), margin=1.0)
    assert win.shape == (2, 16, 16) and win.dtype == np.float32 and win.flags.c_contiguous
    a_car, a_ped = float(class_allowance(1.0)[CAR]), float(class_allowance(1.0)[PED])
    # the car's (lower) median is 20 m over its four points, whatever the outlier; the pedestrian's 8 m
    np.testing.assert_allclose(win[:, 4 * 2 + 1, 1], [20 - a_car, 20 + a_car], rtol=1e-6)
    np.testing.assert_allclose(win[:, 1, 4 * 3 + 2], [8 - a_ped, 8 + a_ped], rtol=1e-6)
    # the cell the pedestrian dominates takes the pedestrian's window
    np.testing.assert_allclose(win[:, 2, 2], [8 - a_ped, 8 + a_ped], rtol=1e-6)


def test_open_where_no_mask_holds_or_too_few_points():
    probs = np.zeros((1, 4, 4), np.float32)
    probs[0, 0, 0] = 0.9
    probs[0, 3, 3] = 0.4                                 # below the mask threshold
    raw = _raw(probs, [0.9], [CAR])
    uv, d = _points_at_cells([(0, 0)] * 3 + [(3, 3)], [10, 10, 10, 50])
    win = depth_windows(raw, uv, d, (16, 16), (16, 16), margin=0.0)
    assert win[0, 0, 0] > 0 and np.isfinite(win[1, 0, 0])
    assert (win[0, 12:, 12:] == 0).all() and np.isinf(win[1, 12:, 12:]).all()
    few = depth_windows(raw, uv[:2], d[:2], (16, 16), (16, 16), margin=0.0, min_points=3)
    assert (few[0] == 0).all() and np.isinf(few[1]).all()
    empty = depth_windows(_raw(np.zeros((0, 4, 4)), [], []), uv, d, (16, 16), (16, 16), margin=0.0)
    assert (empty[0] == 0).all() and np.isinf(empty[1]).all()


def test_windows_at_a_coarser_map_read_the_cell_under_each_map_pixel():
    probs = np.zeros((1, 4, 4), np.float32)
    probs[0, :, 3] = 0.9
    raw = _raw(probs, [0.9], [CAR])
    uv, d = _points_at_cells([(0, 3), (1, 3), (2, 3)], [15, 15, 15])
    fine = depth_windows(raw, uv, d, (16, 16), (16, 16), margin=0.0)
    coarse = depth_windows(raw, uv, d, (16, 16), (8, 8), margin=0.0)   # a map pixel covers 2 x 2 model pixels
    assert np.array_equal(coarse, fine[:, 1::2, 1::2])


def test_the_paint_source_gates_with_the_sample_s_lidar(seg2d_tiny_world, tmp_path):
    """With a margin, SegmenterPaintSource hands painting a window per camera, the store's identity names it,
    and painting refuses points it would otherwise paint; without one nothing changes."""
    from painting.config import load_paint_config
    from painting.job import paint_sample
    from painting.paint import paint_with_config
    from painting.views import views_from_sample
    from scenes import NuScenesReader
    from scenes.synthetic import VAL_SPLIT, VERSION
    from seg2d.checkpoint import save_segmenter
    from seg2d.config_io import load_config
    from seg2d.model import build_model
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    torch.manual_seed(0)
    cfg = load_config(repo / "configs" / "seg2d" / "boxinst.yaml",
                      ["backbone.kind=resnet", "backbone.norm=gn", "backbone.imagenet=false", "backbone.freeze_blocks=0",
                       "backbone.depth=10", "backbone.width=8", "fpn.channels=16", "fcos.num_convs=1",
                       "fcos.score_thresh=0.0", "fcos.prior_prob=0.999", "input.scale=0.25"])
    ckpt = tmp_path / "seg.pt"
    save_segmenter(ckpt, build_model(cfg), cfg)
    from seg2d.paint_source import SegmenterPaintSource

    sample = NuScenesReader(seg2d_tiny_world, VERSION, VAL_SPLIT, nsweeps=3)[0]
    plain, gated = SegmenterPaintSource(ckpt), SegmenterPaintSource(ckpt, depth_gate_margin=0.0)
    assert "depth_gate_margin" not in plain.describe() and gated.describe()["depth_gate_margin"] == 0.0
    assert "depth_gate_quantile" not in gated.describe()      # the median: stores painted before keep their hash
    front = SegmenterPaintSource(ckpt, depth_gate_margin=0.0, depth_gate_quantile=0.0)
    assert front.describe()["depth_gate_quantile"] == 0.0
    # centred on each instance's nearest point, the windows move towards the camera
    fw = front.score_maps_and_depth_windows(sample)[1]
    maps, none = plain.score_maps_and_depth_windows(sample)
    assert none is None
    gmaps, windows = gated.score_maps_and_depth_windows(sample)
    assert list(windows) == list(sample.cameras)
    for n in maps:
        assert np.array_equal(maps[n], gmaps[n]) and windows[n].shape == (2, *maps[n].shape[1:])
    cfg_p = load_paint_config()
    res = paint_with_config(sample.points, views_from_sample(sample, gmaps, depth_windows=windows), cfg_p)
    base = paint_with_config(sample.points, views_from_sample(sample, maps), cfg_p)
    assert res.gated_by.any() and not (res.seen_by & ~base.seen_by).any()
    assert np.array_equal(paint_sample(sample, gated, cfg_p), res.painted)
    assert np.array_equal(paint_sample(sample, plain, cfg_p), base.painted)
    for n in windows:
        gated_px = np.isfinite(windows[n][1])
        assert np.array_equal(gated_px, np.isfinite(fw[n][1]))
        assert (fw[n][1][gated_px] <= windows[n][1][gated_px]).all()
    with pytest.raises(ValueError, match="depth_gate_margin"):
        SegmenterPaintSource(ckpt, depth_gate_margin=-1.0)
    with pytest.raises(ValueError, match="depth_gate_quantile"):
        SegmenterPaintSource(ckpt, depth_gate_margin=1.0, depth_gate_quantile=2.0)


def test_nan_and_missing_points_leave_the_windows_open(seg2d_tiny_world):
    """A camera without keyframe points in view (an empty cloud, or NaN points, which never project) gets
    open windows: the gate has no evidence, so it refuses nothing."""
    import dataclasses

    from scenes import NuScenesReader
    from scenes.synthetic import VAL_SPLIT, VERSION

    sample = NuScenesReader(seg2d_tiny_world, VERSION, VAL_SPLIT, nsweeps=1)[0]
    name = next(iter(sample.cameras))
    uv, d = sample.keyframe_points_in_view(name)
    assert len(d) > 0 and uv.shape == (len(d), 2) and (d > 1.0).all()
    nan = dataclasses.replace(sample, points=np.full_like(sample.points[:50], np.nan))
    nan.points[:, 4] = 0.0
    for s in (nan, dataclasses.replace(sample, points=sample.points[:0])):
        uv, d = s.keyframe_points_in_view(name)
        assert uv.shape == (0, 2) and d.shape == (0,)
    probs = np.zeros((1, 4, 4), np.float32)
    probs[0] = 0.9
    win = depth_windows(_raw(probs, [0.9], [CAR]), np.zeros((0, 2)), np.zeros(0), (16, 16), (16, 16), margin=1.0)
    assert (win[0] == 0).all() and np.isinf(win[1]).all()


def test_instance_depth_quantiles_pick_the_order_statistic():
    inside = torch.tensor([[True, True, True, True, False]])
    d = torch.tensor([30.0, 10.0, 20.0, 40.0, 1.0])
    assert [float(instance_quantiles(inside, d, 1, q)[0]) for q in (0.0, 0.25, 0.5, 1.0)] == [10.0, 10.0, 20.0, 40.0]
    # 0.5 is torch's (lower) median
    assert float(instance_quantiles(inside, d, 1)[0]) == float(torch.nanmedian(d[:4]))
    with pytest.raises(ValueError, match="quantile"):
        instance_quantiles(inside, d, 1, 1.5)
