"""The ablation table (LWSIS Table 4 layout) and the Table 1 layout from evaluated runs: variants x seeds, mean +- std.

Each run folder holds the ``metrics.json`` that :func:`seg2d.evaluate.evaluate` wrote (directly or in
``eval/``). Table 4 rows follow the paper: BoxInst, + PLA, + GCR-image, + GCR-geometry, + PLA + GCR-image,
+ all. Table 1 puts the labelled reference rows (which train on ground-truth masks or GT-labelled points,
``seg2d.config.REFERENCE_VARIANTS``) above BoxInst and LWSIS: CondInst (full masks), PointSup, PointSup + LWSIS.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes, atomic_write_json, read_json

from .coco_eval import METRICS
from .config import REFERENCE_VARIANTS, VARIANTS

__all__ = ["ROWS", "TABLE1_ROWS", "ablation_table", "find_metrics", "markdown_table", "merge_results", "results_json",
           "table1", "table1_markdown", "write_table"]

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

# variant -> (row label, annotation used in training, whether it reads GT masks), in Table 1's order.
TABLE1_ROWS = {
    "condinst_full": ("CondInst (fully supervised, GT masks)", "GT masks", True),
    "pointsup": ("PointSup (10 GT-labelled points per box)", "boxes + GT points", True),
    "lwsis_pointsup": ("PointSup + LWSIS (PLA + GCR)", "boxes + GT points + LiDAR", True),
    "boxinst": ("BoxInst", "boxes", False),
    "lwsis": ("LWSIS", "boxes + LiDAR", False),
}
assert set(TABLE1_ROWS) == set(REFERENCE_VARIANTS) | {"boxinst", "lwsis"}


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


def _gather(runs: Iterable[str | Path]) -> tuple[dict[str, dict[int, dict]], list[str]]:
    """{variant: {seed: metrics}} and the metrics files read; a (variant, seed) pair twice is an error."""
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
    return by_variant, sources


def _stats(variant: str, by_seed: dict[int, dict]) -> dict:
    """Seeds, mean / std / values of every metric, per-class mean AP and delta_AP (filled later)."""
    ms = [by_seed[s] for s in sorted(by_seed)]
    row: dict = {"variant": variant, "seeds": sorted(by_seed)}
    for key in METRICS:
        vals = [m[key] for m in ms if m.get(key) is not None]
        row[key] = dict(zip(("mean", "std"), _mean_std(vals)), values=vals) if vals else None
    row["per_class"] = {c: _mean_std([m["per_class"][c] for m in ms])[0]
                        for c in ms[0].get("per_class", {}) if all(m["per_class"].get(c) is not None for m in ms)}
    return row


def _add_delta(rows: list[dict]) -> None:
    base = next((r for r in rows if r["variant"] == "boxinst"), None)
    for r in rows:
        r["delta_AP"] = None if base is None or r["AP"] is None else r["AP"]["mean"] - base["AP"]["mean"]


def ablation_table(runs: Iterable[str | Path]) -> dict:
    """{"rows": [{variant, label, pla, gcr_img, gcr_geo, seeds, <metric>: {mean, std, values}, delta_AP}], ...}.

    std is the sample standard deviation over seeds (0 with one seed); delta_AP is the mean AP minus
    BoxInst's mean AP. A (variant, seed) pair evaluated twice is an error. Runs of other variants (the
    reference rows) are left to :func:`table1`.
    """
    by_variant, sources = _gather(runs)
    rows = [{"variant": v, "label": label, "pla": pla, "gcr_img": gi, "gcr_geo": gg, **_stats(v, by_variant[v])}
            for v, (label, pla, gi, gg) in ROWS.items() if v in by_variant]
    _add_delta(rows)
    return {"rows": rows, "sources": sources}


def table1(runs: Iterable[str | Path]) -> dict:
    """Table 1 layout: {"rows": [{variant, label, supervision, gt_masks, seeds, <metric>, delta_AP}], ...}.

    ``gt_masks`` marks the rows that trained on ground-truth masks or points labelled from them.
    """
    by_variant, sources = _gather(runs)
    rows = [{"variant": v, "label": label, "supervision": sup, "gt_masks": gt, **_stats(v, by_variant[v])}
            for v, (label, sup, gt) in TABLE1_ROWS.items() if v in by_variant]
    _add_delta(rows)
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


def table1_markdown(table: dict, metrics: tuple[str, ...] = METRICS) -> str:
    """Paper Table 1 layout: the annotation each row trained on, whether it read GT masks, then the metrics."""
    head = ["method", "annotation", "GT masks in training", *metrics, "Δ AP", "seeds"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table["rows"]:
        cells = [r["label"], r["supervision"], "yes (reference)" if r["gt_masks"] else "no"]
        cells += [_cell(r[key], len(r["seeds"])) for key in metrics]
        cells.append("–" if r["delta_AP"] is None else f"{r['delta_AP']:+.2f}")
        cells.append(",".join(str(s) for s in r["seeds"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _row_order(table: str) -> list[str]:
    """A published table's variants in its order: Table 4's for seg2d_ablation, else Table 1's."""
    return list(ROWS if table == "seg2d_ablation" else TABLE1_ROWS)


def _as_list(commit: str | list[str]) -> list[str]:
    return [commit] if isinstance(commit, str) else list(commit)


def results_json(runs: Iterable[str | Path], table: str, world: str) -> dict:
    """A published results file (docs/results layout, docs/CONVENTIONS.md): percent, one value per seed.

    ``table`` is "seg2d_ablation" (the Table-4 variants, in their order) or "seg2d_table1" (its five rows);
    each row holds ``seeds`` and, per metric and per class, the values in the order of ``seeds``.
    """
    by_variant, sources = _gather(runs)
    order = _row_order(table)
    rows = {}
    for variant in (v for v in order if v in by_variant):
        ms = [by_variant[variant][s] for s in sorted(by_variant[variant])]
        row = {"seeds": sorted(by_variant[variant]), **{k: [m.get(k) for m in ms] for k in METRICS}}
        row["per_class"] = {c: [m["per_class"].get(c) for m in ms] for c in ms[0].get("per_class", {})}
        row["commits"] = sorted({m.get("git_commit") or "unknown" for m in ms})
        rows[variant] = row
    commits = sorted({c for r in rows.values() for c in r["commits"]})
    return {"table": table, "unit": "percent", "commit": commits[0] if len(commits) == 1 else commits,
            "world": world, "rows": rows, "sources": sources}


def merge_results(published: dict, new: dict, path: str | Path = "published results") -> dict:
    """``published`` (a docs/results file) with ``new``'s rows added, for rows whose runs are gone from disk.

    Both must be the same table of the same world in percent. A variant already published is refused
    (retrain it under another name, or move the old row to ``superseded`` by hand, saying why), so a row is
    never half replaced. Rows follow the table's order; commits and sources are the union, published ones
    first; every other key of ``published`` (``superseded``, ``shared_box_stage``, ...) is kept as it is.
    """
    for key in ("table", "unit", "world"):
        if published.get(key) != new.get(key):
            raise DataError(path, key, f"is {published.get(key)!r}, the new rows' is {new.get(key)!r}")
    clash = sorted(set(published["rows"]) & set(new["rows"]))
    if clash:
        raise DataError(path, "rows", f"{', '.join(clash)} already published; nothing merged")
    order = _row_order(new["table"])
    rows = {**published["rows"], **new["rows"]}
    unknown = sorted(set(rows) - set(order))
    if unknown:
        raise DataError(path, "rows", f"{', '.join(unknown)} not rows of {new['table']}")
    commits = sorted(set(_as_list(published["commit"])) | set(_as_list(new["commit"])))
    sources = list(published.get("sources", []))
    return {**published, "commit": commits[0] if len(commits) == 1 else commits,
            "rows": {v: rows[v] for v in order if v in rows},
            "sources": sources + [s for s in new.get("sources", []) if s not in sources]}


def write_table(runs: Iterable[str | Path], out: str | Path) -> dict:
    """Write ``out/ablation.md`` and ``out/ablation.json`` (Table 4); returns that table.

    When a reference variant is among the runs, also ``out/table1.md`` and ``out/table1.json``.
    """
    runs = list(runs)
    table = ablation_table(runs)
    out = Path(out)
    atomic_write_json(out / "ablation.json", table, indent=1)
    atomic_write_bytes(out / "ablation.md", markdown_table(table).encode())
    t1 = table1(runs)
    if any(r["variant"] in REFERENCE_VARIANTS for r in t1["rows"]):
        atomic_write_json(out / "table1.json", t1, indent=1)
        atomic_write_bytes(out / "table1.md", table1_markdown(t1).encode())
    return table
