"""Focal and L1 losses, rotated BEV IoU and both NMS flavours, against hand-computed cases."""
import math

import numpy as np
import pytest
import shapely.geometry as sg
import torch
from hypothesis import given, settings, strategies as st

from det3d.config import config_from_dict
from det3d.head import CenterHead
from det3d.losses import clamped_sigmoid, focal_loss_sums, reg_l1_sums
from det3d.nms import bev_iou, nms_circle, nms_rotated
from det3d.structures import BatchTargets, TaskPrediction
from scenes.geometry import bev_corners


def _logit(p):
    p = torch.tensor(p, dtype=torch.float64)
    return torch.log(p / (1 - p))


def test_focal_loss_hand_computed():
    # one class, 1 x 3 map; target [1, 0.5, 0], probabilities [0.8, 0.3, 0.1]; one object at cell 0
    prob = clamped_sigmoid(_logit([0.8, 0.3, 0.1]).view(1, 1, 1, 3))
    target = torch.tensor([1.0, 0.5, 0.0], dtype=torch.float64).view(1, 1, 1, 3)
    ind, cat, mask = torch.tensor([[0, 0]]), torch.tensor([[0, 0]]), torch.tensor([[True, False]])
    loss, n = focal_loss_sums(prob, target, ind, mask, cat)
    pos = math.log(0.8) * 0.2 ** 2
    neg = math.log(0.7) * 0.3 ** 2 * 0.5 ** 4 + math.log(0.9) * 0.1 ** 2
    assert n.item() == 1
    assert loss.item() == pytest.approx(-(pos + neg), rel=1e-9)
    assert loss.item() == pytest.approx(0.0119856, abs=1e-7)


def test_focal_clamp_keeps_loss_finite():
    prob = clamped_sigmoid(torch.tensor([-1e4, 1e4]).view(1, 1, 1, 2))
    assert prob.min().item() == pytest.approx(1e-4) and prob.max().item() == pytest.approx(1 - 1e-4)
    loss, _ = focal_loss_sums(prob, torch.tensor([1.0, 0.0]).view(1, 1, 1, 2), torch.tensor([[0]]),
                              torch.tensor([[True]]), torch.tensor([[0]]))
    assert torch.isfinite(loss)
    # the positive at p = 1e-4: -(1 - 1e-4)^2 log(1e-4) dominates; the negative at p = 1 - 1e-4 as well
    expect = -((1 - 1e-4) ** 2 * math.log(1e-4) + (1 - 1e-4) ** 2 * math.log(1e-4))
    assert loss.item() == pytest.approx(expect, rel=1e-4)


def test_reg_l1_masks_and_normalises_per_channel():
    pred = torch.zeros(1, 3, 1, 2)
    pred[0, :, 0, 1] = torch.tensor([1.0, 2.0, 3.0])
    target = torch.tensor([[[0.0, 0.0, 0.0], [2.0, 0.0, 99.0]]])        # [B, M, R]
    valid = torch.tensor([[[True, True, True], [True, True, False]]])
    l1, n = reg_l1_sums(pred, torch.tensor([[0, 1]]), target, valid)
    assert l1.tolist() == [1.0, 2.0, 0.0] and n.tolist() == [2.0, 2.0, 1.0]


def test_head_total_is_hm_plus_quarter_weighted_reg():
    cfg = config_from_dict({"head": {"tasks": [["car"]], "share_channels": 4, "head_convs": 1},
                            "decode": {"circle_radius2": [1.0]}})
    head = CenterHead(4, cfg.head)
    h = w = 2
    reg = torch.zeros(1, 10, h, w)
    reg[0, :, 1, 1] = torch.arange(10, dtype=torch.float32)            # prediction at cell 3
    p = TaskPrediction(heatmap=_logit([[0.8, 0.3], [0.1, 0.6]]).float().view(1, 1, h, w), regression=reg)
    t = BatchTargets(heatmap=torch.tensor([[[[0.0, 0.5], [0.0, 1.0]]]]), ind=torch.tensor([[3]]),
                     mask=torch.tensor([[True]]), cat=torch.tensor([[0]]), reg=torch.ones(1, 1, 10),
                     reg_mask=torch.tensor([[[True] * 8 + [False] * 2]]))
    out = head.loss([p], [t])
    hm = -(math.log(0.6) * 0.4 ** 2 + math.log(0.2) * 0.8 ** 2 + math.log(0.7) * 0.3 ** 2 * 0.5 ** 4
           + math.log(0.9) * 0.1 ** 2)
    loc = sum(abs(i - 1.0) for i in range(8))                          # velocity masked: nan GT
    assert out["hm_0"].item() == pytest.approx(hm, rel=1e-5)
    assert out["loc_0"].item() == pytest.approx(loc, rel=1e-6)
    assert out["loss"].item() == pytest.approx(hm + 0.25 * loc, rel=1e-5)
    t2 = BatchTargets(**{**t.__dict__, "reg_mask": torch.ones(1, 1, 10, dtype=torch.bool)})
    assert head.loss([p], [t2])["loc_0"].item() == pytest.approx(loc + 0.2 * (8 + 7), rel=1e-6)


def _b(*rows):
    a = np.array(rows, np.float64)   # x, y, w, l, yaw
    return np.c_[a[:, :2], np.zeros(len(a))], np.c_[a[:, 2:4], np.ones(len(a))], a[:, 4]


def test_bev_iou_hand_cases():
    c, s, y = _b([0, 0, 1, 1, 0], [0.5, 0, 1, 1, 0], [0, 0, 1, 1, np.pi / 4], [0, 0, 2, 2, 0.3], [5, 5, 1, 1, 0])
    iou = bev_iou(c, s, y, c, s, y)
    assert iou[0, 1] == pytest.approx(1 / 3, abs=1e-12)                       # half-overlapping squares
    assert iou[0, 2] == pytest.approx(math.sqrt(2) / 2, abs=1e-12)            # octagon 2(sqrt2 - 1) / (2 - it)
    assert iou[0, 3] == pytest.approx(0.25, abs=1e-12)                        # contained in a rotated 2 x 2
    assert iou[0, 4] == 0.0 and np.allclose(np.diag(iou), 1.0)
    np.testing.assert_allclose(iou, iou.T, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_bev_iou_matches_shapely(seed):
    rng = np.random.default_rng(seed)
    n = 40
    c = np.c_[rng.uniform(-4, 4, (n, 2)), np.zeros(n)]
    s = np.c_[rng.uniform(0.2, 5, (n, 2)), np.ones(n)]
    y = rng.uniform(-np.pi, np.pi, n)
    c[:5] = c[5:10]                                                  # some identical centres
    y[5:10] = y[:5] + np.pi / 2                                      # and perpendicular boxes
    iou = bev_iou(c, s, y, c, s, y)
    polys = [sg.Polygon(p) for p in bev_corners(c, s, y)]
    ref = np.array([[a.intersection(b).area / a.union(b).area for b in polys] for a in polys])
    np.testing.assert_allclose(iou, ref, atol=1e-9)


def test_rotated_nms_is_greedy():
    # A; B overlaps A (IoU 1/3); C far away; D overlaps only B (IoU 1/3) -> B goes, so D survives
    c, s, y = _b([0, 0, 1, 1, 0], [0.5, 0, 1, 1, 0], [10, 0, 1, 1, 0], [1.0, 0, 1, 1, 0])
    keep = nms_rotated(c, s, y, [0.9, 0.8, 0.7, 0.6], 0.2)
    assert keep.tolist() == [0, 2, 3]
    assert nms_rotated(c, s, y, [0.9, 0.8, 0.7, 0.6], 0.5).tolist() == [0, 1, 2, 3]   # 1/3 < 0.5
    assert nms_rotated(c, s, y, [0.6, 0.7, 0.8, 0.9], 0.2).tolist() == [3, 2, 0]      # D first suppresses B
    assert nms_rotated(c, s, y, [0.9, 0.8, 0.7, 0.6], 0.2, post_max=2).tolist() == [0, 2]


def test_circle_nms_uses_squared_distance_inclusive():
    centers = np.array([[0.0, 0.0], [1.0, 0.0], [2.5, 0.0], [2.5, 0.9]])
    scores = [0.9, 0.8, 0.7, 0.6]
    # d^2: A-B 1.0, B-C 2.25, C-D 0.81
    assert nms_circle(centers, scores, 1.0).tolist() == [0, 2]
    assert nms_circle(centers, scores, 0.99).tolist() == [0, 1, 2]
    assert nms_circle(centers, scores, 0.5).tolist() == [0, 1, 2, 3]
    assert nms_circle(centers, scores, 2.25).tolist() == [0, 2]
