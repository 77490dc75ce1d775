"""``NuScenesReader``: samples of a nuScenes-schema dataset (real or synthetic) as typed ``Sample`` objects.

It reads the official JSON tables directly (no devkit at run time), once, into a cached index; points are
read per sample and images only when a camera's ``image`` is touched, so it scales to v1.0-trainval.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from scenes.classes import CLASS_TO_ID, category_to_detection_name
from scenes.errors import DataError, UnknownTokenError
from scenes.fileio import resolve_under
from scenes.geometry import invert_rigid, quaternion_to_matrix
from scenes.index import DatasetIndex, load_index
from scenes.schema import CAMERAS
from scenes.splits import resolve_split
from scenes.structures import Boxes3D, CameraFrame, Sample
from scenes.sweeps import merge_sweeps, sweep_path
from scenes.tables import NuScenesTables


class NuScenesReader(Sequence[Sample]):
    """Samples of one split, ordered by scene (split order) then time.

    Args:
        dataroot: the folder holding ``VERSION/*.json``, ``samples/`` and ``sweeps/``.
        version: e.g. ``v1.0-mini``, ``v1.0-trainval`` or a synthetic world's version.
        split: an official split, a name in ``VERSION/splits.json``, a split file, or None for all scenes.
        nsweeps: LiDAR sweeps per sample, the keyframe included (devkit semantics).
        min_distance: points with |x| and |y| below it (sensor frame) are dropped, as the devkit does.
        cameras: which cameras each Sample carries.
        cache_dir: where the index cache lives (default ``$LIDARPAINT_CACHE`` or ``~/.cache/lidarpaint``).
    """

    def __init__(self, dataroot: str | Path, version: str = "v1.0-mini", split: str | None = None,
                 nsweeps: int = 10, min_distance: float = 1.0, cameras: Sequence[str] = CAMERAS,
                 cache_dir: str | Path | None = None, use_cache: bool = True):
        self.dataroot = Path(dataroot)
        self.version = version
        self.split = split
        self.nsweeps = int(nsweeps)
        self.min_distance = float(min_distance)
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise DataError(None, "cameras", f"unknown camera(s) {unknown}; known: {list(CAMERAS)}")
        self.cameras = tuple(cameras)
        self.tables = NuScenesTables(dataroot, version)
        self.index: DatasetIndex = load_index(self.tables, cache_dir, use_cache)
        self._order = self._select(split)

    def _select(self, split: str | None) -> np.ndarray:
        idx = self.index
        if split is None:
            scene_order = np.arange(len(idx.scene_names))
        else:
            names = resolve_split(split, self.dataroot, self.version)
            pos = {n: i for i, n in enumerate(idx.scene_names)}
            present = [pos[n] for n in names if n in pos]
            if not present:
                raise DataError(self.tables.path("scene"), "split",
                                f"none of the {len(names)} scenes of split {split!r} are in {self.version}")
            scene_order = np.array(present, np.int64)
        rank = np.full(len(idx.scene_names), -1, np.int64)
        rank[scene_order] = np.arange(len(scene_order))
        keep = np.flatnonzero(rank[idx.sample_scene] >= 0)
        return keep[np.lexsort((idx.sample_timestamps[keep], rank[idx.sample_scene[keep]]))]

    # ------------------------------------------------------------------------------ sequence API
    def __len__(self) -> int:
        return len(self._order)

    def __getitem__(self, i: int) -> Sample:  # type: ignore[override]
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample index {i} out of range for {len(self)} samples")
        return self.load(int(self._order[i]))

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self[i]

    @property
    def sample_tokens(self) -> list[str]:
        return [self.index.sample_tokens[s] for s in self._order]

    def position(self, token: str) -> int:
        """Position of a sample token in this split."""
        s = self._sample(token)
        hits = np.flatnonzero(self._order == s)
        if not len(hits):
            raise UnknownTokenError(self.tables.path("sample"), "sample.token", f"token {token!r} is not in split {self.split!r}")
        return int(hits[0])

    def get(self, token: str) -> Sample:
        """The sample with this token (any split)."""
        return self.load(self._sample(token))

    def _sample(self, token: str) -> int:
        s = self.index.sample_lookup.get(token)
        if s is None:
            raise UnknownTokenError(self.tables.path("sample"), "sample.token", f"unknown sample token {token!r}")
        return s

    # ------------------------------------------------------------------------------ per sample
    def load(self, s: int, with_points: bool = True) -> Sample:
        """Assemble sample ``s`` (an index into the whole dataset, not the split)."""
        idx = self.index
        li = int(idx.sample_lidar[s])
        points = merge_sweeps(idx, li, self.nsweeps, self.min_distance) if with_points else np.zeros((0, 5), np.float32)
        scene = int(idx.sample_scene[s])
        return Sample(
            token=idx.sample_tokens[s], timestamp=int(idx.lidar_timestamps[li]),
            scene_name=idx.scene_names[scene], scene_token=idx.scene_tokens[scene],
            lidar_token=idx.lidar_tokens[li], lidar_path=sweep_path(idx, li), points=points,
            lidar2ego=idx.lidar_sensor2ego[li], ego2global=idx.lidar_ego2global[li],
            cameras=self.camera_frames(s), boxes=self.boxes(s))

    def camera_frames(self, s: int) -> dict[str, CameraFrame]:
        idx = self.index
        out = {}
        source = self.tables.path("sample_data")
        for name in self.cameras:
            c = int(idx.sample_cams[s, CAMERAS.index(name)])
            if c < 0:
                raise DataError(source, name, f"sample {idx.sample_tokens[s]!r} has no {name} keyframe image")
            path = resolve_under(self.dataroot, idx.cam_files[c], f"sample_data[{idx.cam_tokens[c]}].filename", source)
            out[name] = CameraFrame(
                name=name, token=idx.cam_tokens[c], timestamp=int(idx.cam_timestamps[c]),
                width=int(idx.cam_size[c, 0]), height=int(idx.cam_size[c, 1]), intrinsic=idx.cam_intrinsic[c],
                sensor2ego=idx.cam_sensor2ego[c], ego2global=idx.cam_ego2global[c], path=path)
        return out

    def boxes(self, s: int) -> Boxes3D:
        """The sample's detection-class boxes in its keyframe LiDAR frame."""
        idx = self.index
        a0, n = int(idx.ann_start[s]), int(idx.ann_count[s])
        sl = slice(a0, a0 + n)
        names = [category_to_detection_name(c) for c in idx.ann_category[sl]]
        keep = np.array([d is not None for d in names], bool)
        li = int(idx.sample_lidar[s])
        g2l = invert_rigid(idx.lidar_sensor2ego[li]) @ invert_rigid(idx.lidar_ego2global[li])
        rot = g2l[:3, :3] @ quaternion_to_matrix(idx.ann_rotation[sl][keep])          # [M, 3, 3]
        vel = idx.ann_velocity[sl][keep].copy()
        vel[:, 2] = 0.0  # ground-plane velocity, as nuScenes evaluates it
        return Boxes3D.create(
            centers=idx.ann_translation[sl][keep] @ g2l[:3, :3].T + g2l[:3, 3],
            sizes=idx.ann_size[sl][keep],
            yaws=np.arctan2(rot[:, 1, 0], rot[:, 0, 0]),
            velocities=(vel @ g2l[:3, :3].T)[:, :2],
            labels=[CLASS_TO_ID[d] for d in names if d is not None],
            num_lidar_pts=idx.ann_num_lidar[sl][keep], num_radar_pts=idx.ann_num_radar[sl][keep],
            tokens=np.array(idx.ann_tokens[sl], dtype=object)[keep],
            attributes=np.array(idx.ann_attribute[sl], dtype=object)[keep])
