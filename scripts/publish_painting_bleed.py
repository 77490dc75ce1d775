#!/usr/bin/env python3
r"""Publish painted stores' keyframe-point accuracy into docs/results/painting_bleed.json (docs/CONVENTIONS.md).

    scripts/publish_painting_bleed.py --note "..." \
        --row lwsis synthetic_val 0 runs/acc/lwsis_s0.json --row lwsis synthetic_val 1 runs/acc/lwsis_s1.json \
        --row oracle synthetic_val - runs/acc/oracle.json

Each ``--row NAME SPLIT SEED JSON`` is one store scored by ``scripts/painted_store_accuracy.py`` (its printed
JSON, saved). Rows sharing a NAME are one table row, one value per seed in the order given; SEED is the
segmenter's training seed, or ``-`` for the GT masks (published as null). A row holds, in percent:
``bg_bleed``, ``fg_recall``, ``fg_precision`` over the points painted; ``bg_bleed_in_view`` and
``fg_recall_in_view`` over the points in view (refused points count as painted nothing); and, where the store
was scored with ``--reference``, ``bleed_sources`` (``reference`` / ``near`` / ``far``, which add up to
``bg_bleed``). Beside them: the split, the store's source and painting (read from the store's manifest,
without local paths) and the samples pooled. Rows named replace the same rows of the file; its other rows stay.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from scenes.errors import DataError
from scenes.fileio import atomic_write_json, read_json
from scenes.provenance import git_commit

REPO = Path(__file__).resolve().parents[1]
TABLE = "painting_bleed"
PAINTED = ("bg_bleed", "fg_recall", "fg_precision")
SOURCES = ("reference", "near", "far")


def store_identity(accuracy: dict, path: str) -> dict:
    """What painted the store ``accuracy`` scored: its manifest's source (no local paths), sweeps and filter."""
    manifest = read_json(Path(accuracy["store"]) / "manifest.json")
    source = {k: v for k, v in manifest["source"].items() if k not in ("checkpoint", "dataroot")}
    if not source:
        raise DataError(path, "store", "the store's manifest names no source")
    return {"source": source, "nsweeps": manifest["dataset"]["nsweeps"],
            "occlusion_filter": bool(manifest["paint"]["occlusion"]["enabled"])}


def table_row(entries: list[tuple[str, str, dict, str]]) -> dict:
    """One published row from (split, seed, accuracy JSON, its path) per seed."""
    splits = {split for split, _, _, _ in entries}
    if len(splits) != 1:
        raise DataError(entries[0][3], "--row", f"one row's stores must share a split, got {sorted(splits)}")
    ids = [store_identity(acc, path) for _, _, acc, path in entries]
    shared = [{**i, "source": {k: v for k, v in i["source"].items() if k != "checkpoint_sha256"}} for i in ids]
    if any(s != shared[0] for s in shared):
        raise DataError(entries[-1][3], "--row", "one row's stores must be painted alike (source, sweeps, filter)")
    row = {"split": splits.pop(), "seeds": [None if seed == "-" else int(seed) for _, seed, _, _ in entries],
           **shared[0], "samples": [acc["samples"] for _, _, acc, _ in entries]}
    shas = [i["source"].get("checkpoint_sha256") for i in ids]
    if any(shas):
        row["checkpoint_sha256"] = shas
    for key in PAINTED:
        row[key] = [acc[key] for _, _, acc, _ in entries]
    views = [_in_view(acc, path) for _, _, acc, path in entries]
    row["bg_bleed_in_view"] = [v["bg_bleed"] for v in views]
    row["fg_recall_in_view"] = [v["fg_recall"] for v in views]
    if all(acc["bleed_sources"].get("reference") for _, _, acc, _ in entries):
        row["bleed_sources"] = {s: [acc["bleed_sources"]["percent_of_bg_seen"][s] for _, _, acc, _ in entries]
                                for s in SOURCES}
    return row


def _in_view(acc: dict, path: str) -> dict:
    if "in_view" not in acc:
        raise DataError(path, "in_view", "scored by an older painted_store_accuracy.py: score the store again")
    return acc["in_view"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--row", nargs=4, action="append", required=True, metavar=("NAME", "SPLIT", "SEED", "JSON"))
    ap.add_argument("--note", default="", help="what the rows are (the file's note)")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "painting_bleed.json"))
    args = ap.parse_args(argv)
    try:
        grouped: dict[str, list] = {}
        for name, split, seed, path in args.row:
            if seed != "-" and not seed.isdigit():
                raise DataError(path, "--row", f"seed must be an integer or '-', got {seed!r}")
            grouped.setdefault(name, []).append((split, seed, read_json(path), path))
        rows = {name: table_row(entries) for name, entries in grouped.items()}
        out = Path(args.out)
        doc = read_json(out) if out.is_file() else {}
        if doc and doc.get("table") != TABLE:
            raise DataError(out, "table", f"not a painting bleed file: {doc.get('table')!r}")
        doc = {"table": TABLE, "unit": "percent", "note": args.note or doc.get("note", ""),
               "rows": {**doc.get("rows", {}), **rows}, "commit": git_commit().label}
        atomic_write_json(out, doc, indent=1)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(rows)} rows to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
