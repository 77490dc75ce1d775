#!/usr/bin/env python3
"""Paint every sample of a split with camera class scores and write a painted store (painting.store).

    scripts/paint_dataset.py --data DIR --version V --split S (--seg CKPT | --oracle | --scores DIR) --out DIR
        [--nsweeps 10] [--min-distance 1.0] [--workers K] [--no-pipeline] [--shard i/n]
        [--config configs/painting/default.yaml]
        [--set occlusion.enabled=true] [--preview PNG [--preview-token TOKEN]]

Score sources: --seg a seg2d checkpoint (seg2d.paint_source.SegmenterPaintSource, torch; --seg-min-score paints only
instances scoring at least that, --seg-cross-class-iou suppresses overlapping detections across classes,
--seg-depth-gate M refuses points outside their instance's LiDAR depth +- class extent + M metres,
seg2d.depth_gate; --seg-ground-height H drops instances whose keyframe points lie below H metres above the ego
frame's ground, seg2d.ground_filter); --oracle the ground-truth
masks DATAROOT/VERSION/instance_masks.json (the "oracle painting" row only; --oracle-depth-gate M applies the
same depth gate to them); --scores a score-map directory
(painting.sources: DIR/score_maps.json + DIR/<camera sample_data token>.npy float16 (11, h, w)).
--data may also be a folder holding one exported keyframe (sample.json, as tests/data/nuscenes_sample);
then --version/--split are not needed and nsweeps is 1.

Resumable: rerun the same command after a kill; finished samples whose configuration hash matches are skipped and
the result is byte-identical to an uninterrupted run. --preview writes a PNG of the 6 camera images with the
painted points of one sample (the split's first unless --preview-token) coloured by argmax class.
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

from painting.config import ConfigError, load_paint_config
from painting.job import SAMPLE_JSON, DatasetSpec, PaintJob, run_job
from painting.sources import DirectorySource, OracleSource
from scenes.errors import DataError
from seg2d.config import PRECISIONS  # torch-free

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO / "configs" / "painting" / "default.yaml"


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise DataError(None, "--shard", f"expected i/n, got {text!r}") from None
    return i, n


def write_preview(spec: DatasetSpec, out: Path, png: Path, token: str | None, min_depth: float) -> Path:
    import cv2

    from painting.preview import render_preview
    from painting.store import PaintedStore
    from scenes.fileio import atomic_write_bytes

    store = PaintedStore(out)
    dataset = spec.open()
    token = token or dataset.tokens[0]
    painted = store.load(token)
    mosaic, captions = render_preview(dataset.load(token), painted, min_depth=min_depth)
    bgr = cv2.cvtColor(mosaic, cv2.COLOR_RGB2BGR)
    for text, x, y in captions:
        cv2.putText(bgr, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(bgr, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    ok, data = cv2.imencode(".png", bgr)
    if not ok:
        raise DataError(png, "--preview", "PNG encoding failed")
    atomic_write_bytes(png, data.tobytes())
    return png


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataroot (or a folder with one exported sample.json)")
    ap.add_argument("--version", help="dataset version, e.g. v1.0-mini or v1.0-synthetic")
    ap.add_argument("--split", help="split name (official, DATAROOT/VERSION/splits.json, or a split file)")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--seg", metavar="CKPT", help="seg2d checkpoint")
    src.add_argument("--oracle", action="store_true", help="ground-truth masks (oracle row only)")
    src.add_argument("--scores", metavar="DIR", help="score-map directory")
    ap.add_argument("--out", required=True, help="painted store to write")
    ap.add_argument("--nsweeps", type=int, default=10, help="LiDAR sweeps per sample incl. the keyframe")
    ap.add_argument("--min-distance", type=float, default=1.0, help="drop points within this |x|,|y| square")
    ap.add_argument("--workers", type=int, default=0, help="worker processes (0: paint in this process)")
    ap.add_argument("--shard", default="0/1", help="i/n: paint the i-th of n slices of the split")
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), help="painting YAML (policy, occlusion)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    ap.add_argument("--oracle-stride", type=int, default=1, help="oracle score-map stride (1: full resolution)")
    ap.add_argument("--oracle-depth-gate", type=float, default=None, metavar="METRES",
                    help="the GT masks under the segmenter's depth gate (--seg-depth-gate's rule on each mask; "
                         "stride 1; painting.sources.mask_depth_windows; default: off)")
    ap.add_argument("--seg-input-scale", type=float, default=None,
                    help="seg2d input resize factor (default: the checkpoint's input.scale)")
    ap.add_argument("--seg-min-score", type=float, default=0.0,
                    help="paint only seg2d instances scoring at least this (default 0: all it detects)")
    ap.add_argument("--seg-cross-class-iou", type=float, default=1.0,
                    help="keep only the higher-scoring of two seg2d detections of different classes whose boxes "
                         "overlap by more than this IoU (default 1: off)")
    ap.add_argument("--seg-depth-gate", type=float, default=None, metavar="METRES",
                    help="refuse, per camera, a point whose depth lies outside the depth window of the instance "
                         "painting its pixel: that instance's median keyframe-LiDAR depth +- half its class's "
                         "mean box diagonal + METRES (seg2d.depth_gate; default: off)")
    ap.add_argument("--seg-depth-gate-quantile", type=float, default=0.5, metavar="Q",
                    help="with --seg-depth-gate, centre each window on this order statistic of the instance's "
                         "keyframe depths instead of the median (default 0.5)")
    ap.add_argument("--seg-ground-height", type=float, default=None, metavar="METRES",
                    help="drop the seg2d instances whose keyframe LiDAR points inside their mask lie, but for a "
                         "tenth, below METRES above the ego frame's ground: a road patch detected as a vehicle "
                         "(seg2d.ground_filter; default: off)")
    ap.add_argument("--seg-map-size", choices=("model", "image"), default="model",
                    help="seg2d score maps at the model's input resolution (default) or the camera's")
    ap.add_argument("--seg-precision", choices=PRECISIONS, default=None,
                    help="seg2d inference precision (default: the checkpoint's compute.precision; auto: bf16 where "
                         "the CPU has AMX or AVX512-BF16)")
    ap.add_argument("--device", default="cpu", help="seg2d device (cpu or cuda)")
    ap.add_argument("--preview", metavar="PNG", help="write a PNG overlay of one painted sample")
    ap.add_argument("--preview-token", help="sample token to preview (default: the split's first)")
    ap.add_argument("--no-pipeline", action="store_true",
                    help="with --workers 0, paint strictly one sample at a time (default: a reader thread loads "
                         "the next sample and a writer thread writes the previous one while one is painted; "
                         "the same store bytes)")
    ap.add_argument("--throttle", type=float, default=0.0, help="seconds to sleep after each sample")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    try:
        data = Path(args.data)
        if (data / "sample.json").is_file() and args.version in (None, SAMPLE_JSON):
            spec = DatasetSpec(str(data), SAMPLE_JSON, None, nsweeps=1, min_distance=args.min_distance)
        else:
            if not args.version:
                raise DataError(data, "--version", "required for a nuScenes-schema dataroot")
            spec = DatasetSpec(str(data), args.version, args.split, args.nsweeps, args.min_distance)
        cfg = load_paint_config(args.config, args.set)
        if args.seg_depth_gate is not None and not args.seg_depth_gate >= 0:
            raise DataError(None, "--seg-depth-gate", f"expected metres >= 0, got {args.seg_depth_gate}")
        if not 0 <= args.seg_depth_gate_quantile <= 1:
            raise DataError(None, "--seg-depth-gate-quantile", f"expected 0..1, got {args.seg_depth_gate_quantile}")
        if args.seg_ground_height is not None and not args.seg_ground_height >= 0:
            raise DataError(None, "--seg-ground-height", f"expected metres >= 0, got {args.seg_ground_height}")
        if args.seg:
            from seg2d.paint_source import SegmenterPaintSource

            factory = functools.partial(SegmenterPaintSource, args.seg, args.seg_input_scale, args.device,
                                        args.seg_min_score, args.seg_map_size, args.seg_precision,
                                        args.seg_cross_class_iou, args.seg_depth_gate, args.seg_depth_gate_quantile,
                                        args.seg_ground_height)
        elif args.oracle:
            if spec.version == SAMPLE_JSON:
                raise DataError(data, "--oracle", "an exported keyframe has no instance masks")
            factory = functools.partial(OracleSource, spec.dataroot, spec.version, args.oracle_stride,
                                        args.oracle_depth_gate)
        else:
            factory = functools.partial(DirectorySource, args.scores)
        job = PaintJob(spec, args.out, cfg, factory, workers=args.workers, shard=parse_shard(args.shard),
                       progress=not args.quiet, throttle_s=args.throttle,
                       pipeline=not args.no_pipeline)
        report = run_job(job)
        summary = {"out": str(Path(args.out).resolve()), "samples": report.total, "shard_samples": report.shard_tokens,
                   "skipped": report.skipped, "painted": report.painted, "config_hash": report.config_hash,
                   "empty_samples": len(report.empty), "wall_s": round(report.seconds, 2)}
        if args.preview:
            summary["preview"] = str(write_preview(spec, Path(args.out), Path(args.preview), args.preview_token,
                                                   cfg.min_depth))
        print(json.dumps(summary))
        if report.empty:
            print(f"note: {len(report.empty)} sample(s) hold no points after dropping those within "
                  f"{spec.min_distance} m (|x| and |y|); they are stored empty and listed in the manifest's "
                  f"empty_samples: {', '.join(report.empty[:5])}{' ...' if len(report.empty) > 5 else ''}",
                  file=sys.stderr)
    except (DataError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
