"""The ablation table (LWSIS Table 4 layout) from several evaluated runs: variants x seeds, mean +- std.

Each run folder holds the ``metrics.json`` that :func:`seg2d.evaluate.evaluate` wrote (directly or in
``eval/``). Rows follow the paper: BoxInst, + PLA, + GCR-image, + GCR-geometry, + PLA + GCR-image, + all.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes, atomic_write_json, read_json

from .coco_eval import METRICS
from .config import VARIANTS

__all__ = ["ROWS", "ablation_table", "find_metrics", "markdown_table", "write_table"]

# variant -> (row label, PLA, GCR image, GCR geometry), in the paper's order.
ROWS = {
    "boxinst": ("BoxInst", False, False, False),
    "boxinst_pla": ("+ PLA", True, False, False),
    "boxinst_gcr_img": ("+ GCR-image", False, True, False),
    "boxinst_gcr_geo": ("+ GCR-geometry", False, False, True),
    "boxinst_pla_gcr_img": ("+ PLA + GCR-image", True, True, False),
    "lwsis": ("+ all (LWSIS)", True, True, True),
}
assert tuple(ROWS) == VARIANTS


def find_metrics(run: str | Path) -> Path:
    run = Path(run)
    for p in (run, run / "metrics.json", run / "eval" / "metrics.json"):
        if p.is_file():
            return p
    raise DataError(run, "metrics.json", "no evaluation found (run scripts/eval_seg2d.py on this run first)")


def _mean_std(values: list[float]) -> tuple[float, float]:
    m = sum(values) / len(values)
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else 0.0
    return m, sd


def ablation_table(runs: Iterable[str | Path]) -> dict:
    """{"rows": [{variant, label, pla, gcr_img, gcr_geo, seeds, <metric>: {mean, std, values}, delta_AP}], ...}.

    std is the sample standard deviation over seeds (0 with one seed); delta_AP is the mean AP minus
    BoxInst's mean AP. A (variant, seed) pair evaluated twice is an error.
    """
    by_variant: dict[str, dict[int, dict]] = {}
    sources = []
    for run in runs:
        path = find_metrics(run)
        m = read_json(path, "seg2d metrics")
        for key in ("variant", "seed", "AP"):
            if key not in m:
                raise DataError(path, key, "missing from metrics.json")
        seeds = by_variant.setdefault(m["variant"], {})
        if m["seed"] in seeds:
            raise DataError(path, "seed", f"{m['variant']} seed {m['seed']} appears twice")
        seeds[m["seed"]] = m
        sources.append(str(path))
    rows = []
    for variant, (label, pla, gi, gg) in ROWS.items():
        if variant not in by_variant:
            continue
        ms = [by_variant[variant][s] for s in sorted(by_variant[variant])]
        row = {"variant": variant, "label": label, "pla": pla, "gcr_img": gi, "gcr_geo": gg,
               "seeds": sorted(by_variant[variant])}
        for key in METRICS:
            vals = [m[key] for m in ms if m.get(key) is not None]
            row[key] = dict(zip(("mean", "std"), _mean_std(vals)), values=vals) if vals else None
        row["per_class"] = {c: _mean_std([m["per_class"][c] for m in ms])[0]
                            for c in ms[0].get("per_class", {}) if all(m["per_class"].get(c) is not None for m in ms)}
        rows.append(row)
    base = next((r for r in rows if r["variant"] == "boxinst"), None)
    for r in rows:
        r["delta_AP"] = None if base is None or r["AP"] is None else r["AP"]["mean"] - base["AP"]["mean"]
    return {"rows": rows, "sources": sources}


def _cell(stat: dict | None, seeds: int) -> str:
    if stat is None:
        return "–"
    return f"{stat['mean']:.2f} ± {stat['std']:.2f}" if seeds > 1 else f"{stat['mean']:.2f}"


def markdown_table(table: dict, metrics: tuple[str, ...] = METRICS) -> str:
    """Paper Table 4 layout: check-mark columns for the components, then mean +- std of each metric (the
    value alone for a row with one seed: a std of 0 would claim a spread that was never measured)."""
    head = ["configuration", "PLA", "GCR-img", "GCR-geo", *metrics, "Δ AP", "seeds"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table["rows"]:
        cells = [r["label"], *("✓" if r[k] else "" for k in ("pla", "gcr_img", "gcr_geo"))]
        cells += [_cell(r[key], len(r["seeds"])) for key in metrics]
        cells.append("–" if r["delta_AP"] is None else f"{r['delta_AP']:+.2f}")
        cells.append(",".join(str(s) for s in r["seeds"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_table(runs: Iterable[str | Path], out: str | Path) -> dict:
    """Write ``out/ablation.md`` and ``out/ablation.json``; returns the table."""
    table = ablation_table(runs)
    out = Path(out)
    atomic_write_json(out / "ablation.json", table, indent=1)
    atomic_write_bytes(out / "ablation.md", markdown_table(table).encode())
    return table
