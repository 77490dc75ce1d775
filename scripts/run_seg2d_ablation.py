#!/usr/bin/env python3
"""The seg2d ablation (LWSIS Table 4 layout): train and evaluate each variant for each seed, then gather the table.

    scripts/run_seg2d_ablation.py --data runs/benchmark/world --out runs/seg2d_ablation [--seeds 0 1]
        [--variants boxinst boxinst_pla ...] [--reuse runs/benchmark/seg2d/boxinst_s0 ...] [--threads N]
    scripts/run_seg2d_ablation.py ... --variants condinst_full pointsup lwsis_pointsup boxinst lwsis   # Table 1

Each run is OUT/<variant>_s<seed>/{train,eval}; a run whose eval/metrics.json exists is skipped and an
unfinished training resumes (`train_seg2d.py --resume`), so a killed ablation continues where it stopped.
``--reuse`` adds already evaluated runs (for example the experiment recipe's boxinst and lwsis runs on the
same world and configs) to the table instead of training them again. The table is written to
OUT/ablation.md and OUT/ablation.json. Training reads the training split only; the six Table-4 variants
never read the masks file. The Table-1 reference variants (condinst_full, pointsup, lwsis_pointsup) DO
train on ground-truth masks (seg2d.supervision); with any of them the Table 1 layout is written as well,
to OUT/table1.md and OUT/table1.json, those rows marked as using GT masks / points.

    scripts/run_seg2d_ablation.py --data runs/benchmark/world --out runs/seg2d_ablation --shared-box-stage 1500 \
        [--finetune-iters N] [--seeds 0 1] [--variants ...]

--shared-box-stage ITERS trains, per seed, the shared box stage once (configs/seg2d/box_stage.yaml, FCOS +
BoxInst's projection term on the weak boxes, ITERS iterations) into OUT/box_stage_s<seed>/{train,eval}, then
fine-tunes each variant from its weights (train.init_from) into OUT/<variant>_shared_s<seed>/{train,eval}:
N iterations of the variant's own config, by default its train.iterations minus ITERS (so 1500 + 1500
against the end-to-end 3000), the data stream continuing where the stage's ended (train.data_offset). The
fine-tunes' tables go to OUT/shared/, and OUT/shared/comparison.{md,json} sets each beside the end-to-end
run OUT/<variant>_s<seed> where one exists (mask AP, training minutes). Finished stages and runs are skipped
and unfinished ones resume, as in the plain mode; the box stage reads no masks and no LiDAR labels.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from seg2d.config import ALL_VARIANTS, VARIANTS  # Table 4 rows in order, + Table 1's references
from seg2d.config_io import load_config
from seg2d.shared_stage import (
    SHARED_DIR, STAGE, default_finetune_iters, end_to_end_run, finetune_overrides, finetune_run, stage_run,
    write_comparison,
)

REPO = Path(__file__).resolve().parents[1]
SCRIPTS, CONFIGS = REPO / "scripts", REPO / "configs" / "seg2d"


def run(cmd: list[str]) -> None:
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def train_and_eval(args, folder: Path, variant: str, seed: int, overrides: list[str], threads: list[str]) -> None:
    """Train (resuming an unfinished run) and evaluate one run unless its evaluation exists; the training is
    skipped too once model_final.pt exists (a box stage's evaluation may be missing while its weights are done)."""
    if (folder / "eval" / "metrics.json").is_file():
        return
    py = sys.executable
    if not (folder / "train" / "model_final.pt").is_file():
        run([py, str(SCRIPTS / "train_seg2d.py"), "--config", str(CONFIGS / f"{variant}.yaml"), "--data", args.data,
             "--version", args.version, "--split", args.train_split, "--out", str(folder / "train"), "--seed",
             str(seed), "--resume", "--quiet", *sets(overrides), *threads])
    run([py, str(SCRIPTS / "eval_seg2d.py"), "--ckpt", str(folder / "train" / "model_final.pt"), "--data", args.data,
         "--version", args.version, "--split", args.val_split, "--out", str(folder / "eval"), "--quiet", *threads])


def end_to_end(args, out: Path, threads: list[str]) -> list[Path]:
    runs = [Path(r) for r in args.reuse]
    reused = {(r.name.rsplit("_s", 1)[0], r.name.rsplit("_s", 1)[1]) for r in runs}
    for seed in args.seeds:
        for variant in args.variants:
            if (variant, str(seed)) in reused:
                continue
            folder = end_to_end_run(out, variant, seed)
            runs.append(folder)
            train_and_eval(args, folder, variant, seed, [], threads)
    return runs


def finetune_iters(args) -> dict[str, int]:
    """Each variant's fine-tune length: --finetune-iters, else its own train.iterations minus the stage's."""
    if args.finetune_iters is not None:
        return {v: args.finetune_iters for v in args.variants}
    return {v: default_finetune_iters(load_config(CONFIGS / f"{v}.yaml").train.iterations, args.shared_box_stage)
            for v in args.variants}


def shared_stage(args, out: Path, iters: dict[str, int], threads: list[str]) -> list[Path]:
    """Per seed: the box stage once, then every variant fine-tuned from it; returns the fine-tune runs."""
    stage_iters = args.shared_box_stage
    runs = []
    for seed in args.seeds:
        stage = stage_run(out, seed)
        train_and_eval(args, stage, STAGE, seed, [f"train.iterations={stage_iters}"], threads)
        for variant in args.variants:
            folder = finetune_run(out, variant, seed)
            runs.append(folder)
            overrides = finetune_overrides(stage / "train" / "model_final.pt", stage_iters, iters[variant])
            train_and_eval(args, folder, variant, seed, overrides, threads)
    return runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataroot")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--train-split", default="synthetic_train")
    ap.add_argument("--val-split", default="synthetic_val")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=ALL_VARIANTS)
    ap.add_argument("--reuse", nargs="*", default=[], metavar="RUN", help="evaluated run folders (holding eval/)")
    ap.add_argument("--threads", type=int, help="torch intra-op threads per run")
    ap.add_argument("--shared-box-stage", type=int, metavar="ITERS",
                    help="train the shared box stage for ITERS iterations per seed and fine-tune every variant from it")
    ap.add_argument("--finetune-iters", type=int, metavar="N",
                    help="with --shared-box-stage: fine-tune iterations (default: each variant's own minus ITERS)")
    args = ap.parse_args(argv)
    if args.shared_box_stage is None and args.finetune_iters is not None:
        ap.error("--finetune-iters needs --shared-box-stage")
    iters: dict[str, int] = {}
    if args.shared_box_stage is not None:
        if args.reuse:
            ap.error("--reuse adds end-to-end runs; the shared mode's tables hold its fine-tunes only")
        if args.shared_box_stage < 1 or (args.finetune_iters is not None and args.finetune_iters < 1):
            ap.error("--shared-box-stage and --finetune-iters must be >= 1")
        try:
            iters = finetune_iters(args)
        except ValueError as e:  # no iterations left by default, or a variant config that does not load
            ap.error(str(e))

    out = Path(args.out)
    threads = ["--threads", str(args.threads)] if args.threads else []
    if args.shared_box_stage is None:
        runs, table_dir = end_to_end(args, out, threads), out
    else:
        runs, table_dir = shared_stage(args, out, iters, threads), out / SHARED_DIR
    run([sys.executable, str(SCRIPTS / "eval_seg2d.py"), "--table", *[str(r) for r in runs], "--out", str(table_dir)])
    if args.shared_box_stage is not None:
        write_comparison(out, args.seeds, args.variants)
    return 0


if __name__ == "__main__":
    sys.exit(main())
