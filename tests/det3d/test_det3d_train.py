"""Training: exact resume after a stop, DDP over 2 CPU processes equal to 1 process, checkpoints
loadable with weights_only=True, and the train script end to end (with painted input)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from det3d.config import config_from_dict
from det3d.pipeline import DataSpec, train_detector
from scenes.errors import DataError
from det3d_testlib import SMALL_CFG, write_box_world

REPO = Path(__file__).resolve().parents[2]
VERSION = "v1.0-fixture"
TRAIN_CFG = {**SMALL_CFG, "augment": {"gt_sampling": True, "gt_sample_counts": {"car": 3, "pedestrian": 3}},
             "train": {**SMALL_CFG["train"], "epochs": 3, "batch_size": 2, "num_workers": 0}}


@pytest.fixture(scope="module")
def box_world(tmp_path_factory):
    return write_box_world(tmp_path_factory.mktemp("det3d_world") / "data", VERSION, seed=0, samples_per_scene=4)


def _weights(path):
    state = torch.load(path, map_location="cpu", weights_only=True)
    return state, state["model"]


def test_resume_after_stop_is_exact(box_world, tmp_path):
    spec = DataSpec(str(box_world), VERSION, "fixture_train")
    # bit-exact needs the same intra-op thread count (float reductions split by thread): pin it to 1
    full = train_detector(config_from_dict(TRAIN_CFG), spec, tmp_path / "full", threads=1)
    assert full.finished and full.steps == 3 * 2
    # the interrupted run uses a data worker: the data must not depend on where it is produced
    cfg_w = config_from_dict({**TRAIN_CFG, "train": {**TRAIN_CFG["train"], "num_workers": 1}})
    part = train_detector(cfg_w, spec, tmp_path / "part", stop_after_epoch=1, threads=1)
    assert not part.finished and part.epochs_done == 1 and not (tmp_path / "part" / "model.pt").exists()
    state, _ = _weights(tmp_path / "part" / "checkpoint.pt")
    assert state["epoch"] == 1 and state["step"] == 2 and state["git_commit"]
    resumed = train_detector(cfg_w, spec, tmp_path / "part", resume=True, threads=1)
    assert resumed.finished and resumed.steps == 6
    a, b = _weights(tmp_path / "full" / "model.pt")[1], _weights(tmp_path / "part" / "model.pt")[1]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # config stored resolved, GT database built from the training split
    meta = json.loads((tmp_path / "full" / "gt_database" / "meta.json").read_text())
    assert meta["split"] == "fixture_train" and meta["objects"] > 0
    logged = [json.loads(ln) for ln in (tmp_path / "part" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in logged if "loss" in r] == [1, 2, 3, 4, 5, 6]
    # a different seed really changes the result (the test above could not pass by accident)
    other = train_detector(config_from_dict({**TRAIN_CFG, "train": {**TRAIN_CFG["train"], "seed": 1}}), spec,
                           tmp_path / "other", threads=1)
    c = _weights(tmp_path / "other" / "model.pt")[1]
    assert any(not torch.equal(a[k], c[k]) for k in a if a[k].is_floating_point())


def test_resume_checks_the_config_but_accepts_a_checkpoint_older_than_a_field(box_world, tmp_path):
    spec = DataSpec(str(box_world), VERSION, "fixture_train")
    cfg = config_from_dict(TRAIN_CFG)
    train_detector(cfg, spec, tmp_path / "run", stop_after_epoch=1, threads=1)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    other = config_from_dict({**TRAIN_CFG, "train": {**TRAIN_CFG["train"], "lr_max": 0.002}})
    with pytest.raises(DataError, match=r"checkpoint\.pt.*different config.*\['train'\]"):
        train_detector(other, spec, tmp_path / "run", resume=True, threads=1)
    # A checkpoint written before `train.grad_clip` existed resumes: the field takes its default.
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    del state["config"]["train"]["grad_clip"]
    torch.save(state, ckpt)
    resumed = train_detector(cfg, spec, tmp_path / "run", resume=True, threads=1)
    assert resumed.finished and resumed.steps == 6


def _run_script(args, nproc=1, env_extra=None):
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(env_extra or {})}
    base = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"] if nproc > 1 \
        else [sys.executable]
    r = subprocess.run(base + [str(REPO / "scripts" / "train_det3d.py"), *args], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


def test_ddp_two_processes_equal_one_process(box_world, tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({**TRAIN_CFG, "train": {**TRAIN_CFG["train"], "epochs": 2}}))
    common = ["--config", str(cfg), "--data", str(box_world), "--version", VERSION,
              "--train-split", "fixture_train", "--val-split", "fixture_val", "--no-eval"]
    _run_script(common + ["--out", str(tmp_path / "one")])
    _run_script(common + ["--out", str(tmp_path / "two")], nproc=2)
    s1, w1 = _weights(tmp_path / "one" / "model.pt")
    s2, w2 = _weights(tmp_path / "two" / "model.pt")
    assert json.loads((tmp_path / "two" / "run.json").read_text())["world_size"] == 2
    log1 = [json.loads(x) for x in (tmp_path / "one" / "log.jsonl").read_text().splitlines()]
    log2 = [json.loads(x) for x in (tmp_path / "two" / "log.jsonl").read_text().splitlines()]
    r1 = [(r["loss"], r["grad_norm"]) for r in log1 if "loss" in r]
    r2 = [(r["loss"], r["grad_norm"]) for r in log2 if "loss" in r]
    assert len(r1) == len(r2) == 4
    # Step 1 sees identical weights: loss and gradient norm agree to float rounding (per-process
    # BatchNorm statistics or per-process loss normalisation would be off by ~2% here).
    np.testing.assert_allclose(r1[0], r2[0], rtol=1e-5)
    # Later steps agree to the drift that float summation order (batch of 2 vs 2 x 1) leaves after
    # AdamW, whose first steps move every weight by ~lr whatever its gradient's size.
    np.testing.assert_allclose([r[0] for r in r1], [r[0] for r in r2], rtol=1e-3)
    np.testing.assert_allclose([r[1] for r in r1], [r[1] for r in r2], rtol=2e-2)
    diff = torch.cat([(w1[k].double() - w2[k].double()).abs().flatten() for k in w1
                      if w1[k].is_floating_point() and "running" not in k])
    assert float(diff.median()) < 1e-5 and float(diff.max()) < 4 * 1e-3, (float(diff.median()), float(diff.max()))


def _as_format_1(path: Path) -> None:
    """Rewrite a training checkpoint in det3d's format 1 (before trainbase's schema): extras at the top level,
    the commit as a label with -dirty appended."""
    s = torch.load(path, weights_only=True)
    torch.save({"format": 1, "model": s["model"], "epoch": s["epoch"], "step": s["step"], "config": s["config"],
                "git_commit": s["git_commit"] + ("-dirty" if s["git_dirty"] else ""), **s["extra"],
                "optimizer": s["optimizer"], "scheduler": s["scheduler"]}, path)


def test_a_format_1_checkpoint_resumes_exactly(box_world, tmp_path):
    from det3d.train import read_detector
    spec = DataSpec(str(box_world), VERSION, "fixture_train")
    cfg = config_from_dict({**TRAIN_CFG, "train": {**TRAIN_CFG["train"], "epochs": 2}})
    train_detector(cfg, spec, tmp_path / "full", threads=1)
    train_detector(cfg, spec, tmp_path / "part", stop_after_epoch=1, threads=1)
    _as_format_1(tmp_path / "part" / "checkpoint.pt")
    old = read_detector(tmp_path / "part" / "checkpoint.pt")
    assert (old.schema_version, old.epoch, old.extra["world_size"]) == (1, 1, 1)
    resumed = train_detector(cfg, spec, tmp_path / "part", resume=True, threads=1)
    assert resumed.finished
    a, b = _weights(tmp_path / "full" / "model.pt")[1], _weights(tmp_path / "part" / "model.pt")[1]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
