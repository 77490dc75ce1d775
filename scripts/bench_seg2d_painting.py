#!/usr/bin/env python3
r"""Painting with a trained segmenter, inference included: samples/s of ours against the straightforward path.

    .venv/bin/python scripts/bench_seg2d_painting.py --ckpt runs/seg2d_tables/lwsis_s0/train/model_final.pt \
        --data runs/benchmark/world [--samples 12] [--threads 2] [--min-score 0.3]

Both paths paint the same validation keyframes (6 cameras at 800x450, all their sweeps' points) in one
process, one sample at a time, alternating so machine load hits both alike:

- reference: the model as trained (frozen BatchNorm as separate ops), the training-side dynamic mask head
  (a [P, C+2, H*W] input per instance), grid_sample to full-resolution score maps, every detection;
- ours: ``seg2d.paint_source.SegmenterPaintSource`` (folded trunk, grouped mask head, separable
  interpolation, the training resize): maps at the image resolution with every detection (the
  reference's output, to float rounding and the resize), and maps at the model's input resolution (the
  painting default) with every detection and with ``--min-score``.

Prints one JSON object: seconds per sample (median) of each, the speed-ups, the machine load, the largest
score difference between the reference and ours at the image resolution, and the share of painted points
whose top channel matches the reference's.

``--end-to-end`` times instead the painting job itself (``painting.job.run_job``: reading the 10 sweeps and 6
JPEGs, inference, painting, writing the store) on the first ``--samples`` validation samples (a contiguous
shard), with one ``SegmenterPaintSource`` (``--min-score``) built once: the sequential path
(``pipeline=False``) against the pipelined one (reader and writer threads), alternating ``--repeats`` times,
each into a fresh store, after a 2-sample warm-up; it checks that all the stores hold the same bytes. It
also times each stage of the sequential path on the same samples (load + image decode, score maps, paint,
write) and counts the detections the segmenter keeps per image (time grows with them).

    .venv/bin/python scripts/bench_seg2d_painting.py --end-to-end --ckpt CKPT --data runs/benchmark/world \
        --samples 20 --threads 2 --min-score 0.2 [--repeats 2] [--work runs/paint_speed/bench]
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from seg2d.config import PRECISIONS


def _reference_maps(model, images, input_scale: float, num_classes: int) -> list[np.ndarray]:
    """The unoptimised path: per-instance mask head, grid_sample interpolation (seg2d before the fast paths)."""
    import torch

    from seg2d.fcos_postprocess import decode_detections
    from seg2d.inference import _model_inputs, _to_image_frame

    with torch.no_grad():
        batch, sizes = _model_inputs(images, input_scale, model.size_divisibility)
        _, fcos_out, feats = model._features(batch, sizes)
        dets = decode_detections(fcos_out, sizes, model.score_thresh, model.pre_nms_topk, model.nms_thresh,
                                 model.max_detections)
        out = []
        for b, (d, im) in enumerate(zip(dets, images)):
            logits = model.mask_head(feats, torch.full((len(d.scores),), b, dtype=torch.long), d.locations, d.levels,
                                     d.params)
            probs = logits[:, 0].sigmoid()  # [N, Hm, Wm]
            hm, wm = probs.shape[-2:]
            per_class = probs.new_zeros((num_classes, hm * wm))
            vals = d.scores[:, None] * probs.reshape(len(d.scores), -1)
            per_class.scatter_reduce_(0, d.classes[:, None].expand_as(vals), vals, reduce="amax", include_self=True)
            per_class = _to_image_frame(per_class.reshape(num_classes, hm, wm), model.mask_head.out_stride,
                                        sizes[b], im.shape[:2]).clamp(0.0, 1.0)
            fg = per_class.sum(dim=0, keepdim=True)
            denom = fg.clamp(min=1.0)
            out.append(torch.cat(((1.0 - fg).clamp(min=0.0) / denom, per_class / denom)).numpy())
        return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--version", default="v1.0-synthetic")
    ap.add_argument("--split", default="synthetic_val")
    ap.add_argument("--samples", type=int, default=12)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--min-score", type=float, default=0.3)
    ap.add_argument("--precision", choices=PRECISIONS, default=None,
                    help="also time ours at --min-score in this inference precision (--end-to-end: paint with it)")
    ap.add_argument("--end-to-end", action="store_true", help="time painting.job.run_job, sequential vs pipelined")
    ap.add_argument("--repeats", type=int, default=2, help="--end-to-end: runs of each path, alternating")
    ap.add_argument("--work", default=None, help="--end-to-end: folder for the stores (default: a temporary one)")
    args = ap.parse_args(argv)
    if args.end_to_end:
        return _end_to_end(args)

    import torch

    from painting.config import load_paint_config
    from painting.paint import paint_with_config, set_threads
    from painting.views import views_from_sample
    from scenes import NuScenesReader
    from seg2d.checkpoint import load_segmenter
    from seg2d.paint_source import SegmenterPaintSource

    torch.set_num_threads(args.threads)
    set_threads(args.threads)     # the paint kernels' threads, as many as torch's
    reader = NuScenesReader(args.data, args.version, args.split, nsweeps=10)
    step = max(1, len(reader) // args.samples)
    picks = list(range(0, min(len(reader), step * args.samples), step))
    model, cfg = load_segmenter(args.ckpt)
    model.eval()
    ours = {"ours_image_all": SegmenterPaintSource(args.ckpt, map_size="image"),
            "ours_model_all": SegmenterPaintSource(args.ckpt),
            "ours_model_min_score": SegmenterPaintSource(args.ckpt, min_score=args.min_score)}
    if args.precision:  # the painting default at another inference precision, against the fp32 one as well
        ours[f"ours_model_min_score_{args.precision}"] = SegmenterPaintSource(args.ckpt, min_score=args.min_score,
                                                                              precision=args.precision)
    paint_cfg = load_paint_config()
    nc = ours["ours_model_all"].seg.num_classes

    def reference(sample):
        names = list(sample.cameras)
        maps = _reference_maps(model, [sample.cameras[n].image for n in names], cfg.input.scale, nc)
        return dict(zip(names, maps))

    paths = {"reference": reference, **{k: v.score_maps for k, v in ours.items()}}
    times = {k: [] for k in paths}
    same = {k: [0, 0] for k in ours}  # [points with the reference's top channel, seen points]
    same_fp32 = [0, 0]                 # the --precision path's points with the fp32 min-score path's top channel
    diff = 0.0
    load_before = os.getloadavg()
    for i, pick in enumerate(picks):
        for name, maps_of in paths.items():
            t0 = time.perf_counter()
            sample = reader[pick]
            maps = maps_of(sample)
            scores = paint_with_config(sample.points, views_from_sample(sample, maps), paint_cfg).painted[:, 5:]
            if i > 0:  # the first sample warms caches and oneDNN primitives
                times[name].append(time.perf_counter() - t0)
            if name == "reference":
                ref_maps, ref_top, seen = maps, scores.argmax(1), scores.sum(1) > 0
                continue
            same[name][0] += int((scores.argmax(1) == ref_top)[seen].sum())
            same[name][1] += int(seen.sum())
            if name == "ours_model_min_score":
                fp32_top = scores.argmax(1)
            elif name.startswith("ours_model_min_score_"):
                same_fp32[0] += int((scores.argmax(1) == fp32_top)[seen].sum())
                same_fp32[1] += int(seen.sum())
            if name == "ours_image_all":
                diff = max(diff, max(float(np.abs(ref_maps[c] - maps[c]).max()) for c in maps))
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(json.dumps({
        "checkpoint": args.ckpt, "samples_timed": len(picks) - 1, "threads": args.threads, "min_score": args.min_score,
        "s_per_sample": med, "samples_per_s": {k: 1.0 / v for k, v in med.items()},
        "speedup_vs_reference": {k: med["reference"] / v for k, v in med.items() if k != "reference"},
        "max_abs_score_diff_ours_image_all_vs_reference": diff,
        "top_channel_agreement_with_reference": {k: a / max(b, 1) for k, (a, b) in same.items()},
        **({"precision": args.precision, "top_channel_agreement_with_fp32_min_score": same_fp32[0] / max(same_fp32[1], 1)}
           if args.precision else {}),
        "load_before": load_before, "load_after": os.getloadavg(),
    }, indent=1))
    return 0


def _tree_digest(root) -> str:
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def _end_to_end(args) -> int:
    import shutil
    import tempfile
    from pathlib import Path

    import torch

    from painting.config import load_paint_config
    from painting.job import DatasetSpec, PaintJob, _shard_tokens, load_for_painting, run_job
    from painting.paint import paint_with_config, set_threads
    from painting.store import write_sample_file
    from painting.views import views_from_sample
    from seg2d.inference import predict
    from seg2d.paint_source import SegmenterPaintSource

    torch.set_num_threads(args.threads)
    set_threads(args.threads)
    spec = DatasetSpec(args.data, args.version, args.split, nsweeps=10)
    dataset = spec.open()
    n_total = len(dataset.tokens)
    shard = (0, max(1, round(n_total / args.samples)))
    src = SegmenterPaintSource(args.ckpt, min_score=args.min_score, precision=args.precision)
    cfg = load_paint_config()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="paint_e2e_"))
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)

    def job(out, pipeline, shard_=shard):
        return PaintJob(spec, str(out), cfg, lambda: src, shard=shard_, progress=False, pipeline=pipeline)

    load_before = os.getloadavg()
    run_job(job(work / "warmup", False, (0, max(1, n_total // 2))))   # oneDNN primitives, numba, page cache
    # stage times of the sequential path (its own pass over the same samples)
    mine = _shard_tokens(dataset.tokens, shard)
    stages = {"load_and_decode": [], "score_maps": [], "paint": [], "write": []}
    detections = []
    for token in mine:
        t0 = time.perf_counter()
        sample = load_for_painting(dataset, src, token)
        t1 = time.perf_counter()
        maps = src.score_maps(sample)
        t2 = time.perf_counter()
        painted = paint_with_config(sample.points, views_from_sample(sample, maps), cfg).painted
        t3 = time.perf_counter()
        write_sample_file(work / "stages", token, painted, "stages")
        t4 = time.perf_counter()
        for k, v in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            stages[k].append(v)
        if len(detections) < 30:
            raws = predict(src.seg.model, [sample.cameras[n].image for n in sample.cameras], src.seg.input_scale,
                           src.seg.min_score)
            detections += [len(r.detections.scores) for r in raws]
    runs = {"sequential": [], "pipelined": []}
    cpu = {"sequential": [], "pipelined": []}   # process CPU seconds (all threads) per sample
    loads = []
    digests = set()
    for r in range(args.repeats):
        for name in (("sequential", "pipelined") if r % 2 == 0 else ("pipelined", "sequential")):
            out = work / f"{name}{r}"
            c0 = time.process_time()
            rep = run_job(job(out, name == "pipelined"))
            cpu[name].append((time.process_time() - c0) / rep.painted)
            runs[name].append(rep.painted / rep.seconds)
            loads.append((name, os.getloadavg()[0]))
            digests.add(_tree_digest(out))
    med = {k: float(np.median(v)) for k, v in runs.items()}
    print(json.dumps({
        "checkpoint": args.ckpt, "samples": len(mine), "threads": args.threads, "min_score": args.min_score,
        "precision": src.precision or "checkpoint", "samples_per_s_runs": runs, "samples_per_s_median": med, "pipelined_over_sequential": med["pipelined"] / med["sequential"],
        "stores_identical": len(digests) == 1,
        "cpu_s_per_sample_runs": cpu, "load_1min_after_each_run": loads,
        "sequential_stage_s_per_sample_median": {k: float(np.median(v)) for k, v in stages.items()},
        "sequential_stage_s_per_sample_sum": float(sum(np.median(v) for v in stages.values())),
        "detections_per_image": {"mean": float(np.mean(detections)), "min": int(min(detections)),
                                 "max": int(max(detections)), "images": len(detections)},
        "load_before": load_before, "load_after": os.getloadavg(), "work": str(work),
    }, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
