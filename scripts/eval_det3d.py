#!/usr/bin/env python3
r"""Evaluate a nuScenes detection results file with our metric (and, optionally, the official devkit).

    scripts/eval_det3d.py --results runs/x/results_val.json --data DATAROOT --version v1.0-trainval \
        --split val --out runs/x/eval [--plots] [--devkit]

Writes OUT/metrics_summary.json and OUT/metrics_details.json (the devkit's layouts), with --plots the
per-class precision-recall curves, and prints the devkit-style report. --devkit (needs the nuScenes devkit
installed) also runs the official DetectionEval on the same file and fails unless every value of the two
summaries agrees to 1e-9.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from det3d.eval.compare import summary_differences
from det3d.eval.evaluate import evaluate_results_file, format_summary
from det3d.eval.gt_loader import load_ground_truth
from det3d.eval.results_json import ResultsFormatError
from scenes.errors import DataError


def devkit_summary(results: Path, dataroot: str, version: str, split: str, out: Path) -> dict:
    """The official devkit's metrics summary of the same results file."""
    from nuscenes.eval.detection.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    from nuscenes.nuscenes import NuScenes
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    ev = DetectionEval(nusc, config_factory("detection_cvpr_2019"), str(results), split, str(out), verbose=False)
    metrics, _ = ev.evaluate()
    return metrics.serialize()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", required=True, help="official results JSON")
    ap.add_argument("--data", required=True, help="nuScenes-schema dataroot")
    ap.add_argument("--version", required=True)
    ap.add_argument("--split", required=True)
    ap.add_argument("--out", required=True, help="folder for metrics_summary.json / metrics_details.json")
    ap.add_argument("--plots", action="store_true", help="also write per-class PR curves")
    ap.add_argument("--devkit", action="store_true", help="cross-check with the official nuScenes devkit")
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        gt = load_ground_truth(args.data, args.version, args.split)
        summary = evaluate_results_file(args.results, gt, output_dir=out, render_curves=args.plots)
    except (DataError, ResultsFormatError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_summary(summary))
    if args.devkit:
        try:
            theirs = devkit_summary(Path(args.results), args.data, args.version, args.split, out / "devkit")
        except ImportError:
            print("error: --devkit needs the nuScenes devkit (pip install --no-deps nuscenes-devkit==1.2.0)",
                  file=sys.stderr)
            return 2
        diff = summary_differences(summary, theirs)
        if diff:
            print("devkit disagrees:\n  " + "\n  ".join(diff[:20]), file=sys.stderr)
            return 1
        print(f"devkit agrees on every value (mAP {theirs['mean_ap']:.6f}, NDS {theirs['nd_score']:.6f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
