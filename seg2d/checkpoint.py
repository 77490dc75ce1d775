"""Segmenter checkpoints in the shared schema (:mod:`trainbase.checkpoint`, CONVENTIONS "Checkpoints").

This module adds only what is seg2d's: the kind ``"seg2d"``, the resolved :class:`Seg2DConfig` as the
stored config, and building the model back from it. ``step`` is the number of finished iterations (one
optimizer step each), which is all ``--resume`` needs besides the optimizer state (every random draw is a
function of seed and iteration: :mod:`seg2d.schedule`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from trainbase.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

from .config import Seg2DConfig
from .config_io import config_from_dict, config_to_dict
from .model import LWSISModel, build_model
from .precision import resolve_dtype

__all__ = ["KIND", "load_segmenter", "read_segmenter", "save_segmenter", "segmenter_from"]

KIND = "seg2d"


def save_segmenter(path: str | Path, model: LWSISModel, cfg: Seg2DConfig, extra: dict[str, Any] | None = None,
                   optimizer: torch.optim.Optimizer | None = None, iteration: int = 0) -> None:
    """Atomic (temporary file, then rename), so a crash never leaves a torn checkpoint."""
    save_checkpoint(path, KIND, model, config_to_dict(cfg), step=iteration, optimizer=optimizer, extra=extra)


def read_segmenter(path: str | Path, device: str | torch.device = "cpu") -> Checkpoint:
    """The checkpoint (any schema version); a file that is not a seg2d checkpoint is a DataError naming it."""
    return load_checkpoint(path, KIND, device)


def segmenter_from(ckpt: Checkpoint, device: str | torch.device = "cpu") -> tuple[LWSISModel, Seg2DConfig]:
    """The model of a loaded checkpoint (eval mode, on ``device``) and the resolved config it was trained with."""
    cfg_dict = dict(ckpt.config)
    # The weights come from the checkpoint: do not re-read a torchvision file that may not exist here.
    cfg_dict["backbone"] = {**cfg_dict.get("backbone", {}), "pretrained": None}
    cfg = config_from_dict(cfg_dict)
    model = build_model(cfg)
    model.load_state_dict(ckpt.model)
    model.set_compute(resolve_dtype(cfg.compute.precision, device), cfg.compute.channels_last)
    return model.to(device).eval(), cfg


def load_segmenter(path: str | Path, device: str | torch.device = "cpu") -> tuple[LWSISModel, Seg2DConfig]:
    """The model (eval mode, on ``device``) and config of the seg2d checkpoint at ``path``."""
    return segmenter_from(read_segmenter(path, device), device)
