"""scripts/run_seg2d_ablation.py: evaluated runs are reused or skipped, and the table gathers every (variant, seed)."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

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


def _arg(cmd: list[str], flag: str) -> str:
    return cmd[cmd.index(flag) + 1]


def _sets(cmd: list[str]) -> list[str]:
    return [cmd[i + 1] for i, a in enumerate(cmd) if a == "--set"]


def test_the_shared_mode_trains_one_box_stage_per_seed_then_fine_tunes_each_variant_from_it(tmp_path, monkeypatch):
    calls = _commands(monkeypatch, run_table=False)
    out = tmp_path / "abl"
    assert load_script("run_seg2d_ablation").main(["--data", "D", "--out", str(out), "--seeds", "0", "--variants",
                                                   "boxinst", "lwsis", "--shared-box-stage", "1000"]) == 0
    stage_train, stage_eval, *variants, table = calls
    stage = out / "box_stage_s0"
    assert _arg(stage_train, "--config").endswith("configs/seg2d/box_stage.yaml")
    assert _arg(stage_train, "--out") == str(stage / "train") and _sets(stage_train) == ["train.iterations=1000"]
    assert "--resume" in stage_train and _arg(stage_train, "--split") == "synthetic_train"
    assert _arg(stage_eval, "--ckpt") == str(stage / "train" / "model_final.pt")
    assert _arg(stage_eval, "--split") == "synthetic_val"
    for (train, evaluate), variant in zip(zip(variants[::2], variants[1::2]), ("boxinst", "lwsis")):
        run = out / f"{variant}_shared_s0"
        assert _arg(train, "--config").endswith(f"configs/seg2d/{variant}.yaml") and "--resume" in train
        assert _arg(train, "--out") == str(run / "train") and _arg(train, "--seed") == "0"
        # The variant's own 3000 iterations minus the stage's: equal total iterations to end-to-end training.
        assert _sets(train) == ["train.iterations=2000", f"train.init_from={stage / 'train' / 'model_final.pt'}",
                                "train.data_offset=1000"]
        assert _arg(evaluate, "--out") == str(run / "eval")
    # The fine-tunes get tables of their own, never mixed with the end-to-end runs' OUT/ablation.*.
    assert _arg(table, "--out") == str(out / "shared")
    assert table[table.index("--table") + 1:table.index("--out")] == [str(out / "boxinst_shared_s0"),
                                                                      str(out / "lwsis_shared_s0")]
    assert (out / "shared" / "comparison.json").is_file()


def _trained(run: Path, iterations: int, seconds_per_image: float, init_sha: str | None = None) -> None:
    """A run's train/ files as seg2d.train writes them: config, a resumed log (two calls) and the init record."""
    (run / "train").mkdir(parents=True, exist_ok=True)
    (run / "train" / "config.json").write_text(json.dumps({"train": {"iterations": iterations, "batch_size": 2}}))
    half = iterations // 2
    rows = [{"iteration": it, "loss": 1.0, "images_per_s": 1.0 / seconds_per_image} for it in (half, iterations)]
    (run / "train" / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if init_sha is not None:
        (run / "train" / "init_from.json").write_text(json.dumps({"sha256": init_sha}))


def test_the_shared_mode_skips_finished_runs_and_compares_with_end_to_end(tmp_path, monkeypatch):
    from scenes.fileio import file_sha256

    calls = _commands(monkeypatch, run_table=True)
    out = tmp_path / "abl"
    stage = out / "box_stage_s0"
    _trained(stage, 100, 0.5)
    (stage / "train" / "model_final.pt").write_bytes(b"stage weights")   # trained, not yet evaluated
    sha = file_sha256(stage / "train" / "model_final.pt")
    for variant, ap in (("boxinst", 2.0), ("lwsis", 4.0)):                  # fine-tuned and evaluated earlier
        _evaluated(out / f"{variant}_shared_s0", variant, 0, ap)
        _trained(out / f"{variant}_shared_s0", 50, 1.0, sha if variant == "boxinst" else "an older stage")
    _evaluated(out / "boxinst_s0", "boxinst", 0, 1.5)                     # the end-to-end run beside them
    _trained(out / "boxinst_s0", 150, 1.0)
    assert load_script("run_seg2d_ablation").main(["--data", "D", "--out", str(out), "--seeds", "0", "--variants",
                                                   "boxinst", "lwsis", "--shared-box-stage", "100",
                                                   "--finetune-iters", "50"]) == 0
    stage_eval, table = calls                     # only the stage's missing evaluation, then the table
    assert _arg(stage_eval, "--ckpt") == str(stage / "train" / "model_final.pt") and "--table" in table
    rows = {r["variant"]: r for r in json.loads((out / "shared" / "ablation.json").read_text())["rows"]}
    assert rows["boxinst"]["AP"]["mean"] == 2.0 and rows["lwsis"]["AP"]["mean"] == 4.0
    assert not (out / "ablation.json").exists()
    cmp = json.loads((out / "shared" / "comparison.json").read_text())
    assert cmp["stages"]["0"]["train_s"] == 100.0 and cmp["stages"]["0"]["sha256"] == sha  # 100 its x 2 x 0.5 s
    bi, lw = cmp["rows"]
    assert bi["shared"]["train_s"] == 100.0 and bi["shared"]["total_s"] == 200.0 and bi["shared"]["amortised_s"] == 150.0
    assert bi["end_to_end"]["train_s"] == 300.0 and bi["delta_AP"] == 0.5 and bi["shared"]["stage_matches"]
    assert not lw["shared"]["stage_matches"] and lw["end_to_end"] is None and lw["delta_AP"] is None
    md = (out / "shared" / "comparison.md").read_text()
    assert "| boxinst | 0 | 100 + 50 | 2.00 | 1.7 + 1.7 | 150 | 1.50 | 5.0 | +0.50 |" in md
    assert "4.00 (from an older stage)" in md


def test_the_shared_mode_refuses_a_default_fine_tune_of_no_iterations_and_reused_runs(tmp_path, monkeypatch, capsys):
    calls = _commands(monkeypatch, run_table=False)
    script = load_script("run_seg2d_ablation")
    base = ["--data", "D", "--out", str(tmp_path), "--seeds", "0", "--variants", "boxinst"]
    with pytest.raises(SystemExit):
        script.main([*base, "--shared-box-stage", "3000"])
    assert "leave none of the variant's 3000: pass --finetune-iters" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main([*base, "--shared-box-stage", "100", "--reuse", str(tmp_path / "boxinst_s0")])
    with pytest.raises(SystemExit):
        script.main([*base, "--finetune-iters", "100"])
    assert calls == []
