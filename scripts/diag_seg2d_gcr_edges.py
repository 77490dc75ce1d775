#!/usr/bin/env python3
"""GCR edge purity on training images: the share of GCR edges that join two nodes with the same LiDAR label.

    scripts/diag_seg2d_gcr_edges.py --data runs/benchmark/world [--ckpt runs/.../model_final.pt] [--every 97]

A GCR graph's nodes are an instance's refined LiDAR points inside its 3D box and outside it (within its
2D box); an edge asks the mask to label both ends alike, so an edge between an inside and an outside node
pushes the mask the wrong way. The script prints, for the initial weights (and a checkpoint's), the
purity of the image-similarity, geometry and combined edges next to the share of same-label node pairs
(what random edges would score). Training split only; no ground-truth masks are read.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataroot of a world (e.g. runs/benchmark/world)")
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--ckpt", action="append", default=[], help="trained weights to measure too")
    ap.add_argument("--every", type=int, default=97, help="every n-th training image")
    ap.add_argument("--cache", help="prepared-image cache folder")
    args = ap.parse_args(argv)

    import torch

    from seg2d.checkpoint import load_segmenter
    from seg2d.config_io import load_config
    from seg2d.data import DataSource, collate
    from seg2d.dataset import PreparedImages
    from seg2d.gcr import gcr_edges
    from seg2d.model import build_model

    torch.set_num_threads(1)
    cfg = load_config(REPO / "configs" / "seg2d" / "lwsis.yaml")
    images = PreparedImages(DataSource(args.data, args.version, "synthetic_train"), cfg, args.cache, progress=False)
    torch.manual_seed(0)
    models = [("initial weights", build_model(cfg).eval())]
    models += [(path, load_segmenter(path)[0]) for path in args.ckpt]
    cues = [("image (released: cos > 0.3)", True, False, "separate"),
            ("geometry (released: S_geo >= 0.5)", False, True, "separate"),
            ("image + geometry (paper: W > 0.3)", True, True, "combined")]
    for name, model in models:
        for label, use_img, use_geo, mode in cues:
            gcfg = dataclasses.replace(cfg.gcr, mode=mode)
            same = cross = pairs_same = pairs = 0
            for i in range(0, len(images), args.every):
                batch, sizes, targets = collate([images[i]])
                t = targets[0]
                if len(t.boxes) == 0:
                    continue
                with torch.no_grad():
                    # The features the model's GCR uses: the frozen ImageNet trunk's (gcr.guide imagenet) or P3.
                    x = (batch - model.pixel_mean) / model.pixel_std
                    feats = {} if model.guide_trunk is not None else model.fpn(model.backbone(x))
                    guide, stride = model._guide_features(batch, sizes, feats)
                    edges = gcr_edges(guide[0], stride, t.gcr_coords, t.gcr_xyz, t.gcr_valid, gcfg, use_img,
                                      use_geo) > 0
                g = t.gcr_valid.shape[1]
                inside = torch.arange(g) < cfg.gcr.max_inside  # node slots: inside the 3D box first
                same_label = inside[:, None] == inside[None, :]
                valid = t.gcr_valid[:, :, None] & t.gcr_valid[:, None, :] & ~torch.eye(g, dtype=torch.bool)[None]
                same += int((edges & same_label).sum())
                cross += int((edges & ~same_label).sum())
                pairs_same += int((valid & same_label).sum())
                pairs += int(valid.sum())
            print(f"{name} | {label}: edge purity {same / max(same + cross, 1):.3f} over {same + cross} edges "
                  f"(same-label share of all node pairs {pairs_same / max(pairs, 1):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
