#!/usr/bin/env python3
"""Benchmark: our nuScenes detection metric (det3d.eval) vs the devkit's, same inputs, same process.

A synthetic val-like split: ``--samples`` samples with about 40 GT and 200 predictions each over
the 10 classes (class mix, ranges, noise and false positives roughly like a real detector's), a few
bicycle racks. Both sides get the same boxes; filtering is timed separately from the metric
(devkit: accumulate + calc_ap + calc_tp for every class and threshold, i.e. DetectionEval.evaluate).
Prints the times, the speed-up and whether every summary value agrees to 1e-9.

    python scripts/bench_eval.py --samples 500 --seed 0

``--cold N`` measures what a user meets instead: N fresh processes (after one untimed process that
fills the OS file cache), each timing ``import det3d.eval``, its first ``evaluate()`` and then warm
calls on the same split; medians over the processes. ``--numba-warm`` first runs a numba function
in each process, as the pipeline has (voxelization, NMS) before it evaluates.

    python scripts/bench_eval.py --samples 500 --seed 0 --cold 7
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from det3d.eval.boxes import DetectionBoxes, GroundTruth, RackBoxes
from det3d.eval.config import CVPR_2019
from det3d.eval.constants import ATTRIBUTE_ID, NO_ATTRIBUTE
from det3d.eval.evaluate import evaluate
from det3d.eval.filtering import filter_boxes
from det3d.eval.matching import accumulate
from det3d.eval.metrics import compute_metrics
from scenes.provenance import git_commit

# Rough nuScenes class frequencies and box sizes [w, l, h].
CLASS_P = np.array([0.43, 0.08, 0.015, 0.02, 0.012, 0.19, 0.012, 0.011, 0.09, 0.13])
SIZES = np.array([[1.95, 4.61, 1.72], [2.46, 6.74, 2.73], [2.94, 11.19, 3.47], [2.87, 12.01, 3.82],
                  [2.73, 6.38, 3.13], [0.66, 0.73, 1.76], [0.76, 2.10, 1.44], [0.60, 1.68, 1.27],
                  [0.40, 0.40, 1.06], [2.49, 0.49, 0.98]])
ATTRS = {0: "vehicle.parked", 1: "vehicle.moving", 2: "vehicle.moving", 3: "vehicle.parked", 4: "vehicle.parked",
         5: "pedestrian.moving", 6: "cycle.with_rider", 7: "cycle.without_rider"}


def _boxes(rng, tokens, sample_idx, centre, label, score, num_pts, vel_nan_p) -> DetectionBoxes:
    n = len(label)
    size = SIZES[label] * rng.uniform(0.85, 1.15, (n, 3))
    yaw = rng.uniform(-np.pi, np.pi, n)
    rot = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
    vel = rng.normal(0, 2, (n, 2))
    vel[rng.random(n) < vel_nan_p] = np.nan
    attr = np.array([ATTRIBUTE_ID[ATTRS[c]] if c in ATTRS else NO_ATTRIBUTE for c in label], dtype=np.int64)
    return DetectionBoxes(tokens, sample_idx, centre, size, rot, vel, label, score, attr, num_pts)


def make_split(n_samples: int, seed: int) -> tuple[GroundTruth, DetectionBoxes]:
    """GT (about 40 per sample) and predictions (about 200 per sample, results order = sample order)."""
    rng = np.random.default_rng(seed)
    tokens = tuple(f"{i:032x}" for i in range(n_samples))
    ego = np.stack([rng.uniform(-1500, 1500, n_samples), rng.uniform(-1500, 1500, n_samples),
                    np.zeros(n_samples)], axis=1)
    n_gt = rng.poisson(40, n_samples)
    g_s = np.repeat(np.arange(n_samples), n_gt)
    g_lab = rng.choice(10, size=g_s.size, p=CLASS_P / CLASS_P.sum())
    g_c = ego[g_s] + np.stack([rng.uniform(-60, 60, g_s.size), rng.uniform(-60, 60, g_s.size),
                               rng.uniform(-1, 2, g_s.size)], axis=1)
    g_pts = rng.choice([0, 2, 20, 200], size=g_s.size, p=[0.08, 0.2, 0.4, 0.32])
    gt = _boxes(rng, tokens, g_s, g_c, g_lab, np.full(g_s.size, -1.0), g_pts, 0.05)
    # Predictions: ~70 % of GT detected (some twice), the rest of the 200 are false positives.
    det = rng.random(g_s.size) < 0.7
    dup = det & (rng.random(g_s.size) < 0.3)
    src = np.concatenate([np.flatnonzero(det), np.flatnonzero(dup)])
    t_lab = np.where(rng.random(src.size) < 0.92, g_lab[src], rng.integers(0, 10, src.size))
    t_c = g_c[src] + rng.normal(0, 0.4, (src.size, 3)) * rng.choice([0.3, 1, 4], (src.size, 1))
    n_fp = np.maximum(200 - np.bincount(g_s[src], minlength=n_samples), 0)
    f_s = np.repeat(np.arange(n_samples), n_fp)
    f_c = ego[f_s] + np.stack([rng.uniform(-60, 60, f_s.size), rng.uniform(-60, 60, f_s.size),
                               rng.uniform(-1, 2, f_s.size)], axis=1)
    p_s = np.concatenate([g_s[src], f_s])
    order = np.lexsort((rng.random(p_s.size), p_s))  # grouped by sample, shuffled inside
    p_lab = np.concatenate([t_lab, rng.choice(10, size=f_s.size, p=CLASS_P / CLASS_P.sum())])[order]
    p_c = np.concatenate([t_c, f_c])[order]
    score = np.concatenate([rng.beta(4, 2, src.size), rng.beta(1, 5, f_s.size)])[order]
    score = np.round(score, 3)  # detectors emit rounded scores: many ties
    pred = _boxes(rng, tokens, p_s[order], p_c, p_lab, score, np.full(p_s.size, -1), 0.0)
    # Two bicycle racks per sample, where a few GT bikes stand.
    r_s = np.repeat(np.arange(n_samples), 2)
    r_c = ego[r_s] + np.stack([rng.uniform(-30, 30, r_s.size), rng.uniform(-30, 30, r_s.size), np.zeros(r_s.size)], 1)
    racks = RackBoxes(tokens, r_s, r_c, np.tile([2.0, 6.0, 1.5], (r_s.size, 1)), np.tile([1.0, 0, 0, 0], (r_s.size, 1)))
    return GroundTruth(gt, ego, racks), pred


def devkit_run(gt: GroundTruth, pred: DetectionBoxes) -> tuple[dict, float, float]:
    """The devkit on the same boxes: (summary, filter seconds, evaluate seconds)."""
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval

    # The test oracle drives the devkit without a NuScenes DB; it lives beside the tests (a file, not a package).
    oracle_path = Path(__file__).resolve().parents[1] / "tests" / "det3d" / "eval" / "_eval_oracle.py"
    spec = importlib.util.spec_from_file_location("_eval_oracle", oracle_path)
    oracle = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(oracle)
    FakeNusc, devkit_filter, to_eval_boxes = oracle.FakeNusc, oracle.devkit_filter, oracle.to_eval_boxes

    ego = {t: tuple(gt.ego_xyz[i]) for i, t in enumerate(gt.sample_tokens)}
    racks = {t: [] for t in gt.sample_tokens}
    for s, c, z, r in zip(gt.racks.sample_idx, gt.racks.translation, gt.racks.size, gt.racks.rotation):
        racks[gt.sample_tokens[s]].append((c.tolist(), z.tolist(), r.tolist()))
    nusc = FakeNusc(ego, racks)
    cfg = config_factory("detection_cvpr_2019")
    gt_eb, pred_eb = to_eval_boxes(gt.boxes.to_devkit()), to_eval_boxes(pred.to_devkit())
    t0 = time.perf_counter()
    gt_eb = devkit_filter(nusc, gt_eb, cfg.class_range)
    pred_eb = devkit_filter(nusc, pred_eb, cfg.class_range)
    t1 = time.perf_counter()
    ev = object.__new__(DetectionEval)
    ev.cfg, ev.verbose, ev.gt_boxes, ev.pred_boxes = cfg, False, gt_eb, pred_eb
    metrics, _ = ev.evaluate()
    t2 = time.perf_counter()
    summary = json.loads(json.dumps(metrics.serialize()))
    summary["meta"] = {}  # DetectionEval.main adds the results file's meta here
    return summary, t1 - t0, t2 - t1


def max_abs_diff(a, b) -> float:
    """Largest |a - b| over all numbers of two summaries (nan == nan); inf on a structural mismatch."""
    if isinstance(b, dict):
        if not isinstance(a, dict) or list(map(str, a)) != list(map(str, b)):
            return math.inf
        return max([max_abs_diff(a[k], b[k]) for k in b if k not in ("eval_time", "meta")] or [0.0])
    if isinstance(b, (int, float)) and not isinstance(b, bool):
        if math.isnan(float(a)) and math.isnan(float(b)):
            return 0.0
        return abs(float(a) - float(b))
    return 0.0 if a == b else math.inf


# One fresh process: numpy is loaded first (every caller has it), then the metric's import, its
# first evaluate() and warm calls are timed on their own.
_COLD_CHILD = """
import json, sys, time
import numpy as np
t0 = time.perf_counter()
import det3d.eval
t_import = time.perf_counter() - t0
numba_after_import = "numba" in sys.modules
import importlib.util
spec = importlib.util.spec_from_file_location("bench_eval", {script!r})
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)
make_split = bench.make_split
gt, pred = make_split({samples}, {seed})
if {numba_warm}:
    import numba
    numba.njit(lambda x: x + 1)(1)
t0 = time.perf_counter()
first = det3d.eval.evaluate(gt, pred)
t_first = time.perf_counter() - t0
warm = []
for _ in range(3):
    t0 = time.perf_counter()
    det3d.eval.evaluate(gt, pred)
    warm.append(time.perf_counter() - t0)
print(json.dumps({{"import": t_import, "first": t_first, "warm": sorted(warm)[1], "mean_ap": first.mean_ap,
                  "numba_after_import": numba_after_import, "scipy_linalg": "scipy.linalg" in sys.modules,
                  "module": det3d.eval.__file__}}))
"""


def cold_trial(samples: int, seed: int, numba_warm: bool) -> dict:
    """Import, first-call and warm times of the metric in one fresh interpreter."""
    code = _COLD_CHILD.format(script=str(Path(__file__).resolve()), samples=samples, seed=seed,
                              numba_warm=numba_warm)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def cold_main(args) -> None:
    """--cold: medians over fresh processes, after one untimed one."""
    cold_trial(args.samples, args.seed, args.numba_warm)
    trials = [cold_trial(args.samples, args.seed, args.numba_warm) for _ in range(args.cold)]
    for i, t in enumerate(trials):
        print(f"process {i}: import {t['import'] * 1e3:7.1f} ms | first evaluate() {t['first'] * 1e3:7.1f} ms | "
              f"warm {t['warm'] * 1e3:7.1f} ms | scipy.linalg loaded: {t['scipy_linalg']}")
    med = {k: statistics.median(t[k] for t in trials) for k in ("import", "first", "warm")}
    print(f"median of {args.cold} fresh processes{' (numba already warm)' if args.numba_warm else ''}: "
          f"import det3d.eval {med['import'] * 1e3:.1f} ms, first evaluate() {med['first'] * 1e3:.1f} ms, "
          f"warm evaluate() {med['warm'] * 1e3:.1f} ms (first - warm {(med['first'] - med['warm']) * 1e3:.1f} ms)")
    print(f"mAP {trials[0]['mean_ap']:.6f}; numba imported by det3d.eval: {trials[0]['numba_after_import']}; "
          f"metric from {trials[0]['module']}")
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}, commit {git_commit().label}, seed {args.seed}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of our metric (median reported)")
    ap.add_argument("--cold", type=int, default=0, metavar="N",
                    help="time import and first evaluate() in N fresh processes instead (no devkit run)")
    ap.add_argument("--numba-warm", action="store_true", help="with --cold: run a numba function first")
    args = ap.parse_args(argv)
    if args.cold:
        cold_main(args)
        return

    gt, pred = make_split(args.samples, args.seed)
    print(f"{args.samples} samples: {len(gt.boxes)} GT ({len(gt.boxes) / args.samples:.1f}/sample), "
          f"{len(pred)} predictions ({len(pred) / args.samples:.1f}/sample), {len(gt.racks)} racks")

    t0 = time.perf_counter()
    evaluate(gt, pred)  # first call: first-touch costs, kept out of the warm median (see --cold)
    first = time.perf_counter() - t0
    full, filt, metric = [], [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        gt_f = filter_boxes(gt.boxes, gt.ego_xyz, gt.racks, CVPR_2019.class_range)
        pred_f = filter_boxes(pred, gt.ego_xyz, gt.racks, CVPR_2019.class_range)
        t1 = time.perf_counter()
        ours = compute_metrics(accumulate(gt_f, pred_f, CVPR_2019.class_names, CVPR_2019.dist_ths), CVPR_2019)
        t2 = time.perf_counter()
        filt.append(t1 - t0)
        metric.append(t2 - t1)
        t0 = time.perf_counter()
        evaluate(gt, pred)
        full.append(time.perf_counter() - t0)
    ours_summary = json.loads(json.dumps(ours.summary()))

    dk_summary, dk_filter, dk_metric = devkit_run(gt, pred)
    diff = max_abs_diff(ours_summary, dk_summary)
    m_ours, f_ours, e_ours = statistics.median(metric), statistics.median(filt), statistics.median(full)
    print(f"ours   : metric (accumulate+AP+TP) {m_ours * 1e3:8.1f} ms | filtering {f_ours * 1e3:7.1f} ms | "
          f"evaluate() {e_ours * 1e3:8.1f} ms (median of {args.repeats}; first call {first:.2f} s)")
    print(f"devkit : metric (accumulate+AP+TP) {dk_metric * 1e3:8.1f} ms | filtering {dk_filter * 1e3:7.1f} ms")
    print(f"speed-up: metric {dk_metric / m_ours:.1f}x, filtering {dk_filter / f_ours:.1f}x, "
          f"filter+metric {(dk_filter + dk_metric) / e_ours:.1f}x")
    print(f"mAP {ours_summary['mean_ap']:.6f} (devkit {dk_summary['mean_ap']:.6f}), "
          f"NDS {ours_summary['nd_score']:.6f} (devkit {dk_summary['nd_score']:.6f})")
    print(f"equal to 1e-9: {diff <= 1e-9} (max |diff| {diff:.3g})")
    commit = git_commit().label
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}, commit {commit}, seed {args.seed}")
    if diff > 1e-9:
        raise SystemExit("results differ from the devkit")


if __name__ == "__main__":
    main()
