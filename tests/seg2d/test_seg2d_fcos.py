"""FCOS losses against hand-computed values, target assignment on a crafted case, NMS against a reference."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from seg2d.fcos_losses import giou_loss, sigmoid_focal_loss
from seg2d.fcos_postprocess import Detections, batched_nms, box_iou, cross_class_keep, nms
from seg2d.fcos_targets import assign_targets, centerness_targets, level_size_ranges, make_locations


def test_focal_loss_matches_hand_computation():
    logits = torch.tensor([[0.0, 2.0]])
    targets = torch.tensor([[1.0, 0.0]])
    p_neg = 1.0 / (1.0 + math.exp(-2.0))
    # positive at p = 0.5: alpha (1 - p)^2 (-log p); negative at p = sigmoid(2): (1 - alpha) p^2 (-log(1 - p))
    expected = 0.25 * 0.25 * math.log(2.0) + 0.75 * p_neg**2 * -math.log(1.0 - p_neg)
    assert sigmoid_focal_loss(logits, targets, 0.25, 2.0).item() == pytest.approx(expected, rel=1e-6)


def test_focal_loss_without_focusing_is_bce():
    logits = torch.randn(5, 3)
    targets = (torch.rand(5, 3) > 0.5).float()
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, targets, reduction="sum")
    assert sigmoid_focal_loss(logits, targets, alpha=-1, gamma=0.0).item() == pytest.approx(bce.item(), rel=1e-6)


def test_giou_loss_matches_hand_computation():
    # 1: a 2x2 box centred in a 4x4 one: IoU 4/16, the enclosing box is the target -> 1 - 0.25.
    # 2: x in [-1, 3] x [-1, 1] vs [-2, 1] x [-1, 2]: I = 2*2, U = 8 + 9 - 4 = 13, enclosing 5*3 = 15.
    pred = torch.tensor([[1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 3.0, 1.0]])
    target = torch.tensor([[2.0, 2.0, 2.0, 2.0], [2.0, 1.0, 1.0, 2.0]])
    loss2 = 1.0 - (4 / 13 - (15 - 13) / 15)
    assert giou_loss(pred[:1], target[:1]).item() == pytest.approx(0.75, rel=1e-6)
    assert giou_loss(pred[1:], target[1:]).item() == pytest.approx(loss2, rel=1e-6)
    # FCOS weights each location by its centerness target.
    w = torch.tensor([0.5, 2.0])
    assert giou_loss(pred, target, w).item() == pytest.approx(0.5 * 0.75 + 2.0 * loss2, rel=1e-6)


def test_giou_loss_is_zero_for_a_perfect_box_and_positive_for_disjoint_ones():
    t = torch.tensor([[3.0, 1.0, 2.0, 5.0]])
    assert giou_loss(t, t).item() == pytest.approx(0.0, abs=1e-6)
    # degenerate prediction (zero size) still gives a finite loss > 1 - 0
    assert 0.99 < giou_loss(torch.zeros(1, 4), t).item() <= 2.0


def test_centerness_target():
    reg = torch.tensor([[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0]])
    np.testing.assert_allclose(centerness_targets(reg).numpy(), [math.sqrt(1 / 3 * 2 / 4), 1.0], rtol=1e-6)


def _assign(boxes, labels, image=128, strides=(8, 16, 32), soi=(64.0, 128.0)):
    shapes = [(image // s, image // s) for s in strides]
    locs = make_locations(shapes, list(strides))
    levels = torch.cat([torch.full((len(l),), i) for i, l in enumerate(locs)])
    loc = torch.cat(locs)
    ranges = torch.tensor(level_size_ranges(soi))[levels]
    st = torch.tensor(strides, dtype=torch.float32)[levels]
    t = assign_targets(loc, st, ranges, [torch.tensor(boxes, dtype=torch.float32)], [torch.tensor(labels)], 10, 1.5)
    return loc, levels, t


def _positives(loc, levels, t, gt):
    sel = t.gt_inds[0] == gt
    return sorted((int(levels[i]), *map(int, loc[i].tolist())) for i in sel.nonzero()[:, 0])


def test_fcos_assignment_on_a_crafted_case():
    # A: 20 px box -> P3; its centre region (14 +- 12, clipped to the box) holds P3 locations 12 and 20.
    # B: the whole 128 px image -> too large for P3 (max ltrb 68 at the most central P3 locations), P4
    #    locations 56 and 72 lie in its centre region (64 +- 24) with max ltrb 72 in (64, 128].
    # C (50 px) and D (30 px) share their centre 65; both claim the P3 locations 60, 68 and 76 (inside
    # 65 +- 12), and D, the smaller, wins all nine.
    boxes = [[4, 4, 24, 24], [0, 0, 128, 128], [40, 40, 90, 90], [50, 50, 80, 80]]
    loc, levels, t = _assign(boxes, [1, 3, 2, 7])
    assert _positives(loc, levels, t, 0) == [(0, 12, 12), (0, 12, 20), (0, 20, 12), (0, 20, 20)]
    assert _positives(loc, levels, t, 1) == [(1, 56, 56), (1, 56, 72), (1, 72, 56), (1, 72, 72)]
    assert _positives(loc, levels, t, 2) == []
    assert _positives(loc, levels, t, 3) == [(0, x, y) for x in (60, 68, 76) for y in (60, 68, 76)]
    assert int((t.gt_inds[0] >= 0).sum()) == 17
    # labels follow the GT, everything else is background (num_classes)
    assert set(t.labels[0][t.gt_inds[0] == 3].tolist()) == {7}
    assert set(t.labels[0][t.gt_inds[0] < 0].tolist()) == {10}
    # regression target of D at (60, 60): l, t, r, b
    i = int(((loc[:, 0] == 60) & (loc[:, 1] == 60) & (levels == 0)).nonzero()[0, 0])
    assert t.reg_targets[0, i].tolist() == [10.0, 10.0, 20.0, 20.0]


def test_fcos_assignment_without_boxes_is_all_background():
    loc, levels, t = _assign(np.zeros((0, 4)), np.zeros(0, dtype=np.int64))
    assert (t.labels == 10).all() and (t.gt_inds == -1).all()


def _greedy_nms_reference(boxes, scores, thr):
    order = list(np.argsort(-scores, kind="stable"))
    keep = []
    while order:
        i = order.pop(0)
        keep.append(i)
        if order:
            ious = box_iou(torch.tensor(boxes[i : i + 1]), torch.tensor(boxes[order]))[0].numpy()
            order = [j for j, v in zip(order, ious) if v <= thr]
    return keep


def test_nms_matches_greedy_reference():
    rng = np.random.default_rng(3)
    for _ in range(5):
        xy = rng.uniform(0, 100, (60, 2))
        wh = rng.uniform(5, 40, (60, 2))
        boxes = np.concatenate([xy, xy + wh], 1).astype(np.float32)
        scores = rng.permutation(60).astype(np.float32)
        got = nms(torch.tensor(boxes), torch.tensor(scores), 0.5).tolist()
        assert got == _greedy_nms_reference(boxes, scores, 0.5)


def test_batched_nms_keeps_overlapping_boxes_of_different_classes():
    boxes = torch.tensor([[0, 0, 10, 10], [1, 1, 10, 10], [0, 0, 10, 10]], dtype=torch.float32)
    scores = torch.tensor([0.9, 0.8, 0.7])
    assert sorted(batched_nms(boxes, scores, torch.tensor([0, 0, 1]), 0.5).tolist()) == [0, 2]


def _detections(boxes, scores, classes) -> Detections:
    n = len(scores)
    return Detections(torch.tensor(boxes, dtype=torch.float32), torch.tensor(scores, dtype=torch.float32),
                      torch.tensor(classes), torch.zeros(n, 2), torch.zeros(n, dtype=torch.long), torch.zeros(n, 3))


def test_cross_class_suppression_keeps_the_higher_scoring_class_of_one_object():
    # a truck (class 1) also detected, lower, as a trailer (class 3), and a car (class 0) elsewhere
    dets = _detections([[0, 0, 40, 20], [2, 0, 40, 21], [60, 60, 70, 70]], [0.3, 0.25, 0.5], [1, 3, 0])
    assert cross_class_keep(dets, 0.5).tolist() == [True, False, True]
    assert cross_class_keep(dets, 1.0).all() and cross_class_keep(dets, 0.95).tolist() == [True, True, True]
    kept = dets.select(cross_class_keep(dets, 0.5))
    assert kept.classes.tolist() == [1, 0]  # the detections' order is kept


def _greedy_cross_class_reference(boxes, scores, classes, thr):
    """Kept indices by the textbook loop: in score order, keep a box unless a kept one of another class
    overlaps it by more than thr."""
    kept = []
    for i in np.argsort(-scores, kind="stable"):
        ious = box_iou(torch.tensor(boxes[i : i + 1]), torch.tensor(boxes[kept])).numpy()[0] if kept else []
        if not any(v > thr and classes[j] != classes[i] for j, v in zip(kept, ious)):
            kept.append(int(i))
    return sorted(kept)


def test_cross_class_suppression_matches_the_greedy_loop_and_commutes_with_a_score_threshold():
    rng = np.random.default_rng(4)
    for _ in range(5):
        xy = rng.uniform(0, 100, (40, 2))
        boxes = np.concatenate([xy, xy + rng.uniform(5, 40, (40, 2))], 1).astype(np.float32)
        scores, classes = (rng.permutation(40) / 40).astype(np.float32), rng.integers(0, 3, 40)
        dets = _detections(boxes, scores, classes)
        keep = cross_class_keep(dets, 0.3)
        assert sorted(keep.nonzero()[:, 0].tolist()) == _greedy_cross_class_reference(boxes, scores, classes, 0.3)
        assert 0 < int(keep.sum()) < 40
        # a threshold first, then suppression: the same set as suppression, then the threshold
        high = dets.scores >= 0.5
        after = high.clone()
        after[high] = cross_class_keep(dets.select(high), 0.3)
        assert torch.equal(after, keep & high)
    assert len(cross_class_keep(_detections(np.zeros((0, 4)), [], []), 0.5)) == 0


def test_cross_class_suppression_never_drops_a_box_for_one_of_its_own_class():
    # a crowd: two pedestrians whose boxes overlap by IoU 0.5 (class-aware NMS at 0.6 kept both)
    dets = _detections([[0, 0, 10, 30], [3.33, 0, 13.33, 30]], [0.9, 0.8], [5, 5])
    assert box_iou(dets.boxes[:1], dets.boxes[1:]).item() > 0.45
    assert cross_class_keep(dets, 0.2).all()


def test_decoding_turns_ltrb_in_strides_into_boxes_and_scores():
    from seg2d.fcos import FCOSOutputs
    from seg2d.fcos_postprocess import decode_detections

    locs = make_locations([(4, 4), (2, 2)], [8, 16])
    loc = torch.cat(locs)
    levels = torch.cat([torch.zeros(16, dtype=torch.long), torch.ones(4, dtype=torch.long)])
    n = len(loc)
    cls = torch.full((1, n, 10), -10.0)
    reg = torch.zeros(1, n, 4)
    i = 5  # P3 location (12, 12)
    cls[0, i, 3] = 2.0
    reg[0, i] = torch.tensor([1.0, 1.0, 2.0, 2.0])  # in strides of 8
    j = 16 + 3  # P4 location (24, 24), a second, overlapping box of the same class with a lower score
    cls[0, j, 3] = 1.0
    reg[0, j] = torch.tensor([1.25, 1.25, 0.5, 0.5])  # [4, 4, 32, 32]: IoU 576 / 784 = 0.73 with the first
    out = FCOSOutputs(cls, reg, torch.zeros(1, n), torch.zeros(1, n, 169), loc, levels,
                      torch.tensor([8.0, 16.0])[levels])
    det = decode_detections(out, [(32, 32)], score_thresh=0.05, nms_thresh=0.6)[0]
    assert det.boxes.tolist() == [[4.0, 4.0, 28.0, 28.0]]  # the second box is suppressed
    assert det.classes.tolist() == [3] and det.levels.tolist() == [0]
    assert det.scores.item() == pytest.approx(math.sqrt(torch.sigmoid(torch.tensor(2.0)).item() * 0.5), rel=1e-6)
    # with a lenient NMS threshold both survive, best first
    det2 = decode_detections(out, [(32, 32)], score_thresh=0.05, nms_thresh=0.99)[0]
    assert det2.boxes.tolist() == [[4.0, 4.0, 28.0, 28.0], [4.0, 4.0, 32.0, 32.0]]
