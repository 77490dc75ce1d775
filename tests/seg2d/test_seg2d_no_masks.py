"""Training never opens the ground-truth masks file; evaluation does (the guard's positive control)."""
from __future__ import annotations

import builtins
import io
import os
import shutil

import pytest

from scenes.masks import masks_path
from seg2d.data import DataSource
from seg2d.evaluate import evaluate
from seg2d.train import train

from helpers_seg2d import tiny_train_config

VERSION = "v1.0-synthetic"


@pytest.fixture()
def guarded_world(seg2d_tiny_world, tmp_path, monkeypatch):
    """A private copy of the tiny world whose masks file is renamed, with every way of opening it trapped.

    Returns (root, hidden masks path, list of attempted opens). Being root, file permissions would not
    stop a read, so the guard wraps builtins.open, io.open and os.open instead.
    """
    root = tmp_path / "world"
    shutil.copytree(seg2d_tiny_world, root)
    masks = masks_path(root, VERSION)
    hidden = masks.with_name("hidden_gt_masks.json")
    masks.rename(hidden)
    attempts: list[str] = []

    def trapped(path) -> bool:
        try:
            name = os.fsdecode(path)
        except TypeError:
            return False  # a file descriptor
        return "instance_masks" in name or "hidden_gt_masks" in name

    def wrap(real):
        def guarded(file, *args, **kwargs):
            if trapped(file):
                attempts.append(os.fsdecode(file))
                raise PermissionError(f"ground-truth masks opened: {file}")
            return real(file, *args, **kwargs)
        return guarded

    monkeypatch.setattr(builtins, "open", wrap(builtins.open))
    monkeypatch.setattr(io, "open", wrap(io.open))
    monkeypatch.setattr(os, "open", wrap(os.open))
    return root, hidden, attempts


@pytest.mark.parametrize("variant", ["lwsis"])
def test_training_never_opens_ground_truth_masks(guarded_world, tmp_path, variant):
    root, hidden, attempts = guarded_world
    cfg = tiny_train_config(variant, ("train.iterations=2",))
    final = train(cfg, DataSource(root, VERSION, "synthetic_train"), tmp_path / "run", cache_dir=tmp_path / "cache",
                  progress=False)
    assert final.is_file() and attempts == []
    # Positive control: evaluation reads the masks, and the guard catches it.
    hidden.rename(masks_path(root, VERSION))
    with pytest.raises(PermissionError, match="ground-truth masks opened"):
        evaluate(final, DataSource(root, VERSION, "synthetic_val"), progress=False)
    assert attempts and "instance_masks.json" in attempts[0]
