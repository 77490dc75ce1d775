#!/usr/bin/env python3
r"""How a painted store paints the keyframe LiDAR points, against the ground-truth 3D boxes.

    .venv/bin/python scripts/painted_store_accuracy.py --store runs/benchmark/painted/lwsis_s0/synthetic_val \
        --data runs/benchmark/world --version v1.0-synthetic --split synthetic_val

Pools every keyframe point (time lag 0) of every sample of ``--split`` (the split's samples only, so a store of
the training split can be scored on held-out training scenes with a split file; a sample the store lacks is
an error naming it): ``bg_bleed`` is the share of the seen points
outside every GT 3D box whose top score is a foreground class (a road painted "car" shows up here);
``fg_recall`` / ``fg_precision`` are the object points' (painting.metrics); ``per_class`` splits them by
class: ``recall`` over the seen points inside that class's boxes, ``precision`` over the seen points painted
that class, ``bg_share`` the part of those painted from outside every box; ``confusion`` counts the seen points
by their box's channel (row: background, then the classes) and their top-scoring channel (column), so a class
painted as another (a trailer as truck) shows where ``per_class`` only says "not right". ``bleed_sources`` splits
the bleeding points by where they come from (``painting.metrics.bleed_sources``): ``near`` within ``--margin``
metres of a GT box (masks overshooting an object), ``far`` elsewhere (false instances, or masks reaching past an
object's outline onto what stands behind it); with
``--reference`` (a store of the same split and sweeps, e.g. the GT-mask oracle's), first ``reference``: points
that store paints a foreground class too (painting's parallax, not the masks); ``on_ground`` counts the same
sources over the bleeding points less than ``--ground-height`` above the ego frame's z = 0 plane (the ground
under the ego vehicle in nuScenes; the synthetic world is flat): road, pavement and grass painted a class.
``in_view`` repeats bleed and recall over the points in view, those a camera sees beyond the store's
near plane (``min_depth`` in its manifest's paint config), painted or not: a filter that refuses points
(occlusion, depth gate) leaves them unpainted, which the seen-point rates above drop from their
denominators; with no such filter the two sets agree (up to the projection's rounding at an image edge).
Prints one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--store", required=True, help="painted store folder")
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_val")
    ap.add_argument("--reference", help="a store of the same points (e.g. the oracle's): its bleed is attributed to it")
    ap.add_argument("--margin", type=float, default=1.0, help="metres around a GT box that count as near it")
    ap.add_argument("--ground-height", type=float, default=0.3,
                    help="metres above the ego frame's z = 0 below which a point counts as ground")
    args = ap.parse_args(argv)

    import numpy as np

    from painting.metrics import BLEED_SOURCES, bleed_sources, gt_channels, same_points, seen_and_argmax
    from painting.store import PaintedStore
    from scenes import NuScenesReader
    from scenes.classes import DETECTION_CLASSES
    from scenes.errors import DataError
    from scenes.geometry import transform_points
    from scenes.layout import RAW_FIELDS

    store = PaintedStore(args.store)
    reference = PaintedStore(args.reference) if args.reference else None
    reader = NuScenesReader(args.data, args.version, args.split, nsweeps=1)
    lag = RAW_FIELDS.index("time_lag")
    k = len(DETECTION_CLASSES) + 1                     # channel 0 is background (docs/CONVENTIONS.md)
    confusion = np.zeros((k, k), np.int64)              # [box channel, top-scoring channel] of the seen points
    by_source = np.zeros((2, len(BLEED_SOURCES)), np.int64)   # [all, on the ground] bleeding points per source
    in_view = np.zeros(2, np.int64)                            # [background, object] keyframe points in view
    near = float(store.manifest.get("paint", {}).get("min_depth", 1.0))
    for path, st in ((args.store, store), (args.reference, reference)):
        lacking = [t for t in reader.sample_tokens if st is not None and t not in st]
        if lacking:
            raise DataError(path, "--split", f"the store lacks {len(lacking)} of the {len(reader)} samples of "
                            f"split {args.split!r} (first: {lacking[0]})")
    for token in reader.sample_tokens:
        painted = store.load(token)
        painted = painted[painted[:, lag] == 0]  # keyframe points: the boxes hold at their time
        sample = reader.load(reader.index.sample_lookup[token], with_points=False)
        boxes = sample.boxes
        gt, _ = gt_channels(painted, boxes)
        seen, pred = seen_and_argmax(painted)
        viewed = _in_view(sample, painted[:, :3], near)
        in_view += [int((viewed & (gt == 0)).sum()), int((viewed & (gt > 0)).sum())]
        confusion += np.bincount(gt[seen].astype(np.int64) * k + pred[seen], minlength=k * k).reshape(k, k)
        ref = None
        if reference is not None:
            ref = reference.load(token)
            ref = ref[ref[:, lag] == 0]
            if not same_points(ref, painted):
                raise DataError(args.reference, "--reference", f"sample {token}: its {len(ref)} keyframe points are not "
                                f"the store's {len(painted)}; paint both from the same split and sweeps")
        src = bleed_sources(painted, gt, boxes, args.margin, ref)
        ego_z = transform_points(sample.lidar2ego, painted[:, :3].astype(np.float64))[:, 2]
        for row, sel in enumerate((src >= 0, (src >= 0) & (ego_z < args.ground_height))):
            by_source[row] += np.bincount(src[sel], minlength=len(BLEED_SOURCES))
    samples = len(reader.sample_tokens)
    # every pooled count is a sum over the confusion matrix (a right point is on the diagonal of the classes)
    right = np.diag(confusion)
    counts = {"bg_seen": int(confusion[0].sum()), "bg_painted_fg": int(confusion[0, 1:].sum()),
              "fg_seen": int(confusion[1:].sum()), "fg_right": int(right[1:].sum()),
              "pred_fg": int(confusion[:, 1:].sum()), "pred_fg_right": int(right[1:].sum())}
    seen_per, painted_per = confusion.sum(axis=1), confusion.sum(axis=0)
    ratio = lambda a, b: round(100.0 * counts[a] / counts[b], 3) if counts[b] else None  # noqa: E731
    pct = lambda a, b: round(100.0 * int(a) / int(b), 3) if b else None  # noqa: E731
    per_class = {c: {"recall": pct(right[i], seen_per[i]), "precision": pct(right[i], painted_per[i]),
                     "bg_share": pct(confusion[0, i], painted_per[i]), "seen": int(seen_per[i]),
                     "painted": int(painted_per[i])}
                 for i, c in enumerate(DETECTION_CLASSES, start=1)}
    print(json.dumps({"store": args.store, "samples": samples, "bg_bleed": ratio("bg_painted_fg", "bg_seen"),
                      "fg_recall": ratio("fg_right", "fg_seen"), "fg_precision": ratio("pred_fg_right", "pred_fg"),
                      "unit": "percent of keyframe points", **counts, "per_class": per_class,
                      "in_view": {"min_depth_m": near, "bg_in_view": int(in_view[0]), "fg_in_view": int(in_view[1]),
                                  "bg_bleed": pct(counts["bg_painted_fg"], in_view[0]),
                                  "fg_recall": pct(counts["fg_right"], in_view[1])},
                      "bleed_sources": _sources_summary(by_source, counts["bg_seen"], args, BLEED_SOURCES),
                      "confusion": {"channels": ["background", *DETECTION_CLASSES], "rows": "box channel",
                                    "columns": "top-scoring channel", "counts": confusion.tolist()}}, indent=1))
    return 0 if samples else 2


def _in_view(sample, xyz, min_depth: float):
    """[N] bool: the points some camera of ``sample`` sees beyond ``min_depth`` (painting's projection rule)."""
    import numpy as np

    from scenes.geometry import project_points

    out = np.zeros(len(xyz), bool)
    for name, cam in sample.cameras.items():
        out |= project_points(xyz, sample.lidar2img(name), cam.width, cam.height, min_depth=min_depth)[2]
    return out


def _sources_summary(by_source, bg_seen: int, args, names) -> dict:
    """Counts of bleeding points per source, and each as a percent of the seen background points (they add up
    to ``bg_bleed``); the same for the bleeding points on the ground. No ``reference`` key without one."""
    keep = slice(0, None) if args.reference else slice(1, None)

    def block(counts_row) -> dict:
        counts = dict(zip(names[keep], (int(c) for c in counts_row[keep])))
        pct = {n: round(100.0 * c / bg_seen, 3) if bg_seen else None for n, c in counts.items()}
        return {"counts": counts, "percent_of_bg_seen": pct}

    return {"margin_m": args.margin, "reference": args.reference, **block(by_source[0]),
            "on_ground": {"height_m": args.ground_height, **block(by_source[1])}}


if __name__ == "__main__":
    sys.exit(main())
