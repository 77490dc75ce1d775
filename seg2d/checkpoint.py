"""Segmenter checkpoints: state dict + resolved config + git commit (CONVENTIONS "Checkpoints").

Loadable with ``torch.load(..., weights_only=True)``: only tensors, strings, numbers, lists and dicts.
"""
from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import torch

from .config import Seg2DConfig
from .config_io import config_from_dict, config_to_dict
from .model import LWSISModel, build_model

__all__ = ["git_commit", "load_checkpoint", "save_checkpoint"]


def git_commit(cwd: str | Path | None = None) -> str:
    """HEAD of the repository containing this package, or "unknown" outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd or Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=10, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_checkpoint(path: str | Path, model: LWSISModel, cfg: Seg2DConfig, extra: dict[str, Any] | None = None) -> None:
    """Write atomically (temporary file, then rename) so a crash never leaves a torn checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"state_dict": model.state_dict(), "config": config_to_dict(cfg), "git_commit": git_commit(),
               "extra": dict(extra or {})}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[LWSISModel, Seg2DConfig]:
    payload = torch.load(path, map_location=device, weights_only=True)
    cfg_dict = dict(payload["config"])
    # The weights come from the checkpoint: do not re-read a torchvision file that may not exist here.
    cfg_dict["backbone"] = {**cfg_dict.get("backbone", {}), "pretrained": None}
    cfg = config_from_dict(cfg_dict)
    model = build_model(cfg)
    model.load_state_dict(payload["state_dict"])
    return model.to(device).eval(), cfg
