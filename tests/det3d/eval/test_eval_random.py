"""Randomised equality with the devkit: every number of the metrics summary to 1e-9.

300 seeded cases (see _eval_cases.random_case for what they contain) run through our ``evaluate``
and through the devkit's add_center_dist + filter_eval_boxes + DetectionEval.evaluate.
"""

from __future__ import annotations

import numpy as np
import pytest

from _eval_cases import ours_from_case, random_case
from _eval_oracle import FakeNusc, assert_summaries_equal, devkit_filter, devkit_summary, to_eval_boxes
from det3d.eval.boxes import DetectionBoxes, GroundTruth, RackBoxes
from det3d.eval.config import CVPR_2019
from det3d.eval.constants import TP_METRICS
from det3d.eval.evaluate import evaluate
from det3d.eval.filtering import in_bike_rack, keep_mask

N_CHUNKS, PER_CHUNK = 10, 30  # 300 cases


def _cases(chunk: int):
    rng = np.random.default_rng(1000 + chunk)
    return [random_case(rng) for _ in range(PER_CHUNK)]


@pytest.mark.parametrize("chunk", range(N_CHUNKS))
def test_random_cases_equal_devkit(chunk):
    for k, case in enumerate(_cases(chunk)):
        g, p = ours_from_case(*case)
        ours = evaluate(g, p).summary()
        try:
            assert_summaries_equal(ours, devkit_summary(*case), tol=1e-9)
        except AssertionError as e:
            raise AssertionError(f"chunk {chunk} case {k}: {e}") from None


def test_random_cases_exercise_every_rule():
    """The generator must keep producing what the equality test is meant to cover."""
    seen = dict(rack=0, zero_pts=0, far=0, tied_scores=0, nan_vel=0, no_gt_class=0, no_pred_class=0, matched=0)
    for chunk in range(3):
        for case in _cases(chunk):
            g, p = ours_from_case(*case)
            seen["rack"] += int(in_bike_rack(g.boxes, g.racks).any() or in_bike_rack(p.reindexed(g.sample_tokens), g.racks).any())
            seen["zero_pts"] += int((g.boxes.num_pts == 0).any())
            seen["far"] += int((~keep_mask(g.boxes, g.ego_xyz, RackBoxes.empty(g.sample_tokens),
                                           {n: r for n, r in CVPR_2019.class_range.items()})
                                & (g.boxes.num_pts != 0)).any())
            seen["tied_scores"] += int(len(p) != len(np.unique(p.score)))
            seen["nan_vel"] += int(np.isnan(g.boxes.velocity).any())
            gl, pl = set(g.boxes.label.tolist()), set(p.label.tolist())
            seen["no_gt_class"] += int(bool(pl - gl))
            seen["no_pred_class"] += int(bool(gl - pl))
            s = evaluate(g, p).summary()
            seen["matched"] += int(s["mean_ap"] > 0)
    assert all(v >= 5 for v in seen.values()), seen


def test_filter_keeps_what_devkit_keeps():
    """Box by box: the rows we keep are the boxes the devkit's filter_eval_boxes keeps, in order."""
    rng = np.random.default_rng(77)
    removed_by_rack = 0
    for _ in range(60):
        gt, pred, ego, racks = random_case(rng)
        g, p = ours_from_case(gt, pred, ego, racks)
        nusc = FakeNusc(ego, racks)
        for content, boxes in ((gt, g.boxes), (pred, p.reindexed(g.sample_tokens))):
            dk = devkit_filter(nusc, to_eval_boxes(content), CVPR_2019.class_range)
            keep = keep_mask(boxes, g.ego_xyz, g.racks, CVPR_2019.class_range)
            removed_by_rack += int(in_bike_rack(boxes, g.racks).sum())
            kept = boxes.select(keep)  # row order is the devkit's EvalBoxes.all order for both
            ours_rows = [(kept.sample_tokens[s], tuple(t)) for s, t in zip(kept.sample_idx, kept.translation.tolist())]
            assert ours_rows == [(b.sample_token, tuple(b.translation)) for b in dk.all]
    assert removed_by_rack > 10


def test_curves_equal_devkit():
    """Every (class, threshold) curve, all 101 points of all 8 arrays, to 1e-12."""
    from nuscenes.eval.detection.evaluate import DetectionEval
    from nuscenes.eval.common.config import config_factory

    rng = np.random.default_rng(4242)
    for _ in range(20):
        gt, pred, ego, racks = case = random_case(rng)
        nusc = FakeNusc(ego, racks)
        ev = object.__new__(DetectionEval)
        ev.cfg, ev.verbose = config_factory("detection_cvpr_2019"), False
        ev.gt_boxes = devkit_filter(nusc, to_eval_boxes(gt), ev.cfg.class_range)
        ev.pred_boxes = devkit_filter(nusc, to_eval_boxes(pred), ev.cfg.class_range)
        _, md_list = ev.evaluate()
        ours = evaluate(*ours_from_case(*case)).metric_data
        for (name, th), dk in md_list.md.items():
            for key in ("recall", "precision", "confidence") + TP_METRICS:
                np.testing.assert_allclose(getattr(ours[(name, th)], key), getattr(dk, key),
                                           rtol=0, atol=1e-12, err_msg=f"{name} {th} {key}")


# Offsets whose length is below the threshold with one rounding of the sum of squares and not
# with the other (plain vs fused multiply-add): the match decision depends on the last bit.
EDGE_OFFSETS = [(0.5, 0.20611748385551226, 0.45553878303507006), (1.0, 0.6595884103532637, 0.7516269878920359),
                (2.0, 1.4453268472545597, 1.3824001969781379), (4.0, 2.38002049059377, 3.2148876285733206)]


@pytest.mark.parametrize("th,dx,dy", EDGE_OFFSETS)
def test_match_decision_on_threshold_equals_devkit(th, dx, dy):
    """A prediction at distance == threshold up to the last bit is matched iff the devkit matches it."""
    from nuscenes.eval.common.utils import center_distance
    from nuscenes.eval.detection.algo import accumulate as dk_accumulate

    box = {"sample_token": "s", "size": [1.0, 1.0, 1.0], "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0],
           "detection_name": "car", "attribute_name": "vehicle.parked"}
    gt = {"s": [{**box, "translation": [0.0, 0.0, 0.0], "detection_score": -1.0}]}
    pred = {"s": [{**box, "translation": [dx, dy, 0.0], "detection_score": 0.5}]}
    dk = dk_accumulate(to_eval_boxes(gt), to_eval_boxes(pred), "car", center_distance, th)
    g = GroundTruth(DetectionBoxes.from_devkit(gt), np.zeros((1, 3)), RackBoxes.empty(["s"]))
    ours = evaluate(g, DetectionBoxes.from_devkit(pred)).metric_data[("car", th)]
    assert ours.precision[0] == dk.precision[0]  # 1 if matched, 0 if not


def test_crowded_samples_equal_devkit():
    """Two samples, one class, hundreds of predictions competing for the same GT: the matcher's rounds
    (one visit per sample and class at a time) must give the devkit's sequential scan exactly.

    A 0.1 m grid gives tied distances and distances on a threshold, duplicated GT (each GT with its
    own velocity, so the errors tell which one was taken) gives ties between GT rows, three score
    levels give ties in score; predictions of the two samples interleave.
    """
    from nuscenes.eval.common.utils import center_distance
    from nuscenes.eval.detection.algo import accumulate as dk_accumulate

    rng = np.random.default_rng(99)
    box = {"size": [1.0, 1.0, 1.0], "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0],
           "detection_name": "pedestrian", "attribute_name": "pedestrian.moving"}
    gt, pred = {}, {}
    for tok in ("a", "b"):
        g_xy = np.round(rng.uniform(-6, 6, (40, 2)), 1)
        g_xy[-4:] = g_xy[:4]
        p_xy = np.round(g_xy[rng.integers(0, 40, 250)] + rng.normal(0, 1.5, (250, 2)), 1)
        g_vel = rng.uniform(-3, 3, (40, 2)).tolist()
        gt[tok] = [{**box, "sample_token": tok, "translation": [x, y, 0.0], "velocity": v, "detection_score": -1.0}
                   for (x, y), v in zip(g_xy.tolist(), g_vel)]
        pred[tok] = [{**box, "sample_token": tok, "translation": [x, y, 0.0], "detection_score": s}
                     for (x, y), s in zip(p_xy.tolist(), rng.choice([0.2, 0.5, 0.9], 250).tolist())]
    g = GroundTruth(DetectionBoxes.from_devkit(gt), np.zeros((2, 3)), RackBoxes.empty(["a", "b"]))
    ours = evaluate(g, DetectionBoxes.from_devkit(pred)).metric_data
    gt_eb, pred_eb = to_eval_boxes(gt), to_eval_boxes(pred)
    for th in CVPR_2019.dist_ths:
        dk = dk_accumulate(gt_eb, pred_eb, "pedestrian", center_distance, th)
        for key in ("recall", "precision", "confidence") + TP_METRICS:
            np.testing.assert_array_equal(getattr(ours[("pedestrian", th)], key), getattr(dk, key),
                                          err_msg=f"{th} {key}")
