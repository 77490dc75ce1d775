"""Typed containers for the sensor data every stage reads: ``Boxes3D``, ``CameraFrame``, ``Sample``."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from scenes.classes import DETECTION_CLASSES
from scenes.errors import DataError
from scenes.geometry import (bev_corners, box_corners, intrinsic_to_4x4, invert_rigid, matrix_yaw, project_points,
                             transform_points)
from scenes.images import read_rgb


def check_matrix(m, shape: tuple[int, ...], field: str, path=None) -> np.ndarray:
    """Return ``m`` as a finite float64 array of ``shape``, or raise a DataError naming ``field``."""
    a = np.asarray(m, dtype=np.float64)
    if a.shape != shape:
        raise DataError(path, field, f"expected shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise DataError(path, field, "holds NaN or inf")
    if shape == (4, 4) and not np.allclose(a[3], [0, 0, 0, 1]):
        raise DataError(path, field, f"last row of a rigid transform must be [0, 0, 0, 1], got {a[3].tolist()}")
    return a


@dataclass(frozen=True)
class Boxes3D:
    """N 3D boxes held as arrays, in one frame.

    centers [N, 3] geometric centres; sizes [N, 3] as [w, l, h]; yaws [N] about +z of the length axis
    from +x; velocities [N, 2] m/s (nan where the annotation cannot give one, as in nuScenes); labels [N]
    detection class ids (docs/CONVENTIONS.md order); num_lidar_pts / num_radar_pts [N]; tokens [N]
    sample_annotation tokens ("" for predictions); attributes [N] attribute names ("" if none);
    scores [N] (1 for ground truth).
    """

    centers: np.ndarray
    sizes: np.ndarray
    yaws: np.ndarray
    velocities: np.ndarray
    labels: np.ndarray
    num_lidar_pts: np.ndarray
    num_radar_pts: np.ndarray
    tokens: np.ndarray
    attributes: np.ndarray
    scores: np.ndarray

    @staticmethod
    def create(centers, sizes, yaws, labels, velocities=None, num_lidar_pts=None, num_radar_pts=None,
               tokens=None, attributes=None, scores=None) -> "Boxes3D":
        """Build boxes from array-likes, filling the optional fields with neutral values."""
        c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
        n = len(c)
        return Boxes3D(
            centers=c,
            sizes=np.asarray(sizes, dtype=np.float64).reshape(n, 3),
            yaws=np.asarray(yaws, dtype=np.float64).reshape(n),
            velocities=(np.zeros((n, 2)) if velocities is None else np.asarray(velocities, dtype=np.float64).reshape(n, 2)),
            labels=np.asarray(labels, dtype=np.int64).reshape(n),
            num_lidar_pts=np.full(n, -1, np.int64) if num_lidar_pts is None else np.asarray(num_lidar_pts, np.int64).reshape(n),
            num_radar_pts=np.zeros(n, np.int64) if num_radar_pts is None else np.asarray(num_radar_pts, np.int64).reshape(n),
            tokens=np.full(n, "", dtype=object) if tokens is None else np.asarray(tokens, dtype=object).reshape(n),
            attributes=np.full(n, "", dtype=object) if attributes is None else np.asarray(attributes, dtype=object).reshape(n),
            scores=np.ones(n) if scores is None else np.asarray(scores, dtype=np.float64).reshape(n),
        )

    @staticmethod
    def empty() -> "Boxes3D":
        return Boxes3D.create(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))

    def __post_init__(self):
        n = len(self.centers)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if len(v) != n:
                raise DataError(None, f"Boxes3D.{f.name}", f"has {len(v)} rows, centers has {n}")
        if self.centers.shape != (n, 3) or self.sizes.shape != (n, 3) or self.velocities.shape != (n, 2):
            raise DataError(None, "Boxes3D", "centers/sizes must be [N, 3] and velocities [N, 2]")
        if n and (self.labels.min() < 0 or self.labels.max() >= len(DETECTION_CLASSES)):
            raise DataError(None, "Boxes3D.labels", f"label ids must lie in [0, {len(DETECTION_CLASSES)})")

    def __len__(self) -> int:
        return len(self.centers)

    def __getitem__(self, index) -> "Boxes3D":
        """Slice, boolean-mask or index-array selection (always returns Boxes3D)."""
        if isinstance(index, (int, np.integer)):
            index = [index]
        return Boxes3D(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})

    @staticmethod
    def concat(parts: Iterable["Boxes3D"]) -> "Boxes3D":
        parts = list(parts)
        if not parts:
            return Boxes3D.empty()
        return Boxes3D(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                          for f in dataclasses.fields(Boxes3D)})

    @property
    def names(self) -> list[str]:
        return [DETECTION_CLASSES[i] for i in self.labels]

    def corners(self) -> np.ndarray:
        """[N, 8, 3] corners, devkit order."""
        return box_corners(self.centers, self.sizes, self.yaws)

    def bev_polygons(self) -> np.ndarray:
        """[N, 4, 2] counter-clockwise BEV footprints."""
        return bev_corners(self.centers, self.sizes, self.yaws)

    def transform(self, t: np.ndarray) -> "Boxes3D":
        """Boxes moved by the rigid 4x4 ``t``. The yaw becomes the heading of the rotated length axis.

        Roll and pitch that ``t`` adds are dropped, as a yaw-only box cannot hold them.
        """
        t = check_matrix(t, (4, 4), "transform")
        rot = t[:3, :3]
        heading = np.stack([np.cos(self.yaws), np.sin(self.yaws), np.zeros(len(self))], axis=1) @ rot.T
        vel3 = np.concatenate([self.velocities, np.zeros((len(self), 1))], axis=1) @ rot.T
        return dataclasses.replace(
            self, centers=self.centers @ rot.T + t[:3, 3], yaws=np.arctan2(heading[:, 1], heading[:, 0]),
            velocities=vel3[:, :2])


@dataclass
class CameraFrame:
    """One camera image of a sample with its calibration and the ego pose at the camera's own timestamp.

    The image is read only when ``image`` is first accessed (strictly, ``scenes.images``: a truncated or
    corrupt file, or one whose size differs from ``width`` x ``height``, is a DataError naming it).
    """

    name: str
    token: str
    timestamp: int                 # microseconds
    width: int
    height: int
    intrinsic: np.ndarray          # [3, 3]
    sensor2ego: np.ndarray         # [4, 4] camera -> ego
    ego2global: np.ndarray         # [4, 4] ego(t_cam) -> global
    path: Path | None = None
    loader: Callable[[], np.ndarray] | None = field(default=None, repr=False)
    _image: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        self.intrinsic = check_matrix(self.intrinsic, (3, 3), f"{self.name}.intrinsic", self.path)
        self.sensor2ego = check_matrix(self.sensor2ego, (4, 4), f"{self.name}.sensor2ego", self.path)
        self.ego2global = check_matrix(self.ego2global, (4, 4), f"{self.name}.ego2global", self.path)

    @property
    def image(self) -> np.ndarray:
        """H x W x 3 uint8 RGB."""
        if self._image is None:
            self._image = self.loader() if self.loader is not None else read_rgb(self.path, (self.width, self.height))
        return self._image

    def lidar2cam(self, lidar2ego: np.ndarray, lidar_ego2global: np.ndarray) -> np.ndarray:
        """4x4 chain LiDAR -> ego(t_lidar) -> global -> ego(t_cam) -> camera."""
        global2cam = invert_rigid(self.sensor2ego) @ invert_rigid(self.ego2global)
        return global2cam @ lidar_ego2global @ lidar2ego

    def lidar2img(self, lidar2ego: np.ndarray, lidar_ego2global: np.ndarray) -> np.ndarray:
        """4x4 intrinsic @ lidar2cam: maps LiDAR points to (u*z, v*z, z, 1)."""
        return intrinsic_to_4x4(self.intrinsic) @ self.lidar2cam(lidar2ego, lidar_ego2global)


@dataclass
class Sample:
    """One keyframe: merged LiDAR sweeps in the keyframe LiDAR frame, the cameras, and the 3D boxes.

    points [N, 5] float32 [x, y, z, intensity, time_lag]; lidar2ego / ego2global [4, 4] at the keyframe
    LiDAR timestamp; boxes in the keyframe LiDAR frame (detection classes only). ``masks`` stays None
    unless ground-truth masks were asked for (evaluation and the oracle only).
    """

    token: str
    timestamp: int                 # microseconds, the keyframe LiDAR's
    scene_name: str
    scene_token: str
    lidar_token: str
    lidar_path: Path
    points: np.ndarray
    lidar2ego: np.ndarray
    ego2global: np.ndarray
    cameras: Mapping[str, CameraFrame]
    boxes: Boxes3D
    masks: object | None = None

    def __post_init__(self):
        self.lidar2ego = check_matrix(self.lidar2ego, (4, 4), "lidar2ego", self.lidar_path)
        self.ego2global = check_matrix(self.ego2global, (4, 4), "ego2global", self.lidar_path)
        if self.points.ndim != 2 or self.points.shape[1] != 5 or self.points.dtype != np.float32:
            raise DataError(self.lidar_path, "points", f"expected float32 [N, 5], got {self.points.dtype} {self.points.shape}")

    def lidar2cam(self, camera: str) -> np.ndarray:
        return self.cameras[camera].lidar2cam(self.lidar2ego, self.ego2global)

    def lidar2img(self, camera: str) -> np.ndarray:
        return self.cameras[camera].lidar2img(self.lidar2ego, self.ego2global)

    def keyframe_points_in_view(self, camera: str, min_depth: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(uv [P, 2], camera depth [P]) of the keyframe sweep's points (time lag 0) that ``camera`` sees
        beyond ``min_depth`` (painting's near plane, 1 m); NaN points never project."""
        _, uv, depth, valid = self._keyframe_projection(camera, min_depth)
        return uv[valid], depth[valid]

    def keyframe_heights_in_view(self, camera: str, min_depth: float = 1.0) -> np.ndarray:
        """[P] ego-frame height (z, metres above the ego frame's ground plane) of the same points as
        :meth:`keyframe_points_in_view`, in its order."""
        return self.keyframe_points_and_heights_in_view(camera, min_depth)[2]

    def keyframe_points_and_heights_in_view(self, camera: str, min_depth: float = 1.0
                                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(uv, depth, height) of :meth:`keyframe_points_in_view` and :meth:`keyframe_heights_in_view`, from one
        projection."""
        key, uv, depth, valid = self._keyframe_projection(camera, min_depth)
        return uv[valid], depth[valid], transform_points(self.lidar2ego, key[valid, :3].astype(np.float64))[:, 2]

    def keyframe_views(self, cameras: Sequence[str], heights: bool = False, min_depth: float = 1.0
                       ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray] | None]:
        """Per camera of ``cameras``, (uv, depth) of :meth:`keyframe_points_in_view`, and with ``heights`` the
        list of their :meth:`keyframe_heights_in_view` (else None), one projection per camera."""
        if not heights:
            return [self.keyframe_points_in_view(c, min_depth) for c in cameras], None
        views = [self.keyframe_points_and_heights_in_view(c, min_depth) for c in cameras]
        return [v[:2] for v in views], [v[2] for v in views]

    def _keyframe_projection(self, camera: str, min_depth: float):
        cam = self.cameras[camera]
        key = self.points[self.points[:, 4] == 0]
        return (key, *project_points(key, self.lidar2img(camera), cam.width, cam.height, min_depth=min_depth))

    @property
    def lidar2global(self) -> np.ndarray:
        return self.ego2global @ self.lidar2ego

    @property
    def ego_yaw(self) -> float:
        return float(matrix_yaw(self.ego2global))
