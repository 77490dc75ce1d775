"""Segmenter checkpoints: state dict + resolved config + git commit (CONVENTIONS "Checkpoints").

Loadable with ``torch.load(..., weights_only=True)``: only tensors, strings, numbers, lists and dicts.
A training checkpoint also holds the optimizer state and the number of finished iterations, which is
all ``--resume`` needs (every random draw is a function of seed and iteration: :mod:`seg2d.schedule`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from scenes.fileio import atomic_path, read_checkpoint
from scenes.provenance import git_commit

from .config import Seg2DConfig
from .config_io import config_from_dict, config_to_dict
from .model import LWSISModel, build_model
from .precision import resolve_dtype

__all__ = ["load_checkpoint", "load_payload", "save_checkpoint"]


def save_checkpoint(
    path: str | Path,
    model: LWSISModel,
    cfg: Seg2DConfig,
    extra: dict[str, Any] | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    iteration: int | None = None,
) -> None:
    """Write atomically (temporary file, then rename) so a crash never leaves a torn checkpoint."""
    commit = git_commit()
    payload: dict[str, Any] = {"state_dict": model.state_dict(), "config": config_to_dict(cfg),
                               "git_commit": commit.sha, "git_dirty": commit.dirty, "extra": dict(extra or {})}
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    if iteration is not None:
        payload["iteration"] = int(iteration)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_payload(path: str | Path, device: str | torch.device = "cpu") -> dict[str, Any]:
    """The checkpoint's payload; a file that is not a seg2d checkpoint is a DataError naming it."""
    return read_checkpoint(path, lambda p: torch.load(p, map_location=device, weights_only=True),
                           "seg2d checkpoint", ("state_dict", "config"))


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[LWSISModel, Seg2DConfig]:
    """The model (eval mode, on ``device``) and the resolved config it was trained with."""
    payload = load_payload(path, device)
    cfg_dict = dict(payload["config"])
    # The weights come from the checkpoint: do not re-read a torchvision file that may not exist here.
    cfg_dict["backbone"] = {**cfg_dict.get("backbone", {}), "pretrained": None}
    cfg = config_from_dict(cfg_dict)
    model = build_model(cfg)
    model.load_state_dict(payload["state_dict"])
    model.set_compute(resolve_dtype(cfg.compute.precision, device), cfg.compute.channels_last)
    return model.to(device).eval(), cfg
