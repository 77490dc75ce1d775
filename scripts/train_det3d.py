#!/usr/bin/env python3
r"""Train the CenterPoint-style detector on raw or painted clouds, then evaluate it on the val split.

    scripts/train_det3d.py --config configs/det3d/synthetic_raw.yaml --data DATAROOT --version v1.0-synthetic \
        --train-split synthetic_train --val-split synthetic_val --out runs/det3d_raw
    scripts/train_det3d.py --config configs/det3d/synthetic_painted.yaml ... --painted PAINTED_ROOT
    torchrun --nproc_per_node 2 scripts/train_det3d.py ...            # DDP (gloo on CPU, NCCL on CUDA)

--painted: a painting store (painting.store) per split, as PAINTED/<split> or PAINTED itself.
Outputs in --out: checkpoint.pt (each epoch; --resume continues from it), model.pt, log.jsonl,
config.yaml, gt_database/, results_<val>.json (official nuScenes format), metrics_<val>.json, run.json.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from det3d.config import ConfigError, load_detector_config
from det3d.pipeline import (DataSpec, evaluate_detector, input_record, load_model, summary_line, train_detector,
                            write_run_info)
from scenes.errors import DataError
from scenes.splits import split_label
from trainbase.distributed import cleanup, setup, training_device


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="det3d YAML (configs/det3d/*.yaml)")
    ap.add_argument("--data", required=True, help="nuScenes-schema dataroot")
    ap.add_argument("--version", required=True, help="e.g. v1.0-mini, v1.0-trainval, v1.0-synthetic")
    ap.add_argument("--train-split", required=True)
    ap.add_argument("--val-split", required=True)
    ap.add_argument("--painted", help="painting store root (needed when points.channels is 16)")
    ap.add_argument("--painted-val", help="painting store of the val split, when not under --painted")
    ap.add_argument("--out", default="runs/det3d", help="output folder")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    ap.add_argument("--stop-after-epoch", type=int, help="stop (checkpointed) after this many epochs")
    ap.add_argument("--gt-db", help="GT-sampling database folder (default OUT/gt_database; built when stale)")
    ap.add_argument("--no-eval", action="store_true", help="skip the val-split evaluation")
    ap.add_argument("--eval-also", action="append", default=[], metavar="SPLIT",
                    help="also evaluate on this split (name or split file), e.g. the training split to see underfitting "
                         "or held-out training scenes to choose settings; writes metrics_<split>.json (repeatable)")
    ap.add_argument("--threads", type=int, help="torch CPU threads per process (default: cores left after the "
                                                "data workers, det3d.pipeline.cpu_threads)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        cfg = load_detector_config(args.config, args.set)
        dist_info = setup(args.device)
        device = str(training_device(args.device, dist_info))
        train = DataSpec(args.data, args.version, args.train_split, args.painted)
        t_train = time.perf_counter()
        result = train_detector(cfg, train, args.out, device, dist_info, args.resume, args.stop_after_epoch, args.gt_db,
                                args.threads)
        info = {"prepare_wall_s": round(time.perf_counter() - t_train - result.wall_s, 2),  # GT database, readers
                "config": args.config, "overrides": args.set, "seed": cfg.train.seed, "world_size": dist_info.world_size,
                "device": args.device, "epochs_done": result.epochs_done, "steps": result.steps,
                "train_wall_s": round(result.wall_s, 2), "input": input_record(train), "val_split": args.val_split}
        if dist_info.is_main and result.finished and not args.no_eval:
            val = DataSpec(args.data, args.version, args.val_split, args.painted_val or args.painted)
            t1 = time.perf_counter()
            summary = evaluate_detector(load_model(Path(args.out) / "model.pt", device), val, args.out, device)
            info.update(eval_wall_s=round(time.perf_counter() - t1, 2), mean_ap=summary["mean_ap"],
                        nd_score=summary["nd_score"])
            print(f"{args.val_split}: {summary_line(summary)}")
        if dist_info.is_main and result.finished:
            extra = {}
            for split in args.eval_also:   # same store root as training: the training store covers these splits
                spec = DataSpec(args.data, args.version, split, args.painted)
                s = evaluate_detector(load_model(Path(args.out) / "model.pt", device), spec, args.out, device)
                extra[split_label(split)] = {"mean_ap": s["mean_ap"], "nd_score": s["nd_score"]}
                print(f"{split}: {summary_line(s)}")
            if extra:
                info["also_evaluated"] = extra
        if dist_info.is_main:
            write_run_info(args.out, {**info, "wall_s": round(time.perf_counter() - t0, 2)})
    except (DataError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
