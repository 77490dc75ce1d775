"""Resume helpers (trainbase.resume) and the single-process behaviour of trainbase.distributed."""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import pytest
import torch

from scenes.errors import DataError
from trainbase import distributed
from trainbase.resume import check_same_config, truncate_log


def _write(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_truncate_log_keeps_the_lines_up_to_the_resumed_step(tmp_path):
    log = tmp_path / "log.jsonl"
    rows = [{"step": 1, "loss": 3.0}, {"step": 2, "loss": 2.0}, {"step": 2, "event": "epoch_end"}, {"step": 3, "loss": 1.0}]
    _write(log, rows)
    truncate_log(log, "step", 2)
    assert [json.loads(ln) for ln in log.read_text().splitlines()] == rows[:3]
    truncate_log(log, "step", 0)
    assert log.read_bytes() == b""
    truncate_log(tmp_path / "absent.jsonl", "iteration", 5)  # a fresh run folder: nothing to cut
    assert not (tmp_path / "absent.jsonl").exists()


@pytest.mark.parametrize("text, problem", [("{\"iteration\": 1}\nnot json\n", "not JSON"),
                                           ("{\"iteration\": 1}\n{\"loss\": 1.0}\n", "no integer 'iteration'")])
def test_truncate_log_refuses_a_log_it_cannot_read(tmp_path, text, problem):
    log = tmp_path / "log.jsonl"
    log.write_text(text)
    with pytest.raises(DataError, match=problem) as e:
        truncate_log(log, "iteration", 1)
    assert e.value.path == str(log) and e.value.field == "line 2"
    assert log.read_text() == text  # left as it was


@dataclass(frozen=True)
class _Train:
    lr: float = 0.1
    clip: float = 1.0


@dataclass(frozen=True)
class _Cfg:
    train: _Train = field(default_factory=_Train)


def test_check_same_config_names_the_checkpoint_and_the_sections():
    check_same_config({"train": {"lr": 0.1}}, _Cfg(), "run/ckpt.pt")  # a field newer than the file: its default
    with pytest.raises(DataError, match=r"run/ckpt\.pt: \[config\] the checkpoint was trained with a different "
                                        r"config \(sections \['train'\] differ\)"):
        check_same_config({"train": {"lr": 0.2, "clip": 1.0}}, _Cfg(), "run/ckpt.pt")


def test_distributed_helpers_are_the_identity_in_one_process(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    info = distributed.setup("cpu")
    assert info == distributed.DistInfo() and info.is_main and distributed.world_size() == 1
    t = torch.tensor([2.0, 4.0])
    assert distributed.global_sum(t) is t and distributed.reduce_mean(t) is t
    assert distributed.broadcast_object({"a": 1}) == {"a": 1}
    assert distributed.training_device("cpu", info) == torch.device("cpu")
    distributed.barrier()
    distributed.cleanup()


def test_cuda_without_a_gpu_is_a_config_error(monkeypatch):
    from scenes.config import ConfigError
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match="--device: cuda was asked for but torch sees no CUDA device"):
        distributed.setup("cuda")
    with pytest.raises(ConfigError, match="--device"):
        distributed.training_device("cuda", distributed.DistInfo(local_rank=1))
