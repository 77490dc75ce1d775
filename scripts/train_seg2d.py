#!/usr/bin/env python3
r"""Train the LWSIS weak instance segmenter (one ablation variant) on a nuScenes-schema dataset.

    scripts/train_seg2d.py --config configs/seg2d/lwsis.yaml --data data/benchmark \
        --version v1.0-synthetic --split synthetic_train --out runs/seg2d/lwsis_s0 [--seed 0] [--resume] \
        [--device cuda] [--set train.iterations=500] [--threads 2]

DDP: torchrun --nproc_per_node 2 scripts/train_seg2d.py ... (gloo on CPU, NCCL with --device cuda).
Writes OUT/checkpoint_last.pt (resumable), OUT/log.jsonl, OUT/model_final.pt, OUT/train_summary.json.
With --max-steps N it stops after N iterations of this call, writes no model_final.pt, prints where it
stopped and the command that continues (the same one with --resume).
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from scenes.config import ConfigError
from scenes.errors import DataError


def continue_command(argv: list[str]) -> str:
    """The command line that resumes this run: the same arguments, without --max-steps, with --resume."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--max-steps":
            skip = True
        elif not a.startswith("--max-steps=") and a != "--resume":
            out.append(a)
    return shlex.join(["scripts/train_seg2d.py", *out, "--resume"])


def report_stop(path: Path, total: int, argv: list[str]) -> None:
    """Say where a --max-steps run stopped and how to continue it."""
    from seg2d.checkpoint import read_segmenter
    done = read_segmenter(path).step
    print(f"stopped at iteration {done} of {total} (--max-steps); no model_final.pt yet. Checkpoint: {path}\n"
          f"continue with: {continue_command(argv)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="configs/seg2d/<variant>.yaml")
    ap.add_argument("--data", required=True, help="dataroot (holds VERSION/*.json, samples/, sweeps/)")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_train", help="training split; never the validation split")
    ap.add_argument("--out", help="run folder (default runs/seg2d/<variant>_s<seed>)")
    ap.add_argument("--seed", type=int, help="overrides train.seed")
    ap.add_argument("--resume", action="store_true", help="continue OUT/checkpoint_last.pt")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    ap.add_argument("--cache", help="prepared-image cache folder (default $LIDARPAINT_CACHE/seg2d)")
    ap.add_argument("--threads", type=int, help="torch intra-op threads")
    ap.add_argument("--max-steps", type=int, help="stop after this many iterations (resume later)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)

    import torch

    from seg2d.config_io import load_config
    from seg2d.data import DataSource
    from seg2d.train import train

    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = [*args.set, *([f"train.seed={args.seed}"] if args.seed is not None else [])]
    try:
        cfg = load_config(args.config, overrides)
        out = Path(args.out or f"runs/seg2d/{cfg.variant}_s{cfg.train.seed}")
        path = train(cfg, DataSource(args.data, args.version, args.split), out, resume=args.resume,
                     device=args.device, cache_dir=args.cache, progress=not args.quiet, max_steps=args.max_steps)
        if path.name != "model_final.pt":
            report_stop(path, cfg.train.iterations, sys.argv[1:] if argv is None else list(argv))
            return 0
    except (ConfigError, DataError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
