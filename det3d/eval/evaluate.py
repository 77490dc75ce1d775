"""Top level of the nuScenes detection metric: GT + predictions -> metrics, summary, tables.

``evaluate`` is the devkit's ``DetectionEval.__init__`` filtering followed by ``evaluate()``:
filter GT and predictions (range, zero points, bike racks), accumulate curves for every class and
threshold, reduce them to APs, TP errors, mAP and NDS. ``evaluate_results_file`` adds reading the
results JSON and writing metrics_summary.json / metrics_details.json like the devkit's ``main``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from det3d.eval.boxes import DetectionBoxes, GroundTruth
from det3d.eval.config import CVPR_2019, DetectionEvalConfig
from det3d.eval.constants import TP_METRIC_SHORT, TP_METRICS
from det3d.eval.filtering import filter_boxes
from det3d.eval.matching import accumulate
from det3d.eval.metrics import DetectionMetrics, compute_metrics
from det3d.eval.results_json import read_results
from scenes.fileio import atomic_write_json


def evaluate(gt: GroundTruth, pred: DetectionBoxes,
             config: DetectionEvalConfig = CVPR_2019) -> DetectionMetrics:
    """Evaluate predictions against unfiltered GT of the same samples.

    pred must cover exactly the GT's samples (the devkit asserts the same); its rows may use any
    sample order, and their order is kept, since it decides ties in score.
    """
    start = time.time()
    if set(pred.sample_tokens) != set(gt.sample_tokens):
        missing = sorted(set(gt.sample_tokens) - set(pred.sample_tokens))
        extra = sorted(set(pred.sample_tokens) - set(gt.sample_tokens))
        raise ValueError(f"evaluate: predictions and GT must cover the same samples "
                         f"({len(missing)} GT samples missing, e.g. {missing[:1]}; "
                         f"{len(extra)} unknown, e.g. {extra[:1]})")
    pred = pred.reindexed(gt.sample_tokens)
    per_sample = np.bincount(pred.sample_idx, minlength=len(gt.sample_tokens))
    if per_sample.size and per_sample.max() > config.max_boxes_per_sample:
        worst = int(per_sample.argmax())
        raise ValueError(f"evaluate: sample {gt.sample_tokens[worst]!r} has {per_sample[worst]} predictions; "
                         f"at most {config.max_boxes_per_sample} are allowed")
    gt_f = filter_boxes(gt.boxes, gt.ego_xyz, gt.racks, config.class_range)
    pred_f = filter_boxes(pred, gt.ego_xyz, gt.racks, config.class_range)
    metric_data = accumulate(gt_f, pred_f, config.class_names, config.dist_ths)
    metrics = compute_metrics(metric_data, config)
    return dataclasses.replace(metrics, eval_time=time.time() - start)


def evaluate_results_file(results_path: str | Path, gt: GroundTruth,
                          config: DetectionEvalConfig = CVPR_2019, output_dir: str | Path | None = None,
                          render_curves: bool = False) -> dict[str, Any]:
    """Read a results JSON, evaluate it, optionally write the devkit's output files; -> summary dict.

    With ``output_dir``: metrics_summary.json, metrics_details.json and, with ``render_curves``,
    plots/<class>_pr.png (precision-recall at every threshold).
    """
    pred, meta = read_results(results_path, gt.sample_tokens, config.max_boxes_per_sample)
    metrics = evaluate(gt, pred, config)
    summary = metrics.summary(meta)
    if output_dir is not None:
        out = Path(output_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "metrics_summary.json", summary, indent=2)
        atomic_write_json(out / "metrics_details.json", metrics.details(), indent=2)
        if render_curves:
            from det3d.eval.plots import plot_pr_curves  # matplotlib only when asked for

            for name in config.class_names:
                plot_pr_curves(metrics, name, out / "plots" / f"{name}_pr.png")
    return summary


def format_summary(summary: Mapping[str, Any]) -> str:
    """The devkit's printed report: mAP, mean TP errors, NDS, then a per-class table.

    A second table gives each class's AP at every distance threshold.
    """
    lines = [f"mAP: {summary['mean_ap']:.4f}"]
    lines += [f"{TP_METRIC_SHORT[m]}: {summary['tp_errors'][m]:.4f}" for m in TP_METRICS]
    lines.append(f"NDS: {summary['nd_score']:.4f}")
    if summary.get("eval_time") is not None:
        lines.append(f"Eval time: {summary['eval_time']:.1f}s")
    lines += ["", "Per-class results:",
              "%-20s\t%-6s\t%-6s\t%-6s\t%-6s\t%-6s\t%-6s" % ("Object Class", "AP", "ATE", "ASE", "AOE", "AVE", "AAE")]
    tps = summary["label_tp_errors"]
    for name, ap in summary["mean_dist_aps"].items():
        lines.append("%-20s\t%-6.3f\t%-6.3f\t%-6.3f\t%-6.3f\t%-6.3f\t%-6.3f" % (
            name, ap, tps[name]["trans_err"], tps[name]["scale_err"], tps[name]["orient_err"],
            tps[name]["vel_err"], tps[name]["attr_err"]))
    ths = list(next(iter(summary["label_aps"].values())).keys()) if summary["label_aps"] else []
    lines += ["", "AP per distance threshold (m):", "%-20s" % "Object Class" + "".join(f"\t{t:<6}" for t in ths)]
    for name, aps in summary["label_aps"].items():
        lines.append("%-20s" % name + "".join(f"\t{aps[t]:<6.3f}" for t in ths))
    return "\n".join(lines)
