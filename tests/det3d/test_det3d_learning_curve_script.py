"""scripts/det3d_learning_curve.py: one point per schedule, sorted by length, in percent, from each run's files;
a resumed run's training time adds up its processes."""
from __future__ import annotations

import json

import pytest
import yaml

from tests_common import load_script

curve = load_script("det3d_learning_curve")
HOLDOUT, FIT = "configs/splits/benchmark_train_holdout.json", "configs/splits/benchmark_train_fit.json"


def _fake_run(root, epochs: int, holdout_ap: float, fit_ap: float, epoch_walls: list[tuple[int, float]]):
    from scenes.splits import split_label

    run = root / f"raw_e{epochs}"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump({"train": {"epochs": epochs}}))
    for split, ap in ((HOLDOUT, holdout_ap), (FIT, fit_ap)):
        summary = {"mean_ap": ap, "nd_score": ap / 2, "mean_dist_aps": {"car": ap, "bus": 0.0}}
        (run / f"metrics_{split_label(split)}.json").write_text(json.dumps(summary))
    lines = [{"epoch": e, "step": 1, "loss": 1.0} for e, _ in epoch_walls]
    lines += [{"epoch": e, "event": "epoch_end", "wall_s": w} for e, w in epoch_walls]
    (run / "log.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    return run


def test_points_sorted_in_percent_and_a_resumed_runs_time_summed(tmp_path):
    long = _fake_run(tmp_path, 8, 0.5125, 0.70, [(0, 10.0), (1, 22.0), (2, 12.0)])   # resumed after epoch 1
    short = _fake_run(tmp_path, 4, 0.48, 0.55, [(0, 5.0)])
    assert curve.main(["--holdout", HOLDOUT, "--fit", FIT, "--runs", str(long), str(short),
                       "--out", str(tmp_path / "out")]) == 0
    doc = json.loads((tmp_path / "out" / "curve.json").read_text())
    assert [p["epochs"] for p in doc["points"]] == [4, 8]
    p8 = doc["points"][1]
    assert p8["holdout_mAP"] == pytest.approx(51.25) and p8["fit_mAP"] == pytest.approx(70.0)
    assert p8["holdout_NDS"] == pytest.approx(25.625) and p8["holdout_per_class"] == {"car": 51.25, "bus": 0.0}
    assert p8["train_wall_s"] == pytest.approx(34.0)
    assert (tmp_path / "out" / "curve.png").stat().st_size > 0


def test_a_run_without_the_holdout_metrics_names_the_file(tmp_path):
    run = _fake_run(tmp_path, 8, 0.5, 0.6, [(0, 1.0)])
    from scenes.splits import split_label

    (run / f"metrics_{split_label(HOLDOUT)}.json").unlink()
    with pytest.raises(SystemExit, match=f"metrics_{split_label(HOLDOUT)}.json: missing"):
        curve.main(["--holdout", HOLDOUT, "--fit", FIT, "--runs", str(run), "--out", str(tmp_path / "out")])
