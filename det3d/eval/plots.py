"""Precision-recall plots of one class (all thresholds), drawn headless with matplotlib's Agg."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on training machines; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402

from det3d.eval.metrics import DetectionMetrics  # noqa: E402


def plot_pr_curves(metrics: DetectionMetrics, class_name: str, path: str | Path) -> Path:
    """Plot the class's precision over recall at every matching threshold and save it to ``path``.

    The shaded band marks the region the AP ignores (recall <= min_recall, precision <= min_precision).
    """
    cfg = metrics.cfg
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for th in cfg.dist_ths:
        md = metrics.metric_data[(class_name, th)]
        ap = metrics.label_aps[class_name][th]
        ax.plot(md.recall, md.precision, label=f"{th:g} m: AP {100 * ap:.1f}")
    ax.axvspan(0, cfg.min_recall, color="0.9")
    ax.axhspan(0, cfg.min_precision, color="0.9")
    ax.set(xlim=(0, 1), ylim=(0, 1.05), xlabel="recall", ylabel="precision",
           title=f"{class_name}: AP {100 * metrics.mean_dist_aps[class_name]:.1f} (mean over thresholds)")
    ax.legend(loc="upper right")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path
