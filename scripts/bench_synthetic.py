#!/usr/bin/env python3
"""Throughput of the synthetic world generator (keyframes per minute, 10 sweeps + 6 cameras each).

    scripts/bench_synthetic.py [--config configs/world/benchmark.yaml] [--scenes 2] [--workers 2] [--full]

1. Design check, one process, same keyframes: one raycasting scene (static + moving objects) built per
   timestamp (ours) against the reference design, a static scene built once per scene plus a small
   dynamic one per timestamp (two BVH traversals per ray).
   Prints CPU seconds per keyframe of each (robust to a busy machine) and the ratio.
2. Throughput: generate ``--scenes`` whole scenes of the config (``--full``: all of them) into a fresh
   folder with ``--workers`` processes; prints keyframes/min over the wall time.
The load average is printed before and after: other jobs on the machine slow every wall-clock number
down, so the workers' CPU seconds per keyframe (and the rate two idle cores would give) are printed too.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from scenes.synthetic import generator as gen
from scenes.synthetic.config import load_world_config
from scenes.synthetic.job import generate_dataset
from scenes.synthetic.mesh import RayWorld, SceneMesh


class SplitRayWorld(RayWorld):
    """The alternative design: a static scene built once per scene, a dynamic one per timestamp."""

    def __init__(self, static: SceneMesh, dynamic: SceneMesh, nthreads: int = 1):
        super().__init__(static, dynamic, nthreads, merged=False)


def design_check(cfg, keyframes: int) -> dict:
    c = load_world_config_override(cfg, keyframes)
    out = {}
    for name, cls in (("ours", RayWorld), ("reference", SplitRayWorld)):
        tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
        gen.RayWorld = cls
        try:
            gen.generate_scene(c, 0, 0, tmp, "v1.0-synthetic")  # warm-up (numba caches, imports)
            t0 = time.process_time()  # CPU time: robust to other jobs on the machine
            gen.generate_scene(c, 0, 0, tmp, "v1.0-synthetic")
            out[name] = (time.process_time() - t0) / keyframes
        finally:
            gen.RayWorld = RayWorld
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def load_world_config_override(cfg_path, keyframes):
    return load_world_config(cfg_path, [f"scene.keyframes={keyframes}"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "configs/world/benchmark.yaml"))
    ap.add_argument("--scenes", type=int, default=2, help="whole scenes to generate for the throughput run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="generate every scene of the config")
    ap.add_argument("--design-keyframes", type=int, default=3, help="keyframes for the design check (0 = skip)")
    ap.add_argument("--out", help="keep the generated world here (default: a temporary folder)")
    args = ap.parse_args(argv)
    report = {"config": args.config, "cpus": os.cpu_count(), "load_before": os.getloadavg()}
    if args.design_keyframes:
        d = design_check(args.config, args.design_keyframes)
        report["design_s_per_keyframe"] = {k: round(v, 3) for k, v in d.items()}
        report["design_speedup_vs_reference"] = round(d["reference"] / d["ours"], 2)
        print(f"design: ours (one scene per timestamp) {d['ours']:.2f} CPU s/keyframe, static + dynamic scenes "
              f"{d['reference']:.2f} CPU s/keyframe -> ours is {d['reference'] / d['ours']:.2f}x", flush=True)
    cfg = load_world_config(args.config)
    n = cfg.num_scenes if args.full else min(args.scenes, cfg.num_scenes)
    if not args.full:  # the first n scenes, as train scenes of a smaller world of the same config
        cfg = load_world_config(args.config, [f"train_scenes={n}", "val_scenes=0"])
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_synth_world_"))
    t0 = time.perf_counter()
    summary = generate_dataset(cfg, 0, out, workers=args.workers, progress=True)
    wall = time.perf_counter() - t0
    kf = sum(len(s["keyframe_points"]) for s in summary["generated"])
    cpu_per_kf = sum(s["cpu_seconds"] for s in summary["generated"]) / kf
    report.update({"cpu_s_per_keyframe": round(cpu_per_kf, 3),
                   "keyframes_per_min_if_2_idle_cores": round(2 * 60 / cpu_per_kf, 1)})
    report.update({"scenes": n, "keyframes": kf, "workers": args.workers, "wall_s": round(wall, 1),
                   "keyframes_per_min": round(60 * kf / wall, 1), "load_after": os.getloadavg(),
                   "mean_points_per_keyframe_sweep": float(np.mean([p for s in summary["generated"]
                                                                    for p in s["keyframe_returns"]]))})
    print(f"throughput: {kf} keyframes in {wall:.1f} s with {args.workers} workers -> "
          f"{60 * kf / wall:.1f} keyframes/min; {cpu_per_kf:.2f} CPU s per keyframe in the workers "
          f"(= {2 * 60 / cpu_per_kf:.0f} keyframes/min on 2 idle cores)", flush=True)
    print(json.dumps(report))
    if not args.out:
        shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
