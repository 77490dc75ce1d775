#!/usr/bin/env python3
r"""How best to spend 2 CPU cores on one det3d training: 1 process with 1 or 2 threads, or 2-process DDP.

    scripts/bench_det3d_ddp.py --data DATAROOT [--version v1.0-synthetic] [--split synthetic_train]
        [--config configs/det3d/synthetic_raw.yaml] [--gt-db RUN/gt_database] [--samples 16] [--steps 6]
        [--rounds 2] [--json OUT.json]

The same global batches (``train.batch_size`` samples, prepared once by the real training dataset, with GT
sampling when ``--gt-db`` names a database the pipeline built for this config and split) train in three
ways, alternating for ``--rounds`` rounds in one invocation, so each layout meets the same machine state:

- ``1x1``: one process, one torch thread (the training default with one loader worker on 2 cores);
- ``1x2``: one process, two torch threads;
- ``2x1``: two gloo processes (the trainer's DDP: :class:`torch.nn.parallel.DistributedDataParallel` and
  :class:`det3d.distributed.GlobalBatchNorm`), one thread each, half the batch per process.

It prints seconds per global step and samples/s of each, and each one's ratio to ``1x1``. spconv's CPU
convs run on one thread whatever torch is given (det3d.spconv_compat, quirk 3), so with most of the step in
the sparse encoder a second thread can only speed up the dense neck and head. No data loading is timed:
the loader's worker (37-89 ms per sample) runs beside the training processes in real runs.
Run it on an otherwise idle machine; it prints the load average it started and ended with.
"""
from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import numpy as np
import torch

from det3d.config import load_detector_config
from det3d.dataset import DetectionDataset, input_config
from det3d.gt_sampling import GTDatabase
from det3d.model import CenterPoint
from det3d.pipeline import DataSpec, open_painted, open_reader
from det3d.structures import collate
from trainbase.layouts import compare_layouts, print_report


def build_step(cfg, examples, rank: int, world: int):
    """trainbase.layouts builder: the detector, DDP when world > 1, AdamW; step k trains on this rank's
    share of global batch k (the trainer's split: EpochBatchSampler gives rank r the r-th slice)."""
    torch.manual_seed(0)
    model = CenterPoint(cfg)
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    b = cfg.train.batch_size
    per = b // world
    batches = [collate(examples[i + rank * per:i + (rank + 1) * per]) for i in range(0, len(examples) - b + 1, b)]

    def step(k: int) -> None:
        batch = batches[k % len(batches)]
        losses = model.head.loss(net(*batch.inputs), batch.targets)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        opt.step()
    return step


def prepare(args):
    cfg = load_detector_config(args.config, args.set)
    spec = DataSpec(args.data, args.version, args.split, args.painted)
    reader = open_reader(spec, cfg)
    painted = open_painted(spec, reader, cfg)
    cfg = input_config(cfg, painted)
    db = None
    if cfg.augment.gt_sampling:
        if args.gt_db:
            db = GTDatabase.load(args.gt_db)
        else:
            cfg = load_detector_config(args.config, args.set + ["augment.gt_sampling=false"])
            cfg = input_config(cfg, painted)
            print("note: no --gt-db, GT sampling off (fewer points per sample than training sees)", file=sys.stderr)
    ds = DetectionDataset(reader, cfg, train=True, painted=painted, gt_db=db, seed=0)
    stride = max(1, len(reader) // args.samples)
    examples = [ds[(0, (i * stride) % len(reader))] for i in range(args.samples)]
    return cfg, examples


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "configs/det3d/synthetic_raw.yaml"))
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_train")
    ap.add_argument("--painted", help="painting store (painted configs)")
    ap.add_argument("--gt-db", help="a GT database built by train_det3d.py for this config and split")
    ap.add_argument("--samples", type=int, default=16, help="distinct samples (global batches cycle through them)")
    ap.add_argument("--steps", type=int, default=6, help="timed steps per layout and round")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of the three layouts")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", help="also write the numbers here")
    args = ap.parse_args(argv)
    cfg, examples = prepare(args)
    b = cfg.train.batch_size
    timing = compare_layouts(functools.partial(build_step, cfg, examples), args.steps, args.rounds, b,
                             log=lambda line: print(line, flush=True))
    out = {"config": args.config, "overrides": args.set, "batch_size": b, "gt_sampling": cfg.augment.gt_sampling,
           "voxels_per_sample": float(np.mean([len(e.voxels) for e in examples])), **timing}
    print_report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
