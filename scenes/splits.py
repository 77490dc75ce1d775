"""Split names -> scene names: the official nuScenes splits, a dataset's own splits.json, or a file.

Resolution follows the devkit 1.2.0: a predefined name (train, val, test, mini_train, mini_val,
train_detect, train_track) always means the official list; any other name is looked up in
``DATAROOT/VERSION/splits.json`` (the devkit's custom-split file, which our synthetic worlds write);
failing that, ``split`` may be a path to a JSON list or a text file with one scene name per line.
"""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from scenes.errors import DataError
from scenes.fileio import read_json


@lru_cache(maxsize=1)
def official_splits() -> dict[str, tuple[str, ...]]:
    with resources.files("scenes").joinpath("data/official_splits.json").open("rb") as f:
        return {k: tuple(v) for k, v in json.load(f).items()}


def split_label(split: str) -> str:
    """A split's name in output file names and titles: a split file (``.json``) by its stem, a named split as is."""
    return Path(split).stem if split.endswith(".json") else split


def custom_splits_path(dataroot: str | Path, version: str) -> Path:
    return Path(dataroot) / version / "splits.json"


def resolve_split(split: str, dataroot: str | Path, version: str) -> tuple[str, ...]:
    """The scene names of ``split`` (see the module docstring for the lookup order)."""
    official = official_splits()
    if split in official:
        return official[split]
    custom = custom_splits_path(dataroot, version)
    if custom.is_file():
        table = read_json(custom, "splits")
        if not isinstance(table, dict):
            raise DataError(custom, "splits", "must be a JSON object mapping split names to scene lists")
        if split in table:
            scenes = table[split]
            if not isinstance(scenes, list) or not all(isinstance(s, str) for s in scenes):
                raise DataError(custom, split, "must be a list of scene names")
            return tuple(scenes)
    path = Path(split)
    if path.is_file():
        if path.suffix == ".json":
            scenes = read_json(path, "split")
            if not isinstance(scenes, list) or not all(isinstance(s, str) for s in scenes):
                raise DataError(path, "split", "must be a JSON list of scene names")
            return tuple(scenes)
        return tuple(line.strip() for line in path.read_text().splitlines() if line.strip())
    known = sorted(official) + (sorted(read_json(custom, "splits")) if custom.is_file() else [])
    raise DataError(custom if custom.is_file() else dataroot, "split",
                    f"unknown split {split!r}: not an official split, not in {custom}, not a file. "
                    f"Known: {', '.join(known)}")
