#!/usr/bin/env python3
r"""Publish detector runs into docs/results/det3d_baseline.json (the results layout of docs/CONVENTIONS.md).

    scripts/publish_det3d_baseline.py --encoding zvoxel --world benchmark --world-seed 0 \
        --raw runs/det3d_final/raw_e16_s0 runs/det3d_final/raw_e16_s1 \
        --oracle runs/det3d_final/oracle_e16_s0 --curve runs/det3d_lc/curve/curve.json --note "..."

Rows ``<encoding>_raw`` and ``<encoding>_oracle`` of one world go to a block of the file (``--block``,
default ``benchmark_world``: the world issue 13's checks are measured on). Each row holds, over its runs'
seeds, mAP, NDS, per-class AP and the training split's mAP in percent, with commits, run folders and detector
wall seconds, read from each run's ``run.json`` and ``metrics_<split>.json`` by
``experiment.results_json.benchmark_row``, which also checks that a raw run read raw input and an oracle run
the GT-mask store. ``--curve`` adds the held-out learning curve the schedule was chosen by
(``scripts/det3d_learning_curve.py``). Rows named replace the same rows of the block; its other rows and the
file's other blocks stay.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiment.results_json import benchmark_row
from scenes.errors import DataError
from scenes.fileio import atomic_write_json, read_json
from scenes.provenance import git_commit

REPO = Path(__file__).resolve().parents[1]

TABLE = "det3d_baseline"


def merged(doc: dict | None, block: str, rows: dict, header: dict, curve: dict | None, commit: str) -> dict:
    """``doc`` with ``rows`` replacing the rows they name in ``block``; its other rows and blocks kept."""
    out = {"table": TABLE, "unit": "percent"}
    if doc:
        if doc.get("table") != TABLE or doc.get("unit") != "percent":
            raise DataError("det3d_baseline.json", "table", f"not a det3d baseline file: {doc.get('table')!r}")
        out.update(doc)
    old = dict(out.get(block) or {})
    theirs = (old.get("world"), old.get("world_seed"))
    if old.get("rows") and theirs != (header["world"], header["world_seed"]):
        raise DataError("det3d_baseline.json", block, f"its rows are of world {theirs}, these of "
                        f"{(header['world'], header['world_seed'])}: one block's rows share one world")
    new = {"note": "", **old, **header, "rows": {**old.get("rows", {}), **rows}}
    if curve is not None:
        new["learning_curve"] = curve
    out[block] = new
    out["commit"] = commit
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--encoding", required=True, help="row prefix: the voxel encoding, e.g. zvoxel")
    ap.add_argument("--raw", nargs="+", default=[], help="raw detector runs, one per seed")
    ap.add_argument("--oracle", nargs="+", default=[], help="oracle-painted (GT mask) runs, one per seed")
    ap.add_argument("--block", default="benchmark_world", help="the file's block the rows go to")
    ap.add_argument("--world", required=True)
    ap.add_argument("--world-seed", type=int, required=True)
    ap.add_argument("--val-split", default="synthetic_val")
    ap.add_argument("--train-split", default="synthetic_train")
    ap.add_argument("--curve", type=Path, help="curve.json of scripts/det3d_learning_curve.py")
    ap.add_argument("--note", default="", help="what the rows are (kept when not given)")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "det3d_baseline.json")
    args = ap.parse_args(argv)
    if not args.raw and not args.oracle:
        raise SystemExit("name --raw RUN ... and/or --oracle RUN ...")
    header = {"world": args.world, "world_seed": args.world_seed, **({"note": args.note} if args.note else {})}
    try:
        rows = {f"{args.encoding}_{row}": benchmark_row(row, runs, args.val_split, args.train_split)
                for row, runs in (("raw", args.raw), ("oracle", args.oracle)) if runs}
        curve = read_json(args.curve, "learning curve") if args.curve else None
        doc = read_json(args.out, "det3d baseline") if args.out.is_file() else None
        out = merged(doc, args.block, rows, header, curve, git_commit(REPO).label)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_write_json(args.out, out, indent=2)
    for name, r in rows.items():
        print(f"{name}: mAP {r['mAP']} (seeds {r['seeds']}), train-split mAP {r['train_mAP']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
