"""The report: paper Table 3 layout (rows x mAP, NDS, 10 classes) with a Delta row, the seg2d mask-AP table
beside it, the figures, and provenance. Every number comes from a metrics file a stage wrote."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from experiment.config import ROW_TITLES, ExperimentConfig
from experiment.recipe import Layout
from scenes.classes import DETECTION_CLASSES
from scenes.errors import DataError
from scenes.fileio import read_json

COLUMNS = ("mAP", "NDS") + DETECTION_CLASSES


def mean_std(values: list[float]) -> dict[str, Any]:
    m = sum(values) / len(values)
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else 0.0
    return {"mean": m, "std": sd, "values": values}


def det3d_row(summaries: list[dict]) -> dict[str, dict]:
    """Columns of one table row, in percent, over the seeds' metric summaries (devkit layout)."""
    cols = {"mAP": [100 * s["mean_ap"] for s in summaries], "NDS": [100 * s["nd_score"] for s in summaries]}
    for c in DETECTION_CLASSES:
        cols[c] = [100 * s["mean_dist_aps"][c] for s in summaries]
    return {k: mean_std(v) for k, v in cols.items()}


def collect(cfg: ExperimentConfig, layout: Layout) -> dict[str, Any]:
    """Read every det3d and seg2d metrics file the stages wrote; a missing one is an error, never a blank."""
    val = cfg.data.val_split
    rows = {}
    for row in cfg.rows:
        summaries = []
        for seed in cfg.seeds:
            path = layout.det3d(row, seed) / f"metrics_{val}.json"
            summaries.append(read_json(path, "det3d metrics"))
        rows[row] = {"title": ROW_TITLES[row], "seeds": list(cfg.seeds), "columns": det3d_row(summaries),
                     "tp_errors": [s["tp_errors"] for s in summaries]}
    delta = None
    if "lwsis" in rows:
        delta = {c: rows["lwsis"]["columns"][c]["mean"] - rows["raw"]["columns"][c]["mean"] for c in COLUMNS}
    seg, seg_skipped = None, None
    runs = [layout.seg2d(v, s) / "eval" for v in cfg.seg2d.variants for s in cfg.seeds]
    if all((r / "metrics.json").is_file() for r in runs):
        from seg2d.ablation import ablation_table
        seg = ablation_table(runs)
    elif all((r / "skipped.json").is_file() for r in runs):
        seg_skipped = read_json(runs[0] / "skipped.json", "seg2d eval")["reason"]
    else:
        missing = [str(r) for r in runs if not (r / "metrics.json").is_file()]
        raise DataError(missing[0], "metrics.json", "a seg2d run has no evaluation")
    return {"rows": rows, "delta_lwsis_minus_raw": delta, "seg2d": seg, "seg2d_not_evaluated": seg_skipped,
            "columns": list(COLUMNS)}


def cell(stat: dict, seeds: int) -> str:
    """A table cell: the mean, with ± the std when there are several seeds."""
    return f"{stat['mean']:.1f} ± {stat['std']:.1f}" if seeds > 1 else f"{stat['mean']:.1f}"


def table3_markdown(collected: dict) -> str:
    cols = collected["columns"]
    head = "| | " + " | ".join(c.replace("_", " ") for c in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for row in collected["rows"].values():
        n = len(row["seeds"])
        lines.append(f"| {row['title']} | " + " | ".join(cell(row["columns"][c], n) for c in cols) + " |")
    if collected["delta_lwsis_minus_raw"] is not None:
        d = collected["delta_lwsis_minus_raw"]
        lines.append("| **Δ (LWSIS − raw)** | " + " | ".join(f"{d[c]:+.1f}" for c in cols) + " |")
    return "\n".join(lines)


def positive_classes(collected: dict) -> int:
    d = collected["delta_lwsis_minus_raw"]
    return sum(1 for c in DETECTION_CLASSES if d is not None and d[c] > 0)
