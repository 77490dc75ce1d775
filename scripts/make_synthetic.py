#!/usr/bin/env python3
r"""Generate a synthetic world in the nuScenes schema (version v1.0-synthetic).

    scripts/make_synthetic.py --config configs/world/tiny.yaml --seed 0 --out data/tiny \
        [--workers K] [--shard i/n] [--preview preview.png] [--set traffic.objects_per_100m=30]

Resumable: rerun the same command after a kill and it finishes the missing scenes (same bytes).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from scenes.config import ConfigError
from scenes.errors import DataError
from scenes.synthetic import VAL_SPLIT, VERSION
from scenes.synthetic.config import load_world_config
from scenes.synthetic.job import generate_dataset, parse_shard


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="world YAML (configs/world/{tiny,quick,benchmark}.yaml)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="dataroot to write (VERSION tables go to OUT/v1.0-synthetic)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (scenes in parallel)")
    ap.add_argument("--shard", default="0/1", help="i/n: make only scenes with index %% n == i")
    ap.add_argument("--preview", help="write a PNG of one sample (cameras + LiDAR + masks, and a BEV)")
    ap.add_argument("--preview-sample", type=int, default=0, help="index of the val sample to preview")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    try:
        cfg = load_world_config(args.config, args.set)
        shard = parse_shard(args.shard)
        t0 = time.perf_counter()
        summary = generate_dataset(cfg, args.seed, args.out, workers=max(1, args.workers), shard=shard,
                                   progress=not args.quiet)
        wall = time.perf_counter() - t0
        kf = sum(len(s["keyframe_points"]) for s in summary["generated"])
        print(json.dumps({"dataroot": summary["dataroot"], "version": VERSION, "tables_written": summary["tables_written"],
                          "scenes_generated": len(summary["generated"]), "keyframes_generated": kf,
                          "wall_s": round(wall, 2)}))
        if args.preview:
            if not summary["tables_written"]:
                raise DataError(args.out, "--preview", "the tables are not written yet (other shards still running)")
            from scenes.synthetic.preview import write_preview
            split = VAL_SPLIT if cfg.val_scenes else None
            print("preview:", write_preview(args.out, VERSION, args.preview, args.preview_sample, split))
    except (DataError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
