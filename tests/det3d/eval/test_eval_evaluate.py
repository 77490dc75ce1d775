"""The top level: results file -> metrics_summary.json / metrics_details.json / plots, and its guards."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.detection.evaluate import DetectionEval

from _eval_cases import ours_from_case, random_case
from _eval_oracle import FakeNusc, assert_summaries_equal, devkit_filter, devkit_summary, to_eval_boxes
from det3d.eval.evaluate import evaluate, evaluate_results_file, format_summary
from det3d.eval.results_json import make_meta, write_results


def _case(seed: int = 21):
    rng = np.random.default_rng(seed)
    while True:
        case = random_case(rng)
        if sum(map(len, case[0].values())) > 5 and sum(map(len, case[1].values())) > 5:
            return case


def test_results_file_to_devkit_equal_summary_and_details(tmp_path):
    case = _case()
    gt, pred = ours_from_case(*case)
    results = tmp_path / "results.json"
    write_results(results, pred, make_meta(use_camera=True))
    out = tmp_path / "eval"
    summary = evaluate_results_file(results, gt, output_dir=out, render_curves=True)

    on_disk = json.loads((out / "metrics_summary.json").read_text())
    expected = devkit_summary(*case)
    assert list(on_disk) == list(expected) and on_disk["meta"] == make_meta(use_camera=True)
    assert_summaries_equal(on_disk, expected, tol=1e-9)
    assert_summaries_equal(summary, expected, tol=1e-9)

    # metrics_details.json: same keys and curves as DetectionMetricDataList.serialize().
    ev = object.__new__(DetectionEval)
    ev.cfg, ev.verbose = config_factory("detection_cvpr_2019"), False
    nusc = FakeNusc(case[2], case[3])
    ev.gt_boxes = devkit_filter(nusc, to_eval_boxes(case[0]), ev.cfg.class_range)
    ev.pred_boxes = devkit_filter(nusc, to_eval_boxes(case[1]), ev.cfg.class_range)
    dk_details = ev.evaluate()[1].serialize()
    details = json.loads((out / "metrics_details.json").read_text())
    assert list(details) == list(dk_details)
    for key, curves in dk_details.items():
        for name, values in curves.items():
            np.testing.assert_allclose(details[key][name], values, rtol=0, atol=1e-12, err_msg=f"{key} {name}")

    pngs = sorted((out / "plots").glob("*_pr.png"))
    assert len(pngs) == 10 and all(p.stat().st_size > 5000 for p in pngs)


def test_format_summary_lists_every_class_and_metric():
    gt, pred = ours_from_case(*_case(3))
    text = format_summary(evaluate(gt, pred).summary())
    for token in ("mAP:", "mATE:", "mASE:", "mAOE:", "mAVE:", "mAAE:", "NDS:", "traffic_cone", "barrier"):
        assert token in text
    assert len(text.splitlines()) == 8 + 3 + 10 + 3 + 10


def test_predictions_must_cover_the_gt_samples():
    gt, pred = ours_from_case(*_case(4))
    with pytest.raises(ValueError, match="same samples"):
        evaluate(gt, pred.reindexed(list(pred.sample_tokens) + ["extra"]))


def test_too_many_predictions_per_sample_rejected():
    from det3d.eval.config import DetectionEvalConfig

    gt, pred = ours_from_case(*_case(5))
    worst = int(np.bincount(pred.sample_idx).max())
    with pytest.raises(ValueError, match=f"at most {worst - 1}"):
        evaluate(gt, pred, DetectionEvalConfig(max_boxes_per_sample=worst - 1))


def test_prediction_sample_order_decides_ties_like_the_devkit():
    """Two predictions with the same score in two samples: the one listed later is visited first."""
    box = {"size": [1.0, 1.0, 1.0], "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0],
           "detection_name": "car", "attribute_name": "vehicle.parked"}
    gt = {"a": [{**box, "sample_token": "a", "translation": [0.0, 0.0, 0.0], "num_pts": 3, "detection_score": -1.0}],
          "b": []}
    # Same score; the TP in "a" has a 1.5 m error. Visiting order decides whether the FP in "b" lowers precision first.
    pa = {**box, "sample_token": "a", "translation": [1.5, 0.0, 0.0], "detection_score": 0.5}
    pb = {**box, "sample_token": "b", "translation": [9.0, 9.0, 0.0], "detection_score": 0.5}
    ego = {"a": (0.0, 0.0, 0.0), "b": (0.0, 0.0, 0.0)}
    aps = []
    for pred in ({"a": [pa], "b": [pb]}, {"b": [pb], "a": [pa]}):
        g, p = ours_from_case(gt, pred, ego, {})
        ours = evaluate(g, p).summary()
        assert_summaries_equal(ours, devkit_summary(gt, pred, ego, {}), tol=1e-12)
        aps.append(ours["label_aps"]["car"]["2.0"])
    assert aps[0] != aps[1]


def test_runtime_does_not_import_the_devkit():
    code = ("import sys, numpy as np\n"
            "import det3d.eval, det3d.eval.plots, det3d.eval.gt_loader\n"
            "from det3d.eval import *\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in {'nuscenes', 'pyquaternion', 'shapely'})\n"
            "print(bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
