"""The devkit's own detection unit tests (nuscenes/eval/detection/tests/test_algo.py), ported.

Each scenario is rebuilt here and run through our code; we check the devkit's expected value and,
where the devkit can run the same inputs, that our curve/number equals the devkit's to 1e-12.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from nuscenes.eval.common.utils import center_distance
from nuscenes.eval.detection.algo import accumulate as dk_accumulate
from nuscenes.eval.detection.algo import calc_ap as dk_calc_ap
from nuscenes.eval.detection.algo import calc_tp as dk_calc_tp
from nuscenes.eval.detection.data_classes import DetectionMetricData

from _eval_oracle import devkit_summary, assert_summaries_equal, to_eval_boxes
from _eval_cases import REL_ATTRS, ours_from_case
from det3d.eval.boxes import DetectionBoxes
from det3d.eval.config import CVPR_2019
from det3d.eval.constants import TP_METRICS
from det3d.eval.evaluate import evaluate
from det3d.eval.matching import accumulate
from det3d.eval.metrics import MetricData, calc_ap, calc_tp, compute_metrics

CURVE_KEYS = ("recall", "precision", "confidence") + TP_METRICS


def _mock_results(nsamples, ngt, npred, name, rs: np.random.RandomState, pr: random.Random):
    """Inputs of the devkit's TestAlgo._mock_results, drawn from the same streams in the same order."""

    def attr():
        rel = REL_ATTRS[name]
        return "" if not rel else rel[rs.randint(0, len(rel))]

    def boxes(n_per, scale):
        out = {}
        for s in range(nsamples):
            lst = []
            for _ in range(n_per):
                xy = tuple(rs.rand(2) * scale)
                lst.append({"sample_token": str(s), "translation": (xy[0], xy[1], 0.0),
                            "size": tuple(rs.rand(3) * 4), "rotation": tuple(rs.rand(4)),
                            "velocity": tuple(rs.rand(3)[:2] * 4), "detection_name": name,
                            "detection_score": pr.random(), "attribute_name": attr(),
                            "ego_translation": (pr.random() * 10, 0, 0)})
            out[str(s)] = lst
        return out

    gt = boxes(ngt, 15)
    return gt, boxes(npred, 10)


def test_nd_score_random_case():
    """test_nd_score: 30 samples, 3 GT and 25 predictions per class; NDS 0.08606662159639042.

    The devkit's test matches at 2 m for every threshold; we do the same.
    """
    rs, pr = np.random.RandomState(42), random.Random(42)
    mds = {}
    for name in CVPR_2019.class_names:
        gt, pred = _mock_results(30, 3, 25, name, rs, pr)
        md = accumulate(DetectionBoxes.from_devkit(gt), DetectionBoxes.from_devkit(pred), [name], [2.0])[(name, 2.0)]
        dk = dk_accumulate(to_eval_boxes(gt), to_eval_boxes(pred), name, center_distance, 2)
        for key in CURVE_KEYS:
            np.testing.assert_allclose(getattr(md, key), getattr(dk, key), rtol=0, atol=1e-12, err_msg=key)
        for th in CVPR_2019.dist_ths:
            mds[(name, th)] = md
    metrics = compute_metrics(mds, CVPR_2019)
    assert metrics.nd_score == pytest.approx(0.08606662159639042, abs=1e-12)


def test_calc_tp_min_recall_one_gives_one():
    """test_calc_tp: a min_recall of 1 leaves nothing to average: error 1."""
    rs = np.random.RandomState(42)
    md = MetricData(np.linspace(0, 1, 101), rs.random_sample(101), np.linspace(0, 1, 101)[::-1],
                    *[rs.random_sample(101) for _ in range(5)])
    assert calc_tp(md, min_recall=1, metric_name="trans_err") == 1.0
    # The last confidence is 0, so the highest recall reached is index 99.
    assert calc_tp(md, min_recall=0.1, metric_name="trans_err") == float(np.mean(md.trans_err[11:100]))


@pytest.mark.parametrize("min_recall,min_precision", [(-0.5, 0.4), (0.5, -0.8), (0.7, 1), (1.2, 0)])
def test_calc_ap_rejects_bad_ranges(min_recall, min_precision):
    """test_calc_ap: negative or > 1 recall/precision bounds are refused (devkit: AssertionError)."""
    with pytest.raises(ValueError):
        calc_ap(MetricData.no_predictions(), min_recall, min_precision)


DEFAULTS = {"trans": (0, 0, 0), "size": (1, 1, 1), "rot": (0, 0, 0, 0), "vel": (0, 0),
            "attr": "vehicle.parked", "score": -1.0, "name": "car"}


def _content(data: dict) -> dict:
    out = {}
    for tok, boxes in data.items():
        out[tok] = []
        for b in boxes:
            b = {**DEFAULTS, **b}
            out[tok].append({"sample_token": tok, "translation": b["trans"], "size": b["size"],
                             "rotation": b["rot"], "velocity": b["vel"], "detection_name": b["name"],
                             "detection_score": float(b["score"]), "attribute_name": b["attr"]})
    return out


def _both_curves(gts, preds, name="car", th=2.0):
    """(ours, devkit's) curve for devkit-test-style inputs."""
    g, p = _content(gts), _content(preds)
    tokens = list(dict.fromkeys([*g, *p]))
    ours = accumulate(DetectionBoxes.from_devkit(g, tokens), DetectionBoxes.from_devkit(p, tokens), [name], [th])
    return ours[(name, th)], dk_accumulate(to_eval_boxes(g), to_eval_boxes(p), name, center_distance, th)


CAR1 = {"trans": (1, 1, 1), "name": "car", "score": 1.0}
CAR2 = {"trans": (3, 3, 1), "name": "car", "score": 0.7}
BIKE1 = {"trans": (5, 5, 1), "name": "bicycle", "score": 1.0}
AP_CASES = [  # TestAPSimple: (gts, preds, target AP)
    ({"sample1": []}, {"sample1": [CAR1]}, 0.0),
    ({"sample1": [CAR1]}, {"sample1": []}, 0.0),
    ({"sample1": []}, {"sample1": []}, 0.0),
    ({"sample1": [CAR1]}, {"sample1": [CAR1]}, 1.0),
    ({"sample1": [CAR1, CAR2]}, {"sample1": [CAR1]}, 0.4 / 0.9),
    ({"sample1": [CAR1]}, {"sample1": [CAR1, CAR2]}, 1.0),
    ({"sample1": [CAR2]}, {"sample1": [CAR1, CAR2]}, ((0.8 * 0.4) / 2) / (0.9 * 0.9)),
    ({"sample1": [CAR1]}, {"sample1": [CAR1, BIKE1]}, 1.0),
    ({"sample1": [CAR1], "sample2": [CAR2]}, {"sample1": [CAR1], "sample2": [CAR2]}, 1.0),
    ({"sample1": [CAR1], "sample2": []}, {"sample1": [CAR1], "sample2": []}, 1.0),
    ({"sample1": [CAR1], "sample2": [CAR2]}, {"sample1": [CAR1], "sample2": []}, 0.4 / 0.9),
]


@pytest.mark.parametrize("gts,preds,target", AP_CASES)
def test_ap_simple(gts, preds, target):
    ours, dk = _both_curves(gts, preds)
    ap = calc_ap(ours, 0.1, 0.1)
    assert abs(ap - target) <= 0.01  # the devkit's tolerance: 101 bins
    assert ap == pytest.approx(dk_calc_ap(dk, 0.1, 0.1), abs=1e-12)


GT1, GT2, GT3 = {"trans": (1, 1, 1)}, {"trans": (10, 10, 1), "size": (2, 2, 2)}, {"trans": (20, 20, 1), "size": (2, 4, 2)}
P1 = {"trans": (1, 1, 1), "score": 1.0}
P2 = {"trans": (11, 10, 1), "size": (2, 2, 2), "score": 0.9}
P3 = {"trans": (100, 10, 1), "size": (2, 2, 2), "score": 0.8}
P4 = {"trans": (20, 20, 1), "size": (2, 4, 2), "score": 0.7}
P5 = {"trans": (21, 20, 1), "size": (2, 4, 2), "score": 0.7}
TWO = ((0 + 0) / 2 + (0 + 0.5) / 2) / (2 * 0.9)
THREE = ((0 + 0) / 2 + (0 + 0.5) / 2 + (0.5 + 0.33) / 2) / (3 * 0.9)
TP_CASES = [  # TestTPSimple (translation error): (gts, preds, target)
    ({"sample1": [GT2]}, {"sample1": [P2]}, 1.0),
    ({"sample1": [GT1, GT2]}, {"sample1": [P1, P2]}, TWO),
    ({"sample1": [GT1, GT2]}, {"sample1": [P1, P2, P3]}, TWO),
    ({"sample1": [GT1, GT2, GT3]}, {"sample1": [P1, P2, P4]}, THREE),
    ({"sample1": [GT2, GT3]}, {"sample1": [P2, P5]}, 1.0),
    ({"sample1": [GT1], "sample2": [GT2]}, {"sample1": [P1], "sample2": [P2]}, TWO),
    ({"sample1": [GT1], "sample2": [GT2], "sample3": []}, {"sample1": [P1], "sample2": [P2, P3], "sample3": []}, TWO),
    ({"sample1": [GT2, GT3], "sample2": [GT3]}, {"sample1": [P2], "sample2": [P5]}, 1.0),
]


@pytest.mark.parametrize("gts,preds,target", TP_CASES)
def test_tp_simple(gts, preds, target):
    ours, dk = _both_curves(gts, preds)
    err = calc_tp(ours, 0.1, "trans_err")
    assert abs(err - target) <= 0.01
    assert err == pytest.approx(dk_calc_tp(dk, 0.1, "trans_err"), abs=1e-12)


@pytest.mark.parametrize("metric", TP_METRICS)
def test_tp_no_positives_and_perfect(metric):
    """test_no_positives: no match (too far, or other class) -> 1; test_perfect: exact -> 0."""
    car1, car2 = {"trans": (1, 1, 1), "score": 1.0}, {"trans": (3, 3, 1), "score": 1.0}
    bike1 = {"trans": (1, 1, 1), "score": 1.0, "name": "bicycle", "attr": "cycle.with_rider"}
    for gts, preds, target in [({"s": [car1]}, {"s": [car2]}, 1.0), ({"s": [car1]}, {"s": [bike1]}, 1.0),
                               ({"s": [car1]}, {"s": [car1]}, 0.0),
                               ({"s": [car1]}, {"s": [{**car1, "score": 0.3}]}, 0.0)]:
        ours, dk = _both_curves(gts, preds)
        assert calc_tp(ours, 0.1, metric) == target == dk_calc_tp(dk, 0.1, metric)


def test_perfect_predictions_give_nds_one():
    """Full pipeline: predictions equal to the (finite-velocity) GT score mAP 1, NDS 1, errors 0."""
    rng = np.random.default_rng(5)
    ego, gt = {}, {}
    for s in range(4):
        tok = f"s{s}"
        ego[tok] = (100.0 * s, -50.0, 0.0)
        gt[tok] = []
        for name in CVPR_2019.class_names:
            for _ in range(2):
                t = [ego[tok][0] + rng.uniform(-20, 20), ego[tok][1] + rng.uniform(-20, 20), 1.0]
                yaw = rng.uniform(-np.pi, np.pi)
                gt[tok].append({"sample_token": tok, "translation": t, "size": rng.uniform(0.5, 4, 3).tolist(),
                                "rotation": [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)],
                                "velocity": rng.normal(size=2).tolist(), "num_pts": 10, "detection_name": name,
                                "detection_score": -1.0,
                                "attribute_name": (REL_ATTRS[name] or [""])[0]})
    pred = {t: [{**b, "detection_score": 0.9, "num_pts": -1} for b in boxes] for t, boxes in gt.items()}
    case = (gt, pred, ego, {})
    g, p = ours_from_case(*case)
    summary = evaluate(g, p).summary()
    assert summary["mean_ap"] == pytest.approx(1.0, abs=1e-15)
    assert summary["nd_score"] == pytest.approx(1.0, abs=1e-15)
    assert all(v == 0.0 for v in summary["tp_errors"].values())
    assert_summaries_equal(summary, devkit_summary(*case), tol=1e-12)


def test_devkit_random_md_matches_ours():
    """calc_ap / calc_tp on the devkit's own random curve give the devkit's values exactly."""
    np.random.seed(3)
    dk = DetectionMetricData.random_md()
    ours = MetricData(**{k: np.asarray(v) for k, v in dk.serialize().items()})
    assert calc_ap(ours, 0.1, 0.1) == dk_calc_ap(dk, 0.1, 0.1)
    for m in TP_METRICS:
        assert calc_tp(ours, 0.1, m) == dk_calc_tp(dk, 0.1, m)
