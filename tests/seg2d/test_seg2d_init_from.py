"""train.init_from and the shared box stage: a run starts from exactly another run's weights (model only),
records the file's sha256, resumes bit-identically, and refuses a checkpoint of another architecture; the
box stage trains FCOS + the projection term and nothing else (tiny world, 4 iterations)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import seg2d.train
from scenes.errors import DataError
from scenes.fileio import file_sha256
from seg2d.checkpoint import GUIDE_PREFIX, init_from_checkpoint, read_segmenter, save_segmenter
from seg2d.data import DataSource
from seg2d.model import build_model
from seg2d.train import CHECKPOINT, train

from helpers_seg2d import tiny_train_config

VERSION = "v1.0-synthetic"
FCOS_LOSSES = {"loss_fcos_cls", "loss_fcos_loc", "loss_fcos_ctr"}


def _model(variant: str, seed: int, extra: tuple[str, ...] = ()):
    torch.manual_seed(seed)
    return build_model(tiny_train_config(variant, extra))


def _log(run: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "images_per_s"} for r in rows]


def _equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_init_from_loads_exactly_the_source_weights(tmp_path):
    stage = _model("box_stage", seed=1)
    path = tmp_path / "stage.pt"
    save_segmenter(path, stage, tiny_train_config("box_stage"), {"variant": "box_stage"}, iteration=7)
    # lwsis has the frozen ImageNet guide trunk that the stage lacks: it keeps its own, the rest is the stage's.
    target = _model("lwsis", seed=0)
    guide_before = {k: v.clone() for k, v in target.state_dict().items() if k.startswith(GUIDE_PREFIX)}
    assert guide_before and not _equal(stage.state_dict(), {k: v for k, v in target.state_dict().items()
                                                            if not k.startswith(GUIDE_PREFIX)})
    record = init_from_checkpoint(target, path)
    after = target.state_dict()
    assert _equal({k: v for k, v in after.items() if not k.startswith(GUIDE_PREFIX)}, stage.state_dict())
    assert _equal({k: v for k, v in after.items() if k.startswith(GUIDE_PREFIX)}, guide_before)
    assert (record.sha256, record.step, record.variant, record.path) == (
        file_sha256(path), 7, "box_stage", str(path.resolve()))


def test_a_checkpoint_of_another_architecture_is_refused_naming_the_file_and_keys(tmp_path):
    path = tmp_path / "stage.pt"
    save_segmenter(path, _model("box_stage", 1), tiny_train_config("box_stage"), {"variant": "box_stage"})
    wider = _model("boxinst", 0, ("fpn.channels=32",))
    before = {k: v.clone() for k, v in wider.state_dict().items()}
    with pytest.raises(DataError, match=r"stage\.pt: \[model\] .*shape checkpoint vs this model \(\d+\): "
                                        r"fcos\.bbox_pred\.weight \(4, 16, 3, 3\) vs \(4, 32, 3, 3\)"):
        init_from_checkpoint(wider, path)
    assert _equal(wider.state_dict(), before)  # nothing was loaded
    deeper = _model("boxinst", 0, ("fcos.num_convs=3",))
    with pytest.raises(DataError, match=r"missing from the checkpoint \(\d+\): fcos\.\S*tower"):
        init_from_checkpoint(deeper, path)


@pytest.fixture(scope="module")
def box_stage(seg2d_tiny_world, seg2d_label_cache, tmp_path_factory) -> Path:
    """The box stage trained for 4 iterations on the tiny world."""
    out = tmp_path_factory.mktemp("box_stage")
    return train(tiny_train_config("box_stage"), DataSource(seg2d_tiny_world, VERSION, "synthetic_train"), out,
                 cache_dir=seg2d_label_cache, progress=False)


def test_the_box_stage_trains_fcos_and_the_projection_term_only(box_stage):
    cfg = tiny_train_config("box_stage")
    assert not cfg.uses_gt_masks and not cfg.needs_lidar_labels
    model = build_model(cfg)
    assert model.mask_loss.pla is None and model.mask_loss.gcr is None and model.guide_trunk is None
    keys = {k for row in _log(box_stage.parent) for k in row if k.startswith("loss_")}
    assert keys == FCOS_LOSSES | {"loss_prj"}  # no pairwise, PLA, GCR, GT-mask or GT-point term


def test_a_fine_tune_from_the_box_stage_records_its_source_and_resumes_exactly(
        box_stage, seg2d_tiny_world, seg2d_label_cache, tmp_path, monkeypatch):
    src = DataSource(seg2d_tiny_world, VERSION, "synthetic_train")
    cfg = tiny_train_config("boxinst", (f"train.init_from={box_stage}", "train.data_offset=4"))
    drawn: list[int] = []  # the iterations whose batches were drawn: the data stream continues the stage's
    real_plan = seg2d.train.batch_plan
    monkeypatch.setattr(seg2d.train, "batch_plan", lambda seed, it, *a: drawn.append(it) or real_plan(seed, it, *a))
    full = train(cfg, src, tmp_path / "full", cache_dir=seg2d_label_cache, progress=False)
    assert drawn == [4, 5, 6, 7]
    sha = file_sha256(box_stage)
    record = json.loads((tmp_path / "full" / "init_from.json").read_text())
    assert record["sha256"] == sha and record["path"] == str(box_stage.resolve()) and record["step"] == 4
    assert json.loads((tmp_path / "full" / "train_summary.json").read_text())["init_from"] == record
    assert json.loads((tmp_path / "full" / "config.json").read_text())["train"]["init_from"] == str(box_stage)
    assert read_segmenter(full).extra["init_from"] == record and read_segmenter(full).step == 4
    # A fresh schedule: iteration 0's warm-up learning rate, as in a run from scratch.
    assert _log(tmp_path / "full")[0]["lr"] == _log(box_stage.parent)[0]["lr"]
    cut = train(cfg, src, tmp_path / "cut", cache_dir=seg2d_label_cache, progress=False, max_steps=2)
    assert cut.name == CHECKPOINT and read_segmenter(cut).extra["init_from"] == record
    resumed = train(cfg, src, tmp_path / "cut", resume=True, cache_dir=seg2d_label_cache, progress=False)
    assert _equal(read_segmenter(full).model, read_segmenter(resumed).model)
    assert _log(tmp_path / "full") == _log(tmp_path / "cut")
    # A source that now holds other weights (a retrained stage) stops a resume that would mix two starts.
    again = train(cfg, src, tmp_path / "again", cache_dir=seg2d_label_cache, progress=False, max_steps=2)
    moved = tmp_path / "moved_stage.pt"
    box_stage.rename(moved)
    try:
        save_segmenter(box_stage, _model("box_stage", 5), tiny_train_config("box_stage"), {"variant": "box_stage"})
        with pytest.raises(DataError, match=r"changed since .*again started from it"):
            train(cfg, src, tmp_path / "again", resume=True, cache_dir=seg2d_label_cache, progress=False)
    finally:
        moved.replace(box_stage)
    assert read_segmenter(again).step == 2


def test_a_missing_init_checkpoint_fails_before_training(seg2d_tiny_world, tmp_path):
    cfg = tiny_train_config("boxinst", (f"train.init_from={tmp_path / 'nowhere.pt'}",))
    with pytest.raises(DataError, match=r"nowhere\.pt.*train\.init_from.*not found"):
        train(cfg, DataSource(seg2d_tiny_world, VERSION, "synthetic_train"), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
