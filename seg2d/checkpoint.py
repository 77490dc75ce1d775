"""Segmenter checkpoints in the shared schema (:mod:`trainbase.checkpoint`, CONVENTIONS "Checkpoints").

This module adds only what is seg2d's: the kind ``"seg2d"``, the resolved :class:`Seg2DConfig` as the
stored config, and building the model back from it. ``step`` is the number of finished iterations (one
optimizer step each), which is all ``--resume`` needs besides the optimizer state (every random draw is a
function of seed and iteration: :mod:`seg2d.schedule`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from scenes.errors import DataError
from scenes.fileio import file_sha256
from trainbase.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

from .config import Seg2DConfig
from .config_io import config_from_dict, config_to_dict
from .model import LWSISModel, build_model
from .precision import resolve_dtype

__all__ = ["KIND", "InitRecord", "init_from_checkpoint", "load_segmenter", "read_segmenter", "save_segmenter",
           "segmenter_from"]

KIND = "seg2d"
# The frozen ImageNet copy that GCR's S_img reads (LWSISModel.guide_trunk): rebuilt from the wheel by every
# model that has one and never trained, so init_from neither needs it in the source nor takes it from there.
GUIDE_PREFIX = "guide_trunk."
_SHOWN = 8  # mismatching keys named per kind in an init_from error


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


@dataclass(frozen=True)
class InitRecord:
    """Where a run's starting weights came from (``train.init_from``): recorded in the run's ``init_from.json``,
    ``train_summary.json`` and in every checkpoint it writes (``extra["init_from"]``)."""

    path: str  # as resolved when the run started
    sha256: str
    step: int  # iterations the source had trained
    variant: str
    git_commit: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _trained(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if not k.startswith(GUIDE_PREFIX)}


def _mismatch(source: dict[str, torch.Tensor], target: dict[str, torch.Tensor]) -> str:
    """'' when every trained tensor of ``target`` has a same-shaped one in ``source`` and nothing is left over."""
    missing = sorted(set(target) - set(source))
    unexpected = sorted(set(source) - set(target))
    shapes = [f"{k} {tuple(source[k].shape)} vs {tuple(target[k].shape)}" for k in sorted(set(source) & set(target))
              if source[k].shape != target[k].shape]
    parts = [f"{what} ({len(keys)}): {', '.join(keys[:_SHOWN])}{', ...' if len(keys) > _SHOWN else ''}"
             for what, keys in (("missing from the checkpoint", missing), ("not in this model", unexpected),
                                ("shape checkpoint vs this model", shapes)) if keys]
    return "; ".join(parts)


def init_from_checkpoint(model: LWSISModel, path: str | Path, device: str | torch.device = "cpu") -> InitRecord:
    """Load the model weights of seg2d checkpoint ``path`` into ``model`` (any optimizer state in it is ignored).

    Every trained tensor must match by name and shape, so a checkpoint of another architecture (trunk, FPN,
    head sizes) is a DataError naming the file and the mismatching keys, never a partial load.
    """
    path = Path(path)
    saved = read_segmenter(path, device)  # a missing file or one that is not a seg2d checkpoint: DataError
    source, target = _trained(saved.model), _trained(model.state_dict())
    problem = _mismatch(source, target)
    if problem:
        raise DataError(path, "model", f"does not fit this model (train.init_from needs the same architecture): "
                                       f"{problem}")
    model.load_state_dict({**model.state_dict(), **source})
    return InitRecord(str(path.resolve()), file_sha256(path), saved.step, str(saved.config.get("variant", "")),
                      saved.git_commit)
