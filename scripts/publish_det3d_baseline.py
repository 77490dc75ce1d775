#!/usr/bin/env python3
r"""Publish detector runs into docs/results/det3d_baseline.json (the results layout of docs/CONVENTIONS.md).

    scripts/publish_det3d_baseline.py --encoding zvoxel --world benchmark --world-seed 0 \
        --raw runs/det3d_final/raw_e16_s0 runs/det3d_final/raw_e16_s1 \
        --oracle runs/det3d_final/oracle_e16_s0 --curve runs/det3d_lc/curve/curve.json --note "..."

Rows ``<encoding>_raw`` and ``<encoding>_oracle``, each over its runs' seeds: mAP, NDS, per-class AP and
the training split's mAP, in percent, with commits, run folders and detector wall seconds (read from each
run's ``run.json`` and ``metrics_<split>.json`` by ``experiment.results_json.benchmark_row``, which also
checks that a raw run read raw input and an oracle run the GT-mask store). ``--curve`` adds the held-out
learning curve the schedule was chosen by (``scripts/det3d_learning_curve.py``). Rows named replace the
same rows; other rows and blocks of the file stay.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from experiment.results_json import benchmark_row  # noqa: E402
from scenes.errors import DataError  # noqa: E402
from scenes.fileio import atomic_write_json, read_json  # noqa: E402
from scenes.provenance import git_commit  # noqa: E402

TABLE = "det3d_baseline"


def merged(doc: dict | None, rows: dict, header: dict, curve: dict | None, commit: str) -> dict:
    """``doc`` with ``rows`` replacing the rows they name; its other rows and blocks kept."""
    out = {"table": TABLE, "unit": "percent"}
    if doc:
        if doc.get("table") != TABLE or doc.get("unit") != "percent":
            raise DataError("det3d_baseline.json", "table", f"not a det3d baseline file: {doc.get('table')!r}")
        theirs = (doc.get("world"), doc.get("world_seed"))
        if doc.get("rows") and theirs != (header["world"], header["world_seed"]):
            raise DataError("det3d_baseline.json", "world", f"its rows are of world {theirs}, these of "
                            f"{(header['world'], header['world_seed'])}: one file's rows share one world")
        out.update(doc)
    out.update(header, commit=commit)
    out.setdefault("note", "")
    out["rows"] = {**(doc or {}).get("rows", {}), **rows}
    if curve is not None:
        out["learning_curve"] = curve
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--encoding", required=True, help="row prefix: the voxel encoding, e.g. zvoxel")
    ap.add_argument("--raw", nargs="+", default=[], help="raw detector runs, one per seed")
    ap.add_argument("--oracle", nargs="+", default=[], help="oracle-painted (GT mask) runs, one per seed")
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
        out = merged(doc, rows, header, curve, git_commit(REPO).label)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_write_json(args.out, out, indent=2)
    for name, r in rows.items():
        print(f"{name}: mAP {r['mAP']} (seeds {r['seeds']}), train-split mAP {r['train_mAP']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
