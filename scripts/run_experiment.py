#!/usr/bin/env python3
r"""The whole experiment: world -> weak segmenters -> painted clouds -> detectors -> per-class report.

    scripts/run_experiment.py --config configs/experiment/quick.yaml --out runs/quick
    scripts/run_experiment.py --config configs/experiment/nuscenes-mini.yaml --out runs/mini \
        --set data.dataroot=/data/nuscenes
    scripts/run_experiment.py ... --until data      # stop after a stage kind: data, seg2d, paint, det3d

Each stage is skipped when its outputs exist for the same configuration and resumed when it was cut
short, so rerunning after a kill continues where it stopped. Two runs on one OUT share its finished
stages, and one waits while the other runs a stage they both need (a lock per stage). With ``jobs`` > 1 (the benchmark preset: 2)
independent stages run side by side, one thread per process, each logging to its folder's ``log.txt``
instead of the terminal (experiment.schedule). Writes OUT/report.md, OUT/report.json and OUT/figures/.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiment.config import ConfigError, load_experiment
from experiment.run import STAGE_KINDS, run_experiment
from experiment.stages import StageFailed
from scenes.errors import DataError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="configs/experiment/<name>.yaml")
    ap.add_argument("--out", required=True, help="run folder, e.g. runs/<name>")
    ap.add_argument("--until", default="report", choices=STAGE_KINDS, help="last stage kind to run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    args = ap.parse_args(argv)
    try:
        cfg = load_experiment(args.config, args.set)
        run_experiment(cfg, Path(args.out).resolve(), args.until)
    except (ConfigError, DataError, StageFailed) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
