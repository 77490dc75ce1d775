#!/usr/bin/env python3
r"""The mask-resolution ceiling: COCO mask AP of perfect detections with the best masks a stride-s head can give.

    .venv/bin/python scripts/seg2d_mask_ceiling.py --data runs/benchmark/world --split synthetic_val \
        --scale 0.4 --strides 8 4 [--every 2]

Every ground-truth instance becomes a detection with its true class and score 1, and its mask logits are
the best a stride-s head can output: the fraction of each cell's model-input pixels that the GT mask
covers (an area average). They then go through the model's own path (seg2d.inference.binary_masks:
bilinear interpolation from the s // 2 cell grid to the full-resolution image, threshold 0.5) and
pycocotools. The gap to 100 is what the mask resolution alone costs. Prints one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import time


def _cell_average(mask, scale: float, stride: int, cells_hw: tuple[int, int]):
    """[Hc, Wc] fraction of each stride-``stride`` cell (of the image resized by ``scale``) covered by ``mask``."""
    import cv2
    import numpy as np

    h, w = mask.shape
    # One cell spans stride / scale full-resolution pixels; pad the mask to whole cells, then area-average.
    ph, pw = round(cells_hw[0] * stride / scale), round(cells_hw[1] * stride / scale)
    padded = np.zeros((max(ph, h), max(pw, w)), np.float32)
    padded[:h, :w] = mask
    return cv2.resize(padded[:ph, :pw], (cells_hw[1], cells_hw[0]), interpolation=cv2.INTER_AREA)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_val")
    ap.add_argument("--scale", type=float, default=0.4, help="the segmenter's input scale (input.scale)")
    ap.add_argument("--strides", type=int, nargs="+", default=[8, 4])
    ap.add_argument("--every", type=int, default=1, help="every n-th keyframe only")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from scenes.masks import MaskIndex, decode_mask, masks_path
    from scenes.schema import CAMERAS
    from seg2d.coco_eval import CocoAccumulator, encode_masks
    from seg2d.data import DataSource
    from seg2d.evaluate import split_images
    from seg2d.fcos_postprocess import Detections
    from seg2d.inference import binary_masks
    from seg2d.model import RawPrediction

    t0 = time.perf_counter()
    frames = split_images(DataSource(args.data, args.version, args.split), CAMERAS, args.every)
    index = MaskIndex(masks_path(args.data, args.version))
    accs = {s: CocoAccumulator() for s in args.strides}
    for _, cam in frames:
        gts = index.for_image(cam.token)
        full = [decode_mask(m.rle).astype(np.float32) for m in gts]
        model_hw = (max(1, round(cam.height * args.scale)), max(1, round(cam.width * args.scale)))
        n = len(gts)
        det = Detections(torch.zeros(n, 4), torch.ones(n), torch.tensor([m.label for m in gts], dtype=torch.long),
                         torch.zeros(n, 2), torch.zeros(n, dtype=torch.long), torch.zeros(n, 1))
        for s, acc in accs.items():
            image_id = acc.add_image(cam.width, cam.height)
            for m in gts:
                acc.add_gt(image_id, m.rle, m.label)
            if not n:
                continue
            cells = (-(-model_hw[0] // s), -(-model_hw[1] // s))
            probs = torch.from_numpy(np.stack([_cell_average(f, args.scale, s, cells) for f in full]))
            masks = binary_masks(RawPrediction(det, probs, model_hw, s), (cam.height, cam.width), 0.5)
            acc.add_predictions(image_id, encode_masks(masks, channels_last=True), det.classes.tolist(), [1.0] * n)
    out = {"data": args.data, "split": args.split, "scale": args.scale, "every": args.every, "images": len(frames),
           "wall_s": None, "strides": {}}
    for s, acc in accs.items():
        m = acc.evaluate()
        out["strides"][str(s)] = {k: m[k] for k in ("AP", "AP50", "AP75", "APs", "APm", "APl")}
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
