#!/usr/bin/env python3
r"""Learning curve of det3d schedules on a held-out slice of the *training* scenes (never val).

    .venv/bin/python scripts/det3d_learning_curve.py --holdout configs/splits/benchmark_train_holdout.json \
        --fit configs/splits/benchmark_train_fit.json --runs runs/det3d_lc/raw_e4 runs/det3d_lc/raw_e8 ... \
        --out runs/det3d_lc/curve

Each run is one full ``scripts/train_det3d.py`` schedule (``train.epochs`` differs; the one-cycle LR makes
a short schedule's end a different model from a long one's middle, so each length is its own run), trained
on the fit scenes with ``--val-split HOLDOUT --eval-also FIT``. Reads each run's ``config.yaml``,
``metrics_<holdout>.json``, ``metrics_<fit>.json`` and ``log.jsonl``; writes OUT/curve.json and OUT/curve.png:
held-out and fit-split mAP against epochs, so under- and overfitting both show.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from scenes.fileio import atomic_write_json, read_json
from scenes.splits import split_label


def _metrics(run: Path, split: str) -> dict:
    path = run / f"metrics_{split_label(split)}.json"
    if not path.is_file():
        raise SystemExit(f"{path}: missing (was the run trained with --val-split/--eval-also {split}?)")
    return read_json(path, "det3d metrics")


def _train_wall_s(run: Path) -> float:
    """Training wall seconds from log.jsonl: each process logs ``wall_s`` since its own start at every
    epoch end, so a resumed run is the sum of each process's last value (a drop marks a new process)."""
    total, last = 0.0, 0.0
    for line in (run / "log.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if rec.get("event") != "epoch_end":
            continue
        if rec["wall_s"] < last:
            total += last
        last = rec["wall_s"]
    return total + last


def curve_point(run: Path, holdout: str, fit: str) -> dict:
    """One schedule: its epochs, held-out and fit-split mAP/NDS (percent), per-class held-out AP, time."""
    import yaml

    epochs = int(yaml.safe_load((run / "config.yaml").read_text())["train"]["epochs"])
    ho, tr = _metrics(run, holdout), _metrics(run, fit)
    return {"run": str(run), "epochs": epochs,
            "holdout_mAP": round(100 * ho["mean_ap"], 3), "holdout_NDS": round(100 * ho["nd_score"], 3),
            "fit_mAP": round(100 * tr["mean_ap"], 3),
            "holdout_per_class": {c: round(100 * v, 3) for c, v in ho["mean_dist_aps"].items()},
            "train_wall_s": round(_train_wall_s(run), 1)}


def _plot(points: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [p["epochs"] for p in points]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.plot(ep, [p["holdout_mAP"] for p in points], marker="o", label="held-out training scenes")
    ax.plot(ep, [p["fit_mAP"] for p in points], marker="s", ls="--", label="fit scenes (trained on)")
    ax.set(xlabel="schedule length (epochs)", ylabel="mAP (%)", title="det3d raw, one run per schedule")
    ax.set_xticks(ep)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--holdout", required=True, help="the held-out split each run was scored on (--val-split)")
    ap.add_argument("--fit", required=True, help="the split each run trained on (its --eval-also)")
    ap.add_argument("--runs", nargs="+", required=True, type=Path, help="train_det3d.py output folders")
    ap.add_argument("--out", required=True, type=Path)
    args = ap.parse_args(argv)
    points = sorted((curve_point(r, args.holdout, args.fit) for r in args.runs), key=lambda p: p["epochs"])
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out / "curve.json", {"holdout": args.holdout, "fit": args.fit, "points": points},
                      indent=2)
    _plot(points, args.out / "curve.png")
    for p in points:
        print(f"{p['epochs']:>3} epochs  held-out {p['holdout_mAP']:6.2f}  fit {p['fit_mAP']:6.2f}  "
              f"train {p['train_wall_s'] / 60:5.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
