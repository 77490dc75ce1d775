"""Experiment configs: every preset loads, bad recipes fail with the key named, real-data presets run their
first stage on a fixture in the real schema."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiment.config import ConfigError, load_experiment
from experiment.recipe import Recipe, det3d_launcher
from experiment.run import run_experiment
from scenes.fixtures import write_fixture_dataset
from scenes.splits import official_splits

PRESETS = sorted((Path(__file__).resolve().parents[2] / "configs" / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
def test_presets_load(path):
    cfg = load_experiment(path, ["data.dataroot=/somewhere"] if path.stem.startswith("nuscenes") else [])
    assert cfg.name == path.stem and "raw" in cfg.rows


@pytest.mark.parametrize("override,key", [
    ("rows=[raw, lwsis_typo]", "rows"),
    ("rows=[lwsis]", "rows"),
    ("seg2d.variants=[boxinst]", "rows"),            # the lwsis row needs the lwsis segmenter
    ("data.val_split=synthetic_train", "data.val_split"),
    ("seeds=[0, 0]", "seeds"),
    ("det3d.processes=0", "det3d.processes"),
    ("paint.seg_precision=fp16", "paint.seg_precision"),
    ("paint.seg_cross_class_iou=0", "paint.seg_cross_class_iou"),
    ("paint.seg_depth_gate=-1", "paint.seg_depth_gate"),
    ("paint.seg_depth_gate_quantile=0.25", "paint.seg_depth_gate_quantile"),   # no gate to centre
    ("paint.seg_ground_height=-0.3", "paint.seg_ground_height"),
])
def test_bad_recipes_name_the_key(override, key):
    with pytest.raises(ConfigError) as e:
        load_experiment("configs/experiment/tiny.yaml", [override])
    assert e.value.key == key


@pytest.mark.parametrize("preset,train,val", [("nuscenes-mini", "mini_train", "mini_val"),
                                              ("nuscenes-trainval", "train", "val")])
def test_real_data_presets_run_their_first_stage(tmp_path, preset, train, val):
    splits = official_splits()
    root = write_fixture_dataset(tmp_path / "nuscenes", version=load_experiment(
        f"configs/experiment/{preset}.yaml", ["data.dataroot=x"]).data.version, scenes=2, samples_per_scene=2,
        points_per_sweep=500, scene_names=[splits[train][0], splits[val][0]])
    cfg = load_experiment(f"configs/experiment/{preset}.yaml", [f"data.dataroot={root}"])
    run_experiment(cfg, tmp_path / "run", until="data", log=lambda m: None)
    data = json.loads((tmp_path / "run" / "stages" / "data" / "data.json").read_text())
    assert data["splits"][train]["samples"] == 2 and data["splits"][val]["scenes"] == 1
    assert not data["masks"]
    # the oracle row needs 2D masks, which this dataset lacks: the first stage says so
    with pytest.raises(Exception, match="failed"):
        run_experiment(load_experiment(f"configs/experiment/{preset}.yaml",
                                       [f"data.dataroot={root}", "rows=[raw, oracle]"]),
                       tmp_path / "run2", until="data", log=lambda m: None)
    assert "ground-truth 2D masks" in (tmp_path / "run2" / "stages" / "data" / "log.txt").read_text()


def test_det3d_processes_launch_torchrun_and_enter_only_the_detector_keys(tmp_path):
    assert det3d_launcher(1)[1:] == []
    assert det3d_launcher(2)[1:] == ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]

    def keys(overrides):
        cfg = load_experiment("configs/experiment/tiny.yaml", overrides)
        return {s.name: s.key_hash for s in Recipe(cfg, tmp_path / "run").stages()}
    one, default, two = keys(["det3d.processes=1"]), keys([]), keys(["det3d.processes=2"])
    assert one == default                  # 1 process: the keys earlier runs were recorded with
    det3d = {n for n in one if n.startswith("det3d")}
    assert det3d and all(one[n] != two[n] for n in det3d)
    assert all(one[n] == two[n] for n in one if n not in det3d)


def test_eval_train_adds_the_training_split_evaluation_to_the_detector_runs_only(tmp_path, monkeypatch):
    import experiment.recipe as recipe_mod

    def stages(overrides):
        return {s.name: s for s in Recipe(load_experiment("configs/experiment/tiny.yaml", overrides), tmp_path / "r").stages()}
    off, on = stages([]), stages(["det3d.eval_train=true"])
    det3d = [n for n in off if n.startswith("det3d")]
    assert all(off[n].key_hash != on[n].key_hash for n in det3d)
    assert all(off[n].key_hash == on[n].key_hash for n in off if n not in det3d)
    seen = []
    monkeypatch.setattr(recipe_mod, "run_command", lambda cmd, log, stage, **kw: seen.append([str(c) for c in cmd]))
    for s in (off[det3d[0]], on[det3d[0]]):
        s.run(tmp_path / "f", False)
    assert "--eval-also" not in seen[0]
    i = seen[1].index("--eval-also")
    assert seen[1][i + 1] == "synthetic_train"


def test_the_depth_gate_quantile_reaches_the_command_and_keys_only_off_the_median(tmp_path, monkeypatch):
    import experiment.recipe as recipe_mod

    def stages(overrides):
        return {s.name: s for s in Recipe(load_experiment("configs/experiment/tiny.yaml", overrides), tmp_path / "r").stages()}
    gate = ["paint.seg_depth_gate=4.0"]
    median, low = stages(gate + ["paint.seg_depth_gate_quantile=0.5"]), stages(gate + ["paint.seg_depth_gate_quantile=0.25"])
    assert {n: s.key_hash for n, s in median.items()} == {n: s.key_hash for n, s in stages(gate).items()}
    seg_paint = sorted(n for n in low if n.startswith("paint ") and n != "paint oracle")
    assert seg_paint and all(low[n].key_hash != median[n].key_hash for n in seg_paint)
    seen = []
    monkeypatch.setattr(recipe_mod, "run_command", lambda cmd, log, stage, **kw: seen.append([str(c) for c in cmd]))
    median[seg_paint[0]].run(tmp_path / "f", False)
    low[seg_paint[0]].run(tmp_path / "g", False)
    assert "--seg-depth-gate-quantile" not in seen[0]
    assert seen[2][seen[2].index("--seg-depth-gate-quantile") + 1] == "0.25"


@pytest.mark.parametrize("override,flag,value", [("paint.seg_precision=bf16", "--seg-precision", "bf16"),
                                                 ("paint.seg_cross_class_iou=0.5", "--seg-cross-class-iou", "0.5"),
                                                 ("paint.seg_depth_gate=4.0", "--seg-depth-gate", "4.0"),
                                                 ("paint.seg_ground_height=0.3", "--seg-ground-height", "0.3")])
def test_segmenter_paint_options_reach_the_painting_command_and_the_segmenter_stores_keys_only(
        tmp_path, monkeypatch, override, flag, value):
    """paint.seg_precision, paint.seg_cross_class_iou, paint.seg_depth_gate, paint.seg_ground_height: unset, the paint stages' keys are
    those of earlier runs;
    set, they change the segmenter-painted stores' keys and what follows them (their detectors), and reach
    paint_dataset.py."""
    import experiment.recipe as recipe_mod

    def stages(overrides):
        return {s.name: s for s in Recipe(load_experiment("configs/experiment/tiny.yaml", overrides), tmp_path / "r").stages()}
    off, on = stages([]), stages([override])
    changed = {n for n in off if off[n].key_hash != on[n].key_hash}
    seg_paint = {n for n in off if n.startswith("paint ") and n != "paint oracle"}
    assert seg_paint and seg_paint <= changed
    assert not any(n.startswith(("data", "seg2d")) or n in ("paint oracle",) for n in changed)
    assert all(n.startswith("det3d") for n in changed - seg_paint)
    assert not any(n.startswith("det3d raw") or n.startswith("det3d oracle") for n in changed)
    seen = []
    monkeypatch.setattr(recipe_mod, "run_command", lambda cmd, log, stage, **kw: seen.append([str(c) for c in cmd]))
    name = sorted(seg_paint)[0]
    for s in (off[name], on[name]):
        s.run(tmp_path / "f", False)
    assert not any(flag in cmd for cmd in seen[:2])
    cmd = seen[2]
    assert cmd[cmd.index(flag) + 1] == value
