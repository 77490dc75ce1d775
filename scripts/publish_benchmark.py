#!/usr/bin/env python3
r"""Publish Table 3 rows into docs/results/benchmark.json (the results layout of docs/CONVENTIONS.md).

From an experiment recipe's output folder (its ``benchmark_world.json``, with the recipe's stage times):

    scripts/publish_benchmark.py --experiment runs/benchmark

From detector runs made by hand with the recipe's commands (``scripts/train_det3d.py``), one ``--row`` per
Table 3 row, its runs in any seed order:

    scripts/publish_benchmark.py --world benchmark --world-seed 0 \
        --row raw runs/det3d/raw_s0 runs/det3d/raw_s1 --row lwsis runs/det3d/lwsis_s0 \
        --seg2d lwsis runs/seg2d/lwsis_s0 --note "..."

``--seg2d ROW RUN ...`` names the seg2d runs (``train/`` + ``eval/``) that painted a segmenter row, in the
order of that row's ``--row`` runs; without it they are read from each detector's ``run.json``. Rows named
replace the same rows of that world; other rows and worlds stay. Every number is read from the runs' files.
--markdown prints the world's Table 3 (mean ± std over each row's seeds) and its per-seed gains over raw;
--figure PNG draws its per-class AP bars.

A world block holds one detector schedule. Before a new schedule's rows replace a block's, keep the old ones
under another key (alone, or in the same call, before the new rows are merged):

    scripts/publish_benchmark.py --move-block world_seed_1 world_seed_1_8_epochs [--experiment runs/benchmark_w1]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiment.results_json import (benchmark_row, merge_world, move_block, shown_runs, world_collected,
                                     world_key, world_markdown)
from scenes.errors import DataError
from scenes.fileio import atomic_write_json, read_json
from scenes.provenance import git_commit

REPO = Path(__file__).resolve().parents[1]


def _pairs(values: list[list[str]] | None, flag: str) -> dict[str, list[str]]:
    out = {}
    for v in values or []:
        if len(v) < 2:
            raise SystemExit(f"{flag} needs a row name and at least one run folder, got {v}")
        if v[0] in out:
            raise SystemExit(f"{flag} {v[0]} given twice")
        out[v[0]] = v[1:]
    return out


def entry_from_runs(args) -> dict:
    rows_runs, seg = _pairs(args.row, "--row"), _pairs(args.seg2d, "--seg2d")
    if not rows_runs:
        raise SystemExit("name --experiment OUT, or at least one --row ROW RUN ...")
    unknown = set(seg) - set(rows_runs)
    if unknown:
        raise SystemExit(f"--seg2d names rows without --row: {sorted(unknown)}")
    rows = {r: benchmark_row(r, runs, args.val_split, args.train_split, seg.get(r)) for r, runs in rows_runs.items()}
    return {"world": args.world, "world_seed": args.world_seed, "rows": rows, "note": args.note}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--experiment", help="an experiment recipe's output folder (its benchmark_world.json)")
    ap.add_argument("--world", default="benchmark", help="the world preset's name (configs/world/<name>.yaml)")
    ap.add_argument("--world-seed", type=int, default=0)
    ap.add_argument("--row", nargs="+", action="append", metavar="ROW RUN", help="a row and its det3d run folders")
    ap.add_argument("--seg2d", nargs="+", action="append", metavar="ROW RUN", help="a row's seg2d run folders")
    ap.add_argument("--block", help="the worlds key to write (default world_seed_<n>); e.g. an older schedule's "
                    "rows kept beside the current ones")
    ap.add_argument("--move-block", nargs=2, metavar=("SRC", "DST"), help="rename a worlds block first (e.g. an older "
                    "schedule's rows making way for a new one's); alone, only that")
    ap.add_argument("--val-split", default="synthetic_val")
    ap.add_argument("--train-split", default="synthetic_train", help="the training split whose mAP is reported")
    ap.add_argument("--note", default="", help="what the world's rows are (with --experiment it replaces the recipe's "
                                               "own note; from --row runs the block's old note is kept when not given)")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "benchmark.json"))
    ap.add_argument("--markdown", action="store_true", help="print the world's Table 3 and per-seed gains")
    ap.add_argument("--figure", help="draw the world's per-class AP bars (mean ± std over each row's seeds) to this PNG")
    args = ap.parse_args(argv)
    out, commit = Path(args.out), git_commit().label
    try:
        doc = read_json(out, "benchmark results") if out.is_file() else None
        if args.move_block:
            doc = move_block(doc or {}, *args.move_block, commit)
            if not (args.experiment or args.row):
                atomic_write_json(out, doc, indent=1)
                print(f"moved worlds.{args.move_block[0]} to worlds.{args.move_block[1]} in {out}")
                return 0
        if args.experiment:
            entry = shown_runs(read_json(Path(args.experiment) / "benchmark_world.json", "experiment's benchmark entry"))
            if args.note:  # the recipe writes its own generic note; a given one says what this run was
                entry = {**entry, "note": args.note}
        else:
            entry = entry_from_runs(args)
        merged = merge_world(doc, entry, commit, args.block)   # checks the merged world (raw row present)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_write_json(out, merged, indent=1)
    key = args.block or world_key(entry["world_seed"])
    w = merged["worlds"][key]
    for name, g in w["gains_vs_raw"].items():
        print(f"{key} {name} - raw: seeds {g['seeds']} mAP {g['mAP']}")
    print(f"wrote {out}")
    if args.markdown:
        print(world_markdown(w))
    if args.figure:
        from experiment.figures import ap_bars
        print(f"figure: {ap_bars(world_collected(w), Path(args.figure))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
