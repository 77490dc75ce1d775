#!/usr/bin/env python3
r"""Choose painting's detection threshold (``min_score``), cross-class suppression (``cross_class_iou``),
depth gate (``--seg-depth-gate``) and ground filter (``--seg-ground-height``) on held-out TRAINING scenes,
from the 3D boxes only.

    .venv/bin/python scripts/seg2d_paint_threshold.py --ckpt runs/lc/boxinst_lr0.0003/snapshots/model_003000.pt \
        --data runs/benchmark/world --split configs/splits/benchmark_train_holdout.json --out runs/paint_thresh

The checkpoint must not have trained on the split (the learning-curve models train on
``benchmark_train_fit`` and hold ``benchmark_train_holdout`` out). Each keyframe's points are painted with
the segmenter's score maps, keeping only instances scoring >= t, for every t, and for every cross-class
IoU u (1: off) only the higher-scoring of two detections of different classes whose boxes overlap by more
than u; for every depth-gate margin g (off, or seg2d.depth_gate's windows at g metres from the keyframe
LiDAR: a gated point is not painted by that camera); for every ground height h (off, or seg2d.ground_filter
drops the instances whose keyframe points lie below h metres, before the gate); with the occlusion filter
off and on. Against the
ground-truth 3D boxes (the weak labels training sees; no masks): ``bg_bleed`` (points in view outside every
box painted a class), ``fg_recall`` (object points in view painted their box's class; in view = painted or
refused by some camera, see ``_counts``) and their balance ``(fg_recall + 1 - bg_bleed) / 2``, which picks
(t, u, g, h).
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


def _counts(res, gt: np.ndarray) -> np.ndarray:
    """[COUNTS + SUMS] of one ``PaintResult`` against its points' box channels (float64: exact for counts).

    "Seen" here is *in view*: painted by a camera or refused by one (occluded, or outside its depth window).
    A refused point counts as painted nothing, so a filter that refuses points cannot raise the rates by
    shrinking their denominators (with neither filter on, in view and painted are the same points)."""
    from scenes.layout import SCORES_START
    from painting.metrics import seen_and_argmax

    painted = res.painted
    _, pred = seen_and_argmax(painted)
    seen = (res.seen_by | res.occluded_by | res.gated_by) != 0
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
    ap.add_argument("--depth-gate-margins", nargs="+", default=[None], type=_margin, metavar="M",
                    help="depth-gate margins in metres to try ('off': no gate, the default alone)")
    ap.add_argument("--depth-gate-quantile", type=float, default=0.5,
                    help="the order statistic of an instance's keyframe depths the gate centres on (0.5: median)")
    ap.add_argument("--ground-heights", nargs="+", default=[None], type=_margin, metavar="H",
                    help="ground-filter heights in metres to try ('off': no filter, the default alone)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    gates, grounds = args.depth_gate_margins, args.ground_heights
    if not 0.0 <= args.depth_gate_quantile <= 1.0:
        ap.error(f"--depth-gate-quantile must lie in [0, 1], got {args.depth_gate_quantile}")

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
    from seg2d.depth_gate import depth_windows
    from seg2d.ground_filter import drop_ground_instances
    from seg2d.inference import SegmenterScoreSource, combine_scores, predict

    torch.set_num_threads(args.threads)
    set_threads(args.threads)     # the paint kernels' threads, as many as torch's
    label = split_label(args.split)
    src = SegmenterScoreSource.from_checkpoint(args.ckpt, batch_size=6)
    reader = NuScenesReader(args.data, args.version, args.split, nsweeps=1)
    configs = {"occlusion off": load_paint_config(None, ["occlusion.enabled=false"]),
               "occlusion on": load_paint_config(None, ["occlusion.enabled=true"])}
    grid = [(t, u, g, h) for h in grounds for g in gates for u in args.cross_class_ious for t in args.thresholds]
    counts = {(occ, *key): np.zeros(len(COUNTS) + len(SUMS)) for occ in configs for key in grid}
    for sample in tqdm(reader, desc=f"{label} keyframes"):
        names = list(sample.cameras)
        images = [sample.cameras[n].image for n in names]
        raws = predict(src.model, images, src.input_scale)
        gt, _ = gt_channels(sample.points, sample.boxes)
        seen = heights = None
        if any(x is not None for x in (*grounds, *gates)):
            seen, heights = sample.keyframe_views(names, heights=any(h is not None for h in grounds))
        for t, u, g, h in grid:
            kept = [_filtered(r, t, u) for r in raws]
            if h is not None:
                kept = [drop_ground_instances(r, pts[0], z, im.shape[:2], h)
                        for r, pts, z, im in zip(kept, seen, heights, images)]
            maps = {n: combine_scores(r, src.num_classes, im.shape[:2]).numpy()
                    for n, r, im in zip(names, kept, images)}
            windows = None if g is None else {n: depth_windows(r, *pts, im.shape[:2], im.shape[:2], g,
                                                               quantile=args.depth_gate_quantile)
                                              for n, r, im, pts in zip(names, kept, images, seen)}
            views = views_from_sample(sample, maps, depth_windows=windows)
            for occ, cfg in configs.items():
                counts[(occ, t, u, g, h)] += _counts(paint_with_config(sample.points, views, cfg), gt)

    rows = [{"occlusion": occ, "min_score": t, "cross_class_iou": u, "depth_gate": g, "ground_height": h, **_rates(c),
             **{k: int(v) for k, v in zip(COUNTS, c)}, **{k: float(v) for k, v in zip(SUMS, c[len(COUNTS):])}}
            for (occ, t, u, g, h), c in counts.items()]
    knobs = ("min_score", "cross_class_iou", "depth_gate", "ground_height")
    best = {occ: max((r for r in rows if r["occlusion"] == occ), key=lambda r: r["balanced"]) for occ in configs}
    best = {occ: {k: r[k] for k in knobs} for occ, r in best.items()}
    print("| occlusion | min_score | cross_class_iou | depth gate (m) | ground (m) | bg_bleed % | fg_recall % | balanced % | "
          "fg_other % | fg_own_score % | bg_score % | soft_balanced % |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        mark = " **best balance**" if best[r["occlusion"]] == {k: r[k] for k in knobs} else ""
        gate = "off" if r["depth_gate"] is None else f"{r['depth_gate']:g}"
        ground = "off" if r["ground_height"] is None else f"{r['ground_height']:g}"
        print(f"| {r['occlusion']} | {r['min_score']:.2f}{mark} | {r['cross_class_iou']:.2f} | {gate} | {ground} | "
              f"{r['bg_bleed']:.1f} | {r['fg_recall']:.1f} | {r['balanced']:.1f} | {r['fg_other']:.1f} | "
              f"{r['fg_own_score']:.1f} | {r['bg_score']:.1f} | {r['soft_balanced']:.1f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "paint_threshold.json", {
        "checkpoint": str(Path(args.ckpt).resolve()), "split": args.split, "samples": len(reader),
        "criterion": "max (fg_recall + 1 - bg_bleed) / 2 on keyframe points vs GT 3D boxes", "best_balance": best,
        "depth_gate_quantile": args.depth_gate_quantile,
        "rows": rows, "commit": git_commit().label}, indent=1)
    _plot(rows, label, out / "paint_threshold.png")
    return 0


def _margin(text: str) -> float | None:
    """A --depth-gate-margins or --ground-heights value: 'off' (None) or metres >= 0."""
    if text == "off":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected 'off' or metres >= 0, got {text!r}")
    return value


def _filtered(raw, t: float, u: float):
    """The prediction the model returns with min_score=t, cross_class_iou=u, selected from the unfiltered
    ``raw`` (masks are per detection)."""
    from seg2d.fcos_postprocess import painting_keep
    from seg2d.model import RawPrediction

    keep = painting_keep(raw.detections, t, u)
    return RawPrediction(raw.detections.select(keep), raw.mask_probs[keep], raw.image_size, raw.mask_stride)


def _plot(rows: list[dict], split: str, png: Path) -> None:
    """One panel per rate, against min_score, or against the first of these that was swept: the ground height,
    the depth-gate margin (either filter off drawn as a horizontal line) or the cross-class IoU (1 = off). A
    colour per min_score (or cross-class IoU), occlusion off solid and on dashed. Rows of other knob values
    than the first are left out of the plot (not the table)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [dict(r, depth_gate=-1.0 if r["depth_gate"] is None else r["depth_gate"],
                 ground_height=-1.0 if r["ground_height"] is None else r["ground_height"]) for r in rows]
    by_ground = len({r["ground_height"] for r in rows}) > 1
    by_gate = not by_ground and len({r["depth_gate"] for r in rows}) > 1
    by_iou = not (by_gate or by_ground) and len({r["cross_class_iou"] for r in rows}) > 1
    x_key, group_key = (("ground_height", "min_score") if by_ground else ("depth_gate", "min_score") if by_gate
                        else ("cross_class_iou", "min_score") if by_iou else ("min_score", "cross_class_iou"))
    off_line = by_gate or by_ground   # the knob off is no value on the axis: a reference line
    fixed = {k: rows[0][k] for k in ("min_score", "cross_class_iou", "depth_gate", "ground_height")
             if k not in (x_key, group_key)}
    rows = [r for r in rows if all(r[k] == v for k, v in fixed.items())]
    metrics = ("balanced", "soft_balanced", "fg_recall", "bg_bleed", "fg_other")
    groups = sorted({r[group_key] for r in rows})
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.2))
    for ax, key in zip(axes, metrics):
        for g, colour in zip(groups, plt.cm.viridis(np.linspace(0, 0.85, len(groups)))):
            for occ, style in (("occlusion off", "-"), ("occlusion on", "--")):
                rs = sorted((r for r in rows if r["occlusion"] == occ and r[group_key] == g), key=lambda r: r[x_key])
                if off_line:  # the filter off is no value on the axis: a reference line, not a point
                    off = [r for r in rs if r[x_key] < 0]
                    rs = [r for r in rs if r[x_key] >= 0]
                    for r in off:
                        ax.axhline(r[key], color=colour, linestyle=style, linewidth=0.8, alpha=0.6)
                ax.plot([r[x_key] for r in rs], [r[key] for r in rs], style, color=colour, marker=".",
                        label=f"{group_key} {g:g}, {occ}")
        ax.set_title(f"{key} %", fontsize=9)
        ax.set_xlabel(x_key + (" (1: off)" if by_iou else " m (thin line: off)" if off_line else ""), fontsize=8)
    axes[0].legend(fontsize=6)
    fig.suptitle(f"{split}: keyframe points vs GT 3D boxes", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
