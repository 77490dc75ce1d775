"""What the demo's report adds to a one-seed run: every setting it changes against the benchmark preset
(experiment.preset_diff), and its gain set against the preset's published seed noise (experiment.seed_noise)."""
from __future__ import annotations

import json

import pytest

from experiment.config import load_experiment
from experiment.preset_diff import differences, effective_settings, flatten, markdown
from experiment.recipe import Layout
from experiment.run import seed_noise_quote, summary_line
from experiment.seed_noise import published_noise, quote
from experiment.seed_noise import markdown as noise_markdown
from scenes.errors import DataError

BENCH = "configs/experiment/benchmark.yaml"


def test_flatten_keeps_lists_as_values():
    assert flatten({"a": {"b": 1, "c": [1, 2]}, "d": None}) == {"a.b": 1, "a.c": [1, 2], "d": None}


def test_an_override_shows_as_the_setting_it_changes_not_as_a_string():
    bench = load_experiment(BENCH)
    assert differences(bench, bench) == []
    changed = load_experiment(BENCH, ["seg2d.overrides=[train.iterations=777]", "det3d.overrides=[train.epochs=3]"])
    diffs = {k: (a, b) for k, a, b in differences(changed, bench)}
    assert diffs["seg2d.lwsis.train.iterations"] == (777, 3000) and diffs["seg2d.boxinst.train.iterations"] == (777, 3000)
    assert diffs["det3d.raw.train.epochs"] == (3, 16) and diffs["det3d.painted.train.epochs"] == (3, 16)
    assert not any(k.startswith("recipe.seg2d.overrides") for k in diffs), "the override string itself is not a setting"
    assert len(diffs) == 4


def test_the_quick_preset_lists_its_world_schedules_and_the_variant_it_skips():
    quick, bench = load_experiment("configs/experiment/quick.yaml"), load_experiment(BENCH)
    diffs = differences(quick, bench)
    keys = {k for k, _, _ in diffs}
    assert {"world.train_scenes", "world.camera.width", "seg2d.lwsis.train.iterations", "recipe.seeds",
            "recipe.rows"} <= keys
    assert "det3d.raw.train.epochs" not in keys, "the demo's detectors take the benchmark's epochs"
    assert "recipe.paint.seg_min_score" not in keys, "the demo paints with the benchmark's threshold"
    table = markdown(diffs, "quick", "benchmark")
    assert "| `seg2d.boxinst` | not run | run |" in table, "a variant on one side only is one line"
    assert table.count("seg2d.boxinst") == 1
    assert "runs exactly the settings" in markdown([], "a", "b")


def _published(path, raw, lwsis, seeds=(0, 1, 2), epochs=None):
    rows = {"raw": {"seeds": list(seeds), "mAP": raw, "commits": ["abc"] * len(seeds), "det3d_epochs": epochs},
            "lwsis": {"seeds": list(seeds), "mAP": lwsis, "commits": ["abc"] * len(seeds)}}
    gains = {"lwsis": {"seeds": list(seeds), "mAP": [b - a for a, b in zip(raw, lwsis)]}}
    path.write_text(json.dumps({"table": "benchmark", "unit": "percent", "commit": "def",
                                "worlds": {"world_seed_0": {"rows": rows, "gains_vs_raw": gains}}}))
    return path


def test_the_noise_is_the_largest_seed_std_and_the_quote_compares_the_gain(tmp_path):
    p = _published(tmp_path / "quick.json", raw=[30.0, 32.0, 34.0], lwsis=[35.0, 35.5, 36.0])
    n = published_noise(p, 0)
    assert n["raw"]["std"] == pytest.approx(2.0) and n["lwsis"]["std"] == pytest.approx(0.5)
    assert n["gain"]["mean"] == pytest.approx(3.5) and n["gain"]["std"] == pytest.approx(1.5)
    assert n["noise"] == pytest.approx(2.0) and n["run_commits"] == ["abc"] and n["seeds"] == [0, 1, 2]
    assert quote(n, 4.0)["stands_out"] and quote(n, 4.0)["ratio"] == pytest.approx(2.0)
    low = quote(n, 3.9)
    assert not low["stands_out"] and "does NOT stand out" in noise_markdown(low)
    assert "seeds 0, 1, 2" in noise_markdown(low) and "`abc`" in noise_markdown(low)


def test_a_noise_file_without_the_world_or_with_one_seed_is_refused(tmp_path):
    p = _published(tmp_path / "one.json", raw=[30.0], lwsis=[33.0], seeds=(0,))
    with pytest.raises(DataError, match="at least 2 paired seeds"):
        published_noise(p, 0)
    with pytest.raises(DataError, match="world_seed_5"):
        published_noise(p, 5)


def test_the_summary_line_names_the_report_both_maps_and_the_mask_ap(tmp_path):
    col = lambda v: {"mAP": {"mean": v}}  # noqa: E731
    report = {"table3": {"rows": {"raw": {"title": "CenterPoint (raw)", "columns": col(28.64)},
                                  "lwsis": {"title": "Painted with LWSIS", "columns": col(33.06)}},
                         "seg2d": {"rows": [{"variant": "lwsis", "AP": {"mean": 9.87}}]}}}
    line = summary_line(report, tmp_path)
    assert line == f"report: {tmp_path / 'report.md'}  mAP raw 28.6 -> Painted with LWSIS 33.1; lwsis mask AP 9.9"
    report["table3"]["rows"].pop("lwsis")
    assert summary_line(report, tmp_path).endswith("mAP raw 28.6")


def _run_with_raw_epochs(out, epochs):
    """A run folder whose seed-0 raw detector recorded ``train.epochs`` in its config.yaml."""
    layout = Layout(out)
    layout.det3d("raw", 0).mkdir(parents=True)
    (layout.det3d("raw", 0) / "config.yaml").write_text(f"train:\n  epochs: {epochs}\n")
    return layout


def test_the_report_quotes_the_noise_of_its_own_world_seed_only(tmp_path):
    p = _published(tmp_path / "quick.json", raw=[30.0, 32.0, 34.0], lwsis=[35.0, 35.5, 36.0], epochs=16)
    collected = {"delta_lwsis_minus_raw": {"mAP": 5.0}}
    layout = _run_with_raw_epochs(tmp_path / "run", 16)
    cfg = load_experiment("configs/experiment/quick.yaml", [f"report.seed_std={p}"])
    q = seed_noise_quote(cfg, layout, collected)
    assert q["stands_out"] and q["ratio"] == pytest.approx(2.5) and q["mismatch"] is None
    other = seed_noise_quote(load_experiment("configs/experiment/quick.yaml", [f"report.seed_std={p}",
                                                                             "data.world_seed=3"]), layout, collected)
    assert other["missing"].startswith("not usable here") and "world_seed_3" in other["missing"]
    gone = seed_noise_quote(load_experiment("configs/experiment/quick.yaml",
                                            [f"report.seed_std={tmp_path / 'none.json'}"]), layout, collected)
    assert gone["missing"] == "not published yet"


def test_a_noise_published_with_another_detector_schedule_is_not_this_presets(tmp_path):
    """The preset changed its detector epochs after its noise was published: the ratio is still shown, but
    the gain is not called standing out against another preset's noise, and the report says why."""
    p = _published(tmp_path / "quick.json", raw=[30.0, 32.0, 34.0], lwsis=[35.0, 35.5, 36.0], epochs=10)
    cfg = load_experiment("configs/experiment/quick.yaml", [f"report.seed_std={p}"])
    q = seed_noise_quote(cfg, _run_with_raw_epochs(tmp_path / "run", 16), {"delta_lwsis_minus_raw": {"mAP": 5.0}})
    assert q["ratio"] == pytest.approx(2.5) and not q["stands_out"]
    assert q["mismatch"] == "the published seeds trained their detectors 10 epochs, this run 16"
    assert "cannot be set against it" in noise_markdown(q) and "another preset's" in noise_markdown(q)
    unrecorded = quote(published_noise(_published(tmp_path / "old.json", [30.0, 32.0], [35.0, 36.0], (0, 1)), 0),
                       5.0, 16)
    assert unrecorded["mismatch"] is None and unrecorded["stands_out"], "no recorded schedule: nothing to compare"


def test_the_published_quick_noise_is_what_the_demo_reads():
    """docs/results/quick.json, the file the quick preset's report.seed_std names, holds 3 paired seeds of the
    quick world with the quick preset's rows, and its noise is the largest of the three stds."""
    from pathlib import Path

    cfg = load_experiment("configs/experiment/quick.yaml")
    path = Path(__file__).resolve().parents[2] / cfg.report.seed_std
    n = published_noise(path, cfg.data.world_seed)
    assert n["seeds"] == [0, 1, 2] and n["run_commits"]
    assert n["noise"] == max(n["raw"]["std"], n["lwsis"]["std"], n["gain"]["std"]) > 0
    gains = [b - a for a, b in zip(n["raw"]["values"], n["lwsis"]["values"])]
    assert gains == pytest.approx(n["gain"]["values"], abs=2e-3)   # the gain is paired by seed
    preset_epochs = effective_settings(cfg)["det3d.raw.train.epochs"]
    assert n["det3d_epochs"] == preset_epochs, "a new detector schedule needs its noise republished"
