"""Paint every sample of a split into a painted store: resumable, sharded, with worker processes.

- Resume: a sample is skipped when the store (manifest + journals) records it under the same
  ``config_hash`` and its file exists with the recorded size; anything else is painted (again). Painting is
  deterministic, so a killed-and-rerun job ends with the same bytes as an uninterrupted one.
- Shards: ``shard=(i, n)`` paints the i-th of n contiguous slices of the split, for cluster job arrays
  writing into one store; the manifest is updated under a file lock when a shard starts and ends.
- Workers: ``workers=K`` paints in K spawned processes (numba's threads split between them); 0 paints in
  this process. Only this process writes the journal, one line per finished sample.
- Pipeline (``workers=0``, ``pipeline=True``, the default): a reader thread loads sample k+1 (its sweeps, and
  whatever the source's optional ``prepare(sample)`` reads ahead, e.g. the segmenter's camera images) and a
  writer thread writes sample k-1 (file, then journal line) while sample k is painted in this thread
  (``painting.pipeline``: bounded queues of one). The store is byte-identical to the sequential path's
  (``pipeline=False``); a reading error is raised here as it was raised there (a ``DataError`` names the
  file), after the samples before it are written.
"""
from __future__ import annotations

import functools
import json
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from tqdm import tqdm

from painting.config import PaintConfig
from painting.paint import paint_with_config, set_threads
from painting.pipeline import BackgroundWriter, Prefetcher
from painting.sources import ScoreSource
from painting.store import (JOURNAL_DIR, MANIFEST, _read_manifest, empty_samples, make_header, merged_samples,
                            remove_stale_temporaries, store_lock, write_manifest, write_sample_file)
from painting.views import views_from_sample
from scenes.errors import DataError
from scenes.processes import die_with_parent
from scenes.schema import CAMERAS
from scenes.structures import Sample

SAMPLE_JSON = "sample-json"   # the ``version`` of a folder holding one exported keyframe (sample.json)


@dataclass(frozen=True)
class DatasetSpec:
    """Which samples to paint: a nuScenes-schema dataset split, or (version ``sample-json``) the single
    exported keyframe in ``dataroot/sample.json`` as in tests/data/nuscenes_sample."""

    dataroot: str
    version: str
    split: str | None = None
    nsweeps: int = 10
    min_distance: float = 1.0
    cameras: tuple[str, ...] = CAMERAS

    def __post_init__(self):
        if self.nsweeps < 1:
            raise DataError(None, "nsweeps", f"must be >= 1, got {self.nsweeps}")
        if self.version == SAMPLE_JSON and self.nsweeps != 1:
            raise DataError(Path(self.dataroot) / "sample.json", "nsweeps",
                            "an exported keyframe has no sweeps: use nsweeps=1")

    def open(self) -> "_Dataset":
        return _Dataset(self)


class _Dataset:
    def __init__(self, spec: DatasetSpec):
        self.spec = spec
        if spec.version == SAMPLE_JSON:
            from scenes.sample_json import load_sample_json
            sample, _ = load_sample_json(spec.dataroot, min_distance=spec.min_distance)
            self._single: Sample | None = sample
            self.tokens = [sample.token]
        else:
            from scenes.reader import NuScenesReader
            self._single = None
            self.reader = NuScenesReader(spec.dataroot, spec.version, spec.split, nsweeps=spec.nsweeps,
                                         min_distance=spec.min_distance, cameras=spec.cameras)
            self.tokens = self.reader.sample_tokens

    def load(self, token: str) -> Sample:
        if self._single is not None:
            if token != self._single.token:
                raise DataError(self.spec.dataroot, "sample_token", f"unknown sample {token!r}")
            return self._single
        return self.reader.get(token)


@dataclass(frozen=True)
class PaintJob:
    """source_factory builds the score source (in each worker process too), so it must pickle: e.g.
    ``functools.partial(DirectorySource, path)``. ``throttle_s`` sleeps after each sample (gentle on a
    shared machine; the kill/resume test uses it to stop a job mid-run). ``pipeline``: with ``workers=0``,
    read ahead and write behind in threads (module docstring); False paints strictly one sample at a time."""

    dataset: DatasetSpec
    out: str
    paint: PaintConfig
    source_factory: Callable[[], ScoreSource]
    workers: int = 0
    shard: tuple[int, int] = (0, 1)
    progress: bool = True
    throttle_s: float = 0.0
    pipeline: bool = True

    def __post_init__(self):
        i, n = self.shard
        if not (n >= 1 and 0 <= i < n):
            raise DataError(None, "shard", f"expected i/n with 0 <= i < n, got {i}/{n}")
        if self.workers < 0:
            raise DataError(None, "workers", f"must be >= 0, got {self.workers}")


@dataclass
class JobReport:
    total: int
    shard_tokens: int
    skipped: int
    painted: int
    seconds: float
    config_hash: str
    manifest: Path
    tokens_painted: list[str] = field(default_factory=list)
    empty: list[str] = field(default_factory=list)   # finished samples left with 0 points by min_distance


def paint_sample(sample: Sample, source: ScoreSource, config: PaintConfig) -> np.ndarray:
    """Painted [N, PAINTED_DIMS] points of one sample (scenes.layout)."""
    both = getattr(source, "score_maps_and_depth_windows", None)
    maps, windows = both(sample) if both is not None else (source.score_maps(sample), None)
    return paint_with_config(sample.points, views_from_sample(sample, maps, depth_windows=windows), config).painted


# -------------------------------------------------------------------------------- worker side

_WORKER: dict[str, Any] = {}


def _init_worker(job: PaintJob, chash: str, threads: int | None, job_pid: int) -> None:
    die_with_parent(job_pid)  # a killed job's workers must not paint on beside the run that resumes it
    set_threads(threads)
    _WORKER.update(job=job, chash=chash, dataset=job.dataset.open(), source=job.source_factory())


def load_for_painting(dataset: "_Dataset", source: ScoreSource, token: str) -> Sample:
    """The sample, with what the source reads ahead (its optional ``prepare(sample)``) already read."""
    sample = dataset.load(token)
    prepare = getattr(source, "prepare", None)
    if prepare is not None:
        prepare(sample)
    return sample


def _paint_one(token: str) -> dict[str, Any]:
    w = _WORKER
    sample = w["dataset"].load(token)
    painted = paint_sample(sample, w["source"], w["job"].paint)
    rec = write_sample_file(w["job"].out, token, painted, w["chash"])
    if w["job"].throttle_s > 0:
        time.sleep(w["job"].throttle_s)
    return rec


# -------------------------------------------------------------------------------- driver

def _paint_pipelined(job: PaintJob, chash: str, dataset: "_Dataset", source: ScoreSource, todo: list[str],
                     record: Callable[[dict[str, Any]], None]) -> None:
    """Paint ``todo`` in this thread, reading ahead and writing behind in two threads (module docstring)."""
    def write(item: tuple[str, np.ndarray]) -> None:
        token, painted = item
        record(write_sample_file(job.out, token, painted, chash))

    with Prefetcher(functools.partial(load_for_painting, dataset, source), todo) as samples, \
            BackgroundWriter(write) as writer:
        for token, sample in samples:
            writer.put((token, paint_sample(sample, source, job.paint)))
            del sample   # let the images and sweeps go while the next sample is painted
            if job.throttle_s > 0:
                time.sleep(job.throttle_s)


def _shard_tokens(tokens: list[str], shard: tuple[int, int]) -> list[str]:
    i, n = shard
    bounds = np.linspace(0, len(tokens), n + 1).round().astype(int)
    return tokens[bounds[i]:bounds[i + 1]]


def _open_journal(root: Path, shard: tuple[int, int]):
    jdir = root / JOURNAL_DIR
    jdir.mkdir(parents=True, exist_ok=True)
    path = jdir / f"shard-{shard[0]}-of-{shard[1]}.jsonl"
    if path.exists():   # drop a torn last line left by a kill, so the next record starts on its own line
        data = path.read_bytes()
        keep = data[: data.rfind(b"\n") + 1]
        if keep != data:
            path.write_bytes(keep)
    return path, open(path, "a")


def _start(root: Path, header: dict[str, Any], mine: list[str]) -> dict[str, dict[str, Any]]:
    """Under the lock: adopt or create the manifest for this configuration; returns finished samples."""
    with store_lock(root):
        manifest = dict(header)
        if (root / MANIFEST).exists():
            old = _read_manifest(root)
            for key in ("version", "split"):
                if old["dataset"].get(key) != header["dataset"][key]:
                    raise DataError(root / MANIFEST, f"dataset.{key}",
                                    f"manifest mismatch: {root} holds {key}={old['dataset'].get(key)!r}, this job "
                                    f"paints {header['dataset'][key]!r}; use another --out")
            if old["config_hash"] == header["config_hash"]:
                manifest["samples"] = old["samples"]
        manifest["samples"] = merged_samples(root, manifest)
        for stale in root.glob(f".{MANIFEST}.*.tmp"):
            stale.unlink()
        remove_stale_temporaries(root, mine)
        write_manifest(root, manifest)
        return manifest["samples"]


def _finish(root: Path, chash: str, journal: Path) -> list[str]:
    """Under the lock: fold the journal into the manifest; returns the store's empty samples."""
    with store_lock(root):
        manifest = _read_manifest(root)
        if manifest["config_hash"] != chash:
            raise DataError(root / MANIFEST, "config_hash",
                            f"another job repainted {root} with configuration {manifest['config_hash']} while this "
                            f"one ({chash}) ran; its journal {journal} is kept")
        manifest["samples"] = merged_samples(root, manifest)
        write_manifest(root, manifest)
        journal.unlink(missing_ok=True)
        return empty_samples(manifest["samples"])


def run_job(job: PaintJob) -> JobReport:
    """Paint the job's shard of its split (module docstring)."""
    t0 = time.perf_counter()
    root = Path(job.out)
    dataset = job.dataset.open()   # first: a wrong dataroot is reported as such, not as a source's missing file
    source = job.source_factory()
    spec = job.dataset
    header = make_header(spec.dataroot, spec.version, spec.split, spec.nsweeps, spec.min_distance, spec.cameras,
                         source.describe(), job.paint.to_dict(), dataset.tokens)
    chash = header["config_hash"]
    mine = _shard_tokens(dataset.tokens, job.shard)
    done = _start(root, header, mine)
    todo = [t for t in mine if t not in done]
    journal_path, journal = _open_journal(root, job.shard)
    report = JobReport(len(dataset.tokens), len(mine), len(mine) - len(todo), 0, 0.0, chash, root / MANIFEST)
    bar = tqdm(total=len(mine), initial=report.skipped, desc=f"painting {spec.split or spec.version}"
               f"{'' if job.shard == (0, 1) else f' shard {job.shard[0]}/{job.shard[1]}'}",
               unit="sample", disable=not job.progress, dynamic_ncols=True)

    def record(rec: dict[str, Any]) -> None:
        journal.write(json.dumps(rec) + "\n")
        journal.flush()
        os.fsync(journal.fileno())
        report.painted += 1
        report.tokens_painted.append(rec["token"])
        bar.update(1)

    try:
        if (job.workers == 0 or len(todo) <= 1) and job.pipeline and todo:
            _paint_pipelined(job, chash, dataset, source, todo, record)
        elif job.workers == 0 or len(todo) <= 1:
            _WORKER.update(job=job, chash=chash, dataset=dataset, source=source)
            for token in todo:
                record(_paint_one(token))
        else:
            threads = max(1, (os.cpu_count() or 1) // job.workers)
            ctx = mp.get_context("spawn")   # numba's thread pool does not survive fork
            with ctx.Pool(job.workers, initializer=_init_worker, initargs=(job, chash, threads, os.getpid())) as pool:
                for rec in pool.imap_unordered(_paint_one, todo):
                    record(rec)
    finally:
        journal.close()
        bar.close()
        _WORKER.clear()
    report.empty = _finish(root, chash, journal_path)
    report.seconds = time.perf_counter() - t0
    return report
