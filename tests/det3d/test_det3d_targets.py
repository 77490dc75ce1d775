"""Heatmap/regression targets: CornerNet radius, Gaussian peaks, and encode -> decode round trips."""
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from det3d.config import REG_CHANNELS
from det3d.config import config_from_dict
from det3d.decode import decode_predictions
from det3d.structures import TaskPrediction
from det3d.targets import encode_targets, gaussian_radius
from scenes.structures import Boxes3D

CFG = config_from_dict({
    "voxel": {"point_range": [-20.0, -20.0, -4.0, 20.0, 20.0, 4.0], "voxel_size": [0.25, 0.25, 8.0]},
    "backbone": {"channels": [8, 8, 8], "blocks": [1, 1, 1], "z_kernel": 1, "out_channels": 8, "residual": False},
    "decode": {"nms": "none", "score_threshold": 0.999, "post_max": 500},
})


def _hand_radius(h, w, o):
    """CornerNet's three cases, written out term by term."""
    r1 = ((h + w) + math.sqrt((h + w) ** 2 - 4 * 1 * (w * h * (1 - o) / (1 + o)))) / 2
    r2 = (2 * (h + w) + math.sqrt((2 * (h + w)) ** 2 - 4 * 4 * ((1 - o) * w * h))) / 2
    r3 = (-2 * o * (h + w) + math.sqrt((2 * o * (h + w)) ** 2 - 4 * (4 * o) * ((o - 1) * w * h))) / 2
    return min(r1, r2, r3)


def test_gaussian_radius_matches_cornernet():
    # 10 x 10 cells at overlap 0.1: r1 = 14.264, r2 = 26.325, r3 = (-4 + sqrt(16 + 4 * 0.4 * 90)) / 2 = 4.3246
    assert gaussian_radius(10.0, 10.0, 0.1) == pytest.approx((-4 + math.sqrt(160)) / 2, rel=1e-12)
    assert gaussian_radius(10.0, 10.0, 0.1) == pytest.approx(4.32456, abs=1e-5)
    for h, w, o in [(5.76, 2.44, 0.1), (0.9, 0.8, 0.1), (30.0, 7.0, 0.7), (1.0, 1.0, 0.5)]:
        assert gaussian_radius(h, w, o) == pytest.approx(_hand_radius(h, w, o), rel=1e-12)
    hs, ws = np.array([5.76, 0.9, 30.0]), np.array([2.44, 0.8, 7.0])
    np.testing.assert_allclose(gaussian_radius(hs, ws, 0.1), [_hand_radius(h, w, 0.1) for h, w in zip(hs, ws)])


def test_peak_at_integer_cell_offset_is_fraction_and_min_radius():
    # a car at x=1.3, y=-2.1: cells of 0.25 * 4 = 1 m from -20 -> (21.3, 17.9) -> peak (x 21, y 17)
    b = Boxes3D.create([[1.3, -2.1, -0.5]], [[1.9, 4.6, 1.7]], [0.4], [0], velocities=[[1.0, -2.0]])
    t = encode_targets(b, CFG)[0]
    hm = t.heatmap[0]
    assert hm[17, 21] == 1.0 and hm.max() == 1.0 and np.count_nonzero(hm == 1.0) == 1
    np.testing.assert_allclose(t.reg[0, :2], [0.3, 0.9], atol=1e-6)
    np.testing.assert_allclose(t.reg[0, 2:], [-0.5, np.log(1.9), np.log(4.6), np.log(1.7), np.sin(0.4),
                                             np.cos(0.4), 1.0, -2.0], atol=1e-6)
    assert t.ind[0] == 17 * 40 + 21 and t.mask.sum() == 1
    # radius: (l, w) = (4.6, 1.9) cells -> CornerNet 1.24 -> int 1 -> clamped to min_radius 2: values at +-2, not +-3
    sigma = 5 / 6
    assert hm[17, 23] == pytest.approx(math.exp(-4 / (2 * sigma ** 2)), rel=1e-6)
    assert hm[17, 24] == 0.0 and hm[20, 21] == 0.0
    # other tasks hold nothing
    assert all(tt.heatmap.max() == 0 and not tt.mask.any() for tt in encode_targets(b, CFG)[1:])


def test_nan_velocity_is_masked_and_task_index():
    b = Boxes3D.create([[0.2, 0.2, 0.0], [5.5, 5.5, 0.0]], [[0.6, 0.7, 1.7]] * 2, [0.0, 0.0], [5, 8],
                       velocities=[[np.nan, np.nan], [0.5, 0.0]])
    t = encode_targets(b, CFG)[5]                 # the pedestrian / traffic_cone task
    assert t.mask.sum() == 2 and list(t.cat[:2]) == [0, 1]
    assert not t.reg_mask[0, 8:].any() and t.reg_mask[0, :8].all() and t.reg_mask[1].all()
    assert np.isfinite(t.reg).all()
    assert t.heatmap[0].max() == 1.0 and t.heatmap[1].max() == 1.0


def _targets_as_predictions(targets, shape):
    """Dense 'perfect' head outputs: heatmaps = targets, regression written at the peak cells."""
    h, w = shape
    preds = []
    for t in targets:
        reg = np.zeros((REG_CHANNELS, h * w), np.float32)
        reg[:, t.ind[t.mask]] = t.reg[t.mask].T
        preds.append(TaskPrediction(heatmap=torch.from_numpy(t.heatmap[None]),
                                    regression=torch.from_numpy(reg.reshape(1, REG_CHANNELS, h, w))))
    return preds


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_encode_decode_round_trip(seed):
    rng = np.random.default_rng(seed)
    n = 25
    # one box per 1 m cell at most: centres on distinct cells of a shuffled lattice, jittered inside the cell
    cells = rng.choice(40 * 40, n, replace=False)
    cx, cy = cells % 40, cells // 40
    centers = np.c_[-20 + cx + rng.uniform(0.01, 0.99, n), -20 + cy + rng.uniform(0.01, 0.99, n), rng.uniform(-2, 1, n)]
    sizes = rng.uniform(0.3, 6.0, (n, 3))
    yaws = rng.uniform(-np.pi, np.pi, n)
    labels = rng.integers(0, 10, n)
    vel = rng.normal(0, 3, (n, 2))
    boxes = Boxes3D.create(centers, sizes, yaws, labels, velocities=vel)
    targets = encode_targets(boxes, CFG)
    out = decode_predictions(_targets_as_predictions(targets, CFG.bev_shape), CFG, probabilities=True)[0]
    assert len(out) == n
    # match decoded to original by label and nearest centre
    for i in range(n):
        j = np.argmin(np.linalg.norm(out.centers - centers[i], axis=1) + 100 * (out.labels != labels[i]))
        np.testing.assert_allclose(out.centers[j], centers[i], atol=1e-5)   # float32 maps; grid cell 1 m
        np.testing.assert_allclose(out.sizes[j], sizes[i], rtol=1e-5)
        assert abs(np.angle(np.exp(1j * (out.yaws[j] - yaws[i])))) < 1e-5
        np.testing.assert_allclose(out.velocities[j], vel[i], atol=1e-5)
        assert out.labels[j] == labels[i] and out.scores[j] == pytest.approx(1.0)


def test_boxes_off_the_map_get_no_target():
    b = Boxes3D.create([[25.0, 0.0, 0.0], [-20.5, 3.0, 0.0]], [[2, 4, 1.5]] * 2, [0, 0], [0, 0])
    t = encode_targets(b, CFG)[0]
    assert not t.mask.any() and t.heatmap.max() < 1.0
