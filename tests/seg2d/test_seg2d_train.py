"""Training: checkpoints + resume reproduce an uninterrupted run; 2-process DDP reproduces 1 process."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from seg2d.checkpoint import load_segmenter, read_segmenter
from seg2d.data import DataSource
from seg2d.schedule import batch_plan, lr_at
from seg2d.train import CHECKPOINT, train
from seg2d.train_config import TrainConfig

from helpers_seg2d import CONFIGS, TINY, TINY_TRAIN, tiny_train_config

REPO = Path(__file__).resolve().parents[2]
VERSION = "v1.0-synthetic"


def _state(path):
    return read_segmenter(path).model


def _log(run: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "images_per_s"} for r in rows]


def test_batch_plan_and_lr_are_functions_of_seed_and_iteration():
    a = batch_plan(3, 7, 18, 4, 0.5)
    b = batch_plan(3, 7, 18, 4, 0.5)
    assert a.indices == b.indices and a.flips == b.flips
    assert torch.equal(torch.rand(5, generator=a.generators[1]), torch.rand(5, generator=b.generators[1]))
    # Workers split the global batch into contiguous slices.
    halves = [batch_plan(3, 7, 18, 4, 0.5, rank=r, world_size=2) for r in (0, 1)]
    assert halves[0].indices + halves[1].indices == a.indices
    assert torch.equal(torch.rand(5, generator=halves[1].generators[0]), torch.rand(5, generator=batch_plan(
        3, 7, 18, 4, 0.5).generators[2]))
    # An epoch visits every image once.
    seen = sum((batch_plan(0, it, 18, 3, 0.5).indices for it in range(6)), [])
    assert sorted(seen) == list(range(18))
    cfg = TrainConfig(iterations=100, warmup_iters=10, lr=0.1, warmup_factor=0.01)
    assert lr_at(cfg, 0) == pytest.approx(0.001) and lr_at(cfg, 10) < 0.1 and lr_at(cfg, 99) < 0.01
    step = TrainConfig(iterations=100, warmup_iters=0, lr=0.1, schedule="step", steps=(50, 80), gamma=0.1)
    assert [lr_at(step, i) for i in (0, 50, 80)] == pytest.approx([0.1, 0.01, 0.001])


def test_resume_after_a_stop_gives_the_uninterrupted_result(seg2d_tiny_world, seg2d_label_cache, tmp_path):
    cfg = tiny_train_config("lwsis")  # 4 iterations, checkpoints every 2
    src = DataSource(seg2d_tiny_world, VERSION, "synthetic_train")
    full = train(cfg, src, tmp_path / "full", cache_dir=seg2d_label_cache, progress=False)
    ckpt = train(cfg, src, tmp_path / "cut", cache_dir=seg2d_label_cache, progress=False, max_steps=2)
    assert ckpt.name == CHECKPOINT and read_segmenter(ckpt).step == 2
    with pytest.raises(FileExistsError):
        train(cfg, src, tmp_path / "cut", cache_dir=seg2d_label_cache, progress=False)
    resumed = train(cfg, src, tmp_path / "cut", resume=True, cache_dir=seg2d_label_cache, progress=False)
    a, b = _state(full), _state(resumed)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert _log(tmp_path / "full") == _log(tmp_path / "cut")
    # A different seed trains to different weights: the equality above is not vacuous.
    other = train(tiny_train_config("lwsis", ("train.seed=1",)), src, tmp_path / "other", cache_dir=seg2d_label_cache,
                  progress=False)
    c = _state(other)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    train(tiny_train_config("lwsis", ("train.lr=0.01",)), src, tmp_path / "other2", cache_dir=seg2d_label_cache,
          progress=False, max_steps=2)
    with pytest.raises(ValueError, match=r"different config \(sections \['train'\]"):
        train(tiny_train_config("lwsis", ("train.lr=0.02",)), src, tmp_path / "other2", resume=True,
              cache_dir=seg2d_label_cache, progress=False)
    # A checkpoint written before `gcr.pair_term` existed still resumes: the field takes its default.
    ckpt = tmp_path / "other2" / CHECKPOINT
    payload = torch.load(ckpt, weights_only=True)
    del payload["config"]["gcr"]["pair_term"]
    torch.save(payload, ckpt)
    train(tiny_train_config("lwsis", ("train.lr=0.01",)), src, tmp_path / "other2", resume=True,
          cache_dir=seg2d_label_cache, progress=False, max_steps=1)
    assert read_segmenter(ckpt).step == 3
    model, loaded = load_segmenter(resumed)
    assert loaded == cfg and not model.training


def test_two_process_ddp_equals_one_process_on_the_same_global_batch(seg2d_tiny_world, seg2d_label_cache, tmp_path):
    """torchrun with 2 gloo workers x 1 image == 1 process x 2 images (SGD, 2 iterations)."""
    sets = [*TINY, *TINY_TRAIN, "train.iterations=2", "train.optimizer=sgd", "train.lr=0.05"]
    args = ["--config", str(CONFIGS / "boxinst_pla.yaml"), "--data", str(seg2d_tiny_world), "--version", VERSION,
            "--split", "synthetic_train", "--cache", str(seg2d_label_cache), "--quiet", "--threads", "1"]
    for s in sets:
        args += ["--set", s]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    script = str(REPO / "scripts" / "train_seg2d.py")
    single = subprocess.run([sys.executable, script, *args, "--out", str(tmp_path / "single")], env=env,
                            capture_output=True, text=True, timeout=300)
    assert single.returncode == 0, single.stderr[-3000:]
    ddp = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1",
                          "--nproc_per_node", "2", script, *args, "--out", str(tmp_path / "ddp")], env=env,
                         capture_output=True, text=True, timeout=300)
    assert ddp.returncode == 0, ddp.stderr[-3000:]
    summary = json.loads((tmp_path / "ddp" / "train_summary.json").read_text())
    assert summary["world_size"] == 2
    a, b = _state(tmp_path / "single" / "model_final.pt"), _state(tmp_path / "ddp" / "model_final.pt")
    torch.manual_seed(0)
    from seg2d.model import build_model

    init = build_model(tiny_train_config("boxinst_pla", ("train.optimizer=sgd",))).state_dict()
    moved = max((a[k].float() - init[k].float()).abs().max().item() for k in a)
    diff = max((a[k].float() - b[k].float()).abs().max().item() for k in a)
    assert moved > 1e-3 and diff < 1e-3 * moved, (moved, diff)
    # The logged losses are the global-batch means in both runs.
    la, lb = _log(tmp_path / "single"), _log(tmp_path / "ddp")
    assert [r["iteration"] for r in la] == [r["iteration"] for r in lb]
    for ra, rb in zip(la, lb):
        assert ra["loss"] == pytest.approx(rb["loss"], rel=1e-4)


def test_two_same_seed_trainings_with_two_threads_are_bit_identical(seg2d_tiny_world, seg2d_label_cache, tmp_path):
    """30 iterations with 2 intra-op threads, twice: identical checkpoints and logs. Before seg2d.layers.gather_rows,
    the backward of mask_feats[im_inds] (an index_put with repeated indices) made runs drift apart by iteration 5."""
    cfg = tiny_train_config("lwsis", ("train.iterations=30", "train.checkpoint_interval=30", "train.log_interval=1"))
    src = DataSource(seg2d_tiny_world, VERSION, "synthetic_train")
    torch.set_num_threads(2)  # the seg2d conftest restores the single thread afterwards
    runs = [train(cfg, src, tmp_path / f"run{r}", cache_dir=seg2d_label_cache, progress=False) for r in range(2)]
    a, b = _state(runs[0]), _state(runs[1])
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert _log(tmp_path / "run0") == _log(tmp_path / "run1") and len(_log(tmp_path / "run0")) == 30


def _as_pre_schema_checkpoint(path: Path) -> None:
    """Rewrite a training checkpoint in the layout seg2d wrote before trainbase's schema (no version), its
    config spelling the input scale train.image_scale, as it did before the scale moved to input.scale."""
    p = torch.load(path, weights_only=True)
    config = {k: dict(v) if isinstance(v, dict) else v for k, v in p["config"].items()}
    config["train"]["image_scale"] = config.pop("input")["scale"]
    torch.save({"state_dict": p["model"], "config": config, "git_commit": p["git_commit"],
                "git_dirty": p["git_dirty"], "extra": p["extra"], "optimizer": p["optimizer"],
                "iteration": p["step"]}, path)


def test_a_checkpoint_from_before_the_shared_schema_resumes_exactly(seg2d_tiny_world, seg2d_label_cache, tmp_path):
    cfg = tiny_train_config("boxinst_pla")
    src = DataSource(seg2d_tiny_world, VERSION, "synthetic_train")
    full = train(cfg, src, tmp_path / "full", cache_dir=seg2d_label_cache, progress=False)
    ckpt = train(cfg, src, tmp_path / "cut", cache_dir=seg2d_label_cache, progress=False, max_steps=2)
    _as_pre_schema_checkpoint(ckpt)
    old = read_segmenter(ckpt)
    assert old.schema_version == 0 and old.step == 2 and "input" not in old.config
    assert old.config["train"]["image_scale"] == cfg.input.scale == 0.5
    resumed = train(cfg, src, tmp_path / "cut", resume=True, cache_dir=seg2d_label_cache, progress=False)
    a, b = _state(full), _state(resumed)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    new = read_segmenter(ckpt)   # the next checkpoint is written in the current schema and spelling
    assert new.schema_version == 2 and new.config["input"] == {"scale": 0.5} and "image_scale" not in new.config["train"]
