"""The real nuScenes sensor rig (calibration of the real sample), with intrinsics scaled to any resolution."""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from scenes.geometry import transform_matrix
from scenes.schema import CAMERAS


@dataclass(frozen=True)
class CameraCalib:
    name: str
    rotation: tuple[float, ...]      # wxyz, camera -> ego
    translation: tuple[float, ...]   # camera -> ego
    intrinsic: np.ndarray            # [3, 3] at (width, height)
    width: int
    height: int
    time_offset_us: int              # camera timestamp minus LiDAR keyframe timestamp on the real rig

    @property
    def sensor2ego(self) -> np.ndarray:
        return transform_matrix(self.translation, self.rotation)


@dataclass(frozen=True)
class Rig:
    lidar_rotation: tuple[float, ...]
    lidar_translation: tuple[float, ...]
    cameras: dict[str, CameraCalib]

    @property
    def lidar2ego(self) -> np.ndarray:
        return transform_matrix(self.lidar_translation, self.lidar_rotation)


@lru_cache(maxsize=1)
def _raw() -> dict:
    with resources.files("scenes").joinpath("data/nuscenes_rig.json").open("rb") as f:
        return json.load(f)


def nuscenes_rig(width: int = 1600, height: int = 900) -> Rig:
    """The real rig at ``width`` x ``height`` (intrinsics scaled from 1600x900; the aspect ratio must hold)."""
    raw = _raw()
    cams = {}
    for name in CAMERAS:
        c = raw["cameras"][name]
        sx, sy = width / c["width"], height / c["height"]
        if abs(sx - sy) > 1e-3:
            raise ValueError(f"resolution {width}x{height} changes the 16:9 aspect ratio of {name}")
        k = np.array(c["intrinsic"], np.float64)
        # Scale about pixel corners: a pixel-centre coordinate u maps to (u + 0.5) * s - 0.5.
        k[0, 0] *= sx
        k[1, 1] *= sy
        k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
        k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
        cams[name] = CameraCalib(name, tuple(c["rotation"]), tuple(c["translation"]), k, width, height,
                                 int(c["time_offset_us"]))
    return Rig(tuple(raw["LIDAR_TOP"]["rotation"]), tuple(raw["LIDAR_TOP"]["translation"]), cams)
