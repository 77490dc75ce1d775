"""The shared box stage (issue 12, item 4): where its runs live, and how they compare with end-to-end training.

A box stage (``configs/seg2d/box_stage.yaml``: FCOS + BoxInst's projection term on the weak boxes) is
trained once per seed; each variant then fine-tunes from its weights (``train.init_from``) with its own
losses. Under one ablation folder OUT (``scripts/run_seg2d_ablation.py --shared-box-stage``):

- ``OUT/box_stage_s<seed>/{train,eval}``: the box stage;
- ``OUT/<variant>_shared_s<seed>/{train,eval}``: each variant fine-tuned from it;
- ``OUT/<variant>_s<seed>/{train,eval}``: the end-to-end runs of the plain ablation, never mixed with these;
- ``OUT/shared/ablation.{md,json}`` (and ``table1.*``): the fine-tunes in the Table-4 (Table-1) layout;
- ``OUT/shared/comparison.{md,json}``: per variant and seed, mask AP and training time of the fine-tune
  (box stage + fine-tune) beside the end-to-end run where one exists, the issue's equal-CPU comparison.

This module reads files only (no torch): the script composes it with ``train_seg2d.py`` and ``eval_seg2d.py``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from scenes.fileio import atomic_write_bytes, atomic_write_json, file_sha256, read_json

from .loss_config import STAGE_VARIANTS

__all__ = ["SHARED_DIR", "STAGE", "comparison", "comparison_markdown", "default_finetune_iters", "end_to_end_run",
           "finetune_overrides", "finetune_run", "stage_run", "train_seconds", "write_comparison"]

STAGE = STAGE_VARIANTS[0]  # "box_stage"
SHARED_DIR = "shared"


def stage_run(out: str | Path, seed: int) -> Path:
    return Path(out) / f"{STAGE}_s{seed}"


def finetune_run(out: str | Path, variant: str, seed: int) -> Path:
    return Path(out) / f"{variant}_shared_s{seed}"


def end_to_end_run(out: str | Path, variant: str, seed: int) -> Path:
    return Path(out) / f"{variant}_s{seed}"


def default_finetune_iters(variant_iters: int, stage_iters: int) -> int:
    """The variant's own iteration count minus the stage's: box stage + fine-tune then trains as many
    iterations as the variant's end-to-end run (the issue's example: 1500 + 1500 against 3000)."""
    n = variant_iters - stage_iters
    if n < 1:
        raise ValueError(f"the box stage's {stage_iters} iterations leave none of the variant's {variant_iters}: "
                         "pass --finetune-iters")
    return n


def finetune_overrides(stage_final: str | Path, stage_iters: int, finetune_iters: int) -> list[str]:
    """The ``--set`` values that make a variant's config a fine-tune of the box stage: its weights, its own
    iteration count, and the data stream continued where the stage's ended (``train.data_offset``), so the
    fine-tune sees the batches an end-to-end run would see next instead of the stage's again."""
    return [f"train.iterations={finetune_iters}", f"train.init_from={stage_final}",
            f"train.data_offset={stage_iters}"]


def train_seconds(train_dir: str | Path) -> float | None:
    """Seconds spent in training iterations, summed over every call of a (possibly resumed) run, from its
    ``log.jsonl`` (each row's images/s over the iterations since the previous row); None without a log.

    ``train_summary.json``'s wall time covers the last call only, which undercounts a resumed run."""
    train_dir = Path(train_dir)
    log, cfg = train_dir / "log.jsonl", train_dir / "config.json"
    if not (log.is_file() and cfg.is_file()):
        return None
    batch = read_json(cfg, "seg2d run config")["train"]["batch_size"]
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    done = [0] + [r["iteration"] for r in rows]
    return sum((it - prev) * batch / r["images_per_s"] for prev, it, r in zip(done, done[1:], rows))


def _ap(run: Path) -> float | None:
    path = run / "eval" / "metrics.json"
    return read_json(path, "seg2d metrics")["AP"] if path.is_file() else None


def _iterations(run: Path) -> int | None:
    path = run / "train" / "config.json"
    return read_json(path, "seg2d run config")["train"]["iterations"] if path.is_file() else None


def _init_sha(run: Path) -> str | None:
    path = run / "train" / "init_from.json"
    return read_json(path, "seg2d init_from record")["sha256"] if path.is_file() else None


def _run(run: Path) -> dict:
    return {"run": str(run), "AP": _ap(run), "iterations": _iterations(run), "train_s": train_seconds(run / "train")}


def _sum(*values: float | None) -> float | None:
    return None if any(v is None for v in values) else sum(values)


def comparison(out: str | Path, seeds: Sequence[int], variants: Sequence[str]) -> dict:
    """{"stages": {seed: run}, "rows": [{variant, seed, shared, end_to_end, delta_AP}]} from the runs under ``out``.

    A run's entry holds its mask AP, iterations and training seconds (None where a file is missing). A
    fine-tune's ``total_s`` adds the whole box stage; ``amortised_s`` adds the stage's share over the
    ``variants`` fine-tuned from it. ``stage_matches`` says whether the fine-tune started from the stage's
    present weights (False: the stage was retrained after it; rerun it)."""
    stages, rows = {}, []
    for seed in seeds:
        st = stage_run(out, seed)
        final = st / "train" / "model_final.pt"
        stage = {**_run(st), "sha256": file_sha256(final) if final.is_file() else None}
        stages[seed] = stage
        for variant in variants:
            ft = finetune_run(out, variant, seed)
            init_sha = _init_sha(ft)
            shared = {**_run(ft), "stage_matches": init_sha is not None and init_sha == stage["sha256"]}
            shared["total_s"] = _sum(stage["train_s"], shared["train_s"])
            shared["amortised_s"] = _sum(None if stage["train_s"] is None else stage["train_s"] / len(variants),
                                         shared["train_s"])
            e2e = end_to_end_run(out, variant, seed)
            end_to_end = _run(e2e) if e2e.is_dir() else None
            delta = None if end_to_end is None or None in (shared["AP"], end_to_end["AP"]) else (
                shared["AP"] - end_to_end["AP"])
            rows.append({"variant": variant, "seed": seed, "shared": shared, "end_to_end": end_to_end,
                         "delta_AP": delta})
    return {"stages": {str(s): v for s, v in stages.items()}, "rows": rows}


def _num(value: float | None, fmt: str) -> str:
    return "–" if value is None else format(value, fmt)


def _minutes(seconds: float | None) -> str:
    return _num(None if seconds is None else seconds / 60.0, ".1f")


def comparison_markdown(table: dict) -> str:
    """One row per (variant, seed): shared (stage + fine-tune) against end to end, mask AP and minutes."""
    head = ["variant", "seed", "shared: iterations (stage + fine-tune)", "AP", "train min (stage + fine-tune)",
            "end to end: iterations", "AP", "train min", "Δ AP (shared − end to end)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table["rows"]:
        st, sh, e2e = table["stages"][str(r["seed"])], r["shared"], r["end_to_end"] or {}
        flag = "" if sh["stage_matches"] or sh["AP"] is None else " (from an older stage)"
        cells = [r["variant"], str(r["seed"]), f"{_num(st['iterations'], 'd')} + {_num(sh['iterations'], 'd')}",
                 _num(sh["AP"], ".2f") + flag, f"{_minutes(st['train_s'])} + {_minutes(sh['train_s'])}",
                 _num(e2e.get("iterations"), "d"), _num(e2e.get("AP"), ".2f"), _minutes(e2e.get("train_s")),
                 _num(r["delta_AP"], "+.2f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_comparison(out: str | Path, seeds: Sequence[int], variants: Sequence[str]) -> dict:
    """Write ``out/shared/comparison.json`` and ``.md``; returns the table."""
    table = comparison(out, seeds, variants)
    folder = Path(out) / SHARED_DIR
    atomic_write_json(folder / "comparison.json", table, indent=1)
    atomic_write_bytes(folder / "comparison.md", comparison_markdown(table).encode())
    return table
