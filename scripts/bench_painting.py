#!/usr/bin/env python3
"""Benchmark the paint op against a straightforward per-camera numpy reference (painting.reference), in one
process.

    scripts/bench_painting.py [--data tests/data/nuscenes_sample] [--threads 2] [--strides 4,1] [--runs 7]

The real keyframe stands in for a 10-sweep cloud by repetition, two ways: "raw x10" (all 34,688 points,
min_distance 0, 8,274 of them self-hits within 1 m of the sensor: 346,880 points) and "reader x13" (the
26,414 points the reader keeps with min_distance 1 m: 343,382 points). The 6 cameras get random float16
score maps at each stride (full resolution 1600 x 900, or stride 4). Both
implementations run on the same inputs; the outputs must be identical (bit for bit: the reference does the
same float32 operations in the same order). Prints points x cameras per second, ms per frame and the
speed-up, for the default policy with and without the occlusion filter.

    scripts/bench_painting.py --store runs/benchmark/painted/lwsis_s0/synthetic_train [--samples 40]

times the store's sample decoder instead (``painting.store.decode_painted``, what every det3d loader step
reads) against the numpy reference (``painting.reference.reference_decode``) on the store's first sample
files, file reads included and warm in the page cache; the outputs must be identical bit for bit.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from painting.config import OcclusionConfig
from painting.reference import reference_decode, reference_paint
from painting.views import views_from_sample
from scenes.layout import NUM_SCORE_CHANNELS, SCORES_START

REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "nuscenes_sample"


def random_maps(sample, stride: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    maps = {}
    for name, cam in sample.cameras.items():
        m = rng.random((NUM_SCORE_CHANNELS, -(-cam.height // stride), -(-cam.width // stride)), dtype=np.float32) ** 4
        maps[name] = (m / m.sum(axis=0)).astype(np.float16)
    return maps


def _time(fn, runs: int) -> tuple[float, object]:
    out = fn()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def _compare(points, views, occ, runs: int, threads: int) -> dict:
    """Reference and kernel on the same inputs: times (median), throughput, bit-identity; plus 1 thread."""
    from painting.paint import paint, set_threads
    t_ref, ref = _time(lambda: reference_paint(points, views, occlusion=occ), max(1, runs // 3))
    t_ours, ours = _time(lambda: paint(points, views, occlusion=occ), runs)
    buf = np.empty_like(ours)
    t_reuse, _ = _time(lambda: paint(points, views, occlusion=occ, out=buf), runs)
    set_threads(1)
    t_one, _ = _time(lambda: paint(points, views, occlusion=occ), runs)
    set_threads(threads)
    pc = len(points) * len(views)
    return {"occlusion": occ is not None, "points": len(points), "cameras": len(views),
            "ours_ms": round(t_ours * 1e3, 2), "ours_reused_out_ms": round(t_reuse * 1e3, 2),
            "ours_1thread_ms": round(t_one * 1e3, 2),
            "reference_ms": round(t_ref * 1e3, 1), "speedup": round(t_ref / t_ours, 1),
            "ours_Mpc_per_s": round(pc / t_ours / 1e6, 1), "reference_Mpc_per_s": round(pc / t_ref / 1e6, 1),
            "identical": bool(np.array_equal(ref.view(np.uint32), ours.view(np.uint32))),
            "seen": round(float((ours[:, SCORES_START:].sum(1) > 0).mean()), 4)}


def bench_decode(store: Path, samples: int, runs: int) -> dict:
    """decode_painted vs np.load + reference_decode over the first ``samples`` files of a store, best of
    ``runs`` passes each (alternating), after one pass that warms the page cache and compiles the kernel."""
    from painting.store import SAMPLES_DIR, decode_painted

    files = sorted((store / SAMPLES_DIR).glob("*.npy"))[:samples]
    if not files:
        raise SystemExit(f"error: {store / SAMPLES_DIR}: no sample files")

    def reference(f: Path) -> np.ndarray:
        return reference_decode(np.load(f, allow_pickle=False))

    identical, total = True, 0
    for f in files:   # one sample at a time: 40 decoded samples of both kinds would hold over 1 GB
        ours = decode_painted(f)
        identical = np.array_equal(ours.view(np.uint32), reference(f).view(np.uint32)) and identical
        total += len(ours)
    points = total / len(files)
    best = {"ours": float("inf"), "reference": float("inf")}
    for _ in range(runs):
        for name, fn in (("ours", decode_painted), ("reference", reference)):
            t0 = time.perf_counter()
            for f in files:
                fn(f)
            best[name] = min(best[name], (time.perf_counter() - t0) / len(files))
    return {"store": str(store), "samples": len(files), "points_per_sample": round(points),
            "ours_ms": round(best["ours"] * 1e3, 2), "reference_ms": round(best["reference"] * 1e3, 2),
            "speedup": round(best["reference"] / best["ours"], 1), "identical": identical,
            "loadavg": [round(x, 2) for x in os.getloadavg()]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(REAL))
    ap.add_argument("--clouds", default="raw,reader", help="which clouds: raw (x10), reader (x13)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--strides", default="4,1", help="score-map strides to run")
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--store", type=Path, help="time the store decoder on this painted store split instead")
    ap.add_argument("--samples", type=int, default=40, help="with --store: sample files to decode")
    args = ap.parse_args(argv)
    if args.store is not None:
        row = bench_decode(args.store, args.samples, args.runs)
        print(json.dumps(row))
        return 0 if row["identical"] else 1

    from painting.paint import set_threads
    from scenes.sample_json import load_sample_json
    threads = set_threads(args.threads)
    clouds = {"raw": (0.0, 10), "reader": (1.0, 13)}
    rng = np.random.default_rng(args.seed)
    load = os.getloadavg()
    results = []
    for cloud in args.clouds.split(","):
        min_distance, repeat = clouds[cloud]
        sample, _ = load_sample_json(args.data, min_distance=min_distance)
        points = np.ascontiguousarray(np.tile(sample.points, (repeat, 1)))
        for stride in (int(s) for s in args.strides.split(",")):
            views = views_from_sample(sample, random_maps(sample, stride, rng))
            for occ in (None, OcclusionConfig(enabled=True)):
                row = _compare(points, views, occ, args.runs, threads)
                row = {"cloud": f"{cloud} x{repeat}", "stride": stride, **row}
                results.append(row)
                print(json.dumps(row), flush=True)
    print(json.dumps({"threads": threads, "loadavg_before": [round(x, 2) for x in load],
                      "loadavg_after": [round(x, 2) for x in os.getloadavg()], "cpus": os.cpu_count()}))
    return 0 if all(r["identical"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
