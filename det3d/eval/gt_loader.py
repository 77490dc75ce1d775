"""GT for the metric from a nuScenes-schema dataset, as the devkit's ``load_gt`` builds it.

The devkit's evaluation prepares GT in three steps; this module reproduces the first and collects
what the other two need, which ``evaluate`` then applies:
  * ``load_gt`` (or ``load_gt_of_sample_tokens`` for a custom split): every sample of the split's
    scenes in ``sample`` table order; per sample its annotations in table order, those of a detection
    category only, with the centred-difference velocity (nan when not estimable), lidar + radar
    point count and the single attribute name ('' when none);
  * ``add_center_dist``: the ego translation of each sample's LIDAR_TOP keyframe;
  * ``filter_eval_boxes``: the sample's bicycle-rack annotations.
The tables are read through ``scenes`` (its cached ``DatasetIndex``), never through the devkit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from det3d.eval.boxes import DetectionBoxes, GroundTruth, RackBoxes
from det3d.eval.constants import ATTRIBUTE_ID, BIKE_RACK_CATEGORY, DETECTION_ID, NO_ATTRIBUTE
from scenes.classes import category_to_detection_name
from scenes.index import DatasetIndex, load_index
from scenes.splits import official_splits, resolve_split
from scenes.tables import NuScenesTables

# The devkit refuses an official split on a version it does not belong to (load_gt).
_SPLIT_VERSION_SUFFIX = {"train": "trainval", "val": "trainval", "train_detect": "trainval",
                         "train_track": "trainval", "mini_train": "mini", "mini_val": "mini", "test": "test"}


def split_sample_indices(index: DatasetIndex, scene_names: Sequence[str]) -> np.ndarray:
    """Samples (index positions) whose scene is in ``scene_names``, in ``sample`` table order.  -> (S,)"""
    wanted = set(scene_names)
    in_split = np.array([n in wanted for n in index.scene_names], dtype=bool)  # per scene
    return np.flatnonzero(in_split[index.sample_scene]) if len(index.sample_scene) else np.zeros(0, np.int64)


def ground_truth_from_index(index: DatasetIndex, scene_names: Sequence[str]) -> GroundTruth:
    """The GroundTruth of the samples of ``scene_names`` (see the module docstring)."""
    samples = split_sample_indices(index, scene_names)
    tokens = [index.sample_tokens[s] for s in samples]
    # Annotation rows of the split, sample by sample (each sample's rows are in table order).
    counts = index.ann_count[samples]
    rows = (np.repeat(index.ann_start[samples], counts)
            + np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)).astype(np.int64)
    sample_of_row = np.repeat(np.arange(len(samples)), counts)
    names = [category_to_detection_name(index.ann_category[a]) for a in rows]
    det = np.array([n is not None for n in names], dtype=bool)
    rack = np.array([index.ann_category[a] == BIKE_RACK_CATEGORY for a in rows], dtype=bool)

    d_rows = rows[det]
    attrs = [index.ann_attribute[a] for a in d_rows]
    boxes = DetectionBoxes(
        tokens, sample_idx=sample_of_row[det],
        translation=index.ann_translation[d_rows], size=index.ann_size[d_rows],
        rotation=index.ann_rotation[d_rows], velocity=index.ann_velocity[d_rows, :2],
        label=np.array([DETECTION_ID[n] for n in names if n is not None], dtype=np.int64),
        score=np.full(d_rows.size, -1.0),
        attribute=np.array([ATTRIBUTE_ID[a] if a else NO_ATTRIBUTE for a in attrs], dtype=np.int64),
        num_pts=index.ann_num_lidar[d_rows] + index.ann_num_radar[d_rows])
    r_rows = rows[rack]
    racks = RackBoxes(tokens, sample_of_row[rack], index.ann_translation[r_rows], index.ann_size[r_rows],
                      index.ann_rotation[r_rows])
    # The LIDAR_TOP keyframe's ego translation (the translation column of its ego2global matrix).
    ego = index.lidar_ego2global[index.sample_lidar[samples], :3, 3].reshape(-1, 3)
    return GroundTruth(boxes, ego, racks)


def load_ground_truth(dataroot: str | Path, version: str, split: str,
                      cache_dir: str | Path | None = None, use_cache: bool = True) -> GroundTruth:
    """GroundTruth of a split: an official one, one of ``VERSION/splits.json``, or a scene-list file."""
    if split in official_splits():
        suffix = _SPLIT_VERSION_SUFFIX.get(split)
        if suffix is not None and not version.endswith(suffix):
            raise ValueError(f"split {split!r} does not belong to dataset version {version!r} "
                             f"(it needs a version ending in {suffix!r})")
    tables = NuScenesTables(dataroot, version)
    index = load_index(tables, cache_dir, use_cache)
    gt = ground_truth_from_index(index, resolve_split(split, dataroot, version))
    if not gt.sample_tokens:
        raise ValueError(f"{tables.path('scene')}: split {split!r} has no sample in {version!r}")
    if split == "test" and len(index.ann_tokens) == 0:
        raise ValueError(f"{tables.path('sample_annotation')}: the test split has no annotations to evaluate against")
    return gt
