"""The detector's dataset: nuScenes-schema samples -> voxelized, augmented, target-encoded examples.

Points come from the reader (raw) or from a painting store (painted: the same points, then the scores;
scenes.layout), so a raw and a painted run differ only in the points. :func:`input_config` is the one
place that reconciles ``cfg.points.channels`` with the input: the raw layout's count, or the count the
painted store's manifest records. Every random
choice of an example is drawn from ``numpy.random.default_rng([seed, epoch, index])``: the data of a
run is a pure function of the seed, whatever the worker count, process count or resume point.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import numpy as np
import torch.utils.data

from det3d.augment import random_global_transform
from det3d.config import DetectorConfig
from det3d.gt_sampling import GTDatabase, derived_sample_counts, sample_ground_truth
from det3d.structures import DetExample
from det3d.targets import encode_targets
from det3d.voxelize import voxelize
from scenes.classes import NUM_CLASSES
from scenes.errors import DataError
from scenes.layout import PAINTED_DIMS, RAW_DIMS
from scenes.reader import NuScenesReader
from scenes.structures import Boxes3D


class PaintedSource(Protocol):
    """What det3d needs of ``painting.store.PaintedStore``."""

    @property
    def channels(self) -> int:  # the manifest's channel count (scenes.layout.PAINTED_DIMS)
        ...

    @property
    def config_hash(self) -> str:  # what the samples were painted with: a repainted store gets a new one
        ...

    def load(self, sample_token: str) -> np.ndarray:  # float32 [N, channels]
        ...


def input_channels(painted: PaintedSource | None) -> int:
    """Channels of the points a run reads: the raw layout's without a store, else the store's manifest's."""
    return RAW_DIMS if painted is None else int(painted.channels)


def input_config(cfg: DetectorConfig, painted: PaintedSource | None) -> DetectorConfig:
    """``cfg`` with ``points.channels`` taken from the input (``None`` in the YAML) or checked against it (an
    explicit value, as older YAMLs and every checkpoint hold); a mismatch is a DataError naming the key."""
    have = input_channels(painted)
    want = cfg.points.channels
    if want is not None and want != have:
        kind = {RAW_DIMS: "raw", PAINTED_DIMS: "painted"}
        hint = "pass --painted DIR" if painted is None else "drop --painted, or drop points.channels from the YAML"
        raise DataError(None, "points.channels", f"the config asks for {kind.get(want, want)} ({want}-channel) points "
                                                 f"but the input is {kind.get(have, have)} ({have} channels): {hint}")
    return replace(cfg, points=replace(cfg.points, channels=have))


def select_sweeps(points: np.ndarray, nsweeps: int) -> np.ndarray:
    """Keep the points of the ``nsweeps`` newest sweeps (each sweep has one time lag, column 4)."""
    lags = np.unique(points[:, 4])
    if len(lags) <= nsweeps:
        return points
    return points[points[:, 4] <= lags[nsweeps - 1]]


def instance_map(reader: NuScenesReader) -> dict[str, str]:
    """sample_annotation token -> instance token, for every annotation of the dataset."""
    return dict(zip(reader.index.ann_tokens, reader.index.ann_instance))


def cbgs_order(frame_labels: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """CBGS (Zhu et al. 2019; mmdet3d's CBGSDataset): per class c present in the split, the frames holding c,
    drawn with replacement ``len(frames_c) * (1/C) / share_c`` times, share_c = len(frames_c) / sum_k
    len(frames_k), C the number of classes present; concatenated in class order. Frame indices [M]."""
    frames = [np.flatnonzero([np.any(lab == c) for lab in frame_labels]) for c in range(NUM_CLASSES)]
    frames = [f for f in frames if len(f)]
    if not frames:
        return np.arange(len(frame_labels))
    total = sum(len(f) for f in frames)
    parts = [rng.choice(f, size=int(len(f) * (1.0 / len(frames)) / (len(f) / total)), replace=True) for f in frames]
    return np.concatenate(parts).astype(np.int64)


def training_boxes(boxes: Boxes3D) -> Boxes3D:
    """Drop boxes no sensor saw (CenterPoint trains on boxes with lidar + radar points > 0)."""
    known = (boxes.num_lidar_pts >= 0)
    return boxes[~known | (boxes.num_lidar_pts + np.maximum(boxes.num_radar_pts, 0) > 0)]


class DetectionDataset(torch.utils.data.Dataset):
    """Examples of one split. ``__getitem__`` takes an index or an ``(epoch, index)`` pair.

    Args:
        reader: the split's samples (its ``nsweeps`` must equal ``cfg.points.nsweeps`` for raw input).
        cfg: the detector config.
        train: augment and encode targets (else: no augmentation, no targets).
        painted: a painting store for painted points (``cfg.points.channels`` must agree: :func:`input_config`).
        gt_db: the GT-sampling database (training with ``augment.gt_sampling``).
        seed: the run's seed.
    """

    def __init__(self, reader: NuScenesReader, cfg: DetectorConfig, train: bool, painted: PaintedSource | None = None,
                 gt_db: GTDatabase | None = None, seed: int = 0):
        cfg = input_config(cfg, painted)
        if not cfg.points.painted and reader.nsweeps != cfg.points.nsweeps:
            raise DataError(None, "points.nsweeps", f"reader merges {reader.nsweeps} sweeps, config wants {cfg.points.nsweeps}")
        if train and cfg.augment.gt_sampling and gt_db is None:
            raise DataError(None, "augment.gt_sampling", "GT sampling is on but no database was given")
        self.reader, self.cfg, self.train, self.painted, self.gt_db, self.seed = reader, cfg, train, painted, gt_db, seed
        self.tokens = reader.sample_tokens
        self.sample_counts = cfg.augment.sample_counts
        self.instance_of: dict[str, str] = {}
        if train and cfg.augment.gt_sampling:
            self.sample_counts = derived_sample_counts(cfg.augment.sample_counts, gt_db,
                                                       cfg.augment.gt_sample_instance_fraction)
            if cfg.augment.gt_sample_max_repeats:
                self.instance_of = instance_map(reader)
        # the frames an epoch walks: the split in order, or its fixed CBGS resampling (drawn once per seed)
        self.order = np.arange(len(self.tokens))
        if train and cfg.train.cbgs:
            labels = [training_boxes(reader.boxes(reader.index.sample_lookup[t])).labels for t in self.tokens]
            self.order = cbgs_order(labels, np.random.default_rng([seed, 0x6B65]))

    def __len__(self) -> int:
        return len(self.order)

    def load(self, i: int) -> tuple[str, np.ndarray, Boxes3D, np.ndarray]:
        """(token, points [N, C], boxes, lidar2global) of sample ``i`` of the split, unaugmented."""
        token = self.tokens[i]
        s = self.reader.index.sample_lookup[token]
        sample = self.reader.load(s, with_points=self.painted is None)
        if self.painted is None:
            points = sample.points
        else:
            points = np.asarray(self.painted.load(token))
            if points.ndim != 2 or points.shape[1] != self.cfg.points.channels or points.dtype != np.float32:
                raise DataError(None, f"painted[{token}]", f"expected float32 [N, {self.cfg.points.channels}], "
                                                           f"got {points.dtype} {points.shape}")
            points = select_sweeps(points, self.cfg.points.nsweeps)
        return token, points, sample.boxes, sample.lidar2global

    def __getitem__(self, key) -> DetExample:
        epoch, j = key if isinstance(key, tuple) else (0, key)
        token, points, boxes, l2g = self.load(int(self.order[int(j)]))
        # keyed on the position j, not the frame: a frame CBGS repeats gets its own augmentation each time
        return self.prepare(token, points, boxes, l2g, np.random.default_rng([self.seed, int(epoch), int(j)]))

    def prepare(self, token: str, points: np.ndarray, boxes: Boxes3D, lidar2global: np.ndarray,
                rng: np.random.Generator) -> DetExample:
        cfg, vc = self.cfg, self.cfg.voxel
        if self.train:
            boxes = training_boxes(boxes)
            if cfg.augment.gt_sampling:
                present = [self.instance_of.get(t, "") for t in boxes.tokens] if self.instance_of else ()
                points, boxes = sample_ground_truth(points, boxes, self.gt_db, self.sample_counts, rng,
                                                    cfg.augment.gt_sample_max_repeats, present)
            points, boxes = random_global_transform(points, boxes, cfg.augment, rng, cfg.augment.shuffle_points)
            pr = vc.point_range
            inside = ((boxes.centers[:, 0] >= pr[0]) & (boxes.centers[:, 0] < pr[3]) &
                      (boxes.centers[:, 1] >= pr[1]) & (boxes.centers[:, 1] < pr[4]))
            boxes = boxes[inside]
        feats = np.array(points, dtype=np.float32, copy=True)
        feats[:, 3] *= cfg.points.intensity_scale
        vox = voxelize(feats, vc.point_range, vc.voxel_size, vc.max_points_per_voxel,
                       vc.max_voxels_train if self.train else vc.max_voxels_eval, with_points=cfg.vfe.kind == "pointnet")
        targets = encode_targets(boxes, cfg) if self.train else None
        return DetExample(token=token, voxels=vox, targets=targets, boxes=boxes, lidar2global=lidar2global,
                          num_points=len(points))


class EpochBatchSampler(torch.utils.data.Sampler):
    """Global batches of ``(epoch, index)`` keys from a permutation seeded by (seed, epoch); each process
    takes its contiguous share of every global batch. The last incomplete batch is dropped, so every
    process runs the same number of steps."""

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world_size: int = 1, shuffle: bool = True):
        if batch_size % world_size:
            raise ValueError(f"global batch {batch_size} is not divisible by {world_size} processes")
        if n < batch_size and shuffle:
            raise ValueError(f"{n} training samples cannot fill one batch of {batch_size}")
        self.n, self.batch, self.seed, self.rank, self.world, self.shuffle = n, batch_size, seed, rank, world_size, shuffle
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n // self.batch if self.shuffle else -(-self.n // self.batch)

    def __iter__(self):
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.n) if self.shuffle else np.arange(self.n)
        per = self.batch // self.world
        for b in range(len(self)):
            chunk = order[b * self.batch:(b + 1) * self.batch][self.rank * per:(self.rank + 1) * per]
            if len(chunk):
                yield [(self.epoch, int(i)) for i in chunk]
