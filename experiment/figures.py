"""Report figures: per-class AP bars, PR curves at 2 m, a BEV of detections vs GT, painted points on cameras."""
from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")  # headless: reports are made on training machines
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scenes.classes import DETECTION_CLASSES  # noqa: E402
from scenes.geometry import bev_corners, invert_rigid, quaternion_yaw  # noqa: E402

ROW_COLOURS = {"raw": "#7f7f7f", "boxinst": "#1f77b4", "lwsis": "#d62728", "oracle": "#2ca02c",
               "lwsis_occlusion": "#ff7f0e"}


def ap_bars(collected: dict, path: Path) -> Path:
    """Grouped bars: each class's AP (mean over seeds, error bar = std) for every row."""
    rows = collected["rows"]
    x = np.arange(len(DETECTION_CLASSES))
    w = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=(12, 4.8))
    for k, (name, row) in enumerate(rows.items()):
        mean = [row["columns"][c]["mean"] for c in DETECTION_CLASSES]
        std = [row["columns"][c]["std"] for c in DETECTION_CLASSES]
        ax.bar(x + (k - (len(rows) - 1) / 2) * w, mean, w, yerr=std if len(row["seeds"]) > 1 else None,
               label=f"{row['title']} (mAP {row['columns']['mAP']['mean']:.1f})", color=ROW_COLOURS.get(name))
    ax.set_xticks(x, [c.replace("_", "\n") for c in DETECTION_CLASSES])
    ax.set_ylabel("AP (%)")
    ax.set_ylim(0, 100)
    # below the axes: inside, it hides the tallest (oracle) bars
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=len(rows), frameon=False)
    counts = {len(r["seeds"]) for r in rows.values()}
    if len(counts) > 1:
        spread = " (mean ± std over each row's seeds)"
    else:
        n = counts.pop()
        spread = f" (mean ± std over {n} seeds)" if n > 1 else ""
    ax.set_title("Per-class AP on the validation split" + spread)
    return _save(fig, path)


def pr_curves(metrics_by_row: dict, titles: dict, path: Path, threshold: float = 2.0) -> Path:
    """One panel per class: precision over recall at ``threshold`` m for each row (first seed)."""
    fig, axes = plt.subplots(2, 5, figsize=(16, 6.4), sharex=True, sharey=True)
    for ax, cls in zip(axes.ravel(), DETECTION_CLASSES):
        for row, metrics in metrics_by_row.items():
            md = metrics.metric_data[(cls, threshold)]
            ap = 100 * metrics.label_aps[cls][threshold]
            ax.plot(md.recall, md.precision, color=ROW_COLOURS.get(row), label=f"{titles[row]}: {ap:.1f}")
        ax.set_title(cls, fontsize=10)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=6, loc="lower left")
    for ax in axes[-1]:
        ax.set_xlabel("recall")
    for ax in axes[:, 0]:
        ax.set_ylabel("precision")
    fig.suptitle(f"Precision-recall at {threshold:g} m centre distance (AP in the legend)")
    return _save(fig, path)


def bev(sample, gt_boxes, preds_by_row: dict, titles: dict, path: Path, score_min: float = 0.3,
        extent: float = 50.0) -> Path:
    """BEV of one val sample in its LiDAR frame: points, GT (green) and each row's detections (red)."""
    g2l = invert_rigid(sample.lidar2global)
    fig, axes = plt.subplots(1, len(preds_by_row), figsize=(6.5 * len(preds_by_row), 6.5), squeeze=False)
    pts = sample.points
    near = (np.abs(pts[:, 0]) < extent) & (np.abs(pts[:, 1]) < extent)
    for ax, (row, pred) in zip(axes[0], preds_by_row.items()):
        ax.scatter(pts[near, 0], pts[near, 1], s=0.05, c="0.6", rasterized=True)
        _draw_boxes(ax, gt_boxes.bev_polygons(), "#2ca02c", 1.4)
        keep = pred.score >= score_min
        centers = pred.translation[keep] @ g2l[:3, :3].T + g2l[:3, 3]
        yaws = quaternion_yaw(pred.rotation[keep]) + np.arctan2(g2l[1, 0], g2l[0, 0])
        _draw_boxes(ax, bev_corners(centers, pred.size[keep], yaws), "#d62728", 0.9)
        ax.set_title(f"{titles[row]}: {int(keep.sum())} detections ≥ {score_min} (red), GT green", fontsize=9)
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect("equal")
    return _save(fig, path)


def _draw_boxes(ax, polys: np.ndarray, colour: str, lw: float) -> None:
    for p in polys:
        q = np.vstack([p, p[:1]])
        ax.plot(q[:, 0], q[:, 1], color=colour, lw=lw)
        front = (p[0] + p[1]) / 2  # heading tick: the front face is corners 0-1 (devkit order)
        c = p.mean(axis=0)
        ax.plot([c[0], front[0]], [c[1], front[1]], color=colour, lw=lw)


def painted_cameras(sample, painted: np.ndarray, path: Path) -> Path:
    """The 6 cameras with the painted points coloured by argmax class (painting.preview)."""
    from painting.preview import render_preview
    mosaic, captions = render_preview(sample, painted)
    img = cv2.cvtColor(mosaic, cv2.COLOR_RGB2BGR)
    for text, x, y in captions:
        cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError(f"PNG encoding failed for {path}")
    path.write_bytes(buf.tobytes())
    return path


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
