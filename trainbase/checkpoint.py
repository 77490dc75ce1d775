"""One checkpoint schema for seg2d and det3d, and its one loader (CONVENTIONS "Checkpoints").

A checkpoint is a ``torch.save`` dict of tensors, numbers, strings, lists and dicts, read back with
``torch.load(..., weights_only=True)`` only: a file that is not ours is a DataError naming it, and nothing in
it runs. Schema version 2 (this module) holds::

    schema "lidarpaint-checkpoint", schema_version 2, kind "seg2d" | "det3d",
    model (state dict), config (resolved, plain data), step (optimizer steps done), epoch (det3d) or None,
    git_commit, git_dirty, extra (dict), and for training checkpoints optimizer / scheduler states.

The loader also reads the two formats written before it (:mod:`trainbase.legacy`), so every checkpoint under
``runs/`` keeps loading; it never rewrites them.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import torch

from scenes.errors import DataError
from scenes.fileio import atomic_path
from scenes.provenance import Commit, git_commit

from .legacy import upgrade_det3d_format1, upgrade_seg2d_unversioned

__all__ = ["KINDS", "SCHEMA", "SCHEMA_VERSION", "Checkpoint", "load_checkpoint", "save_checkpoint"]

SCHEMA = "lidarpaint-checkpoint"
SCHEMA_VERSION = 2   # 1 was det3d's {"format": 1, ...}; seg2d's checkpoints carried no version
KINDS = ("seg2d", "det3d")
_REQUIRED = ("kind", "model", "config", "step")
_SAFE = "a torch.save file of tensors, numbers, strings, lists and dicts, read with weights_only=True " \
        "(nothing in the file was run)"


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint; ``schema_version`` is the version the file was written with (0: seg2d before
    versions, 1: det3d format 1, 2: this schema)."""

    path: Path
    kind: str
    model: dict[str, torch.Tensor]
    config: dict[str, Any]
    step: int
    epoch: int | None = None
    git_commit: str = "unknown"
    git_dirty: bool | None = None
    optimizer: dict[str, Any] | None = None
    scheduler: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    @property
    def commit_label(self) -> str:
        """The commit with ``-dirty`` when the checkout had uncommitted changes (det3d's record)."""
        return Commit(self.git_commit, self.git_dirty).label


def save_checkpoint(path: str | Path, kind: str, model: torch.nn.Module, config: Mapping[str, Any], *,
                    step: int, epoch: int | None = None, optimizer: torch.optim.Optimizer | None = None,
                    scheduler: Any = None, extra: Mapping[str, Any] | None = None,
                    commit: Commit | None = None) -> None:
    """Write a schema-2 checkpoint atomically (temporary file, then rename): a crash never leaves a torn one.

    ``config`` is the resolved config as plain data; ``commit`` defaults to this checkout's."""
    if kind not in KINDS:
        raise ValueError(f"checkpoint kind must be one of {KINDS}, got {kind!r}")
    commit = commit or git_commit()
    payload: dict[str, Any] = {
        "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "kind": kind, "model": model.state_dict(),
        "config": dict(config), "step": int(step), "epoch": None if epoch is None else int(epoch),
        "git_commit": commit.sha, "git_dirty": commit.dirty, "extra": dict(extra or {})}
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    if scheduler is not None:
        payload["scheduler"] = scheduler.state_dict()
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | Path, kind: str, device: str | torch.device = "cpu") -> Checkpoint:
    """The ``kind`` checkpoint at ``path`` (any schema version), tensors on ``device``.

    A missing file, a file torch cannot read safely, a payload of another program, a checkpoint of the other
    kind or of a newer schema: each is a DataError naming the file and saying what was expected."""
    path = Path(path)
    what = f"{kind} checkpoint"
    payload = _read(path, what, device)
    if "schema_version" in payload:
        payload = _current(path, payload, what)
    elif "format" in payload:
        payload = upgrade_det3d_format1(path, payload)
    elif "state_dict" in payload:
        payload = upgrade_seg2d_unversioned(path, payload)
    else:
        raise DataError(path, "checkpoint", f"not a {what}: it has none of the keys 'schema_version' (schema "
                                            f"{SCHEMA_VERSION}), 'format' (det3d format 1) or 'state_dict' (seg2d "
                                            f"before schema versions); its keys are {sorted(map(str, payload))[:8]}")
    if payload["kind"] != kind:
        raise DataError(path, "kind", f"this is a {payload['kind']} checkpoint; expected a {what}")
    return _checkpoint(path, payload)


def _read(path: Path, what: str, device: str | torch.device) -> dict:
    """``torch.load(weights_only=True)``; whatever it raises for a file that is not ours (pickled code, a torn
    zip, a text file) becomes a DataError naming the path, with no retry by a loader that would run code."""
    if not path.is_file():
        raise DataError(path, "checkpoint", f"{what} not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch warns about pickle protocols before failing anyway
            payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # noqa: BLE001  (any failure of the loader means "not our checkpoint")
        raise DataError(path, "checkpoint", f"not a valid {what} ({_loader_reason(e)}); expected {_SAFE}") from None
    if not isinstance(payload, dict):
        raise DataError(path, "checkpoint", f"holds a {type(payload).__name__}; expected a dict, {_SAFE}")
    return payload


def _loader_reason(err: Exception) -> str:
    """One line of what the loader said, without torch's advice to load the file unsafely."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    line = next((ln for ln in lines if "GLOBAL" in ln or "Unsupported" in ln), lines[0] if lines else "")
    return f"{type(err).__name__}: {line.split('. ')[0][:160]}"


def _current(path: Path, payload: dict, what: str) -> dict:
    version = payload["schema_version"]
    if payload.get("schema") != SCHEMA or not isinstance(version, int):
        raise DataError(path, "schema", f"not a {what}: schema {payload.get('schema')!r} version {version!r}")
    if version > SCHEMA_VERSION:
        raise DataError(path, "schema_version", f"written with checkpoint schema {version}; this code reads "
                                                f"schema {SCHEMA_VERSION} and older (update the checkout)")
    missing = [k for k in _REQUIRED if k not in payload]
    if missing:
        raise DataError(path, "checkpoint", f"lacks {missing}; a {what} of schema {version} holds {list(_REQUIRED)}")
    return payload


def _checkpoint(path: Path, p: dict) -> Checkpoint:
    return Checkpoint(path=path, kind=p["kind"], model=p["model"], config=p["config"], step=int(p["step"]),
                      epoch=None if p.get("epoch") is None else int(p["epoch"]),
                      git_commit=p.get("git_commit") or "unknown", git_dirty=p.get("git_dirty"),
                      optimizer=p.get("optimizer"), scheduler=p.get("scheduler"), extra=dict(p.get("extra") or {}),
                      schema_version=int(p.get("schema_version", SCHEMA_VERSION)))
