"""The recipe's first stage on any dataset: open every split, read one sample fully, count what is there.

    python -m experiment.check_data --data DATAROOT --version V --splits TRAIN VAL --out data.json

A wrong dataroot, a missing table or split, an unreadable first point file or image fails here, in seconds,
with an error naming the file — not an hour later inside training.
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from scenes.classes import DETECTION_CLASSES
from scenes.errors import DataError
from scenes.fileio import atomic_write_json
from scenes.masks import masks_path
from scenes.reader import NuScenesReader


def check(dataroot: str, version: str, splits: list[str]) -> dict:
    """Per split: samples, scenes, boxes per class, one sample's points and images; whether masks exist."""
    out = {"dataroot": str(dataroot), "version": version, "splits": {},
           "masks": masks_path(dataroot, version).is_file()}
    seen: dict[str, set[str]] = {}
    for split in splits:
        reader = NuScenesReader(dataroot, version, split, nsweeps=1)
        if len(reader) == 0:
            raise DataError(Path(dataroot) / version, "split", f"split {split!r} has no samples")
        first = reader[0]
        for cam in first.cameras.values():
            cam.image  # noqa: B018  (reads and decodes: proves the files are there)
        counts = Counter()
        scenes = set()
        for s in reader._order:
            boxes = reader.boxes(int(s))
            counts.update(boxes.names)
            scenes.add(reader.index.scene_names[reader.index.sample_scene[s]])
        seen[split] = scenes
        out["splits"][split] = {"samples": len(reader), "scenes": len(scenes), "first_sample_points": len(first.points),
                                "boxes": {c: counts.get(c, 0) for c in DETECTION_CLASSES}}
    overlap = set.intersection(*seen.values()) if len(seen) > 1 else set()
    if overlap:
        raise DataError(Path(dataroot) / version, "splits", f"splits share scenes {sorted(overlap)[:3]}: validation "
                                                           "data would enter training")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", required=True)
    ap.add_argument("--splits", nargs="+", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--need-masks", action="store_true", help="fail unless ground-truth 2D masks exist (oracle row)")
    args = ap.parse_args(argv)
    try:
        summary = check(args.data, args.version, args.splits)
        if args.need_masks and not summary["masks"]:
            raise DataError(masks_path(args.data, args.version), "masks",
                            "the oracle row paints with ground-truth 2D masks, and this dataset has none: "
                            "add them (docs/REAL_NUSCENES.md) or drop 'oracle' from rows")
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_write_json(args.out, summary, indent=2)
    for split, s in summary["splits"].items():
        print(f"{split}: {s['samples']} samples in {s['scenes']} scenes; boxes {s['boxes']}")
    print(f"ground-truth masks: {'present' if summary['masks'] else 'absent (mask AP and the oracle row need them)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
