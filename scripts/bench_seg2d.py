#!/usr/bin/env python3
r"""Segmenter throughput on the benchmark world: training images/s and inference images/s per variant.

    scripts/bench_seg2d.py --data data/benchmark [--variants boxinst lwsis] [--threads 2] \
        [--steps 10] [--set input.scale=0.5] [--ckpt lwsis=runs/seg2d/lwsis_s0/model_final.pt]

Prints one JSON object: the machine's pace (a float32 matmul reference, GFLOP/s, measured in the same
process before and after, and a dense 3x3 convolution in fp32 and bf16), the load average, and per variant
training/inference images/s, forward GFLOP per step and effective GFLOP/s (3x forward FLOPs / step time),
with the ratio to the first variant. --before adds a row "before" first: the first variant with the
pre-Lite0 settings (ResNet-10 from scratch, stride-8 mask branch, fp32), measured in the same process. Training uses prepared training images at the config's input.scale;
inference takes full-resolution validation images (trained weights with --ckpt, else initial ones, whose
detections are not representative: pass --ckpt for numbers to publish).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# The segmenter as it was before the ImageNet trunk and stride-4 masks (commit f2a47c7's configs).
BEFORE = ["backbone.kind=resnet", "backbone.depth=10", "backbone.width=32", "backbone.norm=gn",
          "backbone.imagenet=false", "backbone.freeze_blocks=0", "condinst.mask_branch_levels=[p3]",
          "condinst.mask_branch_convs=4", "compute.precision=fp32", "compute.channels_last=false", "gcr.guide=fpn"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataroot of a world (e.g. runs/benchmark/world)")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--variants", nargs="+", default=["boxinst", "lwsis"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10, help="timed training steps per variant")
    ap.add_argument("--infer-images", type=int, default=12, help="timed validation images per variant")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--ckpt", action="append", default=[], metavar="VARIANT=PATH", help="trained weights for inference")
    ap.add_argument("--cache", help="prepared-image cache folder")
    ap.add_argument("--before", action="store_true", help="add the pre-Lite0 settings of the first variant first")
    ap.add_argument("--no-inference", action="store_true", help="time training only")
    args = ap.parse_args(argv)

    import torch

    from seg2d.checkpoint import load_segmenter
    from seg2d.config_io import load_config
    from seg2d.data import DataSource
    from seg2d.dataset import PreparedImages
    from seg2d.evaluate import split_images
    from seg2d.speed import conv_reference_gflops, inference_speed, reference_gflops, training_speed

    torch.set_num_threads(args.threads)
    ckpts = dict(item.split("=", 1) for item in args.ckpt)
    result = {"threads": args.threads, "load_before": os.getloadavg(), "reference_gflops_before": reference_gflops(),
              "conv3x3_gflops_fp32": conv_reference_gflops(torch.float32),
              "conv3x3_gflops_bf16": conv_reference_gflops(torch.bfloat16), "variants": {}}
    frames = None
    rows = [("before", args.variants[0], BEFORE)] if args.before else []
    rows += [(v, v, []) for v in args.variants]
    for label, variant, extra in rows:
        cfg = load_config(REPO / "configs" / "seg2d" / f"{variant}.yaml", [*extra, *args.set])
        images = PreparedImages(DataSource(args.data, args.version, "synthetic_train"), cfg, args.cache)
        if frames is None:
            val = split_images(DataSource(args.data, args.version, "synthetic_val"), cfg.data.cameras, every=7)
            frames = [cam.image for _, cam in val[: args.infer_images]]
        train_speed = training_speed(cfg, images, args.steps)
        entry = {"train": train_speed, "overrides": [*extra, *args.set],
                 "minutes_for_config_iterations": cfg.train.iterations * train_speed["s_per_step"] / 60}
        if not args.no_inference:
            model = load_segmenter(ckpts[label])[0] if label in ckpts else None
            entry["inference"] = {**inference_speed(cfg, frames, model), "weights": ckpts.get(label, "initial")}
        result["variants"][label] = entry
    first = next(iter(result["variants"].values()))
    for v in result["variants"].values():
        v["train_ratio_to_first"] = v["train"]["images_per_s"] / first["train"]["images_per_s"]
        if "inference" in v:
            v["inference_ratio_to_first"] = v["inference"]["images_per_s"] / first["inference"]["images_per_s"]
    result["reference_gflops_after"] = reference_gflops()
    result["load_after"] = os.getloadavg()
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
