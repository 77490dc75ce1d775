#!/usr/bin/env python3
"""Painting accuracy against ground-truth 3D boxes, for each overlap policy with and without the occlusion filter.

    scripts/eval_painting.py --data DIR --version V --split S (--oracle | --scores DIR) [--nsweeps 10]
        [--oracle-stride 1] [--config configs/painting/default.yaml] [--set occlusion.rel_tol=0.2] [--out FILE.json]

For every sample of the split, each variant paints the merged cloud and is scored per point (painting.metrics):
keyframe points against the keyframe boxes; sweep points against the boxes moved back to the sweep's time by
their velocity, split into static and moving (> 1 m/s) objects, to show the error of painting sweeps with the
keyframe images. Counts are pooled over all samples. Prints one JSON object per variant and a markdown table.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from painting.config import POLICIES, ConfigError, load_paint_config
from painting.job import DatasetSpec
from painting.metrics import moving_mask, point_agreement, seen_and_argmax, sweep_gt_channels
from painting.paint import paint_with_config
from painting.sources import DirectorySource, OracleSource
from painting.views import views_from_sample
from scenes.errors import DataError
from scenes.fileio import atomic_write_json
from scenes.layout import RAW_FIELDS

REPO = Path(__file__).resolve().parents[1]
LAG_BINS = (0.0, 0.001, 0.15, 0.3, 0.5)   # keyframe, then sweeps by time lag (s)


def _rounded(x: float) -> float | None:
    return None if np.isnan(x) else round(x, 4)


def _score(gt, pred, seen, multi):
    """painting.metrics.point_agreement over all points and over those two or more cameras painted."""
    fg = gt > 0
    allp = point_agreement(gt, pred, seen)
    over = point_agreement(gt[multi], pred[multi], seen[multi])
    return {"points": int(len(gt)), "fg_points": int(fg.sum()),
            **{k: _rounded(allp[k]) for k in ("fg_seen", "fg_recall", "fg_precision", "bg_bleed")},
            "overlap_points": int(multi.sum()), "overlap_fg_recall": _rounded(over["fg_recall"]),
            "overlap_bg_bleed": _rounded(over["bg_bleed"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", required=True)
    ap.add_argument("--split")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--oracle", action="store_true")
    src.add_argument("--scores", metavar="DIR")
    ap.add_argument("--oracle-stride", type=int, default=1)
    ap.add_argument("--nsweeps", type=int, default=10)
    ap.add_argument("--config", default=str(REPO / "configs" / "painting" / "default.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", help="write the results as JSON here too")
    args = ap.parse_args(argv)
    try:
        base = load_paint_config(args.config, args.set)
        spec = DatasetSpec(args.data, args.version, args.split, args.nsweeps)
        dataset = spec.open()
        source = (OracleSource(args.data, args.version, args.oracle_stride) if args.oracle
                  else DirectorySource(args.scores))
        variants = [dataclasses.replace(base, policy=p, occlusion=dataclasses.replace(base.occlusion, enabled=o))
                    for o in (False, True) for p in POLICIES]
        acc: dict[int, dict[str, list]] = {k: {"gt": [], "pred": [], "seen": [], "multi": [], "lag": [], "moving": []}
                                           for k in range(len(variants))}
        for token in dataset.tokens:
            sample = dataset.load(token)
            views = views_from_sample(sample, source.score_maps(sample))
            gt = sweep_gt_channels(sample.points, sample.boxes)
            moving = moving_mask(sample.points, sample.boxes)
            for k, cfg in enumerate(variants):
                res = paint_with_config(sample.points, views, cfg)
                seen, pred = seen_and_argmax(res.painted)
                nseen = np.array([bin(b).count("1") for b in range(1 << len(views))])[res.seen_by] \
                    if len(views) <= 12 else np.zeros(len(gt), int)
                a = acc[k]
                a["gt"].append(gt)
                a["pred"].append(pred)
                a["seen"].append(seen)
                a["multi"].append(nseen >= 2)
                a["lag"].append(sample.points[:, RAW_FIELDS.index("time_lag")])
                a["moving"].append(moving)
        rows = []
        for k, cfg in enumerate(variants):
            a = {key: np.concatenate(v) for key, v in acc[k].items()}
            key = a["lag"] == 0
            row = {"policy": cfg.policy, "occlusion": cfg.occlusion.enabled, "keyframe": _score(
                a["gt"][key], a["pred"][key], a["seen"][key], a["multi"][key]), "sweeps": {}}
            for lo, hi in zip(LAG_BINS[:-1], LAG_BINS[1:]):
                sel = (a["lag"] >= lo) & (a["lag"] < hi) if lo > 0 else key
                for name, mv in (("static", ~a["moving"]), ("moving", a["moving"])):
                    s = sel & mv
                    fg = (a["gt"] > 0) & s & a["seen"]
                    label = "keyframe" if lo == 0 else f"lag [{lo:.2f}, {hi:.2f}) s"
                    row["sweeps"][f"{name} {label}"] = {
                        "fg_points": int(fg.sum()),
                        "fg_recall": round(float((fg & (a["pred"] == a["gt"])).mean() / fg.mean()), 4) if fg.any() else None}
            rows.append(row)
            print(json.dumps(row), flush=True)
        print("\n| policy | occlusion | fg seen | fg recall | fg precision | bg bleed | overlap fg recall | overlap bleed |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            kf = r["keyframe"]
            print(f"| {r['policy']} | {'on' if r['occlusion'] else 'off'} | {kf['fg_seen']} | {kf['fg_recall']} | "
                  f"{kf['fg_precision']} | {kf['bg_bleed']} | {kf['overlap_fg_recall']} | {kf['overlap_bg_bleed']} |")
        if args.out:
            atomic_write_json(args.out, {"data": args.data, "version": args.version, "split": args.split,
                                         "nsweeps": args.nsweeps, "source": source.describe(),
                                         "base_config": base.to_dict(), "results": rows}, indent=1)
    except (DataError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
