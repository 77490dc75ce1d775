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
    ap.add_argument("--sweep", action="store_true",
                    help="also print purity and edge count per threshold of each cue and of the combined rule")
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
    if args.sweep:
        _sweep(images, models[0][1], cfg, args.every)
    return 0


def _node_pairs(images, model, cfg, every: int):
    """Per node pair of every sampled image's GCR graphs: S_img, S_img of channel-centred features, S_geo, and
    whether both nodes carry the same LiDAR label (inside / outside the 3D box)."""
    import torch

    from seg2d.data import collate
    from seg2d.gcr import geometric_similarity, image_similarity

    cols: dict[str, list] = {"img": [], "img_centred": [], "geo": [], "same": []}
    for i in range(0, len(images), every):
        batch, sizes, targets = collate([images[i]])
        t = targets[0]
        if len(t.boxes) == 0:
            continue
        with torch.no_grad():
            feats = {} if model.guide_trunk is not None else model.fpn(model.backbone((batch - model.pixel_mean) / model.pixel_std))
            guide, stride = model._guide_features(batch, sizes, feats)
            f = guide[0]
            valid_nodes = t.gcr_valid.bool()
            s_img = image_similarity(f, stride, t.gcr_coords)
            s_cen = image_similarity(f - f.mean(dim=(1, 2), keepdim=True), stride, t.gcr_coords)
            s_geo = geometric_similarity(t.gcr_xyz.float(), valid_nodes)
        g = valid_nodes.shape[1]
        inside = torch.arange(g) < cfg.gcr.max_inside  # node slots: inside the 3D box first
        pair = valid_nodes[:, :, None] & valid_nodes[:, None, :] & ~torch.eye(g, dtype=torch.bool)[None]
        for key, val in (("img", s_img), ("img_centred", s_cen), ("geo", s_geo),
                         ("same", (inside[:, None] == inside[None, :]).expand_as(pair))):
            cols[key].append(val[pair])
    return {k: torch.cat(v) for k, v in cols.items()}


def _sweep(images, model, cfg, every: int) -> None:
    """Purity (share of edges joining same-label nodes) and edge count per rule and threshold."""
    s = _node_pairs(images, model, cfg, every)
    same = s["same"]
    print(f"sweep over {len(same)} node pairs, same-label share {same.float().mean():.3f}")
    print("| rule | threshold | edges | purity |\n|---|---|---|---|")

    def row(rule: str, th: float, edges) -> None:
        n = int(edges.sum())
        print(f"| {rule} | {th} | {n} | {int((edges & same).sum()) / max(n, 1):.3f} |")

    for key in ("img", "img_centred"):
        for th in (0.3, 0.5, 0.7, 0.8, 0.9, 0.95):
            row(f"S_{key} > t", th, s[key] > th)
    for th in (0.5, 1.0, 1.5):
        row("S_geo >= t", th, s["geo"] >= th)
    g = cfg.gcr
    for tau in (0.3, 0.35, 0.4, 0.45):
        row(f"{g.w_img} S_img + {g.w_geo} S_geo > tau", tau, g.w_img * s["img"] + g.w_geo * s["geo"] > tau)


if __name__ == "__main__":
    sys.exit(main())
