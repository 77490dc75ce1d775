"""One detector run end to end, as the scripts and the experiment runner call it:
GT database -> training -> inference on the val split -> results JSON -> nuScenes metric.

Outputs under ``out``: ``checkpoint.pt`` (each epoch), ``model.pt`` (final weights + config + commit),
``log.jsonl``, ``config.yaml`` (resolved), ``gt_database/``, ``results_<split>.json`` (official
format), ``metrics_<split>.json`` (the devkit's metrics_summary layout) and ``run.json`` (provenance).
"""
from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from tqdm import tqdm

from det3d.config import DetectorConfig, config_to_dict
from det3d.dataset import DetectionDataset, PaintedSource, input_config, instance_map, training_boxes
from det3d.eval import evaluate
from det3d.eval.gt_loader import load_ground_truth
from det3d.export import write_predictions
from det3d.gt_sampling import DB_FORMAT, GTDatabase, build_database
from det3d.inference import predict
from det3d.model import CenterPoint
from det3d.train import fit, read_detector, save_detector
from scenes.classes import DETECTION_CLASSES
from scenes.config import config_hash
from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes, atomic_write_json, read_json
from scenes.provenance import git_commit
from scenes.reader import NuScenesReader
from scenes.splits import split_label
from trainbase.distributed import DistInfo, barrier


@dataclass(frozen=True)
class DataSpec:
    """Where a split's samples come from: a nuScenes-schema dataroot and, for painted runs, a store."""

    dataroot: str
    version: str
    split: str
    painted: str | None = None


def cpu_threads(num_workers: int, local_world_size: int = 1) -> int:
    """Intra-op threads for one training process on the CPU: the cores left after the data workers.

    On the 2-core reference machine with one data worker that is 1: spconv's CPU convs run on one
    thread anyway (det3d.spconv_compat), and OpenMP teams on an oversubscribed machine spin-wait (a
    2-thread train step was measured 7x slower than a 1-thread one while other jobs ran)."""
    cores = (os.cpu_count() or 1) // max(1, local_world_size)
    return max(1, cores - num_workers)


def open_reader(spec: DataSpec, cfg: DetectorConfig) -> NuScenesReader:
    return NuScenesReader(spec.dataroot, spec.version, spec.split, nsweeps=cfg.points.nsweeps, cameras=())


def store_candidates(spec: DataSpec) -> tuple[Path, Path]:
    """Where a split's painting store may be: ``painted/<split>``, then ``painted`` itself."""
    root = Path(spec.painted)
    return root / spec.split, root


def open_painted(spec: DataSpec, reader: NuScenesReader, cfg: DetectorConfig) -> PaintedSource | None:
    """The painting store holding every sample of the split, ``painted/<split>`` or ``painted`` itself; None
    for raw input (no ``--painted``). ``det3d.dataset.input_config`` then checks ``cfg`` against it."""
    if not spec.painted:
        return None
    from painting.store import PaintedStore
    tried = []
    for cand in store_candidates(spec):
        if not (cand / "manifest.json").is_file():
            tried.append(f"{cand} (no manifest.json)")
            continue
        store = PaintedStore(cand)
        nsw = store.manifest.get("dataset", {}).get("nsweeps")
        if nsw is not None and nsw < cfg.points.nsweeps:
            raise DataError(cand / "manifest.json", "dataset.nsweeps",
                            f"painted with {nsw} sweeps; the config needs {cfg.points.nsweeps}")
        missing = set(reader.sample_tokens) - set(store.tokens)
        if not missing:
            return store
        tried.append(f"{cand} ({len(missing)} of the split's samples missing)")
    raise DataError(spec.painted, "--painted", f"no painting store covers split {spec.split!r}: tried " + "; ".join(tried))


def prepare_gt_database(cfg: DetectorConfig, reader: NuScenesReader, painted: PaintedSource | None,
                        folder: Path, dist_info: DistInfo, spec: DataSpec) -> GTDatabase:
    """Build (rank 0, once) or reuse the GT-sampling database of the *training* split."""
    fingerprint = {"dataroot": str(Path(spec.dataroot).resolve()), "version": spec.version, "split": spec.split,
                   "painted": str(Path(spec.painted).resolve()) if spec.painted else None,
                   "nsweeps": cfg.points.nsweeps, "channels": cfg.points.channels,
                   "min_points": cfg.augment.db_min_points, "format": DB_FORMAT}
    if painted is not None:
        # a store repainted in place (the recipe's redo keeps the path) must not reuse the old scores
        fingerprint["painted_config"] = painted.config_hash
    key = config_hash(fingerprint)
    if dist_info.is_main:
        meta = GTDatabase.read_meta(folder)
        if meta is None or meta.get("key") != key:
            plain = DetectionDataset(reader, cfg, train=False, painted=painted)

            def samples():
                for i in tqdm(range(len(plain)), desc="det3d GT database", disable=None, dynamic_ncols=True, leave=False):
                    token, points, boxes, _ = plain.load(i)
                    yield token, points, training_boxes(boxes)
            db = build_database(samples(), cfg.augment.db_min_points, instance_map(reader))
            db.save(folder, {"key": key, **fingerprint,
                             "distinct_instances": dict(zip(DETECTION_CLASSES, db.distinct_instances().tolist()))})
    else:
        # poll instead of a collective: building trainval's database outlasts the process group's timeout
        while (GTDatabase.read_meta(folder) or {}).get("key") != key:
            time.sleep(2.0)
    barrier()
    return GTDatabase.load(folder)


def train_detector(cfg: DetectorConfig, train: DataSpec, out: str | Path, device: str = "cpu",
                   dist_info: DistInfo = DistInfo(), resume: bool = False, stop_after_epoch: int | None = None,
                   gt_db_dir: str | Path | None = None, threads: int | None = None):
    """Train on ``train``; returns :class:`det3d.train.FitResult` and writes model.pt when finished.

    ``threads``: torch intra-op threads on the CPU (default :func:`cpu_threads`)."""
    if not device.startswith("cuda"):
        torch.set_num_threads(threads or cpu_threads(cfg.train.num_workers,
                                                     int(os.environ.get("LOCAL_WORLD_SIZE", "1"))))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    commit = git_commit()
    reader = open_reader(train, cfg)
    painted = open_painted(train, reader, cfg)
    cfg = input_config(cfg, painted)       # points.channels from the input: config.yaml and model.pt record it
    db = None
    if cfg.augment.gt_sampling:
        db = prepare_gt_database(cfg, reader, painted, Path(gt_db_dir) if gt_db_dir else out / "gt_database",
                                 dist_info, train)
    if dist_info.is_main:
        atomic_write_bytes(out / "config.yaml", yaml.safe_dump(config_to_dict(cfg), sort_keys=False).encode())
    dataset = DetectionDataset(reader, cfg, train=True, painted=painted, gt_db=db, seed=cfg.train.seed)
    if dist_info.is_main:   # what the sampling settings came to on this world (GT-sampling counts, CBGS length)
        atomic_write_json(out / "sampling.json", {
            "frames": len(reader.sample_tokens), "epoch_length": len(dataset),
            "gt_sample_counts": dict(zip(DETECTION_CLASSES, dataset.sample_counts)),
            "distinct_instances": None if db is None else dict(zip(DETECTION_CLASSES, db.distinct_instances().tolist()))},
            indent=1)
    result = fit(cfg, dataset, out, device, dist_info, resume, stop_after_epoch, commit)
    if result.finished and dist_info.is_main:
        save_detector(out / "model.pt", result.model, cfg, result.epochs_done, result.steps, commit,
                      {"seed": cfg.train.seed, "train_split": train.split})
    return result


def load_model(path: str | Path, device: str = "cpu") -> CenterPoint:
    """A trained detector from ``model.pt`` or ``checkpoint.pt`` (config read from the file)."""
    from det3d.config import config_from_dict
    saved = read_detector(path, device)
    model = CenterPoint(config_from_dict(saved.config)).to(device)
    model.load_state_dict(saved.model)
    return model.eval()


def evaluate_detector(model: CenterPoint, spec: DataSpec, out: str | Path, device: str = "cpu",
                      progress: bool = True, num_workers: int = 1, threads: int | None = None) -> dict[str, Any]:
    """Predict ``spec``'s split, write ``results_<split>.json`` and ``metrics_<split>.json``; -> summary."""
    if not device.startswith("cuda"):
        torch.set_num_threads(threads or cpu_threads(num_workers))
    out = Path(out)
    cfg = model.cfg
    reader = open_reader(spec, cfg)
    painted = open_painted(spec, reader, cfg)
    t0 = time.perf_counter()
    preds = predict(model, DetectionDataset(reader, cfg, train=False, painted=painted), device,
                    num_workers=num_workers, progress=progress)
    infer_s = time.perf_counter() - t0
    label = split_label(spec.split)
    boxes = write_predictions(out / f"results_{label}.json", preds, reader.sample_tokens, cfg.points.painted)
    metrics = evaluate(load_ground_truth(spec.dataroot, spec.version, spec.split), boxes)
    summary = metrics.summary(None)
    summary["inference_ms_per_frame"] = 1000.0 * infer_s / max(1, len(preds))
    atomic_write_json(out / f"metrics_{label}.json", summary, indent=2)
    return summary


def input_record(spec: DataSpec) -> dict[str, Any]:
    """What ``run.json`` records of a run's training input: the data and, for a painted run, the store and
    what painted it (its manifest's ``source``: the segmenter checkpoint and its sha256, or the oracle), so
    a published row can be traced to the segmenter that made its channels (experiment.results_json)."""
    rec: dict[str, Any] = {"dataroot": str(Path(spec.dataroot).resolve()), "version": spec.version,
                           "split": spec.split, "painted": None}
    if spec.painted:
        candidates = store_candidates(spec)
        store = next((c for c in candidates if (c / "manifest.json").is_file()), candidates[1])
        manifest = read_json(store / "manifest.json", "painting store manifest")
        rec["painted"] = {"store": str(store.resolve()), "config_hash": manifest.get("config_hash"),
                          "source": manifest.get("source")}
    return rec


def write_run_info(out: str | Path, info: dict[str, Any]) -> None:
    base = {"commit": git_commit().label, "machine": platform.node(), "python": platform.python_version(),
            "torch": torch.__version__, "cpu_threads": torch.get_num_threads(), "numpy": np.__version__}
    atomic_write_json(Path(out) / "run.json", {**base, **info}, indent=2)


def summary_line(summary: dict[str, Any]) -> str:
    aps = " ".join(f"{k}={v:.3f}" for k, v in summary["mean_dist_aps"].items())
    return f"mAP {summary['mean_ap']:.4f} NDS {summary['nd_score']:.4f} | {aps}"


__all__ = ["DataSpec", "train_detector", "evaluate_detector", "load_model", "input_record", "write_run_info", "summary_line",
           "open_reader", "open_painted", "prepare_gt_database", "cpu_threads"]
