#!/usr/bin/env python3
r"""Convert nuInsSeg (LWSIS's instance masks for nuScenes) into DATAROOT/VERSION/instance_masks.json, the
ground-truth masks that seg2d's mask AP and the oracle painting row read.

    scripts/convert_nuinsseg.py --data /data/nuscenes --version v1.0-trainval
    scripts/convert_nuinsseg.py --data /data/nuscenes --version v1.0-mini --report runs/nuinsseg_mini.json
    scripts/convert_nuinsseg.py --data /data/nuscenes --version v1.0-mini \
        --nuinsseg downloads/nuinsseg-mini/nuinsseg.json --out runs/masks/instance_masks.json --strict

Reads DATAROOT/VERSION/nuinsseg.json (or --nuinsseg), joins it to the nuScenes tables of VERSION and writes
the masks atomically. It prints a summary: records read, masks and images written, records skipped as
empty, as outside the ten detection classes (per category), or as not joining the tables (the first
few by name; --report writes them all). --strict fails on the first record that does not join instead.
docs/REAL_NUSCENES.md lists the nuInsSeg fields used and ignored.
"""
from __future__ import annotations

import argparse
import json
import sys

from scenes.errors import DataError
from scenes.fileio import atomic_write_json
from scenes.nuinsseg import convert_dataset

SHOWN_UNJOINED = 10


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="nuScenes dataroot (holds VERSION/*.json)")
    ap.add_argument("--version", required=True, help="e.g. v1.0-mini or v1.0-trainval")
    ap.add_argument("--nuinsseg", help="the nuInsSeg table (default DATAROOT/VERSION/nuinsseg.json)")
    ap.add_argument("--out", help="output file (default DATAROOT/VERSION/instance_masks.json)")
    ap.add_argument("--report", help="also write the full summary, every skipped record included, as JSON here")
    ap.add_argument("--strict", action="store_true", help="fail on a record whose tokens do not join the tables")
    args = ap.parse_args(argv)
    try:
        out, summary = convert_dataset(args.data, args.version, args.nuinsseg, args.out, strict=args.strict)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.report:
        atomic_write_json(args.report, summary.to_dict(), indent=1)
    print(f"wrote {out}")
    print(json.dumps(summary.to_dict(max_unjoined=SHOWN_UNJOINED), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
