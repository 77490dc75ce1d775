"""The checkpoint formats written before schema 2, mapped onto it (read only; files are never rewritten).

- seg2d, unversioned: ``state_dict``, ``config``, ``git_commit`` (sha), ``git_dirty``, ``extra`` and, for
  training checkpoints, ``optimizer`` and ``iteration`` (one optimizer step per iteration).
- det3d ``format`` 1: ``model``, ``config``, ``epoch``, ``step``, ``git_commit`` (sha, ``-dirty`` appended
  for a dirty checkout), ``optimizer`` / ``scheduler``, and its extras (``seed``, ``world_size``,
  ``train_split``) at the top level.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from scenes.errors import DataError

__all__ = ["upgrade_det3d_format1", "upgrade_seg2d_unversioned"]

_DET3D_KEYS = {"format", "model", "config", "epoch", "step", "git_commit", "optimizer", "scheduler"}


def _require(path: Path, payload: dict, keys: tuple[str, ...], what: str) -> None:
    missing = [k for k in keys if k not in payload]
    if missing:
        raise DataError(path, "checkpoint", f"lacks {missing}; a {what} holds {list(keys)}")


def upgrade_seg2d_unversioned(path: Path, payload: dict) -> dict[str, Any]:
    _require(path, payload, ("state_dict", "config"), "seg2d checkpoint from before schema versions")
    return {"kind": "seg2d", "schema_version": 0, "model": payload["state_dict"], "config": payload["config"],
            "step": int(payload.get("iteration", 0)), "epoch": None, "git_commit": payload.get("git_commit"),
            "git_dirty": payload.get("git_dirty"), "optimizer": payload.get("optimizer"),
            "extra": dict(payload.get("extra") or {})}


def upgrade_det3d_format1(path: Path, payload: dict) -> dict[str, Any]:
    if payload["format"] != 1:
        raise DataError(path, "format", f"unknown det3d checkpoint format {payload['format']!r} (only 1 predates "
                                        "schema versions)")
    _require(path, payload, ("format", "model", "config", "epoch", "step"), "det3d checkpoint of format 1")
    label = str(payload.get("git_commit") or "unknown")
    sha = label.removesuffix("-dirty")
    dirty = None if sha == "unknown" else label.endswith("-dirty")
    return {"kind": "det3d", "schema_version": 1, "model": payload["model"], "config": payload["config"],
            "step": int(payload["step"]), "epoch": int(payload["epoch"]), "git_commit": sha, "git_dirty": dirty,
            "optimizer": payload.get("optimizer"), "scheduler": payload.get("scheduler"),
            "extra": {k: v for k, v in payload.items() if k not in _DET3D_KEYS}}
