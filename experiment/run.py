"""Run the recipe's stages in order, then write ``report.md``, ``report.json`` and the figures."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from experiment import figures, preset_diff, seed_noise
from experiment.config import ROW_TITLES, SEG_ROWS, ExperimentConfig, load_experiment, repo_path
from experiment.provenance import folder_bytes, machine, now_iso
from scenes.provenance import git_commit
from experiment.recipe import Layout, Recipe, paint_source
from experiment.report import collect, positive_classes, table3_markdown
from experiment.results_json import benchmark_row, run_epochs, world_entry
from experiment.schedule import run_stages
from experiment.stages import run_stage
from scenes.config import to_dict
from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes, atomic_write_json, read_json

STAGE_KINDS = ("data", "seg2d", "paint", "det3d", "report")


def run_experiment(cfg: ExperimentConfig, out: str | Path, until: str = "report",
                   log: Callable[[str], None] = print) -> dict:
    """Run every stage up to and including kind ``until`` (data, seg2d, paint, det3d, report)."""
    if until not in STAGE_KINDS:
        raise ValueError(f"until must be one of {STAGE_KINDS}, got {until!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "experiment_config.json", to_dict(cfg), indent=2)
    recipe = Recipe(cfg, out)
    last = STAGE_KINDS.index(until)
    t0 = time.perf_counter()
    stages = [s for s in recipe.stages() if STAGE_KINDS.index(s.name.split()[0]) <= last]
    records = run_stages(stages, cfg.jobs, lambda stage: run_stage(stage, log))
    if until == "report":
        report = write_report(cfg, out, records, time.perf_counter() - t0)
        log(summary_line(report, out))
    return records


def summary_line(report: dict, out: Path) -> str:
    """The recipe's last line: where the report is, mAP raw -> painted, and the painting segmenter's mask AP."""
    t3 = report["table3"]
    rows = t3["rows"]
    painted = "lwsis" if "lwsis" in rows else next((r for r in rows if r != "raw"), None)
    line = f"report: {out / 'report.md'}  mAP raw {rows['raw']['columns']['mAP']['mean']:.1f}"
    if painted is None:
        return line
    line += f" -> {rows[painted]['title']} {rows[painted]['columns']['mAP']['mean']:.1f}"
    seg = next((r for r in (t3["seg2d"] or {}).get("rows", []) if r["variant"] == SEG_ROWS.get(painted)), None)
    if seg is not None:
        line += f"; {seg['variant']} mask AP {seg['AP']['mean']:.1f}"
    return line


def _short_commit(git: dict | None, at_finish: dict | None = None) -> str:
    """``abc123456789`` (``+dirty`` when uncommitted changes were present) at the stage's start, and the
    commit at its finish when one was made meanwhile; records from before stages kept their commit say
    ``not recorded``."""
    if not git:
        return "not recorded"
    def one(g: dict) -> str:
        return f"`{g['commit'][:12]}`" + (" +dirty" if g.get("dirty") else "")
    return one(git) + (f" (at finish {one(at_finish)})" if at_finish else "")


def write_report(cfg: ExperimentConfig, out: Path, records: dict, wall_s: float) -> dict:
    layout = Layout(out)
    collected = collect(cfg, layout)
    figs = make_figures(cfg, layout, collected)
    provenance = {"config": to_dict(cfg), "seeds": list(cfg.seeds), "git": git_commit().as_dict(), "machine": machine(),
                  "finished": now_iso(), "recipe_wall_s_this_run": round(wall_s, 1),
                  "stages": {name: {"wall_s": r["wall_s"], "finished": r["finished"], "attempts": r["attempts"],
                                    "git": r.get("git"), "git_at_finish": r.get("git_at_finish"),
                                    "skipped_this_run": r["skipped"]}
                             for name, r in records.items()},
                  "data": read_json(out / "stages" / "data" / "data.json", "data summary"),
                  "disk_bytes": disk_usage(cfg, layout)}
    report = {"name": cfg.name, "table3": collected, "figures": {k: str(v.relative_to(out)) for k, v in figs.items()},
              "provenance": provenance, "seed_noise": seed_noise_quote(cfg, layout, collected),
              "preset_differences": preset_differences(cfg)}
    atomic_write_json(out / "report.json", report, indent=2)
    atomic_write_bytes(out / "report.md", render_markdown(cfg, report).encode())
    if cfg.data.world:
        atomic_write_json(out / "benchmark_world.json", benchmark_world(cfg, layout, records), indent=1)
    return report


def seed_noise_quote(cfg: ExperimentConfig, layout: Layout, collected: dict) -> dict | None:
    """The preset's published seed noise against this run's LWSIS gain (experiment.seed_noise); None when
    the preset names none. A named file not yet published says so instead of failing the report."""
    r = cfg.report
    if r.seed_std is None or collected["delta_lwsis_minus_raw"] is None:
        return None
    path = repo_path(r.seed_std)
    if not path.is_file():
        return {"source": r.seed_std, "missing": "not published yet"}
    try:   # e.g. a run on another world seed than the one measured
        noise = seed_noise.published_noise(path, cfg.data.world_seed)
    except DataError as e:
        return {"source": r.seed_std, "missing": f"not usable here: {e}"}
    this_epochs = run_epochs(layout.det3d("raw", cfg.seeds[0]))
    return seed_noise.quote(noise, collected["delta_lwsis_minus_raw"]["mAP"], this_epochs)


def preset_differences(cfg: ExperimentConfig) -> dict | None:
    """Every setting this preset runs differently from ``report.compare_to`` (experiment.preset_diff)."""
    if cfg.report.compare_to is None:
        return None
    ref = load_experiment(cfg.report.compare_to)
    return {"reference": ref.name, "config": cfg.report.compare_to,
            "settings": [{"key": k, "this": a, "reference": b} for k, a, b in preset_diff.differences(cfg, ref)]}


def disk_usage(cfg: ExperimentConfig, layout: Layout) -> dict:
    """Bytes on disk: the world, what each seed alone wrote (its segmenters, painted stores, detectors and
    their GT databases) and what the seeds share (the oracle's store, the raw and oracle GT databases)."""
    per_seed = {}
    for seed in cfg.seeds:
        own = [paint_source(r, seed) for r in cfg.painted_rows if paint_source(r, seed) != "oracle"]
        parts = ([layout.seg2d(v, seed) for v in cfg.seg2d.variants] + [layout.det3d(r, seed) for r in cfg.rows]
                 + [layout.painted(s) for s in own] + [layout.gt_database(s) for s in own])
        per_seed[str(seed)] = sum(folder_bytes(p) for p in parts)
    shared = [layout.painted("oracle"), layout.gt_database("raw"), layout.gt_database("oracle")]
    return {"world": folder_bytes(layout.world()), "per_seed": per_seed,
            "shared_by_seeds": sum(folder_bytes(p) for p in shared), "total": folder_bytes(layout.out)}


def benchmark_world(cfg: ExperimentConfig, layout: Layout, records: dict) -> dict:
    """This world's block of docs/results/benchmark.json (experiment.results_json), with the recipe's own
    stage times; ``scripts/publish_benchmark.py --experiment OUT`` merges it there."""
    d = cfg.data
    rows = {}
    for row in cfg.rows:
        seg = SEG_ROWS.get(row)
        times = {"det3d": [records[f"det3d {row} seed {s}"]["wall_s"] for s in cfg.seeds]}
        if row != "raw":
            times["paint"] = [records[f"paint {paint_source(row, s)}"]["wall_s"] for s in cfg.seeds]
        if seg:
            # training and its evaluation: the segmenter's whole cost, as before the two were separate stages
            times["seg2d"] = [round(records[f"seg2d {seg} seed {s}"]["wall_s"]
                                    + records[f"seg2d eval {seg} seed {s}"]["wall_s"], 1) for s in cfg.seeds]
        rows[row] = benchmark_row(row, [layout.det3d(row, s) for s in cfg.seeds], d.val_split, d.train_split,
                                  [layout.seg2d(seg, s) for s in cfg.seeds] if seg else None, times)
    note = (f"experiment {cfg.name!r} (scripts/run_experiment.py), world {d.world}; stage times from the "
            "recipe's stage records, the oracle's painting shared by the seeds")
    return world_entry(Path(d.world).stem, d.world_seed, rows, note)


def make_figures(cfg: ExperimentConfig, layout: Layout, collected: dict) -> dict[str, Path]:
    from det3d.eval.evaluate import evaluate
    from det3d.eval.gt_loader import load_ground_truth
    from det3d.eval.results_json import read_results
    from painting.store import PaintedStore
    from scenes.reader import NuScenesReader

    d, seed = cfg.data, cfg.seeds[0]
    fig_dir = layout.out / "figures"
    out = {"ap_bars": figures.ap_bars(collected, fig_dir / "per_class_ap.png")}
    recipe = Recipe(cfg, layout.out)
    gt = load_ground_truth(recipe.dataroot, d.version, d.val_split)
    shown = [r for r in ("raw", "lwsis", "oracle") if r in cfg.rows] or list(cfg.rows[:2])
    preds, metrics = {}, {}
    for row in shown:
        pred, _ = read_results(layout.det3d(row, seed) / f"results_{d.val_split}.json", gt.sample_tokens)
        preds[row], metrics[row] = pred, evaluate(gt, pred)
    out["pr_curves"] = figures.pr_curves(metrics, ROW_TITLES, fig_dir / "pr_curves_2m.png")
    reader = NuScenesReader(recipe.dataroot, d.version, d.val_split, nsweeps=1)
    k = min(cfg.report.bev_sample, len(reader) - 1)
    sample = reader[k]
    token_ix = list(gt.sample_tokens).index(sample.token)
    per_sample = {row: p.select(np.flatnonzero(p.sample_idx == token_ix)) for row, p in preds.items()}
    out["bev"] = figures.bev(sample, sample.boxes, per_sample, ROW_TITLES, fig_dir / "bev_val_sample.png")
    row = "lwsis" if "lwsis" in cfg.rows else (cfg.painted_rows[0] if cfg.painted_rows else None)
    if row is not None:
        store = PaintedStore(layout.painted(paint_source(row, seed)) / d.val_split)
        full = NuScenesReader(recipe.dataroot, d.version, d.val_split, nsweeps=cfg.paint.nsweeps)
        s = full[min(cfg.report.preview_sample, len(full) - 1)]
        out["painted_cameras"] = figures.painted_cameras(s, store.load(s.token), fig_dir / f"painted_{row}.png")
    return out


def _seed_noise_lines(q: dict | None) -> list[str]:
    if q is None:
        return []
    if "missing" in q:
        return [f"Seed noise: `{q['source']}` is {q['missing']}, so this one-seed gain cannot be set against "
                "the preset's seed std.", ""]
    return [seed_noise.markdown(q), ""]


def _differences_lines(cfg: ExperimentConfig, diff: dict | None) -> list[str]:
    if diff is None:
        return []
    rows = [(s["key"], s["this"], s["reference"]) for s in diff["settings"]]
    return [f"## What `{cfg.name}` changes against `{diff['reference']}` (`{diff['config']}`)", "",
            "Every setting the tools run with (world, segmenter, painting and detector configs after the "
            "preset's overrides) that differs:", "", preset_diff.markdown(rows, cfg.name, diff["reference"]), ""]


def render_markdown(cfg: ExperimentConfig, report: dict) -> str:
    t3 = report["table3"]
    prov = report["provenance"]
    git = prov["git"]
    lines = [f"# Experiment `{cfg.name}`", "",
             f"Commit `{git['commit'][:12]}`{' (uncommitted changes present)' if git['dirty'] else ''}, "
             f"finished {prov['finished']}, seeds {list(cfg.seeds)}, machine {prov['machine']['host']} "
             f"({prov['machine']['cpu_count']} CPUs, torch {prov['machine'].get('torch')}).", ""]
    if cfg.notes:
        lines += [cfg.notes.strip(), ""]
    lines += ["## Detection on the validation split (nuScenes metric, AP in %)", "",
              "Per-class AP is the mean over the 0.5/1/2/4 m matching thresholds, as nuScenes reports it"
              + (f"; mean ± std over {len(cfg.seeds)} seeds." if len(cfg.seeds) > 1 else "; one seed."), "",
              table3_markdown(t3), ""]
    if t3["delta_lwsis_minus_raw"] is not None:
        lines += [f"LWSIS painting changes mAP by {t3['delta_lwsis_minus_raw']['mAP']:+.1f} and improves "
                  f"{positive_classes(t3)} of 10 classes.", ""]
    lines += _seed_noise_lines(report.get("seed_noise"))
    if t3["seg2d"] is not None:
        from seg2d.ablation import markdown_table
        lines += ["## Weak segmenters (COCO mask AP on the validation masks, %)", "", markdown_table(t3["seg2d"]), ""]
    elif t3.get("seg2d_not_evaluated"):
        lines += ["## Weak segmenters", "", f"Mask AP not measured: {t3['seg2d_not_evaluated']}.", ""]
    lines += _differences_lines(cfg, report.get("preset_differences"))
    lines += ["## Figures", ""] + [f"![{k}]({v})" for k, v in report["figures"].items()] + [""]
    lines += ["## Provenance", "", "| stage | wall time (s) | attempts | commit at start |", "|---|---|---|---|"]
    lines += [f"| {name} | {s['wall_s']:.0f} | {s['attempts']} | {_short_commit(s.get('git'), s.get('git_at_finish'))} |"
              for name, s in prov["stages"].items()]
    d = prov["data"]
    world = (f"the synthetic world `{cfg.data.world}` generated with world seed {cfg.data.world_seed}"
             if cfg.data.world else "a nuScenes dataroot")
    disk = prov["disk_bytes"]
    gb = lambda b: f"{b / 1e9:.2f} GB"  # noqa: E731
    lines += ["", f"Disk: world {gb(disk['world'])}; per seed (its segmenters, painted stores and detectors) "
              + ", ".join(f"seed {k} {gb(v)}" for k, v in disk["per_seed"].items())
              + f"; shared by the seeds (oracle store, raw and oracle GT databases) {gb(disk['shared_by_seeds'])}; "
              f"the whole run folder {gb(disk['total'])}."]
    lines += ["", f"Data: {world}, at `{d['dataroot']}` version `{d['version']}`; "
              + "; ".join(f"{k}: {v['samples']} samples / {v['scenes']} scenes" for k, v in d["splits"].items()) + ".",
              "", "Configuration: `experiment_config.json` beside this report; every stage's command and output "
              "is in its folder's `log.txt`.", ""]
    return "\n".join(lines)
