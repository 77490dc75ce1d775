"""Helpers for the det3d tests: clouds with points inside boxes, a small learnable world in the
nuScenes schema, and an in-test painted-points provider with ``painting.store.PaintedStore``'s API."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scenes.layout import NUM_SCORE_CHANNELS, PAINTED_DIMS
from scenes.fileio import save_points
from scenes.geometry import points_in_boxes, rotz
from scenes.reader import NuScenesReader
from scenes.structures import Boxes3D

SMALL_CFG = {
    "name": "test-small",
    "points": {"channels": 5, "nsweeps": 1},
    "voxel": {"point_range": [-48.0, -48.0, -4.0, 48.0, 48.0, 4.0], "voxel_size": [0.4, 0.4, 8.0],
              "max_points_per_voxel": 8},
    "backbone": {"channels": [16, 32], "blocks": [1, 1], "z_kernel": 1, "out_channels": 32},
    "neck": {"layer_nums": [1], "strides": [1], "channels": [32], "upsample_strides": [1],
             "upsample_channels": [32]},
    "head": {"share_channels": 32, "head_convs": 1},
    "augment": {"gt_sampling": False},
    "train": {"epochs": 2, "batch_size": 2, "num_workers": 0, "log_every": 1},
}


def points_inside(boxes: Boxes3D, per_box: int, rng: np.random.Generator, shrink: float = 0.9) -> np.ndarray:
    """[M * per_box, 3] points uniformly inside each box (shrunk, so they are strictly inside)."""
    if not len(boxes):
        return np.zeros((0, 3))
    local = (rng.random((len(boxes), per_box, 3)) - 0.5) * shrink * boxes.sizes[:, None, [1, 0, 2]]  # l, w, h
    world = np.einsum("mij,mkj->mki", rotz(boxes.yaws), local) + boxes.centers[:, None, :]
    return world.reshape(-1, 3)


def box_cloud(boxes: Boxes3D, rng: np.random.Generator, per_box: int = 60, ground: int = 3000,
              extent: float = 45.0) -> np.ndarray:
    """float32 [N, 5] cloud: points inside every box (intensity coding the class) plus a ground plane."""
    obj = points_inside(boxes, per_box, rng)
    inten = np.repeat(20.0 * (1 + boxes.labels), per_box) if len(boxes) else np.zeros(0)
    g = np.c_[rng.uniform(-extent, extent, (ground, 2)), rng.normal(-1.8, 0.02, ground)]
    g = g[~points_in_boxes(g, boxes.centers, boxes.sizes, boxes.yaws).any(axis=1)] if len(boxes) else g
    pts = np.zeros((len(obj) + len(g), 5), np.float32)
    pts[:, :3] = np.r_[obj, g]
    pts[:len(obj), 3] = inten
    pts[len(obj):, 3] = 5.0
    return pts


def write_box_world(root: Path, version: str = "v1.0-fixture", seed: int = 0, scenes: int = 2,
                    samples_per_scene: int = 3, objects: int = 12) -> Path:
    """The schema fixture (scenes.fixtures) with every keyframe cloud replaced by points in its boxes."""
    from scenes.fixtures import write_fixture_dataset
    write_fixture_dataset(root, version, seed=seed, scenes=scenes, samples_per_scene=samples_per_scene,
                          points_per_sweep=300, objects=objects, image_size=(64, 36))
    rng = np.random.default_rng(seed + 1000)
    reader = NuScenesReader(root, version, nsweeps=1, cameras=(), use_cache=False)
    for s in range(len(reader.index.sample_tokens)):
        sample = reader.load(s, with_points=False)
        save_points(sample.lidar_path, box_cloud(sample.boxes, rng))
    return root


class InTestPaintedStore:
    """``load(token) -> float32 [N, PAINTED_DIMS]``: the reader's points plus one-hot scores of the box each point
    lies in (background outside boxes). Stands in for painting.store.PaintedStore in tests."""

    channels = PAINTED_DIMS
    config_hash = "det3d-test-boxes"

    def __init__(self, reader: NuScenesReader):
        self.reader = reader

    def load(self, sample_token: str) -> np.ndarray:
        s = self.reader.get(sample_token)
        return paint_by_boxes(s.points, s.boxes)


def paint_by_boxes(points: np.ndarray, boxes: Boxes3D) -> np.ndarray:
    scores = np.zeros((len(points), NUM_SCORE_CHANNELS), np.float32)
    if not len(boxes):
        scores[:, 0] = 1.0
        return np.concatenate([points, scores], axis=1).astype(np.float32)
    inside = points_in_boxes(points[:, :3], boxes.centers, boxes.sizes, boxes.yaws)   # [N, M]
    hit = inside.any(axis=1)
    scores[~hit, 0] = 1.0
    scores[np.flatnonzero(hit), 1 + boxes.labels[inside[hit].argmax(axis=1)]] = 1.0
    return np.concatenate([points, scores], axis=1).astype(np.float32)


def write_painted_store(root: Path, reader: NuScenesReader, split: str) -> Path:
    """A real ``painting.store`` store of the split, painted by :func:`paint_by_boxes` (boxes as masks)."""
    from painting.store import make_header, write_manifest, write_sample_file
    header = make_header(reader.dataroot, reader.version, split, reader.nsweeps, reader.min_distance, [],
                         {"kind": "det3d-test-boxes"}, {}, reader.sample_tokens)
    painter = InTestPaintedStore(reader)
    for token in reader.sample_tokens:
        rec = write_sample_file(root, token, painter.load(token), header["config_hash"])
        header["samples"][token] = {k: rec[k] for k in ("file", "sha256", "num_points", "bytes")}
    write_manifest(Path(root), header)
    return Path(root)
