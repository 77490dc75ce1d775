#!/usr/bin/env python3
"""Write box-shaped score maps for the exported real keyframe (one-hot class inside each devkit 2D box,
the nearest box on top, background elsewhere) as a score-map directory for scripts/paint_dataset.py --scores.

    scripts/box_score_maps.py --data tests/data/nuscenes_sample --out runs/box_scores [--stride 1]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from painting.sources import ScoreMapWriter, boxes_to_score_maps
from scenes.errors import DataError
from scenes.sample_json import load_sample_json


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="folder with sample.json")
    ap.add_argument("--out", required=True, help="score-map directory to write")
    ap.add_argument("--stride", type=int, default=1, help="map stride (1: full resolution)")
    args = ap.parse_args(argv)
    try:
        sample, camera_boxes = load_sample_json(args.data)
        writer = ScoreMapWriter(args.out, {"kind": "devkit_camera_boxes", "data": str(Path(args.data).resolve()),
                                           "stride": args.stride})
        for name, cam in sample.cameras.items():
            boxes = camera_boxes.get(name, [])
            maps = boxes_to_score_maps(np.array([b.bbox_xyxy for b in boxes]).reshape(-1, 4),
                                       np.array([b.label for b in boxes], np.int64),
                                       np.array([b.depth for b in boxes]), cam.width, cam.height, args.stride)
            writer.write(cam.token, maps)
        print(args.out)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
