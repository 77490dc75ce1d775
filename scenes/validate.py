"""Read a whole nuScenes-schema dataset the way its users will, and fail on the first bad file.

``validate_dataset`` parses every table (each record against the schema, every token reference), the
custom splits and the ground-truth masks, then reads every file the ``sample_data`` and ``map`` records
name: point clouds through ``load_points`` (size, values, layout), images strictly through
``scenes.images`` (structure and recorded size). It uses the same functions the reader does, so a dataset
that passes reads cleanly in every stage; whatever fails is a ``DataError`` naming the file.

    python -m scenes.validate DATAROOT VERSION
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Iterable

from scenes.errors import DataError
from scenes.fileio import load_points, read_json, resolve_under
from scenes.images import read_rgb
from scenes.index import build_index
from scenes.masks import MaskIndex, masks_path
from scenes.splits import custom_splits_path, resolve_split
from scenes.tables import NuScenesTables


def _check_splits(dataroot: Path, version: str) -> int:
    path = custom_splits_path(dataroot, version)
    if not path.is_file():
        return 0
    table = read_json(path, "splits")
    if not isinstance(table, dict):
        raise DataError(path, "splits", "must be a JSON object mapping split names to scene lists")
    for name in table:
        resolve_split(name, dataroot, version)
    return len(table)


def _data_files(tables: NuScenesTables, dataroot: Path) -> list[tuple[str, Path, dict]]:
    """(relative name, path, record) of every file the sample_data and map records name."""
    out = []
    for table in ("sample_data", "map"):
        source = tables.path(table)
        for r in tables.table(table):
            path = resolve_under(dataroot, r["filename"], f"{table}[{r['token']}].filename", source)
            out.append((r["filename"], path, r))
    return out


def _read(path: Path, record: dict) -> None:
    """Read one data file as its stage would."""
    if "fileformat" not in record:                     # a map record: a mask image of any size
        read_rgb(path)
    elif record["fileformat"] == "pcd" or path.name.endswith(".pcd.bin"):
        load_points(path, allow_empty=not record["is_key_frame"])  # the devkit allows empty sweeps
    else:
        read_rgb(path, (record["width"], record["height"]))


def validate_dataset(dataroot: str | Path, version: str, only: Iterable[str] | None = None) -> dict[str, int]:
    """Check the dataset (module docstring); ``only`` limits the data files read to these relative names
    (the tables, splits and masks are always read). Returns what was checked."""
    dataroot = Path(dataroot)
    tables = NuScenesTables(dataroot, version)
    index = build_index(tables)
    counts = {"samples": len(index.sample_tokens), "splits": _check_splits(dataroot, version), "masks": 0,
              "files": 0}
    masks = masks_path(dataroot, version)
    if masks.is_file():
        counts["masks"] = len(MaskIndex(masks)._load())  # parses and checks every image and annotation
    wanted = None if only is None else set(only)
    for rel, path, record in _data_files(tables, dataroot):
        if wanted is None or rel in wanted:
            _read(path, record)
            counts["files"] += 1
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataroot")
    ap.add_argument("version")
    args = ap.parse_args(argv)
    try:
        counts = validate_dataset(args.dataroot, args.version)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{args.dataroot} ({args.version}): valid; " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
