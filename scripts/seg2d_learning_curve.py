#!/usr/bin/env python3
r"""Learning curve of seg2d runs on a held-out slice of the *training* scenes, without ground-truth masks.

    .venv/bin/python scripts/seg2d_learning_curve.py --data runs/benchmark/world \
        --holdout configs/splits/benchmark_train_holdout.json \
        --runs runs/lc/boxinst_lr0.001 runs/lc/boxinst_lr0.0003 --out runs/lc/curve

Each run was trained on the rest of the training scenes (e.g. --split configs/splits/benchmark_train_fit.json)
with train.snapshot_interval set. Every snapshot (and model_final.pt) is scored with seg2d.weak_eval: box AP
against the weak 2D boxes and agreement with PLA's LiDAR point labels. Writes OUT/curve.json and
OUT/curve.png. Nothing here reads instance_masks.json or the validation split.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _checkpoints(run: Path) -> list[tuple[int, Path]]:
    from seg2d.checkpoint import read_segmenter

    found = [(int(p.stem.split("_")[1]), p) for p in sorted((run / "snapshots").glob("model_*.pt"))]
    final = run / "model_final.pt"
    if final.is_file():
        it = read_segmenter(final).step
        if it not in {i for i, _ in found}:
            found.append((it, final))
    return sorted(found)


def _plot(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, rows in curves.items():
        its = [r["iteration"] for r in rows]
        axes[0].plot(its, [r["box_AP"] for r in rows], marker="o", label=name)
        axes[1].plot(its, [r["point_agreement"] for r in rows], marker="o", label=name)
    axes[0].set(xlabel="iteration", ylabel="box AP (%) vs weak boxes", title="held-out training scenes")
    axes[1].set(xlabel="iteration", ylabel="PLA point agreement (%)", title="held-out training scenes")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataroot of the world the runs trained on")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--holdout", required=True, help="split (name or JSON list of scenes) held out of training")
    ap.add_argument("--runs", nargs="+", required=True, help="run folders (with snapshots/)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--cache", help="prepared-image cache folder")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    import torch

    from scenes.fileio import atomic_write_json
    from seg2d.checkpoint import load_segmenter
    from seg2d.data import DataSource
    from seg2d.dataset import PreparedImages
    from seg2d.weak_eval import weak_metrics

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    result_path = out / "curve.json"
    curves = json.loads(result_path.read_text())["curves"] if result_path.is_file() else {}
    for run in map(Path, args.runs):
        rows = curves.setdefault(run.name, [])
        done = {r["iteration"] for r in rows}
        for it, ckpt in _checkpoints(run):
            if it in done:
                continue  # resumable: each point is computed once
            model, cfg = load_segmenter(ckpt)
            items = PreparedImages(DataSource(args.data, args.version, args.holdout), cfg, args.cache, progress=False)
            row = {"iteration": it, "checkpoint": str(ckpt), **weak_metrics(model, list(items))}
            rows.append(row)
            rows.sort(key=lambda r: r["iteration"])
            atomic_write_json(result_path, {"holdout": args.holdout, "data": args.data, "curves": curves}, indent=1)
            print(json.dumps({"run": run.name, **{k: row[k] for k in ("iteration", "box_AP", "box_AP50",
                                                                       "point_agreement", "point_agreement_matched")}}),
                  flush=True)
    out.mkdir(parents=True, exist_ok=True)
    _plot(curves, out / "curve.png")
    atomic_write_json(result_path, {"holdout": args.holdout, "data": args.data, "curves": curves}, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
