#!/usr/bin/env python3
"""Benchmark the paint op against a straightforward per-camera numpy reference, in one process.

    scripts/bench_painting.py [--data tests/data/nuscenes_sample] [--threads 2] [--strides 4,1] [--runs 7]

The real keyframe stands in for a 10-sweep cloud by repetition, two ways: "raw x10" (all 34,688 points,
min_distance 0, 8,274 of them self-hits within 1 m of the sensor: 346,880 points) and "reader x13" (the
26,414 points the reader keeps with min_distance 1 m: 343,382 points). The 6 cameras get random float16
score maps at each stride (full resolution 1600 x 900, or stride 4). Both
implementations run on the same inputs; the outputs must be identical (bit for bit: the reference does the
same float32 operations in the same order). Prints points x cameras per second, ms per frame and the
speed-up, for the default policy with and without the occlusion filter.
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
from painting.paint import zbuffer_cells
from painting.views import CameraView, views_from_sample

REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "nuscenes_sample"
F32 = np.float32


def _lex_better(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[M, 11] rows: a ranks before b (lower background, then higher class scores in channel order)."""
    res = np.zeros(len(a), bool)
    for c in range(a.shape[1] - 1, 0, -1):
        res = (a[:, c] > b[:, c]) | ((a[:, c] == b[:, c]) & res)
    return (a[:, 0] < b[:, 0]) | ((a[:, 0] == b[:, 0]) & res)


def reference_paint(points: np.ndarray, views: list[CameraView], policy: str = "max_foreground",
                    occlusion: OcclusionConfig | None = None, min_depth: float = 1.0) -> np.ndarray:
    """Per camera: project all points, mask, gather the map pixels, normalise; then combine the cameras.

    Plain numpy with full-size temporaries, written for clarity. ``mean`` sums in camera order: it equals the
    kernel's rank-order sum exactly where at most two cameras see a point (true for the nuScenes rig).
    """
    n = len(points)
    x, y, z = (points[:, k].astype(F32) for k in range(3))
    md = F32(min_depth)
    per_cam = []
    for view in views:
        m = view.lidar2img[:3, :4].astype(F32)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            d = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3]
            inv = F32(1.0) / d
            uh = (m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3]) * inv + F32(0.5)
            wh = (m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3]) * inv + F32(0.5)
            fu, fw = np.floor(uh), np.floor(wh)
            ok = (d > md) & (fu >= 0) & (fu < F32(view.width)) & (fw >= 0) & (fw < F32(view.height))
        idx = np.flatnonzero(ok)
        if occlusion is not None and occlusion.enabled:
            idx = idx[~_occluded(d[idx], fu[idx], fw[idx], view, occlusion)]
        sx, sy = (F32(s) for s in view.map_scale)
        h, w = view.scores.shape[1:]
        mc = np.minimum(np.floor(uh[idx] * sx).astype(np.int64), w - 1)
        mr = np.minimum(np.floor(wh[idx] * sy).astype(np.int64), h - 1)
        g = view.scores[:, mr, mc].T.astype(F32)                       # [M, 11]
        s = g[:, 0].copy()
        for c in range(1, g.shape[1]):
            s = s + g[:, c]
        good = (g >= 0).all(axis=1) & (s > 0) & np.isfinite(s)
        per_cam.append((idx[good], g[good] * (F32(1.0) / s[good])[:, None]))
    out = np.zeros((n, 16), F32)
    out[:, :5] = points[:, :5]
    count = np.zeros(n, np.int64)
    for idx, _ in per_cam:
        count[idx] += 1
    acc = np.zeros((n, 11), F32)
    have = np.zeros(n, bool)
    for idx, rows in per_cam:
        if policy == "max_foreground":
            take = ~have[idx] | _lex_better(rows, acc[idx])
            acc[idx[take]] = rows[take]
        elif policy == "mean":
            acc[idx] = np.where(have[idx, None], acc[idx] + rows, rows)
        else:
            acc[idx] = np.where(have[idx, None], np.maximum(acc[idx], rows), rows)
        have[idx] = True
    multi = count > 1
    if policy == "mean":
        acc[multi] = acc[multi] / count[multi, None].astype(F32)
    elif policy == "elementwise_max":
        s = acc[multi, 0].copy()
        for c in range(1, 11):
            s = s + acc[multi, c]
        acc[multi] = acc[multi] * (F32(1.0) / s)[:, None]
    out[:, 5:] = acc
    return out


def _occluded(d, fu, fw, view: CameraView, occ: OcclusionConfig) -> np.ndarray:
    """The z-buffer test for the in-view points of one camera (np.minimum.at + a shifted-window min)."""
    cell = int(zbuffer_cells([view], occ)[0])
    gw, gh = -(-view.width // cell), -(-view.height // cell)
    ci = (fw.astype(np.int64) // cell) * gw + fu.astype(np.int64) // cell
    zb = np.full(gw * gh, F32(3.0e38), F32)
    np.minimum.at(zb, ci, d)
    zb = zb.reshape(gh, gw)
    rx, ry = occ.window_x, occ.window_y
    pad = np.pad(zb, ((0, 0), (rx, rx)), constant_values=F32(3.0e38))
    zb = np.min([pad[:, k:k + gw] for k in range(2 * rx + 1)], axis=0)
    pad = np.pad(zb, ((ry, ry), (0, 0)), constant_values=F32(3.0e38))
    zb = np.min([pad[k:k + gh] for k in range(2 * ry + 1)], axis=0).reshape(-1)
    return d > zb[ci] * (F32(1.0) + F32(occ.rel_tol)) + F32(occ.abs_tol)


def random_maps(sample, stride: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    maps = {}
    for name, cam in sample.cameras.items():
        m = rng.random((11, -(-cam.height // stride), -(-cam.width // stride)), dtype=np.float32) ** 4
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
            "seen": round(float((ours[:, 5:].sum(1) > 0).mean()), 4)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(REAL))
    ap.add_argument("--clouds", default="raw,reader", help="which clouds: raw (x10), reader (x13)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--strides", default="4,1", help="score-map strides to run")
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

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
