"""benchmark.json's rows from run folders (experiment.results_json, scripts/publish_benchmark.py): percent per
seed, seeds sorted and paired, the row's input checked against its name, merges that keep other worlds."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from experiment.results_json import benchmark_row, merge_world, shown_runs, world_entry, world_markdown
from scenes.classes import DETECTION_CLASSES
from scenes.errors import DataError
from tests_common import REPO, load_script


def _det_run(folder, seed, m_ap, source=None, train_map=None, record=True, epochs=None):
    """A detector run folder as train_det3d.py leaves it, with made-up metrics (``epochs``: its config.yaml's)."""
    folder.mkdir(parents=True)
    aps = {c: m_ap * (0.5 + i / 20) for i, c in enumerate(DETECTION_CLASSES)}
    (folder / "metrics_synthetic_val.json").write_text(json.dumps({"mean_ap": m_ap, "nd_score": m_ap / 2,
                                                                   "mean_dist_aps": aps}))
    if train_map is not None:
        (folder / "metrics_synthetic_train.json").write_text(json.dumps({"mean_ap": train_map, "nd_score": 0.0,
                                                                         "mean_dist_aps": aps}))
    painted = None if source is None else {"store": "/x", "config_hash": "h", "source": source}
    if record:
        (folder / "run.json").write_text(json.dumps({"seed": seed, "commit": f"c{seed}", "wall_s": 10.0 + seed,
                                                     "input": {"painted": painted}}))
    train = {"seed": seed, **({} if epochs is None else {"epochs": epochs})}
    if not record or epochs is not None:
        (folder / "config.yaml").write_text(yaml.safe_dump({"train": train}))
    if not record:
        (folder / "model.pt").write_bytes(b"")
    return folder


def _seg_run(folder, seed, variant="lwsis", ap=16.5, gt_masks=False):
    (folder / "eval").mkdir(parents=True)
    (folder / "train").mkdir()
    (folder / "eval" / "metrics.json").write_text(json.dumps({"seed": seed, "variant": variant, "AP": ap,
                                                              "git_commit": "s", "eval_wall_s": 5.0}))
    (folder / "train" / "train_summary.json").write_text(json.dumps({"uses_gt_masks": gt_masks, "resumed_from": 0,
                                                                     "wall_s_this_call": 100.0}))
    return folder


def _seg_source(seg_folder):
    return {"kind": "seg2d", "checkpoint": str(seg_folder / "train" / "model_final.pt")}


def test_a_row_is_percent_per_seed_sorted_and_gains_pair_by_seed(tmp_path):
    raw = [_det_run(tmp_path / "raw_s1", 1, 0.40, train_map=0.5), _det_run(tmp_path / "raw_s0", 0, 0.50, train_map=0.6)]
    row = benchmark_row("raw", raw, "synthetic_val", "synthetic_train")
    assert row["seeds"] == [0, 1] and row["mAP"] == [50.0, 40.0] and row["NDS"] == [25.0, 20.0]
    assert row["train_mAP"] == [60.0, 50.0] and row["commits"] == ["c0", "c1"]
    assert row["per_class"]["car"] == [25.0, 20.0] and set(row["per_class"]) == set(DETECTION_CLASSES)
    assert row["stage_wall_s"] == {"det3d": [10.0, 11.0]}
    seg = _seg_run(tmp_path / "seg_lwsis_s1", 1)
    lw = benchmark_row("lwsis", [_det_run(tmp_path / "lw_s1", 1, 0.47, source=_seg_source(seg))], "synthetic_val")
    assert lw["seg2d"]["mask_AP"] == [16.5] and lw["stage_wall_s"]["seg2d"] == [105.0]
    assert lw["stage_wall_s"]["paint"] == [None], "no painting time is recorded in the runs: null, not a guess"
    w = world_entry("benchmark", 3, {"lwsis": lw, "raw": row})
    assert list(w["rows"]) == ["raw", "lwsis"]
    assert w["gains_vs_raw"]["lwsis"]["seeds"] == [1]
    assert w["gains_vs_raw"]["lwsis"]["mAP"] == [pytest.approx(7.0)]
    md = world_markdown(w)
    assert "| CenterPoint (raw) | 0, 1 | 45.0 ± 7.1 | 22.5 ± 3.5 |" in md
    assert "| 0 | 50.0 | — | — |" in md and "| 1 | 40.0 | 47.0 | +7.0 |" in md, "gains only where a seed has both"


def test_a_row_refuses_input_that_is_not_its_own(tmp_path):
    seg = _seg_run(tmp_path / "seg", 0)
    painted = _det_run(tmp_path / "p_s0", 0, 0.5, source=_seg_source(seg))
    with pytest.raises(DataError, match="input.painted"):
        benchmark_row("raw", [painted], "synthetic_val")
    with pytest.raises(DataError, match="oracle"):
        benchmark_row("oracle", [painted], "synthetic_val")
    oracle = _det_run(tmp_path / "o_s0", 0, 0.7, source={"kind": "oracle"})
    with pytest.raises(DataError, match="seg2d"):
        benchmark_row("lwsis", [oracle], "synthetic_val")


def test_a_segmenter_row_needs_its_weak_variant_at_the_same_seed(tmp_path):
    det = _det_run(tmp_path / "d_s0", 0, 0.5, source={"kind": "directory"})
    with pytest.raises(DataError, match="one seg2d run per detector seed"):
        benchmark_row("lwsis", [det], "synthetic_val")
    for name, seg, match in (("gt", _seg_run(tmp_path / "gt", 0, "lwsis", gt_masks=True), "GT masks"),
                             ("variant", _seg_run(tmp_path / "bx", 0, "boxinst"), "'boxinst'"),
                             ("seed", _seg_run(tmp_path / "s1", 1), "seg2d seed 1")):
        with pytest.raises(DataError, match=match):
            benchmark_row("lwsis", [det], "synthetic_val", seg2d_runs=[seg])
    with pytest.raises(DataError, match="one seg2d run per detector run, got 0 for 1"):
        benchmark_row("lwsis", [det], "synthetic_val", seg2d_runs=[])
    with pytest.raises(DataError, match="takes no seg2d runs"):
        benchmark_row("raw", [_det_run(tmp_path / "raw0", 0, 0.4)], "synthetic_val", seg2d_runs=[tmp_path / "gt"])
    ok = benchmark_row("boxinst", [det], "synthetic_val", seg2d_runs=[_seg_run(tmp_path / "bx0", 0, "boxinst", 14.0)])
    assert ok["seg2d"] == {"variant": "boxinst", "mask_AP": [14.0], "commits": ["s"], "runs": [str(tmp_path / "bx0")]}


def test_duplicate_seeds_missing_files_and_unknown_rows_are_named(tmp_path):
    a, b = _det_run(tmp_path / "a", 0, 0.5), _det_run(tmp_path / "b", 0, 0.4)
    with pytest.raises(DataError, match="twice"):
        benchmark_row("raw", [a, b], "synthetic_val")
    with pytest.raises(DataError, match="metrics_other_val.json"):
        benchmark_row("raw", [a], "other_val")
    with pytest.raises(DataError, match="unknown row"):
        benchmark_row("painted", [a], "synthetic_val")
    with pytest.raises(DataError, match="run.json"):
        benchmark_row("raw", [tmp_path / "nowhere"], "synthetic_val")
    # a run stopped between its evaluation and its run.json: the seed from config.yaml, no commit invented
    late = benchmark_row("raw", [_det_run(tmp_path / "late", 4, 0.3, record=False)], "synthetic_val")
    assert late["seeds"] == [4] and late["commits"] == [None] and late["stage_wall_s"]["det3d"] == [None]


def test_merging_replaces_named_rows_and_keeps_other_worlds(tmp_path):
    r0 = benchmark_row("raw", [_det_run(tmp_path / "r0", 0, 0.5)], "synthetic_val")
    r1 = benchmark_row("raw", [_det_run(tmp_path / "r1", 1, 0.45)], "synthetic_val")
    o0 = benchmark_row("oracle", [_det_run(tmp_path / "o0", 0, 0.8, source={"kind": "oracle"})], "synthetic_val")
    doc = merge_world(None, world_entry("benchmark", 0, {"raw": r0, "oracle": o0}, "first"), "abc")
    doc = merge_world(doc, world_entry("benchmark", 7, {"raw": r1}), "abc")
    doc = merge_world(doc, world_entry("benchmark", 0, {"raw": r1}), "def")
    assert doc["table"] == "benchmark" and doc["unit"] == "percent" and doc["commit"] == "def"
    w0 = doc["worlds"]["world_seed_0"]
    assert w0["rows"]["raw"]["seeds"] == [1] and w0["rows"]["oracle"]["seeds"] == [0] and w0["note"] == "first"
    assert w0["gains_vs_raw"]["oracle"] == {"seeds": [], "mAP": []}, "no seed in common: no gain claimed"
    assert doc["worlds"]["world_seed_7"]["rows"]["raw"]["mAP"] == [45.0]
    with pytest.raises(DataError, match="not a benchmark"):
        merge_world({"table": "seg2d_table1", "unit": "percent"}, world_entry("benchmark", 0, {"raw": r0}), "x")


def test_publish_script_writes_the_layout_from_run_folders(tmp_path, capsys):
    seg = _seg_run(tmp_path / "seg2d" / "lwsis_s0", 0)
    raw = _det_run(tmp_path / "det3d" / "raw_s0", 0, 0.48, train_map=0.6)
    lw = _det_run(tmp_path / "det3d" / "lwsis_s0", 0, 0.53, source=_seg_source(seg), train_map=0.66)
    out = tmp_path / "docs" / "benchmark.json"
    script = load_script("publish_benchmark")
    assert script.main(["--world-seed", "2", "--row", "raw", str(raw), "--row", "lwsis", str(lw),
                        "--note", "by hand", "--out", str(out), "--markdown", "--figure", str(tmp_path / "bars.png")]) == 0
    assert (tmp_path / "bars.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads(out.read_text())
    w = doc["worlds"]["world_seed_2"]
    assert w["world_seed"] == 2 and w["world"] == "benchmark" and w["note"] == "by hand"
    assert w["rows"]["lwsis"]["seg2d"]["runs"] == [str(seg)]
    assert np.isclose(w["gains_vs_raw"]["lwsis"]["mAP"][0], 5.0)
    printed = capsys.readouterr().out
    assert "world_seed_2 lwsis - raw: seeds [0]" in printed
    assert "| Painted with LWSIS | 0 | 53.0 | 26.5 | 26.5 |" in printed and "| 0 | 48.0 | 53.0 | +5.0 |" in printed
    assert script.main(["--row", "raw", str(lw), "--out", str(out)]) == 2, "a painted run is no raw row"
    assert json.loads(out.read_text()) == doc, "a refused publish leaves the file as it was"
    # a later row alone joins the world's raw row; alone in a new world it has nothing to be measured against
    lw1 = _det_run(tmp_path / "det3d" / "lwsis_s1", 1, 0.50, source=_seg_source(_seg_run(tmp_path / "seg2d" / "l1", 1)))
    assert script.main(["--world-seed", "2", "--row", "lwsis", str(lw), str(lw1), "--out", str(out)]) == 0
    w = json.loads(out.read_text())["worlds"]["world_seed_2"]
    assert w["rows"]["lwsis"]["seeds"] == [0, 1] and w["rows"]["raw"]["seeds"] == [0] and w["note"] == "by hand"
    assert script.main(["--world-seed", "5", "--row", "lwsis", str(lw), "--out", str(out)]) == 2


def test_publishing_an_experiment_folder_takes_a_given_note_over_the_recipe_s(tmp_path, capsys):
    raw = _det_run(tmp_path / "det3d" / "raw_s0", 0, 0.48)
    exp = tmp_path / "exp"
    exp.mkdir()
    recipe_note = "experiment 'benchmark' (scripts/run_experiment.py), ..."
    (exp / "benchmark_world.json").write_text(json.dumps(world_entry("benchmark", 0, {"raw": benchmark_row("raw", [raw], "synthetic_val")},
                                                                     recipe_note)))
    out = tmp_path / "benchmark.json"
    script = load_script("publish_benchmark")
    assert script.main(["--experiment", str(exp), "--block", "world_seed_0_preset", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["worlds"]["world_seed_0_preset"]["note"] == recipe_note
    assert script.main(["--experiment", str(exp), "--block", "world_seed_0_preset", "--out", str(out),
                        "--note", "the preset's own run, seeds 0 and 1"]) == 0
    w = json.loads(out.read_text())["worlds"]["world_seed_0_preset"]
    assert w["note"] == "the preset's own run, seeds 0 and 1" and w["rows"]["raw"]["seeds"] == [0]


def test_rows_of_different_detector_schedules_never_share_a_world_block(tmp_path, capsys):
    """A gain is only painting's between detectors trained alike: a row mixing schedules is refused, and so
    is a world holding rows of two schedules; --block keeps an older schedule's rows beside the current."""
    raw16 = [_det_run(tmp_path / f"raw16_s{s}", s, 0.6, epochs=16) for s in (0, 1)]
    raw8 = _det_run(tmp_path / "raw8_s0", 0, 0.48, epochs=8)
    seg = _seg_run(tmp_path / "seg" / "lwsis_s0", 0)
    lw8 = _det_run(tmp_path / "lw8_s0", 0, 0.53, source=_seg_source(seg), epochs=8)
    assert benchmark_row("raw", raw16, "synthetic_val")["det3d_epochs"] == 16
    with pytest.raises(DataError, match="mixes detector schedules"):
        benchmark_row("raw", [raw16[0], _det_run(tmp_path / "raw8_s1", 1, 0.5, epochs=8)], "synthetic_val")
    with pytest.raises(DataError, match="different numbers of epochs"):
        world_entry("benchmark", 0, {"raw": benchmark_row("raw", raw16, "synthetic_val"),
                                     "lwsis": benchmark_row("lwsis", [lw8], "synthetic_val")})
    out = tmp_path / "benchmark.json"
    script = load_script("publish_benchmark")
    assert script.main(["--row", "raw", str(raw8), "--row", "lwsis", str(lw8), "--out", str(out),
                        "--block", "world_seed_0_8_epochs"]) == 0
    assert script.main(["--row", "raw", *map(str, raw16), "--out", str(out)]) == 0
    assert script.main(["--row", "lwsis", str(lw8), "--out", str(out)]) == 2, "an 8-epoch row beside 16-epoch raw"
    worlds = json.loads(out.read_text())["worlds"]
    assert set(worlds) == {"world_seed_0", "world_seed_0_8_epochs"}
    assert worlds["world_seed_0"]["rows"]["raw"]["mAP"] == [60.0, 60.0] and "lwsis" not in worlds["world_seed_0"]["rows"]
    assert worlds["world_seed_0_8_epochs"]["gains_vs_raw"]["lwsis"]["mAP"] == [5.0]


def test_moving_a_block_keeps_an_older_schedule_beside_the_new_one(tmp_path, capsys):
    """--move-block renames a block so that a new schedule's rows can take its key. It never overwrites a
    block or moves one that is not there, and a refused call leaves the file as it was."""
    raw8 = _det_run(tmp_path / "raw8_s0", 0, 0.48, epochs=8)
    raw16 = _det_run(tmp_path / "raw16_s0", 0, 0.6, epochs=16)
    lw16 = _det_run(tmp_path / "lw16_s0", 0, 0.66, source=_seg_source(_seg_run(tmp_path / "seg" / "l0", 0)), epochs=16)
    out = tmp_path / "benchmark.json"
    script = load_script("publish_benchmark")
    assert script.main(["--move-block", "world_seed_1", "old", "--out", str(out)]) == 2, "no file, no block"
    assert not out.exists()
    assert script.main(["--world-seed", "1", "--row", "raw", str(raw8), "--out", str(out)]) == 0
    before = out.read_text()
    assert script.main(["--move-block", "world_seed_9", "old", "--out", str(out)]) == 2
    assert script.main(["--move-block", "world_seed_1", "world_seed_1", "--out", str(out)]) == 2
    assert script.main(["--world-seed", "1", "--move-block", "world_seed_1", "old", "--row", "raw", str(lw16),
                        "--out", str(out)]) == 2, "the move is not written when the rows are refused"
    assert out.read_text() == before
    assert script.main(["--world-seed", "1", "--move-block", "world_seed_1", "world_seed_1_8_epochs",
                        "--row", "raw", str(raw16), "--row", "lwsis", str(lw16), "--out", str(out)]) == 0
    worlds = json.loads(out.read_text())["worlds"]
    assert set(worlds) == {"world_seed_1", "world_seed_1_8_epochs"}
    assert worlds["world_seed_1"]["rows"]["raw"]["det3d_epochs"] == 16
    assert np.isclose(worlds["world_seed_1"]["gains_vs_raw"]["lwsis"]["mAP"][0], 6.0)
    assert worlds["world_seed_1_8_epochs"]["rows"]["raw"]["mAP"] == [48.0]
    assert script.main(["--move-block", "world_seed_1_8_epochs", "w1_old", "--out", str(out)]) == 0
    assert set(json.loads(out.read_text())["worlds"]) == {"world_seed_1", "w1_old"}
    assert "moved worlds.world_seed_1_8_epochs to worlds.w1_old" in capsys.readouterr().out


def test_runs_recorded_by_another_checkout_are_named_relative_to_this_one(tmp_path):
    """A recipe run from a worktree records /abs/path/to/this/repo/runs/...: published, it reads runs/..."""
    entry = {"world": "benchmark", "world_seed": 1, "rows": {
        "raw": {"det3d_runs": [str(REPO / "runs" / "w1" / "det3d" / "raw_s0")]},
        "lwsis": {"det3d_runs": [str(REPO / "runs" / "w1" / "det3d" / "lwsis_s0")],
                  "seg2d": {"variant": "lwsis", "runs": [str(REPO / "runs" / "w1" / "seg2d" / "lwsis_s0")]}},
        "oracle": {"det3d_runs": [str(tmp_path / "elsewhere" / "oracle_s0")]}}}
    out = shown_runs(entry)
    assert out["rows"]["raw"]["det3d_runs"] == ["runs/w1/det3d/raw_s0"]
    assert out["rows"]["lwsis"]["seg2d"]["runs"] == ["runs/w1/seg2d/lwsis_s0"]
    assert out["rows"]["oracle"]["det3d_runs"] == [str(tmp_path / "elsewhere" / "oracle_s0")]   # outside: kept
    assert entry["rows"]["raw"]["det3d_runs"][0].startswith(str(REPO)), "the input is not changed"


def test_det3d_baseline_script_publishes_encoding_rows_and_keeps_other_blocks(tmp_path):
    raw = [_det_run(tmp_path / f"raw_s{s}", s, m, train_map=m + 0.1) for s, m in ((1, 0.50), (0, 0.48))]
    oracle = _det_run(tmp_path / "oracle_s0", 0, 0.77, source={"kind": "oracle"})
    out = tmp_path / "det3d_baseline.json"
    out.write_text(json.dumps({"table": "det3d_baseline", "unit": "percent", "quick_world": {"rows": {"a": 1}}}))
    curve = tmp_path / "curve.json"
    curve.write_text(json.dumps({"points": [{"epochs": 8, "holdout_mAP": 46.5}]}))
    script = load_script("publish_det3d_baseline")
    base = ["--encoding", "zvoxel", "--world", "benchmark", "--world-seed", "0", "--out", str(out)]
    assert script.main(base + ["--raw", *map(str, raw), "--oracle", str(oracle), "--curve", str(curve),
                               "--note", "8 epochs"]) == 0
    doc = json.loads(out.read_text())
    assert doc["quick_world"] == {"rows": {"a": 1}}
    doc = doc["benchmark_world"]
    assert doc["learning_curve"]["points"][0]["epochs"] == 8
    r = doc["rows"]["zvoxel_raw"]
    assert r["seeds"] == [0, 1] and r["mAP"] == [48.0, 50.0] and r["train_mAP"] == [58.0, 60.0]
    assert doc["rows"]["zvoxel_oracle"]["mAP"] == [77.0] and (doc["world"], doc["world_seed"]) == ("benchmark", 0)
    before = out.read_text()
    assert script.main(base + ["--raw", str(oracle)]) == 2, "an oracle-painted run is no raw row"
    other_world = ["--encoding", "zvoxel", "--world", "quick", "--world-seed", "0", "--out", str(out)]
    assert script.main(other_world + ["--raw", str(raw[0])]) == 2, "rows of two worlds in one file"
    assert out.read_text() == before, "a refused publish leaves the file as it was"
    assert script.main(base + ["--oracle", str(oracle)]) == 0
    doc = json.loads(out.read_text())["benchmark_world"]
    assert doc["rows"]["zvoxel_raw"] == r and doc["note"] == "8 epochs", "rows not named and the note stay"
    assert script.main(other_world + ["--raw", str(raw[0]), "--block", "quick_world_b"]) == 0, "another block"
