"""The dataset job: generate every scene (in worker processes, or one shard of a cluster array), keep one
"part" file per finished scene, and merge the parts into the nuScenes tables, the masks and the splits.

Resumable and reproducible: a scene's files and part are deterministic functions of (config, seed,
scene index), every file is written atomically, and a finished scene's part is only reused when its
config digest matches and every file it names still has the size and sha256 the part records (a damaged
or deleted file makes the scene regenerate), so a killed run re-run gives the same bytes as an
uninterrupted one. The tables
are written once all parts exist (by whichever shard finishes last; writes are atomic and identical).
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
from pathlib import Path

from tqdm import tqdm

from scenes.errors import DataError
from scenes.fileio import atomic_write_json, read_json
from scenes.masks import MaskWriter, masks_path
from scenes.processes import die_with_parent
from scenes.synthetic import TRAIN_SPLIT, VAL_SPLIT, VERSION
from scenes.synthetic.config import WorldConfig, world_config_from_dict
from scenes.synthetic.generator import generate_scene, namespace
from scenes.synthetic.world import scene_name
from scenes.writer import NuScenesWriter

STATE_DIR = ".synthetic"


def _state(out: Path) -> Path:
    return out / STATE_DIR


def part_path(out: Path, cfg: WorldConfig, index: int) -> Path:
    return _state(out) / "parts" / f"{scene_name(cfg, index)}.json"


def _check_manifest(out: Path, cfg: WorldConfig, seed: int) -> None:
    path = _state(out) / "manifest.json"
    want = {"config": cfg.to_dict(), "seed": int(seed), "digest": cfg.digest(), "version": VERSION}
    if path.is_file():
        have = read_json(path, "synthetic manifest")
        if have.get("digest") != want["digest"] or have.get("seed") != want["seed"]:
            raise DataError(path, "digest", f"{out} holds a world of another config or seed "
                                            f"({have.get('digest')}, seed {have.get('seed')}); use a new --out")
    else:
        atomic_write_json(path, want, indent=1)


def _file_records(out: Path, tables: dict) -> dict[str, list]:
    """{relative file: [bytes, sha256]} of every file a scene's records name (point clouds, images, maps)."""
    names = [r["filename"] for t in ("sample_data", "map") for r in tables.get(t, [])]
    return {n: [(out / n).stat().st_size, hashlib.sha256((out / n).read_bytes()).hexdigest()] for n in names}


def _files_intact(out: Path, files: dict) -> bool:
    """Whether every recorded file exists with its recorded size and hash (size first: it is free)."""
    for name, (size, digest) in files.items():
        p = out / name
        if not p.is_file() or p.stat().st_size != size:
            return False
    return all(hashlib.sha256((out / n).read_bytes()).hexdigest() == d for n, (_, d) in files.items())


def _part_done(out: Path, path: Path, digest: str) -> bool:
    """A finished scene: its part has this config digest and its files are intact (else it is regenerated)."""
    if not path.is_file():
        return False
    try:
        with open(path, "rb") as f:
            part = json.load(f)
    except (json.JSONDecodeError, OSError):
        return False
    if not isinstance(part, dict) or part.get("digest") != digest or not isinstance(part.get("files"), dict):
        return False  # parts written before file records existed cannot be checked: regenerate them
    return _files_intact(out, part["files"])


def _work(args, debug: bool = False) -> dict:
    cfg_dict, seed, index, out = args
    cfg = world_config_from_dict(cfg_dict)
    part = generate_scene(cfg, seed, index, out, VERSION, debug=debug)
    extra = {k: part.pop(k) for k in ("debug", "world") if k in part}
    part["digest"] = cfg.digest()
    part["files"] = _file_records(Path(out), part["tables"])
    timing = {k: part["stats"].pop(k) for k in ("seconds", "cpu_seconds")}  # keep the part deterministic
    atomic_write_json(part_path(Path(out), cfg, index), part, indent=None)
    return {"name": part["name"], **timing, **part["stats"], **extra}


def sweep_leftovers(out: Path) -> int:
    """Remove the temporary files a killed run left behind (``atomic_path`` names them ``.NAME.*.tmp``)."""
    n = 0
    for dirpath, _, files in os.walk(out):
        for f in files:
            if f.startswith(".") and f.endswith(".tmp"):
                os.remove(os.path.join(dirpath, f))
                n += 1
    return n


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise DataError(None, "--shard", f"expected i/n (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise DataError(None, "--shard", f"need 0 <= i < n, got {text!r}")
    return i, n


def generate_dataset(cfg: WorldConfig, seed: int, out: str | Path, workers: int = 1,
                     shard: tuple[int, int] = (0, 1), progress: bool = True, debug: bool = False) -> dict:
    """Generate (or finish) the world under ``out``. Returns a summary with per-scene stats and whether
    the tables were written (False while other shards still have scenes to make). ``debug`` (one
    worker only) keeps each generated scene's world and per-keyframe renders in the stats."""
    out = Path(out)
    if debug and workers > 1:
        raise ValueError("debug output needs workers=1")
    _check_manifest(out, cfg, seed)
    if shard[1] == 1:  # with several shards, another one may be writing right now
        sweep_leftovers(out)
    digest = cfg.digest()
    mine = [i for i in range(cfg.num_scenes) if i % shard[1] == shard[0]]
    todo = [i for i in mine if not _part_done(out, part_path(out, cfg, i), digest)]
    jobs = [(cfg.to_dict(), int(seed), i, str(out)) for i in todo]
    stats = []
    bar = tqdm(total=len(mine), initial=len(mine) - len(todo), desc=f"world {cfg.name}", unit="scene",
               disable=not progress)
    if workers > 1 and len(jobs) > 1:
        ctx = mp.get_context("spawn")  # open3d's thread pools do not survive a fork
        with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(os.getpid(),)) as pool:
            for s in pool.imap_unordered(_work, jobs):
                stats.append(s)
                bar.update(1)
    else:
        for j in jobs:
            stats.append(_work(j, debug))
            bar.update(1)
    bar.close()
    # this shard's scenes were just checked or made; only the other shards' parts need a look
    done = all(i in mine or _part_done(out, part_path(out, cfg, i), digest) for i in range(cfg.num_scenes))
    if done:
        merge_parts(cfg, seed, out)
    return {"generated": sorted(stats, key=lambda s: s["name"]), "tables_written": done,
            "dataroot": str(out), "version": VERSION}


def _init_worker(generator_pid: int) -> None:
    # a SIGTERM or SIGKILL of the generator skips the pool's clean-up, and its workers would go on
    # writing scenes beside the run that resumes it; one still starting up at the kill must not either
    die_with_parent(generator_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def merge_parts(cfg: WorldConfig, seed: int, out: Path) -> Path:
    """Merge every scene's part into the tables, ``instance_masks.json`` and ``splits.json``."""
    w = NuScenesWriter(out, VERSION, namespace(cfg, seed))
    masks = MaskWriter()
    names = []
    for i in range(cfg.num_scenes):
        path = part_path(out, cfg, i)
        part = read_json(path, "scene part")
        w.merge(part["tables"], path)
        other = MaskWriter()
        other.images, other.annotations = part["masks"]["images"], part["masks"]["annotations"]
        masks.extend(other)
        names.append(part["name"])
    root = w.write(splits={TRAIN_SPLIT: names[:cfg.train_scenes], VAL_SPLIT: names[cfg.train_scenes:]})
    masks.write(masks_path(out, VERSION))
    return root
