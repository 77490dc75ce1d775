"""The training images of a split, prepared once into a disk cache and read back one image at a time.

Preparation (:func:`seg2d.data.prepare_sample`) costs tens of milliseconds per image; the six ablation
variants and their seeds share it, so it runs once per (dataset, split, labelling config) and lands in
``CACHE/seg2d-<key>/``: one ``.npz`` per sample (written atomically, so a killed preparation resumes) and
an ``index.json`` written last. Under DDP every rank prepares its share of the samples, then all read the
same cache. The cache key covers the dataset tables' fingerprint, the split's samples and every config
value the labels depend on, so a changed world or rule can never reuse stale labels.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from scenes import NuScenesReader
from scenes.config import config_hash, to_dict
from scenes.errors import DataError
from scenes.fileio import atomic_path, atomic_write_json, read_json
from trainbase.distributed import DistInfo, barrier

from .config import Seg2DConfig
from .data import DataSource, TrainImage, prepare_sample

__all__ = ["PreparedImages", "cache_root", "labels_key"]

CACHE_FORMAT = 2  # 2: TrainImage.box_tokens (the sample_annotation token of each box)


def cache_root(cache_dir: str | Path | None = None) -> Path:
    """``cache_dir``, else ``$LIDARPAINT_CACHE/seg2d``, else ``~/.cache/lidarpaint/seg2d``."""
    if cache_dir is not None:
        return Path(cache_dir)
    return Path(os.environ.get("LIDARPAINT_CACHE") or Path.home() / ".cache" / "lidarpaint") / "seg2d"


def labels_key(reader: NuScenesReader, source: DataSource, cfg: Seg2DConfig) -> str:
    """Digest of everything the prepared images depend on.

    The split enters through its samples, not its spelling: a split name and a file listing the same
    scenes (or one file reached by two paths) share one cache.
    """
    tokens = hashlib.sha1("\n".join(reader.sample_tokens).encode()).hexdigest()
    return config_hash({
        "format": CACHE_FORMAT, "dataroot": str(Path(source.dataroot).resolve()), "version": source.version,
        "fingerprint": reader.tables.fingerprint(), "samples": tokens,
        # "image_scale" was the field's name (train.image_scale) when the existing caches were keyed.
        "data": to_dict(cfg.data), "pla": to_dict(cfg.pla), "image_scale": cfg.input.scale,
        "gcr_nodes": [cfg.gcr.max_inside, cfg.gcr.max_outside],
    })


class PreparedImages(Sequence[TrainImage]):
    """Weakly labelled training images of one split (a Sequence of :class:`seg2d.data.TrainImage`).

    Images left without boxes are kept as negatives when ``data.keep_empty_images`` holds.
    """

    def __init__(
        self,
        source: DataSource,
        cfg: Seg2DConfig,
        cache_dir: str | Path | None = None,
        progress: bool = True,
        dist_info: DistInfo = DistInfo(),
    ) -> None:
        self.source, self.cfg = source, cfg
        reader = NuScenesReader(source.dataroot, source.version, source.split, nsweeps=1, cameras=cfg.data.cameras)
        self.key = labels_key(reader, source, cfg)
        self.folder = cache_root(cache_dir) / f"seg2d-{self.key}"
        index_path = self.folder / "index.json"
        if not self._complete(index_path):
            self._prepare(reader, progress and dist_info.is_main, dist_info)
            if dist_info.is_main:
                self._write_index(reader, index_path)
            barrier()
        index = read_json(index_path, "seg2d prepared-image index")
        # Every prepared sample in order, negatives included (seg2d.supervision prepares per sample).
        self.sample_tokens = list(dict.fromkeys(e["sample_token"] for e in index["images"]))
        keep_empty = cfg.data.keep_empty_images
        self.entries = [e for e in index["images"] if keep_empty or e["num_boxes"] > 0]
        if not self.entries:
            raise DataError(index_path, "images", f"split {source.split!r} has no training image with a box")

    def _complete(self, index_path: Path) -> bool:
        if not index_path.is_file():
            return False
        return read_json(index_path, "seg2d prepared-image index").get("key") == self.key

    def _file(self, token: str) -> Path:
        return self.folder / f"{token}.npz"

    def _prepare(self, reader: NuScenesReader, progress: bool, info: DistInfo) -> None:
        todo = [i for i, tok in enumerate(reader.sample_tokens)
                if i % info.world_size == info.rank and not self._file(tok).is_file()]
        for i in tqdm(todo, desc="seg2d: preparing images", disable=not progress, dynamic_ncols=True):
            sample = reader[i]
            items = prepare_sample(sample, self.cfg)
            arrays = {f"{it.camera}.{name}": value for it in items for name, value in it.arrays().items()}
            arrays.update({f"{it.camera}.camera_token": np.array(it.camera_token) for it in items})
            with atomic_path(self._file(sample.token)) as tmp, open(tmp, "wb") as f:
                np.savez(f, **arrays)

    def _write_index(self, reader: NuScenesReader, index_path: Path) -> None:
        images = []
        for tok in reader.sample_tokens:
            with np.load(self._file(tok)) as z:
                for cam in self.cfg.data.cameras:
                    images.append({"sample_token": tok, "camera": cam, "camera_token": str(z[f"{cam}.camera_token"]),
                                   "num_boxes": int(len(z[f"{cam}.labels"]))})
        atomic_write_json(index_path, {"key": self.key, "source": to_dict(self.source), "images": images}, indent=None)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, i: int) -> TrainImage:  # type: ignore[override]
        e = self.entries[i]
        cam = e["camera"]
        with np.load(self._file(e["sample_token"])) as z:
            arrays = {name: z[f"{cam}.{name}"] for name in TrainImage.ARRAYS}
        return TrainImage.from_arrays(arrays, e["sample_token"], cam, e["camera_token"])

    def sample_images(self, sample_token: str) -> list[TrainImage]:
        """Every camera image of one prepared sample (images without boxes too), in ``data.cameras`` order."""
        with np.load(self._file(sample_token)) as z:
            return [TrainImage.from_arrays({name: z[f"{cam}.{name}"] for name in TrainImage.ARRAYS}, sample_token,
                                           cam, str(z[f"{cam}.camera_token"])) for cam in self.cfg.data.cameras]

    @property
    def num_boxes(self) -> int:
        return sum(e["num_boxes"] for e in self.entries)
