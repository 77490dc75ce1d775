#!/usr/bin/env python3
r"""Choose painting's detection threshold (``min_score``) and cross-class suppression (``cross_class_iou``) on
held-out TRAINING scenes, from the 3D boxes only.

    .venv/bin/python scripts/seg2d_paint_threshold.py --ckpt runs/lc/boxinst_lr0.0003/snapshots/model_003000.pt \
        --data runs/benchmark/world --split configs/splits/benchmark_train_holdout.json --out runs/paint_thresh

The checkpoint must not have trained on the split (the learning-curve models train on
``benchmark_train_fit`` and hold ``benchmark_train_holdout`` out). Each keyframe's points are painted with
the segmenter's score maps, keeping only instances scoring >= t, for every t, and for every cross-class
IoU u (1: off) only the higher-scoring of two detections of different classes whose boxes overlap by more
than u; with the occlusion filter off and on. Against the ground-truth 3D boxes (the weak labels training
sees; no masks): ``bg_bleed`` (seen points outside every box painted a class), ``fg_recall`` (seen object
points painted their box's class) and their balance ``(fg_recall + 1 - bg_bleed) / 2``, which picks (t, u).
Reported beside them: ``fg_other`` (seen object points painted another object class: the confusion
cross-class suppression targets), and the soft scores the detector reads, ``fg_own_score`` (mean score of
the box's class on seen object points), ``bg_score`` (mean background score on seen background points) and
their mean ``soft_balanced``.
Writes OUT/paint_threshold.json and a plot OUT/paint_threshold.png; prints the table.

On the validation split it only reports (the bleed of a final model, docs/RESULTS.md): the table then marks
the best balance, but a threshold is never chosen there.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

COUNTS = ("bg_seen", "bg_fg", "fg_seen", "fg_right", "fg_other_class")
SUMS = ("fg_own_score_sum", "bg_score_sum")


def _counts(painted: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """[COUNTS + SUMS] of one painted cloud against its points' box channels (float64: exact for counts)."""
    from scenes.layout import SCORES_START
    from painting.metrics import seen_and_argmax

    seen, pred = seen_and_argmax(painted)
    fg = gt > 0
    scores = painted[:, SCORES_START:].astype(np.float64)
    own = np.take_along_axis(scores, gt[:, None], axis=1)[:, 0]  # the box's channel (background outside boxes)
    return np.array([(~fg & seen).sum(), (~fg & seen & (pred > 0)).sum(), (fg & seen).sum(),
                     (fg & seen & (pred == gt)).sum(), (fg & seen & (pred > 0) & (pred != gt)).sum(),
                     own[fg & seen].sum(), own[~fg & seen].sum()], np.float64)


def _rates(c: np.ndarray) -> dict[str, float]:
    bleed, recall = c[1] / max(c[0], 1), c[3] / max(c[2], 1)
    return {"bg_bleed": 100 * bleed, "fg_recall": 100 * recall, "balanced": 100 * (recall + 1 - bleed) / 2,
            "fg_other": 100 * c[4] / max(c[2], 1), "fg_own_score": 100 * c[5] / max(c[2], 1),
            "bg_score": 100 * c[6] / max(c[0], 1),
            "soft_balanced": 50 * (c[5] / max(c[2], 1) + c[6] / max(c[0], 1))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", required=True, help="held-out training scenes (a split file), or a split to report on")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    ap.add_argument("--cross-class-ious", type=float, nargs="+", default=[1.0],
                    help="cross-class suppression IoUs to try (1: off, the default alone)")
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

    torch.set_num_threads(args.threads)
    set_threads(args.threads)     # the paint kernels' threads, as many as torch's
    label = split_label(args.split)
    src = SegmenterScoreSource.from_checkpoint(args.ckpt, batch_size=6)
    reader = NuScenesReader(args.data, args.version, args.split, nsweeps=1)
    configs = {"occlusion off": load_paint_config(None, ["occlusion.enabled=false"]),
               "occlusion on": load_paint_config(None, ["occlusion.enabled=true"])}
    grid = [(t, u) for u in args.cross_class_ious for t in args.thresholds]
    counts = {(occ, t, u): np.zeros(len(COUNTS) + len(SUMS)) for occ in configs for t, u in grid}
    for sample in tqdm(reader, desc=f"{label} keyframes"):
        names = list(sample.cameras)
        images = [sample.cameras[n].image for n in names]
        raws = predict(src.model, images, src.input_scale)
        gt, _ = gt_channels(sample.points, sample.boxes)
        for t, u in grid:
            maps = {n: combine_scores(_filtered(r, t, u), src.num_classes,
                                      im.shape[:2]).numpy() for n, r, im in zip(names, raws, images)}
            views = views_from_sample(sample, maps)
            for occ, cfg in configs.items():
                counts[(occ, t, u)] += _counts(paint_with_config(sample.points, views, cfg).painted, gt)

    rows = [{"occlusion": occ, "min_score": t, "cross_class_iou": u, **_rates(c),
             **{k: int(v) for k, v in zip(COUNTS, c)}, **{k: float(v) for k, v in zip(SUMS, c[len(COUNTS):])}}
            for (occ, t, u), c in counts.items()]
    best = {occ: max((r for r in rows if r["occlusion"] == occ), key=lambda r: r["balanced"]) for occ in configs}
    best = {occ: {"min_score": r["min_score"], "cross_class_iou": r["cross_class_iou"]} for occ, r in best.items()}
    print("| occlusion | min_score | cross_class_iou | bg_bleed % | fg_recall % | balanced % | fg_other % | "
          "fg_own_score % | bg_score % | soft_balanced % |\n|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        pick = {"min_score": r["min_score"], "cross_class_iou": r["cross_class_iou"]}
        mark = " **best balance**" if best[r["occlusion"]] == pick else ""
        print(f"| {r['occlusion']} | {r['min_score']:.2f}{mark} | {r['cross_class_iou']:.2f} | {r['bg_bleed']:.1f} | "
              f"{r['fg_recall']:.1f} | {r['balanced']:.1f} | {r['fg_other']:.1f} | {r['fg_own_score']:.1f} | "
              f"{r['bg_score']:.1f} | {r['soft_balanced']:.1f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "paint_threshold.json", {
        "checkpoint": str(Path(args.ckpt).resolve()), "split": args.split, "samples": len(reader),
        "criterion": "max (fg_recall + 1 - bg_bleed) / 2 on keyframe points vs GT 3D boxes", "best_balance": best,
        "rows": rows, "commit": git_commit().label}, indent=1)
    _plot(rows, label, out / "paint_threshold.png")
    return 0


def _filtered(raw, t: float, u: float):
    """The prediction the model returns with min_score=t, cross_class_iou=u, selected from the unfiltered
    ``raw`` (masks are per detection)."""
    from seg2d.fcos_postprocess import painting_keep
    from seg2d.model import RawPrediction

    keep = painting_keep(raw.detections, t, u)
    return RawPrediction(raw.detections.select(keep), raw.mask_probs[keep], raw.image_size, raw.mask_stride)


def _plot(rows: list[dict], split: str, png: Path) -> None:
    """One panel per rate, against min_score (or, when several were swept, the cross-class IoU, 1 = off):
    a colour per value of the other knob, occlusion off solid and on dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_iou = len({r["cross_class_iou"] for r in rows}) > 1
    x_key, group_key = ("cross_class_iou", "min_score") if by_iou else ("min_score", "cross_class_iou")
    metrics = ("balanced", "soft_balanced", "fg_recall", "bg_bleed", "fg_other")
    groups = sorted({r[group_key] for r in rows})
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.2))
    for ax, key in zip(axes, metrics):
        for g, colour in zip(groups, plt.cm.viridis(np.linspace(0, 0.85, len(groups)))):
            for occ, style in (("occlusion off", "-"), ("occlusion on", "--")):
                rs = sorted((r for r in rows if r["occlusion"] == occ and r[group_key] == g), key=lambda r: r[x_key])
                ax.plot([r[x_key] for r in rs], [r[key] for r in rs], style, color=colour, marker=".",
                        label=f"{group_key} {g:g}, {occ}")
        ax.set_title(f"{key} %", fontsize=9)
        ax.set_xlabel(x_key + (" (1: off)" if by_iou else ""), fontsize=8)
    axes[0].legend(fontsize=6)
    fig.suptitle(f"{split}: keyframe points vs GT 3D boxes", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
