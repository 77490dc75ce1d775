#!/usr/bin/env python3
r"""Benchmark the detector on CPU: training samples/s, inference ms/frame, and where the time goes.

    scripts/bench_det3d.py --data DATAROOT --version v1.0-synthetic --split synthetic_train \
        [--config configs/det3d/synthetic_raw.yaml] [--samples 24] [--steps 12] [--val-frames 12]

Measured in one process, each against a reference run in the same process:
- the data pipeline (load 10 sweeps, GT sampling, augmentation, voxelization, targets) per sample, and
  our numba voxelizer against a plain numpy (np.unique) voxelizer on the same clouds;
- a training step per sample (forward, loss, backward, AdamW) of the config, against the same network
  with CenterPoint's unfused separate-branch head and a 64/128-channel neck (``--reference``);
- training throughput through the real loader (1 data worker, the thread policy of train_det3d.py);
- inference ms/frame (voxelize + network + decode + NMS, eval mode) of the trained-for-a-few-steps model;
- with ``--profile-step``: where one training step's time goes (cProfile: spconv's rulebook, gathers and
  scatter-adds, the GEMMs, the autograd engine's own C++ work), and the sparse encoder's effective GFLOP/s.
It prints a projection of one full run (epochs x train samples + the val inference) to compare with
the 12-minute budget; the authoritative number is a real `train_det3d.py` run, timed with `time`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from det3d.config import load_detector_config
from det3d.dataset import DetectionDataset, EpochBatchSampler, input_config, instance_map, training_boxes
from det3d.gt_sampling import build_database
from det3d.model import CenterPoint
from det3d.pipeline import DataSpec, cpu_threads, open_painted, open_reader
from det3d.profiling import step_profile
from det3d.structures import collate
from det3d.voxelize import voxelize

REFERENCE_OVERRIDES = ["neck.layer_nums=[1,2]", "neck.channels=[64,128]", "neck.upsample_channels=[64,64]",
                       "head.share_channels=64", "head.head_channels=64", "head.head_convs=2", "head.final_kernel=3"]


def numpy_voxelize(points, point_range, voxel_size, max_points, max_voxels):
    """Reference: sort-based hard voxelization (np.unique) with the same semantics as det3d.voxelize."""
    lo, vs = np.asarray(point_range[:3]), np.asarray(voxel_size)
    grid = np.round((np.asarray(point_range[3:]) - lo) / vs).astype(np.int64)
    cell = np.floor((points[:, :3].astype(np.float64) - lo) / vs).astype(np.int64)
    ok = np.flatnonzero(np.all((cell >= 0) & (cell < grid), axis=1))
    c = cell[ok]
    key = (c[:, 2] * grid[1] + c[:, 1]) * grid[0] + c[:, 0]
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    rank = np.empty(len(uniq), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
    vid = rank[inv]
    order = np.argsort(vid, kind="stable")
    counts = np.bincount(vid)
    pos = np.empty(len(vid), np.int64)
    pos[order] = np.arange(len(vid)) - np.repeat(np.cumsum(counts) - counts, counts)
    keep = (vid < max_voxels) & (pos < max_points)
    v, f = vid[keep], points[ok[keep]].astype(np.float64)
    n = min(len(uniq), max_voxels)
    sums = np.stack([np.bincount(v, f[:, ch], n) for ch in range(f.shape[1])], 1)
    return (sums / np.bincount(v, minlength=n)[:, None]).astype(np.float32)


def timed(fn, repeat: int):
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return float(np.median(walls)), float(np.median(cpus))


def train_step_time(cfg, examples, steps: int):
    torch.manual_seed(0)
    model = CenterPoint(cfg)
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    b = cfg.train.batch_size
    batches = [collate(examples[i:i + b]) for i in range(0, len(examples) - b + 1, b)]
    it = iter(range(10 ** 9))

    def step():
        batch = batches[next(it) % len(batches)]
        loss = model.loss(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    step()  # warm-up (spconv's first call)
    wall, cpu = timed(step, steps)
    return model, wall / b, cpu / b


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "configs/det3d/synthetic_raw.yaml"))
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_train")
    ap.add_argument("--painted", help="painting store (painted configs)")
    ap.add_argument("--samples", type=int, default=24, help="samples used for the data and step timings")
    ap.add_argument("--steps", type=int, default=12, help="timed training steps per variant")
    ap.add_argument("--loader-steps", type=int, default=12, help="steps timed through the real DataLoader")
    ap.add_argument("--train-samples", type=int, default=480, help="for the full-run projection")
    ap.add_argument("--val-samples", type=int, default=160, help="for the full-run projection")
    ap.add_argument("--checkpoint", help="time inference with this trained model (model.pt); default: the model "
                                         "trained for the few benchmark steps, whose many low-score candidates "
                                         "make decoding slower than a trained model's")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", help="also write the numbers here")
    ap.add_argument("--profile-step", action="store_true", help="also profile one training step (spconv's parts)")
    args = ap.parse_args(argv)

    cfg = load_detector_config(args.config, args.set)
    threads = cpu_threads(cfg.train.num_workers)
    torch.set_num_threads(threads)
    spec = DataSpec(args.data, args.version, args.split, args.painted)
    reader = open_reader(spec, cfg)
    painted = open_painted(spec, reader, cfg)
    cfg = input_config(cfg, painted)
    n = max(args.samples, cfg.train.batch_size)       # small splits are cycled through
    plain = DetectionDataset(reader, cfg, train=False, painted=painted)
    t0 = time.perf_counter()
    raw = [plain.load(i % len(reader)) for i in range(n)]
    load_ms = 1000 * (time.perf_counter() - t0) / n
    db = build_database(((t, p, training_boxes(b)) for t, p, b, _ in raw[:len(reader)]), cfg.augment.db_min_points,
                        instance_map(reader)) if cfg.augment.gt_sampling else None
    ds = DetectionDataset(reader, cfg, train=True, painted=painted, gt_db=db, seed=0)
    ds[(n, 0)]  # compiles the numba kernels (GT paste, augmentation, voxelizer): seconds, once per process
    t0 = time.perf_counter()
    examples = [ds[(i // len(reader), i % len(reader))] for i in range(n)]
    data_ms = 1000 * (time.perf_counter() - t0) / n
    vc = cfg.voxel
    clouds = [p for _, p, _, _ in raw[:8]]
    ours = timed(lambda: [voxelize(p, vc.point_range, vc.voxel_size, vc.max_points_per_voxel, vc.max_voxels_train)
                          for p in clouds], 3)[0] / len(clouds)
    ref = timed(lambda: [numpy_voxelize(p, vc.point_range, vc.voxel_size, vc.max_points_per_voxel, vc.max_voxels_train)
                         for p in clouds], 3)[0] / len(clouds)

    model, step_wall, step_cpu = train_step_time(cfg, examples, args.steps)
    profile = step_profile(model, collate(examples[:cfg.train.batch_size])) if args.profile_step else None
    ref_cfg = input_config(load_detector_config(args.config, args.set + REFERENCE_OVERRIDES), painted)
    _, ref_wall, ref_cpu = train_step_time(ref_cfg, examples, max(3, args.steps // 3))

    # the real loader: 1 worker prepares batches while the main process trains
    sampler = EpochBatchSampler(len(reader), min(cfg.train.batch_size, len(reader)), 0)
    loader = torch.utils.data.DataLoader(ds, batch_sampler=sampler, collate_fn=collate,
                                         num_workers=cfg.train.num_workers, persistent_workers=cfg.train.num_workers > 0)
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    done, epoch = 0, 0
    t0 = None
    while done < args.loader_steps + 1:
        sampler.set_epoch(epoch)
        for batch in loader:
            if done == 1:
                t0 = time.perf_counter()      # after the worker's start-up and the first batch
            loss = model.loss(batch)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            done += 1
            if done >= args.loader_steps + 1:
                break
        epoch += 1
    loader_sps = (done - 1) * sampler.batch / (time.perf_counter() - t0)

    if args.checkpoint:
        from det3d.pipeline import load_model
        model = load_model(args.checkpoint)
        if model.cfg.points.channels != cfg.points.channels:
            raise SystemExit(f"{args.checkpoint}: trained on {model.cfg.points.channels}-channel points, the config has "
                             f"{cfg.points.channels}")
        cfg = model.cfg
    model.eval()
    evald = DetectionDataset(reader, cfg, train=False, painted=painted)
    frames = [collate([evald[i % len(reader)]]) for i in range(12)]
    with torch.no_grad():
        model.predict(frames[0])
        infer_s = timed(lambda: [model.predict(f) for f in frames], 2)[0] / len(frames)
        net_s = timed(lambda: [model(*f.inputs) for f in frames], 2)[0] / len(frames)
    prep_s = timed(lambda: [evald[i % len(reader)] for i in range(len(frames))], 2)[0] / len(frames)
    epochs = load_detector_config(args.config, args.set).train.epochs
    projected = epochs * args.train_samples / loader_sps + args.val_samples * (infer_s + prep_s)
    out = {
        "config": args.config, "overrides": args.set, "checkpoint": args.checkpoint, "threads": threads, "workers": cfg.train.num_workers,
        "voxels_per_sample": float(np.mean([len(e.voxels) for e in examples])),
        "points_per_sample": float(np.mean([e.num_points for e in examples])),
        "load_ms_per_sample": load_ms, "data_pipeline_ms_per_sample": data_ms,
        "voxelize_ms": 1000 * ours, "voxelize_numpy_reference_ms": 1000 * ref, "voxelize_speedup": ref / ours,
        "train_step_s_per_sample": step_wall, "train_step_cpu_s_per_sample": step_cpu,
        "reference_train_step_s_per_sample": ref_wall, "train_step_speedup_vs_reference": ref_wall / step_wall,
        "loader_train_samples_per_s": loader_sps,
        "inference_ms_per_frame": 1000 * (infer_s + prep_s), "inference_network_ms_per_frame": 1000 * net_s,
        "inference_decode_ms_per_frame": 1000 * (infer_s - net_s), "inference_prepare_ms_per_frame": 1000 * prep_s,
        "projected_full_run_min": projected / 60, "epochs": epochs,
        "load_average": os.getloadavg(),
    }
    if profile is not None:
        out["step_profile"] = profile
    for k, v in out.items():
        print(f"{k:38s} {v:.3f}" if isinstance(v, float) else f"{k:38s} {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
