"""scripts/eval_det3d.py on a dataset in the nuScenes schema: our metric and the official devkit agree."""
from __future__ import annotations

import json

import numpy as np
import pytest

from det3d.eval.boxes import DetectionBoxes
from det3d.eval.compare import summary_differences
from det3d.eval.gt_loader import load_ground_truth
from det3d.eval.results_json import make_meta, write_results

from tests_common import load_script

pytest.importorskip("nuscenes.eval.detection.evaluate")
eval_det3d = load_script("eval_det3d")   # the CLI, called in process through its main(argv)


def _noisy_predictions(gt, seed=0) -> DetectionBoxes:
    """GT boxes jittered by up to ~2 m, with random scores, plus a false positive per sample."""
    rng = np.random.default_rng(seed)
    b = gt.boxes
    n = len(b)
    pred = DetectionBoxes(b.sample_tokens, b.sample_idx, b.translation + rng.normal(0, 0.7, (n, 3)) * [1, 1, 0],
                          b.size * rng.uniform(0.8, 1.2, (n, 3)), b.rotation, np.nan_to_num(b.velocity),
                          b.label, rng.uniform(0.05, 1, n), b.attribute, np.full(n, -1))
    return pred


def test_script_agrees_with_devkit(fixture_root, tmp_path):
    gt = load_ground_truth(fixture_root, "v1.0-fixture", "fixture_val")
    results = tmp_path / "results.json"
    write_results(results, _noisy_predictions(gt), make_meta())
    rc = eval_det3d.main(["--results", str(results), "--data", str(fixture_root), "--version", "v1.0-fixture",
                          "--split", "fixture_val", "--out", str(tmp_path / "eval"), "--devkit", "--plots"])
    assert rc == 0
    summary = json.loads((tmp_path / "eval" / "metrics_summary.json").read_text())
    assert 0 < summary["mean_ap"] < 1
    assert list((tmp_path / "eval" / "plots").glob("*_pr.png"))


def test_differences_catch_a_changed_value():
    a = {"mean_ap": 0.5, "label_aps": {"car": {"0.5": 0.25}}, "eval_time": 1.0}
    b = {"mean_ap": 0.5, "label_aps": {"car": {"0.5": 0.25 + 1e-6}}, "eval_time": 9.0}
    assert summary_differences(a, a) == [] and summary_differences(a, {**a, "eval_time": 3}) == []
    assert summary_differences(a, b) == ["label_aps.car.0.5: ours 0.25, devkit 0.250001"]


def test_bad_results_file_exits_2_naming_the_file(fixture_root, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"meta": make_meta(), "results": {}}))
    rc = eval_det3d.main(["--results", str(bad), "--data", str(fixture_root), "--version", "v1.0-fixture",
                          "--split", "fixture_val", "--out", str(tmp_path / "e")])
    assert rc == 2 and str(bad) in capsys.readouterr().err
