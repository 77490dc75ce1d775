"""The recipe end to end on the tiny world: the report's structure, every number computed, and an exact
resume after the recipe is killed during detector training."""
from __future__ import annotations

import json
import math
import re
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiment.config import load_experiment
from experiment.results_json import det3d_seed, seg2d_run_of
from experiment.run import run_experiment

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "experiment" / "tiny.yaml"
# Two detector epochs so that a kill can land between the first checkpoint and the end.
OVERRIDES = ["det3d.overrides=[train.epochs=2, train.batch_size=1]", "det3d.eval_train=true",
             "jobs=2",   # stages side by side (experiment.schedule), each process on one thread
             # what the demo's report adds: its differences from the benchmark preset, and the published
             # seed noise (not published for this preset: the report says so)
             "report.compare_to=configs/experiment/benchmark.yaml", "report.seed_std=docs/results/no_such_preset.json"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "tiny"
    cfg = load_experiment(CONFIG, OVERRIDES)
    run_experiment(cfg, out, log=lambda m: None)
    return out


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def test_report_structure_and_every_number_computed(tiny_run):
    report = json.loads((tiny_run / "report.json").read_text())
    t3 = report["table3"]
    assert list(t3["rows"]) == ["raw", "boxinst", "lwsis", "oracle"]
    for row in t3["rows"].values():
        assert set(row["columns"]) == set(t3["columns"]) and len(t3["columns"]) == 12
        for stat in row["columns"].values():
            assert len(stat["values"]) == 1 and all(math.isfinite(v) and 0 <= v <= 100 for v in stat["values"])
    # each cell equals what the detector run's own metrics file says
    for row, folder in (("raw", "raw_s0"), ("lwsis", "lwsis_s0")):
        m = json.loads((tiny_run / "det3d" / folder / "metrics_synthetic_val.json").read_text())
        assert t3["rows"][row]["columns"]["mAP"]["mean"] == pytest.approx(100 * m["mean_ap"])
        assert t3["rows"][row]["columns"]["car"]["mean"] == pytest.approx(100 * m["mean_dist_aps"]["car"])
    d = t3["delta_lwsis_minus_raw"]
    assert d["NDS"] == pytest.approx(t3["rows"]["lwsis"]["columns"]["NDS"]["mean"] - t3["rows"]["raw"]["columns"]["NDS"]["mean"])
    assert [r["variant"] for r in t3["seg2d"]["rows"]] == ["boxinst", "lwsis"]
    assert all(math.isfinite(x) for x in _numbers(report))
    md = (tiny_run / "report.md").read_text()
    assert "Painted with LWSIS" in md and "Δ (LWSIS − raw)" in md and "mask AP" in md
    assert "generated with world seed 0" in md, "the report states the world seed"
    disk = report["provenance"]["disk_bytes"]
    assert disk["world"] > 0 and disk["per_seed"]["0"] > 0 and disk["shared_by_seeds"] > 0
    assert disk["world"] + disk["per_seed"]["0"] + disk["shared_by_seeds"] <= disk["total"]
    assert "Disk: world" in md and "seed 0" in md
    assert not re.search(r"\b(TODO|TBD|nan|NaN|None|inf)\b", md)
    assert "## What `tiny` changes against `benchmark`" in md and "| `world.train_scenes` | 1 | 12 |" in md
    assert {"key": "recipe.seeds", "this": [0], "reference": [0, 1]} in report["preset_differences"]["settings"]
    assert report["seed_noise"] == {"source": "docs/results/no_such_preset.json", "missing": "not published yet"}
    assert "is not published yet" in md
    for rel in report["figures"].values():
        png = tiny_run / rel
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    prov = report["provenance"]
    assert len(prov["git"]["commit"]) == 40 and prov["seeds"] == [0] and prov["machine"]["cpu_count"] >= 1
    assert set(prov["stages"]) >= {"data", "seg2d lwsis seed 0", "seg2d eval lwsis seed 0", "paint oracle", "det3d raw seed 0"}
    assert all(s["wall_s"] >= 0 for s in prov["stages"].values())
    assert all(len(s["git"]["commit"]) == 40 for s in prov["stages"].values()), "each stage records its commit"
    assert md.count("| `") >= len(prov["stages"]), "the provenance table shows each stage's commit"


def test_the_benchmark_entry_equals_the_report_and_carries_the_stage_times(tiny_run):
    entry = json.loads((tiny_run / "benchmark_world.json").read_text())
    report = json.loads((tiny_run / "report.json").read_text())
    t3, stages = report["table3"], report["provenance"]["stages"]
    assert entry["world_seed"] == 0 and entry["world"] == "tiny" and list(entry["rows"]) == list(t3["rows"])
    for name, row in entry["rows"].items():
        assert row["seeds"] == [0]
        assert row["mAP"][0] == pytest.approx(t3["rows"][name]["columns"]["mAP"]["values"][0], abs=1e-3)
        assert row["per_class"]["car"][0] == pytest.approx(t3["rows"][name]["columns"]["car"]["values"][0], abs=1e-3)
        assert row["stage_wall_s"]["det3d"] == [stages[f"det3d {name} seed 0"]["wall_s"]]
        assert row["train_mAP"][0] is not None and 0 <= row["train_mAP"][0] <= 100   # det3d.eval_train
    lw = entry["rows"]["lwsis"]
    assert lw["seg2d"]["variant"] == "lwsis" and lw["stage_wall_s"]["paint"] == [stages["paint lwsis_s0"]["wall_s"]]
    assert lw["stage_wall_s"]["seg2d"] == [pytest.approx(stages["seg2d lwsis seed 0"]["wall_s"]
                                                         + stages["seg2d eval lwsis seed 0"]["wall_s"], abs=0.1)]
    assert lw["seg2d"]["mask_AP"][0] == pytest.approx(
        next(r for r in t3["seg2d"]["rows"] if r["variant"] == "lwsis")["AP"]["values"][0])
    assert entry["gains_vs_raw"]["lwsis"]["mAP"][0] == pytest.approx(t3["delta_lwsis_minus_raw"]["mAP"], abs=2e-3)
    # each detector's run.json records its input: raw points, or the store and the segmenter that painted it
    raw_input = json.loads((tiny_run / "det3d" / "raw_s0" / "run.json").read_text())["input"]
    assert raw_input["painted"] is None and raw_input["split"] == "synthetic_train"
    det = det3d_seed(tiny_run / "det3d" / "lwsis_s0", "synthetic_val")
    assert seg2d_run_of(det).resolve() == (tiny_run / "seg2d" / "lwsis_s0").resolve()
    assert det["input"]["painted"]["store"].startswith(str((tiny_run / "painted" / "lwsis_s0").resolve()))


def test_rerun_skips_every_stage(tiny_run):
    logs = []
    records = run_experiment(load_experiment(CONFIG, OVERRIDES), tiny_run, log=logs.append)
    assert records and all(r["skipped"] for r in records.values())


def test_killed_during_detector_training_resumes_to_the_same_report(tiny_run, tmp_path):
    out = tmp_path / "tiny"
    out.mkdir()
    # Every stage but the raw detector is reused (their DONE records match this configuration), so the
    # kill lands in the one stage that runs again; its GT database is rebuilt too.
    for part in ("world", "stages", "seg2d", "painted", "det3d"):
        shutil.copytree(tiny_run / part, out / part, symlinks=True)
    shutil.rmtree(out / "det3d" / "raw_s0")
    shutil.rmtree(out / "det3d" / "gt_database" / "raw")
    cmd = [sys.executable, str(REPO / "scripts" / "run_experiment.py"), "--config", str(CONFIG), "--out", str(out),
           *[a for o in OVERRIDES for a in ("--set", o)]]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ckpt = out / "det3d" / "raw_s0" / "checkpoint.pt"
    deadline = time.time() + 600
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "the recipe finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "report.json").exists() and not (out / "det3d" / "raw_s0" / "DONE.json").exists()
    records = run_experiment(load_experiment(CONFIG, OVERRIDES), out, log=lambda m: None)
    assert [n for n, r in records.items() if not r["skipped"]] == ["det3d raw seed 0"]
    started = json.loads((out / "det3d" / "raw_s0" / "STARTED.json").read_text())
    assert started["attempts"] == 2
    a = json.loads((tiny_run / "report.json").read_text())["table3"]
    b = json.loads((out / "report.json").read_text())["table3"]
    assert a["rows"] == b["rows"] and a["delta_lwsis_minus_raw"] == b["delta_lwsis_minus_raw"]
    assert a["seg2d"]["rows"] == b["seg2d"]["rows"]
    # and benchmark.json's entry: every number, times and commits aside (the paths name each run's folder)
    def numbers(entry):
        aside = ("stage_wall_s", "det3d_runs", "seg2d", "commits")
        return {r: {k: v for k, v in row.items() if k not in aside} for r, row in entry["rows"].items()}
    ea, eb = (json.loads((o / "benchmark_world.json").read_text()) for o in (tiny_run, out))
    assert numbers(ea) == numbers(eb) and ea["gains_vs_raw"] == eb["gains_vs_raw"]
    assert ea["rows"]["lwsis"]["seg2d"]["mask_AP"] == eb["rows"]["lwsis"]["seg2d"]["mask_AP"]
