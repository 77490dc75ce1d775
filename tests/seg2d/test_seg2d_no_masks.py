"""No weak variant's training opens the ground-truth masks file, nor does the shared box stage's (every one
that claims no masks); evaluation does (the guard's positive control), and so do the Table-1 reference
variants, through seg2d.supervision only."""
from __future__ import annotations

import builtins
import io
import os
import shutil
import traceback
from pathlib import Path

import pytest

import seg2d.supervision
from scenes.masks import masks_path
from seg2d.config import STAGE_VARIANTS, VARIANTS
from seg2d.data import DataSource
from seg2d.evaluate import evaluate
from seg2d.train import train

from helpers_seg2d import tiny_train_config

VERSION = "v1.0-synthetic"


@pytest.fixture()
def guarded_world(seg2d_tiny_world, tmp_path, monkeypatch):
    """A private copy of the tiny world whose masks file is renamed, with every way of opening it trapped.

    Returns (root, hidden masks path, list of attempted opens). Being root, file permissions would not
    stop a read, so the guard wraps builtins.open, io.open and os.open instead. Each attempt is recorded
    with the source files on its call stack.
    """
    root = tmp_path / "world"
    shutil.copytree(seg2d_tiny_world, root)
    masks = masks_path(root, VERSION)
    hidden = masks.with_name("hidden_gt_masks.json")
    masks.rename(hidden)
    attempts: list[tuple[str, set[str]]] = []

    def trapped(path) -> bool:
        try:
            name = os.fsdecode(path)
        except TypeError:
            return False  # a file descriptor
        return "instance_masks" in name or "hidden_gt_masks" in name

    def wrap(real):
        def guarded(file, *args, **kwargs):
            if trapped(file):
                attempts.append((os.fsdecode(file), {f.filename for f in traceback.extract_stack()}))
                raise PermissionError(f"ground-truth masks opened: {file}")
            return real(file, *args, **kwargs)
        return guarded

    monkeypatch.setattr(builtins, "open", wrap(builtins.open))
    monkeypatch.setattr(io, "open", wrap(io.open))
    monkeypatch.setattr(os, "open", wrap(os.open))
    return root, hidden, attempts


@pytest.mark.parametrize("variant", (*VARIANTS, *STAGE_VARIANTS))
def test_training_never_opens_ground_truth_masks(guarded_world, tmp_path, variant):
    root, hidden, attempts = guarded_world
    cfg = tiny_train_config(variant, ("train.iterations=2",))
    assert not cfg.uses_gt_masks
    final = train(cfg, DataSource(root, VERSION, "synthetic_train"), tmp_path / "run", cache_dir=tmp_path / "cache",
                  progress=False)
    assert final.is_file() and attempts == []
    if variant != "lwsis":
        return
    # Positive control (once): evaluation reads the masks, and the guard catches it.
    hidden.rename(masks_path(root, VERSION))
    with pytest.raises(PermissionError, match="ground-truth masks opened"):
        evaluate(final, DataSource(root, VERSION, "synthetic_val"), progress=False)
    assert attempts and "instance_masks.json" in attempts[0][0]


def test_a_reference_variant_opens_the_masks_through_supervision_only(guarded_world, tmp_path):
    root, hidden, attempts = guarded_world
    hidden.rename(masks_path(root, VERSION))
    cfg = tiny_train_config("pointsup", ("train.iterations=2",))
    assert cfg.uses_gt_masks
    with pytest.raises(PermissionError, match="ground-truth masks opened"):
        train(cfg, DataSource(root, VERSION, "synthetic_train"), tmp_path / "run", cache_dir=tmp_path / "cache",
              progress=False)
    supervision = str(Path(seg2d.supervision.__file__).resolve())
    assert attempts and all("instance_masks.json" in path for path, _ in attempts)
    assert all(supervision in {str(Path(f).resolve()) for f in stack} for _, stack in attempts)
    assert not (tmp_path / "run" / "checkpoint_last.pt").exists()  # refused before any training step
