"""``benchmark.json``: the paper's Table 3 rows per world, in the results layout of docs/CONVENTIONS.md
("Results JSON"): every AP, mAP and NDS in percent, one value per seed in the order of ``seeds``.

Every number is read from the files the tools wrote: a detector run's ``run.json`` and
``metrics_<split>.json``, and for a segmenter-painted row the seg2d run's ``eval/metrics.json`` and
``train/train_summary.json``. The recipe writes its world's entry beside its report (experiment.run);
``scripts/publish_benchmark.py`` merges entries, from the recipe or from detector runs made by hand with the
same commands, into docs/results/benchmark.json.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from experiment.config import ROW_TITLES, ROWS, SEG_ROWS
from experiment.report import cell, mean_std
from scenes.classes import DETECTION_CLASSES
from scenes.errors import DataError
from scenes.fileio import read_json
from scenes.splits import split_label

TABLE = "benchmark"


def world_key(world_seed: int) -> str:
    return f"world_seed_{world_seed}"


def _pct(fraction: float) -> float:
    return round(100.0 * float(fraction), 3)


def run_epochs(run: Path) -> int | None:
    """The schedule a detector run trained (``train.epochs`` of its ``config.yaml``); None where unrecorded."""
    path = run / "config.yaml"
    if not path.is_file():
        return None
    epochs = ((yaml.safe_load(path.read_text()) or {}).get("train") or {}).get("epochs")
    return None if epochs is None else int(epochs)


def _run_record(run: Path) -> dict[str, Any]:
    """``run.json``; a run stopped after its evaluation but before writing it has only ``config.yaml``, whose
    seed is taken, its commit and times then left unknown (null), never guessed."""
    if (run / "run.json").is_file():
        info = read_json(run / "run.json", "det3d run record")
    elif (run / "config.yaml").is_file() and (run / "model.pt").is_file():
        cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
        info = {"seed": (cfg.get("train") or {}).get("seed")}
    else:
        raise DataError(run / "run.json", "run.json", "file not found (and no config.yaml + model.pt beside it)")
    if info.get("seed") is None:
        raise DataError(run / "run.json", "seed", "the run record has no seed")
    return info


_REPO = Path(__file__).resolve().parents[1]


def _shown(run: Path) -> str:
    """A run folder as the published file names it: relative to the repository where it lies inside it
    (an experiment records absolute paths), so the file holds no path of the machine that made it."""
    try:
        return str(run.resolve().relative_to(_REPO)) if run.is_absolute() else str(run)
    except ValueError:
        return str(run)


def det3d_seed(run: str | Path, val_split: str, train_split: str | None = None) -> dict[str, Any]:
    """One detector run's numbers (percent) and provenance, from its ``run.json`` and metrics files."""
    run = Path(run)
    info = _run_record(run)
    m = read_json(run / f"metrics_{split_label(val_split)}.json", "det3d metrics")
    out = {"seed": int(info["seed"]), "mAP": _pct(m["mean_ap"]), "NDS": _pct(m["nd_score"]),
           "per_class": {c: _pct(m["mean_dist_aps"][c]) for c in DETECTION_CLASSES},
           "train_mAP": None, "commit": info.get("commit"), "det3d_wall_s": info.get("wall_s"),
           "input": info.get("input"), "epochs": run_epochs(run), "run": _shown(run)}
    train = None if train_split is None else run / f"metrics_{split_label(train_split)}.json"
    if train is not None and train.is_file():
        out["train_mAP"] = _pct(read_json(train, "det3d metrics")["mean_ap"])
    return out


def seg2d_seed(run: str | Path) -> dict[str, Any]:
    """A segmenter run's mask AP (percent), training time and commit, from ``eval/`` and ``train/``."""
    run = Path(run)
    m = read_json(run / "eval" / "metrics.json", "seg2d metrics")
    t = read_json(run / "train" / "train_summary.json", "seg2d training summary")
    # A resumed training's summary times only its last call: its total is unknown, and left so.
    wall = t.get("wall_s_this_call") if t.get("resumed_from", 0) == 0 else None
    wall = None if wall is None else round(wall + m.get("eval_wall_s", 0.0), 1)
    return {"seed": int(m["seed"]), "variant": m["variant"], "uses_gt_masks": bool(t.get("uses_gt_masks")),
            "mask_AP": m["AP"], "commit": m.get("git_commit"), "seg2d_wall_s": wall, "run": _shown(run)}


def seg2d_run_of(det: Mapping[str, Any]) -> Path | None:
    """The seg2d run folder whose checkpoint painted a detector run's input, where its run.json records it."""
    painted = (det.get("input") or {}).get("painted") or {}
    source = painted.get("source") or {}
    if source.get("kind") != "seg2d" or not source.get("checkpoint"):
        return None
    return Path(source["checkpoint"]).parent.parent          # <run>/train/model_final.pt


def _check_source(row: str, det: Mapping[str, Any]) -> None:
    """A row's detector must read what the row says: raw input, the oracle's store, a segmenter's store."""
    if det.get("input") is None:
        return                                                 # run.json from before inputs were recorded
    painted = det["input"].get("painted")
    kind = None if painted is None else (painted.get("source") or {}).get("kind")
    # score maps from a directory (painting.sources) are a segmenter's too, computed elsewhere
    want = (None,) if row == "raw" else (("oracle",) if row == "oracle" else ("seg2d", "directory"))
    if kind not in want:
        raise DataError(Path(det["run"]) / "run.json", "input.painted",
                        f"row {row!r} needs {want[0] or 'raw'} input, the run read {kind or 'raw'} input")


def _seg2d_block(row: str, dets: list[dict], seg2d_runs: Sequence[str | Path] | None) -> dict | None:
    variant = SEG_ROWS.get(row)
    if variant is None:
        return None
    runs = list(seg2d_runs) if seg2d_runs is not None else [seg2d_run_of(d) for d in dets]
    if len(runs) != len(dets) or any(r is None for r in runs):
        raise DataError(dets[0]["run"], "seg2d", f"row {row!r}: name one seg2d run per detector seed "
                        "(its run.json does not record the painting segmenter)")
    segs = [seg2d_seed(r) for r in runs]
    for d, s in zip(dets, segs):
        if s["variant"] != variant or s["uses_gt_masks"]:
            raise DataError(s["run"], "variant", f"row {row!r} paints with the weakly supervised {variant!r}; "
                            f"this run is {s['variant']!r}" + (" trained on GT masks" if s["uses_gt_masks"] else ""))
        if s["seed"] != d["seed"]:
            raise DataError(s["run"], "seed", f"seg2d seed {s['seed']} beside detector seed {d['seed']}")
    return {"variant": variant, "mask_AP": [s["mask_AP"] for s in segs], "commits": [s["commit"] for s in segs],
            "runs": [s["run"] for s in segs], "_wall": [s["seg2d_wall_s"] for s in segs]}


def benchmark_row(row: str, det3d_runs: Sequence[str | Path], val_split: str, train_split: str | None = None,
                  seg2d_runs: Sequence[str | Path] | None = None,
                  stage_wall_s: Mapping[str, Sequence[float | None]] | None = None) -> dict[str, Any]:
    """One Table 3 row over its seeds (sorted): mAP, NDS, per-class AP, training-split mAP, the commits, the
    stage times (seconds; null where no record exists) and, for a segmenter row, the segmenter's mask AP.

    ``seg2d_runs`` (one per detector run, same order) default to the segmenters the runs' ``run.json``
    records; ``stage_wall_s`` ({"seg2d"|"paint"|"det3d": one per run}, e.g. the recipe's stage records)
    replaces the times read from the runs' own files, which hold no painting time."""
    if row not in ROWS:
        raise DataError(row, "row", f"unknown row; known: {list(ROWS)}")
    dets = [det3d_seed(r, val_split, train_split) for r in det3d_runs]
    order = sorted(range(len(dets)), key=lambda i: dets[i]["seed"])
    dets = [dets[i] for i in order]
    seeds = [d["seed"] for d in dets]
    if len(set(seeds)) != len(seeds):
        raise DataError(dets[0]["run"], "seed", f"row {row!r} lists seed {seeds} twice")
    for d in dets:
        _check_source(row, d)
    epochs = {d["epochs"] for d in dets}
    if len(epochs) > 1:
        raise DataError(dets[0]["run"], "train.epochs", f"row {row!r} mixes detector schedules {sorted(epochs, key=str)}")
    if seg2d_runs is not None and (SEG_ROWS.get(row) is None or len(seg2d_runs) != len(dets)):
        takes = "one seg2d run per detector run" if SEG_ROWS.get(row) else "no seg2d runs"
        raise DataError(row, "seg2d", f"row {row!r} takes {takes}, got {len(seg2d_runs)} for {len(dets)}")
    seg = _seg2d_block(row, dets, None if seg2d_runs is None else [seg2d_runs[i] for i in order])
    out = {"seeds": seeds, "mAP": [d["mAP"] for d in dets], "NDS": [d["NDS"] for d in dets],
           "per_class": {c: [d["per_class"][c] for d in dets] for c in DETECTION_CLASSES},
           "train_mAP": [d["train_mAP"] for d in dets], "commits": [d["commit"] for d in dets],
           "det3d_runs": [d["run"] for d in dets], "det3d_epochs": epochs.pop()}
    stages = {"det3d": [d["det3d_wall_s"] for d in dets]}
    if row != "raw":
        stages["paint"] = [None] * len(dets)
    if seg is not None:
        stages["seg2d"] = seg.pop("_wall")
        out["seg2d"] = seg
    for kind, values in (stage_wall_s or {}).items():
        if kind not in stages or len(values) != len(dets):
            raise DataError(row, f"stage_wall_s.{kind}", f"row {row!r} has no {kind} stage, or not one time per seed")
        stages[kind] = [values[i] for i in order]
    out["stage_wall_s"] = stages
    return out


def gains_vs_raw(rows: Mapping[str, Mapping[str, Any]]) -> dict[str, dict]:
    """Each painted row's mAP minus raw's, paired by seed (only the seeds both rows have)."""
    raw = dict(zip(rows["raw"]["seeds"], rows["raw"]["mAP"]))
    out = {}
    for name, r in rows.items():
        if name == "raw":
            continue
        pairs = [(s, m - raw[s]) for s, m in zip(r["seeds"], r["mAP"]) if s in raw]
        out[name] = {"seeds": [s for s, _ in pairs], "mAP": [round(g, 3) for _, g in pairs]}
    return out


def world_entry(world: str, world_seed: int, rows: Mapping[str, dict], note: str = "") -> dict[str, Any]:
    """One world's block: its rows in Table 3 order and the seed-paired gains over raw."""
    if "raw" not in rows:
        raise DataError(world, "rows", "the raw row is what every gain is measured against")
    # a gain is only a painting gain between detectors trained alike; rows published before the schedule
    # was recorded count as unrecorded (None), so they cannot sit beside recorded ones either
    schedules = {r: rows[r].get("det3d_epochs") for r in rows}
    if len(set(schedules.values())) > 1:
        raise DataError(world, "det3d_epochs", f"rows trained for different numbers of epochs {schedules}; "
                        "publish each schedule in its own block")
    ordered = {r: rows[r] for r in ROWS if r in rows}
    return {"world": world, "world_seed": int(world_seed), "note": note, "rows": ordered,
            "gains_vs_raw": gains_vs_raw(ordered)}


def shown_runs(entry: Mapping[str, Any]) -> dict[str, Any]:
    """``entry`` with its run folders named relative to this repository where they lie inside it. A recipe
    run from another checkout (a worktree) wrote them relative to that one, so absolute here."""
    rows = {}
    for name, row in entry["rows"].items():
        row = {**row, "det3d_runs": [_shown(Path(r)) for r in row.get("det3d_runs", [])]}
        if row.get("seg2d"):
            row["seg2d"] = {**row["seg2d"], "runs": [_shown(Path(r)) for r in row["seg2d"].get("runs", [])]}
        rows[name] = row
    return {**entry, "rows": rows}


def _check_table(doc: Mapping[str, Any]) -> None:
    if doc.get("table") != TABLE or doc.get("unit") != "percent":
        raise DataError("benchmark.json", "table", f"not a benchmark results file: {doc.get('table')!r}")


def merge_world(doc: Mapping[str, Any] | None, entry: Mapping[str, Any], commit: str,
                key: str | None = None) -> dict[str, Any]:
    """``doc`` with ``entry`` under ``key`` (default its ``world_seed_<n>``); rows ``entry`` names replace the
    old ones, other rows and worlds stay."""
    out = {"table": TABLE, "unit": "percent", "commit": commit, "worlds": {}}
    if doc:
        _check_table(doc)
        out["worlds"] = {k: dict(v) for k, v in doc.get("worlds", {}).items()}
    key = key or world_key(entry["world_seed"])
    old = out["worlds"].get(key, {})
    rows = {**old.get("rows", {}), **entry["rows"]}
    out["worlds"][key] = world_entry(entry["world"], entry["world_seed"], rows, entry.get("note") or old.get("note", ""))
    return out


def move_block(doc: Mapping[str, Any], src: str, dst: str, commit: str) -> dict[str, Any]:
    """``doc`` with its worlds block ``src`` renamed ``dst``: how an older schedule's rows make way for a new
    schedule's in ``world_seed_<n>`` and stay published beside them. Refuses a missing ``src`` and an existing
    ``dst``, so no rows are dropped or overwritten."""
    _check_table(doc)
    worlds = dict(doc.get("worlds", {}))
    if src not in worlds:
        raise DataError("benchmark.json", f"worlds.{src}", f"no such block to move (blocks: {sorted(worlds)})")
    if dst in worlds:
        raise DataError("benchmark.json", f"worlds.{dst}", "already exists; moving onto it would overwrite its rows")
    worlds[dst] = worlds.pop(src)
    return {**doc, "commit": commit, "worlds": worlds}


def world_collected(entry: Mapping[str, Any]) -> dict[str, Any]:
    """A world's rows in the report's table layout (experiment.report), for its figures: per column
    {"mean", "std", "values"} over the row's own seeds, the seeds in each row's title."""
    rows = {}
    for name, r in entry["rows"].items():
        cols = {"mAP": mean_std(r["mAP"]), "NDS": mean_std(r["NDS"]),
                **{c: mean_std(r["per_class"][c]) for c in DETECTION_CLASSES}}
        seeds = ", ".join(map(str, r["seeds"]))
        rows[name] = {"title": f"{ROW_TITLES[name]}, seed{'s' if len(r['seeds']) > 1 else ''} {seeds}",
                      "seeds": r["seeds"], "columns": cols}
    return {"rows": rows}


def world_markdown(entry: Mapping[str, Any]) -> str:
    """One world's Table 3 (mean ± sample std over each row's seeds) and its per-seed mAP with the gains
    over raw paired by seed, as docs/RESULTS.md shows them."""
    cols = ["mAP", "NDS", *DETECTION_CLASSES]
    lines = ["| " + " | ".join(["row", "seeds", *(c.replace("_", " ") for c in cols)]) + " |",
             "|---" * (len(cols) + 2) + "|"]
    for name, r in world_collected(entry)["rows"].items():
        cells = [cell(r["columns"][c], len(r["seeds"])) for c in cols]
        lines.append(f"| {ROW_TITLES[name]} | {', '.join(map(str, r['seeds']))} | " + " | ".join(cells) + " |")
    seeds = sorted({s for r in entry["rows"].values() for s in r["seeds"]})
    names = list(entry["rows"])
    lines += ["", "| seed | " + " | ".join(names) + " | " + " | ".join(f"{n} − raw" for n in names[1:]) + " |",
              "|---" * (2 * len(names)) + "|"]
    for s in seeds:
        m = {n: dict(zip(r["seeds"], r["mAP"])).get(s) for n, r in entry["rows"].items()}
        gains = [dict(zip(g["seeds"], g["mAP"])).get(s) for g in entry["gains_vs_raw"].values()]
        show = [("—" if v is None else f"{v:.1f}") for v in m.values()]
        show += [("—" if g is None else f"{g:+.1f}") for g in gains]
        lines.append(f"| {s} | " + " | ".join(show) + " |")
    return "\n".join(lines)


__all__ = ["det3d_seed", "seg2d_seed", "seg2d_run_of", "benchmark_row", "gains_vs_raw", "world_entry",
           "merge_world", "world_collected", "world_markdown", "world_key", "TABLE"]
