"""scripts/run_seg2d_ablation.py: evaluated runs are reused or skipped, and the table gathers every (variant, seed)."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

from seg2d.coco_eval import METRICS
from tests_common import load_script


def _evaluated(folder: Path, variant: str, seed: int, ap: float) -> Path:
    (folder / "eval").mkdir(parents=True)
    m = {k: ap for k in METRICS} | {"variant": variant, "seed": seed, "per_class": {}}
    (folder / "eval" / "metrics.json").write_text(json.dumps(m))
    return folder


def _commands(monkeypatch, run_table: bool) -> list[list[str]]:
    """The commands the script runs (through subprocess.run), recorded; only the table step may really run.
    The script is reached through its CLI alone (tests_common.load_script(...).main)."""
    calls: list[list[str]] = []
    real_run = subprocess.run

    def record(cmd, check):
        calls.append(cmd)
        if run_table and "--table" in cmd:
            real_run(cmd, check=check)

    monkeypatch.setattr(subprocess, "run", record)
    return calls


def test_reused_and_finished_runs_are_not_trained_again(tmp_path, monkeypatch):
    calls = _commands(monkeypatch, run_table=True)
    reused = _evaluated(tmp_path / "recipe" / "boxinst_s0", "boxinst", 0, 1.0)
    out = tmp_path / "abl"
    _evaluated(out / "lwsis_s0", "lwsis", 0, 3.5)                      # finished earlier: skipped
    assert load_script("run_seg2d_ablation").main(["--data", str(tmp_path / "nowhere"), "--out", str(out), "--seeds", "0",
                     "--variants", "boxinst", "lwsis", "--reuse", str(reused)]) == 0
    assert all("--table" in c for c in calls), "nothing may be trained or evaluated again"
    table = json.loads((out / "ablation.json").read_text())
    rows = {r["variant"]: r for r in table["rows"]}
    assert rows["lwsis"]["AP"]["mean"] == 3.5 and rows["boxinst"]["AP"]["mean"] == 1.0
    assert abs(rows["lwsis"]["delta_AP"] - 2.5) < 1e-9


def test_a_missing_run_is_trained_then_evaluated_on_the_validation_split(tmp_path, monkeypatch):
    calls = _commands(monkeypatch, run_table=False)
    load_script("run_seg2d_ablation").main(["--data", "D", "--out", str(tmp_path), "--seeds", "1", "--variants", "boxinst_pla"])
    train, evaluate, table = calls
    assert train[train.index("--split") + 1] == "synthetic_train" and "--resume" in train
    assert train[train.index("--seed") + 1] == "1" and train[train.index("--config") + 1].endswith("boxinst_pla.yaml")
    assert evaluate[evaluate.index("--split") + 1] == "synthetic_val"
    assert table[-3:-2] == [str(tmp_path / "boxinst_pla_s1")]


def test_reference_variants_give_the_table1_layout_marked_as_using_gt_masks(tmp_path, monkeypatch):
    calls = _commands(monkeypatch, run_table=True)
    variants = ["condinst_full", "pointsup", "lwsis_pointsup", "boxinst", "lwsis"]
    for ap, v in zip((30.0, 20.0, 22.0, 1.0, 3.0), variants):
        _evaluated(tmp_path / f"{v}_s0", v, 0, ap)
    assert load_script("run_seg2d_ablation").main(["--data", "D", "--out", str(tmp_path), "--seeds", "0", "--variants", *variants]) == 0
    assert all("--table" in c for c in calls)
    t1 = json.loads((tmp_path / "table1.json").read_text())
    assert [r["variant"] for r in t1["rows"]] == variants
    assert [r["gt_masks"] for r in t1["rows"]] == [True, True, True, False, False]
    assert t1["rows"][0]["AP"]["mean"] == 30.0 and abs(t1["rows"][2]["delta_AP"] - 21.0) < 1e-9
    md = (tmp_path / "table1.md").read_text().splitlines()
    assert "GT masks in training" in md[0] and "yes (reference)" in md[2] and md[-1].split("|")[3].strip() == "no"
    # Table 4 keeps its own rows: the references have no place among its check-mark columns.
    t4 = json.loads((tmp_path / "ablation.json").read_text())
    assert [r["variant"] for r in t4["rows"]] == ["boxinst", "lwsis"]


def test_a_reference_variant_trains_from_its_own_config(tmp_path, monkeypatch):
    calls = _commands(monkeypatch, run_table=False)
    load_script("run_seg2d_ablation").main(["--data", "D", "--out", str(tmp_path), "--seeds", "0", "--variants", "pointsup"])
    assert calls[0][calls[0].index("--config") + 1].endswith("pointsup.yaml")
    assert (Path(calls[0][calls[0].index("--config") + 1])).is_file()
