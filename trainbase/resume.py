"""Resuming a training run: the config check and the scalar log, shared by seg2d and det3d.

A resumed run restarts from its checkpoint's step and logs the steps after it again, so the JSONL log is cut
back to that step first; the result is the log an uninterrupted run would have written.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from scenes.config import config_diff
from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes

from .checkpoint import Checkpoint

__all__ = ["check_same_config", "training_state", "truncate_log"]


def check_same_config(saved: Mapping[str, Any], cfg: Any, path: str | Path) -> None:
    """Refuse to resume checkpoint ``path`` (whose resolved config is ``saved``) under a different ``cfg``.

    A field added to the code after the checkpoint was written takes its default (``config_diff``)."""
    diff = config_diff(saved, cfg)
    if diff:
        raise DataError(path, "config", f"the checkpoint was trained with a different config (sections {diff} "
                                        "differ); use a new --out or the same config")


def training_state(ckpt: Checkpoint, scheduler: bool = False) -> Checkpoint:
    """``ckpt`` itself, once it is known to hold the optimizer (and, with ``scheduler``, the scheduler) state
    that resuming needs: a final model file has none, which is a DataError naming it, not a KeyError."""
    missing = [k for k, need in (("optimizer", True), ("scheduler", scheduler)) if need and getattr(ckpt, k) is None]
    if missing:
        raise DataError(ckpt.path, "checkpoint", f"holds no {' or '.join(missing)} state: a final model, not a "
                                                 "training checkpoint that --resume can continue")
    return ckpt


def truncate_log(path: str | Path, key: str, upto: int) -> None:
    """Keep the lines of JSONL log ``path`` whose counter ``key`` is <= ``upto`` (atomically; no file: no-op).

    A line that is not a JSON object holding ``key`` is a DataError naming the file and line: cutting a
    log we cannot read would silently drop its history."""
    path = Path(path)
    if not path.is_file():
        return
    keep = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        if _counter(path, number, line, key) <= upto:
            keep.append(line + "\n")
    atomic_write_bytes(path, "".join(keep).encode())


def _counter(path: Path, number: int, line: str, key: str) -> int:
    try:
        row = json.loads(line)
    except json.JSONDecodeError as e:
        raise DataError(path, f"line {number}", f"not JSON ({e.msg}); cannot cut the log back for --resume") from None
    if not isinstance(row, dict) or not isinstance(row.get(key), int):
        raise DataError(path, f"line {number}", f"has no integer {key!r}; cannot cut the log back for --resume")
    return row[key]
