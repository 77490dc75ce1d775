#!/usr/bin/env python3
r"""Choose painting's detection threshold (``min_score``) on held-out TRAINING scenes, from the 3D boxes only.

    .venv/bin/python scripts/seg2d_paint_threshold.py --ckpt runs/lc/boxinst_lr0.0003/snapshots/model_003000.pt \
        --data runs/benchmark/world --split configs/splits/benchmark_train_holdout.json --out runs/paint_thresh

The checkpoint must not have trained on the split (the learning-curve models train on
``benchmark_train_fit`` and hold ``benchmark_train_holdout`` out). Each keyframe's points are painted with
the segmenter's score maps, keeping only instances scoring >= t, for every t; with the occlusion filter off
and on. Against the ground-truth 3D boxes (the weak labels training sees; no masks): ``bg_bleed`` (seen
points outside every box painted a class), ``fg_recall`` (seen object points painted their box's class)
and their balance ``(fg_recall + 1 - bg_bleed) / 2``, which picks t. Writes OUT/paint_threshold.json and a
plot OUT/paint_threshold.png; prints the table.

On the validation split it only reports (the bleed of a final model, docs/RESULTS.md): the table then marks
the best balance, but a threshold is never chosen there.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

COUNTS = ("bg_seen", "bg_fg", "fg_seen", "fg_right")


def _counts(painted: np.ndarray, gt: np.ndarray) -> np.ndarray:
    from painting.metrics import seen_and_argmax

    seen, pred = seen_and_argmax(painted)
    fg = gt > 0
    return np.array([(~fg & seen).sum(), (~fg & seen & (pred > 0)).sum(), (fg & seen).sum(),
                     (fg & seen & (pred == gt)).sum()], np.int64)


def _rates(c: np.ndarray) -> dict[str, float]:
    bleed, recall = c[1] / max(c[0], 1), c[3] / max(c[2], 1)
    return {"bg_bleed": 100 * bleed, "fg_recall": 100 * recall, "balanced": 100 * (recall + 1 - bleed) / 2}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", required=True, help="held-out training scenes (a split file), or a split to report on")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    import torch
    from tqdm import tqdm

    from painting.config import load_paint_config
    from painting.metrics import gt_channels
    from painting.paint import paint_with_config
    from painting.paint import set_threads
    from painting.views import views_from_sample
    from scenes import NuScenesReader
    from scenes.fileio import atomic_write_json
    from scenes.provenance import git_commit
    from scenes.splits import split_label
    from seg2d.inference import SegmenterScoreSource, combine_scores, predict
    from seg2d.model import RawPrediction

    torch.set_num_threads(args.threads)
    set_threads(args.threads)     # the paint kernels' threads, as many as torch's
    label = split_label(args.split)
    src = SegmenterScoreSource.from_checkpoint(args.ckpt, batch_size=6)
    reader = NuScenesReader(args.data, args.version, args.split, nsweeps=1)
    configs = {"occlusion off": load_paint_config(None, ["occlusion.enabled=false"]),
               "occlusion on": load_paint_config(None, ["occlusion.enabled=true"])}
    counts = {(occ, t): np.zeros(len(COUNTS), np.int64) for occ in configs for t in args.thresholds}
    for sample in tqdm(reader, desc=f"{label} keyframes"):
        names = list(sample.cameras)
        images = [sample.cameras[n].image for n in names]
        raws = predict(src.model, images, src.input_scale)
        gt, _ = gt_channels(sample.points, sample.boxes)
        for t in args.thresholds:
            kept = [RawPrediction(r.detections.select(r.detections.scores >= t), r.mask_probs[r.detections.scores >= t],
                                  r.image_size, r.mask_stride) for r in raws]
            maps = {n: combine_scores(r, src.num_classes, im.shape[:2]).numpy() for n, r, im in zip(names, kept, images)}
            views = views_from_sample(sample, maps)
            for occ, cfg in configs.items():
                counts[(occ, t)] += _counts(paint_with_config(sample.points, views, cfg).painted, gt)

    rows = [{"occlusion": occ, "min_score": t, **_rates(c), **dict(zip(COUNTS, c.tolist()))}
            for (occ, t), c in counts.items()]
    best = {occ: max((r for r in rows if r["occlusion"] == occ), key=lambda r: r["balanced"])["min_score"]
            for occ in configs}
    print("| occlusion | min_score | bg_bleed % | fg_recall % | balanced % |\n|---|---|---|---|---|")
    for r in rows:
        mark = " **best balance**" if best[r["occlusion"]] == r["min_score"] else ""
        print(f"| {r['occlusion']} | {r['min_score']:.2f}{mark} | {r['bg_bleed']:.1f} | {r['fg_recall']:.1f} | "
              f"{r['balanced']:.1f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "paint_threshold.json", {
        "checkpoint": str(Path(args.ckpt).resolve()), "split": args.split, "samples": len(reader),
        "criterion": "max (fg_recall + 1 - bg_bleed) / 2 on keyframe points vs GT 3D boxes", "best_balance": best,
        "rows": rows, "commit": git_commit().label}, indent=1)
    _plot(rows, label, out / "paint_threshold.png")
    return 0


def _plot(rows: list[dict], split: str, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for occ, style in (("occlusion off", "-"), ("occlusion on", "--")):
        rs = [r for r in rows if r["occlusion"] == occ]
        ts = [r["min_score"] for r in rs]
        for key, colour in (("bg_bleed", "tab:red"), ("fg_recall", "tab:green"), ("balanced", "tab:blue")):
            ax.plot(ts, [r[key] for r in rs], style, color=colour, label=f"{key} ({occ})")
    ax.set_xlabel("painting min_score"), ax.set_ylabel("% of keyframe points")
    ax.set_title(f"{split}: keyframe points vs GT 3D boxes")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
