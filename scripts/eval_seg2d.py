#!/usr/bin/env python3
r"""COCO mask AP of a trained segmenter on a split's ground-truth masks, or the ablation table of many runs.

    scripts/eval_seg2d.py --ckpt runs/seg2d/lwsis_s0/model_final.pt --data data/benchmark \
        --version v1.0-synthetic --split synthetic_val --out runs/seg2d/lwsis_s0/eval [--device cuda]
    scripts/eval_seg2d.py --table runs/seg2d/*_s* --out docs/seg2d_ablation
    scripts/eval_seg2d.py --table RUN ... --out OUT --results seg2d_ablation "benchmark, world_seed 0" \
        --merge-into docs/results/seg2d_ablation.json

The first writes OUT/metrics.json (AP, AP50, AP75, APs, APm, APl, per class; percent) and
OUT/masks_vs_gt.png; the second writes OUT/ablation.md and OUT/ablation.json (LWSIS Table 4 layout,
mean +- std over seeds) from the runs' metrics.json files. With --results it also writes OUT/<TABLE>.json
in the docs/results layout, and with --merge-into it adds those rows to a published file of that table
(atomically; a row already there is refused and nothing is written), keeping the rows whose runs are gone.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from scenes.errors import DataError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", help="model_final.pt (or any seg2d checkpoint)")
    ap.add_argument("--data", help="dataroot")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_val")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--every", type=int, default=1, help="evaluate every n-th keyframe only")
    ap.add_argument("--vis", type=int, default=4, help="validation images in the PNG")
    ap.add_argument("--threads", type=int, help="torch intra-op threads")
    ap.add_argument("--table", nargs="+", metavar="RUN", help="gather these runs' metrics into the ablation table")
    ap.add_argument("--results", nargs=2, metavar=("TABLE", "WORLD"),
                    help="with --table: also write OUT/<TABLE>.json in the docs/results layout "
                         "(TABLE seg2d_ablation or seg2d_table1; WORLD e.g. 'benchmark, world_seed 0')")
    ap.add_argument("--merge-into", metavar="JSON", help="with --results: add the new rows to this published file")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.merge_into and not args.results:
        ap.error("--merge-into needs --results")
    try:
        if args.table:
            from seg2d.ablation import markdown_table, write_table

            table = write_table(args.table, args.out)
            if args.results:
                from scenes.fileio import atomic_write_json
                from seg2d.ablation import results_json

                name, world = args.results
                new = results_json(args.table, name, world)
                atomic_write_json(Path(args.out) / f"{name}.json", new, indent=1)
                if args.merge_into:
                    from scenes.fileio import read_json
                    from seg2d.ablation import merge_results

                    merged = merge_results(read_json(args.merge_into, "published results"), new, args.merge_into)
                    atomic_write_json(args.merge_into, merged, indent=1)
            print(markdown_table(table), end="")
            return 0
        if not (args.ckpt and args.data):
            ap.error("--ckpt and --data are required unless --table is given")
        import torch

        from seg2d.data import DataSource
        from seg2d.evaluate import evaluate

        if args.threads:
            torch.set_num_threads(args.threads)
        metrics = evaluate(args.ckpt, DataSource(args.data, args.version, args.split), args.out, device=args.device,
                           every=args.every, vis_images=args.vis, progress=not args.quiet)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: metrics[k] for k in ("AP", "AP50", "AP75", "APs", "APm", "APl", "per_class")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
