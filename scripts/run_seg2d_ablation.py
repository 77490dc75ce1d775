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
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from seg2d.config import ALL_VARIANTS, VARIANTS  # Table 4 rows in order, + Table 1's references

REPO = Path(__file__).resolve().parents[1]


def run(cmd: list[str]) -> None:
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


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
    args = ap.parse_args(argv)

    out, py = Path(args.out), sys.executable
    threads = ["--threads", str(args.threads)] if args.threads else []
    runs = [Path(r) for r in args.reuse]
    reused = {(r.name.rsplit("_s", 1)[0], r.name.rsplit("_s", 1)[1]) for r in runs}
    for seed in args.seeds:
        for variant in args.variants:
            if (variant, str(seed)) in reused:
                continue
            folder = out / f"{variant}_s{seed}"
            runs.append(folder)
            if (folder / "eval" / "metrics.json").is_file():
                continue
            run([py, str(REPO / "scripts" / "train_seg2d.py"), "--config", str(REPO / "configs" / "seg2d" / f"{variant}.yaml"),
                 "--data", args.data, "--version", args.version, "--split", args.train_split, "--out",
                 str(folder / "train"), "--seed", str(seed), "--resume", "--quiet", *threads])
            run([py, str(REPO / "scripts" / "eval_seg2d.py"), "--ckpt", str(folder / "train" / "model_final.pt"),
                 "--data", args.data, "--version", args.version, "--split", args.val_split, "--out",
                 str(folder / "eval"), "--quiet", *threads])
    run([py, str(REPO / "scripts" / "eval_seg2d.py"), "--table", *[str(r) for r in runs], "--out", str(out)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
