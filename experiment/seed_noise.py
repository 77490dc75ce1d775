"""A preset's published seed noise, quoted by a one-seed run of it (the demo).

One seed cannot say whether a gain of 2 mAP is painting or chance. The preset is therefore run once with
several seeds and published (``scripts/publish_benchmark.py --experiment OUT --out docs/results/<name>.json``);
a later one-seed run reads that file and states its own LWSIS − raw gain in units of the published std.
A noise measured with another detector schedule than the run's is a different preset's: the quote says so
and does not call the gain standing out.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from experiment.report import mean_std
from experiment.results_json import world_key
from scenes.errors import DataError
from scenes.fileio import read_json

# The demo's check (issue 14): its gain should be at least this many published stds.
REQUIRED_RATIO = 2.0


def published_noise(path: str | Path, world_seed: int) -> dict[str, Any]:
    """The seed std of the raw row, the LWSIS row and their seed-paired gain, from a results file in the
    layout of docs/CONVENTIONS.md ("Results JSON"); ``noise`` is the largest of the three."""
    path = Path(path)
    doc = read_json(path, "published seed noise")
    world = (doc.get("worlds") or {}).get(world_key(world_seed))
    if world is None:
        raise DataError(path, f"worlds.{world_key(world_seed)}", "no entry for this world seed")
    rows, gains = world["rows"], world["gains_vs_raw"]
    if "raw" not in rows or "lwsis" not in rows or len(gains["lwsis"]["seeds"]) < 2:
        raise DataError(path, "rows", "needs raw and lwsis rows with at least 2 paired seeds")
    raw, lwsis, gain = mean_std(rows["raw"]["mAP"]), mean_std(rows["lwsis"]["mAP"]), mean_std(gains["lwsis"]["mAP"])
    commits = sorted({c for r in ("raw", "lwsis") for c in rows[r]["commits"] if c})
    return {"source": str(path), "published_at": doc.get("commit"), "run_commits": commits,
            "seeds": gains["lwsis"]["seeds"], "raw": raw, "lwsis": lwsis, "gain": gain,
            "noise": max(raw["std"], lwsis["std"], gain["std"]), "det3d_epochs": rows["raw"].get("det3d_epochs")}


def quote(noise: Mapping[str, Any], this_gain: float, this_epochs: int | None = None) -> dict[str, Any]:
    """This run's gain against the published noise: the ratio and whether it clears REQUIRED_RATIO.
    ``mismatch`` names a detector schedule that differs from the published seeds' (both known); such a
    noise belongs to another preset, so the gain is not called standing out against it."""
    ratio = this_gain / noise["noise"] if noise["noise"] > 0 else float("inf")
    theirs = noise.get("det3d_epochs")
    mismatch = (f"the published seeds trained their detectors {theirs} epochs, this run {this_epochs}"
                if theirs is not None and this_epochs is not None and theirs != this_epochs else None)
    return {**noise, "this_gain": this_gain, "ratio": ratio, "required_ratio": REQUIRED_RATIO,
            "mismatch": mismatch, "stands_out": bool(ratio >= REQUIRED_RATIO and mismatch is None)}


def markdown(q: Mapping[str, Any]) -> str:
    """The report's paragraph on the quote."""
    seeds = ", ".join(map(str, q["seeds"]))
    commits = ", ".join(f"`{c[:12]}`" for c in q["run_commits"]) or "not recorded"
    if q["mismatch"]:
        verdict = f"cannot be set against it: {q['mismatch']}, so that noise is another preset's"
    elif q["stands_out"]:
        verdict = "stands out of the seed noise"
    else:
        verdict = f"does NOT stand out of the seed noise (needs {q['required_ratio']:.0f}×)"
    return (f"Seed noise of this preset, measured once with seeds {seeds} (`{q['source']}`, runs at {commits}): "
            f"raw {q['raw']['mean']:.1f} ± {q['raw']['std']:.1f} mAP, LWSIS-painted {q['lwsis']['mean']:.1f} ± "
            f"{q['lwsis']['std']:.1f}, gain {q['gain']['mean']:+.1f} ± {q['gain']['std']:.1f} (paired by seed). "
            f"This run's gain, {q['this_gain']:+.1f}, is {q['ratio']:.1f}× the largest of those stds "
            f"({q['noise']:.1f}): it {verdict}.")


__all__ = ["published_noise", "quote", "markdown", "REQUIRED_RATIO"]
