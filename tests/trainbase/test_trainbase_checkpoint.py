"""The one checkpoint schema (trainbase.checkpoint): a round trip, the two formats written before it (files
built here by hand in exactly the old layouts) read through the same loader, and bad files refused with a
DataError naming the file."""
from __future__ import annotations

import pytest
import torch

from scenes.errors import DataError
from scenes.provenance import Commit
from trainbase.checkpoint import SCHEMA, SCHEMA_VERSION, load_checkpoint, save_checkpoint
from trainbase.resume import training_state

SHA = "0123456789abcdef0123456789abcdef01234567"


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Linear(3, 2)


def _same_state(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_round_trip_of_a_training_checkpoint(tmp_path):
    model = _model()
    opt = torch.optim.SGD(model.parameters(), lr=0.1, momentum=0.9)
    model(torch.ones(1, 3)).sum().backward()
    opt.step()
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1)
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, "det3d", model, {"train": {"lr": 0.1}}, step=7, epoch=2, optimizer=opt, scheduler=sched,
                    extra={"seed": 3}, commit=Commit(SHA, True))
    raw = torch.load(path, weights_only=True)
    assert raw["schema"] == SCHEMA and raw["schema_version"] == SCHEMA_VERSION == 2 and raw["kind"] == "det3d"
    ck = load_checkpoint(path, "det3d")
    assert (ck.step, ck.epoch, ck.extra, ck.config) == (7, 2, {"seed": 3}, {"train": {"lr": 0.1}})
    assert ck.git_commit == SHA and ck.git_dirty is True and ck.commit_label == SHA + "-dirty"
    assert ck.schema_version == 2 and ck.path == path
    assert _same_state(ck.model, model.state_dict())
    restored = torch.optim.SGD(_model().parameters(), lr=0.1, momentum=0.9)
    restored.load_state_dict(training_state(ck, scheduler=True).optimizer)
    assert torch.equal(restored.state_dict()["state"][0]["momentum_buffer"], opt.state_dict()["state"][0]["momentum_buffer"])


def test_old_seg2d_checkpoint_without_a_version_loads(tmp_path):
    """The layout seg2d wrote before schema 2: state_dict, config, git_commit, git_dirty, extra, iteration."""
    model = _model()
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    path = tmp_path / "checkpoint_last.pt"
    torch.save({"state_dict": model.state_dict(), "config": {"variant": "lwsis"}, "git_commit": SHA,
                "git_dirty": False, "extra": {"variant": "lwsis"}, "optimizer": opt.state_dict(), "iteration": 1500},
               path)
    ck = load_checkpoint(path, "seg2d")
    assert (ck.kind, ck.schema_version, ck.step, ck.epoch) == ("seg2d", 0, 1500, None)
    assert ck.config == {"variant": "lwsis"} and ck.extra == {"variant": "lwsis"}
    assert (ck.git_commit, ck.git_dirty) == (SHA, False) and ck.optimizer is not None and ck.scheduler is None
    assert _same_state(ck.model, model.state_dict())
    final = tmp_path / "model_final.pt"   # a final model of that era: no optimizer; iteration may be absent
    torch.save({"state_dict": model.state_dict(), "config": {}, "git_commit": "unknown", "extra": {}}, final)
    ck = load_checkpoint(final, "seg2d")
    assert ck.step == 0 and ck.git_commit == "unknown" and ck.git_dirty is None
    with pytest.raises(DataError, match="holds no optimizer state") as e:
        training_state(ck)
    assert e.value.path == str(final)


def test_old_det3d_format_1_loads(tmp_path):
    """det3d's format 1: model, epoch, step, config, git_commit label, optimizer/scheduler, extras on top."""
    model = _model()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=1e-2, total_steps=10)
    path = tmp_path / "checkpoint.pt"
    torch.save({"format": 1, "model": model.state_dict(), "epoch": 3, "step": 12, "config": {"train": {}},
                "git_commit": SHA + "-dirty", "seed": 0, "world_size": 2, "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict()}, path)
    ck = load_checkpoint(path, "det3d")
    assert (ck.kind, ck.schema_version, ck.epoch, ck.step) == ("det3d", 1, 3, 12)
    assert (ck.git_commit, ck.git_dirty, ck.commit_label) == (SHA, True, SHA + "-dirty")
    assert ck.extra == {"seed": 0, "world_size": 2}
    assert training_state(ck, scheduler=True).scheduler["total_steps"] == 10
    assert _same_state(ck.model, model.state_dict())


def test_a_checkpoint_of_the_other_kind_names_the_file(tmp_path):
    path = tmp_path / "model.pt"
    save_checkpoint(path, "det3d", _model(), {}, step=1, commit=Commit(SHA, False))
    with pytest.raises(DataError, match="this is a det3d checkpoint; expected a seg2d checkpoint") as e:
        load_checkpoint(path, "seg2d")
    assert e.value.path == str(path)
    old_seg2d = tmp_path / "seg.pt"
    torch.save({"state_dict": {}, "config": {}}, old_seg2d)
    with pytest.raises(DataError, match="this is a seg2d checkpoint; expected a det3d checkpoint"):
        load_checkpoint(old_seg2d, "det3d")


@pytest.mark.parametrize("payload, field, message", [
    ({"schema": SCHEMA, "schema_version": 3, "kind": "seg2d"}, "schema_version", "checkpoint schema 3; this code reads schema 2"),
    ({"schema": "someone-else", "schema_version": 2}, "schema", "not a seg2d checkpoint: schema 'someone-else'"),
    ({"schema": SCHEMA, "schema_version": 2, "kind": "seg2d", "model": {}}, "checkpoint", r"lacks \['config', 'step'\]"),
    ({"format": 2, "model": {}, "config": {}}, "format", "unknown det3d checkpoint format 2"),
    ({"format": 1, "model": {}, "config": {}}, "checkpoint", r"lacks \['epoch', 'step'\]"),
    ({"weights": torch.zeros(1)}, "checkpoint", r"none of the keys 'schema_version'.*its keys are \['weights'\]"),
])
def test_unknown_or_incomplete_payloads(tmp_path, payload, field, message):
    path = tmp_path / "bad.pt"
    torch.save(payload, path)
    with pytest.raises(DataError, match=message) as e:
        load_checkpoint(path, "seg2d")
    assert e.value.path == str(path) and e.value.field == field


def test_files_torch_cannot_read_safely(tmp_path):
    torn = tmp_path / "torn.pt"
    torn.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(DataError, match="not a valid seg2d checkpoint") as e:
        load_checkpoint(torn, "seg2d")
    assert e.value.path == str(torn) and e.value.__cause__ is None
    with pytest.raises(DataError, match="det3d checkpoint not found"):
        load_checkpoint(tmp_path / "missing.pt", "det3d")
    with pytest.raises(ValueError, match="kind must be one of"):
        save_checkpoint(tmp_path / "x.pt", "yolo", _model(), {}, step=0)
