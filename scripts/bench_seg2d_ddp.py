#!/usr/bin/env python3
r"""How best to spend 2 CPU cores on one seg2d training: 1 process with 1 or 2 threads, or 2-process DDP.

    scripts/bench_seg2d_ddp.py --data DATAROOT [--version v1.0-synthetic] [--split synthetic_train]
        [--variant lwsis] [--steps 8] [--rounds 2] [--cache DIR] [--set KEY=VALUE] [--json OUT.json]

The training step of ``configs/seg2d/<variant>.yaml`` (forward with every loss, backward, AdamW) on the
trainer's own batches (``seg2d.schedule.batch_plan``: under DDP rank r takes its slice of global batch k,
as ``seg2d.train`` does), timed in three layouts that alternate for ``--rounds`` rounds in one invocation
(trainbase.layouts): ``1x1`` one process, one thread; ``1x2`` one process, two threads; ``2x1`` two gloo
processes with one thread each (``torchrun --nproc_per_node 2 scripts/train_seg2d.py ...``). Iterations
start past the loss warm-ups, so every loss runs. The prepared training images come from the cache that
training uses (built on first use). Run it on an otherwise idle machine; it prints the load average.
"""
from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import torch

from seg2d.config_io import load_config
from seg2d.data import DataSource, collate
from seg2d.dataset import PreparedImages
from seg2d.model import build_model
from seg2d.schedule import batch_plan, build_optimizer
from trainbase.distributed import DistInfo
from trainbase.layouts import compare_layouts, print_report

REPO = Path(__file__).resolve().parents[1]
FIRST_ITERATION = 10_000      # past every loss warm-up


def build_step(cfg, data: str, version: str, split: str, cache: str | None, rank: int, world: int):
    """trainbase.layouts builder: the segmenter (DDP when world > 1), its optimizer and this rank's batches."""
    tc = cfg.train
    images = PreparedImages(DataSource(data, version, split), cfg, cache, progress=False,
                            dist_info=DistInfo(rank, world, rank))
    torch.manual_seed(tc.seed)
    model = build_model(cfg).train()
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    optimizer = build_optimizer(model, tc)

    def step(k: int) -> None:
        it = FIRST_ITERATION + k
        plan = batch_plan(tc.seed, it, len(images), tc.batch_size, tc.hflip_prob, rank, world)
        batch, sizes, targets = collate([images[i] for i in plan.indices], plan.flips)
        losses = net(batch, sizes, targets, iteration=it, generator=plan.generators)
        optimizer.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        optimizer.step()
    return step


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataroot of a world (e.g. runs/benchmark/world)")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_train")
    ap.add_argument("--variant", default="lwsis")
    ap.add_argument("--steps", type=int, default=8, help="timed steps per layout and round")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--cache", help="prepared-image cache folder (default: training's)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", help="also write the numbers here")
    args = ap.parse_args(argv)
    cfg = load_config(REPO / "configs" / "seg2d" / f"{args.variant}.yaml", args.set)
    b = cfg.train.batch_size
    PreparedImages(DataSource(args.data, args.version, args.split), cfg, args.cache)   # prepare once, here
    builder = functools.partial(build_step, cfg, args.data, args.version, args.split, args.cache)
    timing = compare_layouts(builder, args.steps, args.rounds, b, log=lambda line: print(line, flush=True))
    out = {"variant": args.variant, "overrides": args.set, "batch_size": b, "precision": cfg.compute.precision,
           **timing}
    print_report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
