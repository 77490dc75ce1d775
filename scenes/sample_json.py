"""Read a single exported keyframe (``sample.json`` + ``LIDAR_TOP.pcd.bin`` + ``CAM_*.jpg``) as a ``Sample``.

This is the layout of ``tests/data/nuscenes_sample``: calibration as 4x4 matrices, boxes in the
LiDAR frame, and the devkit's per-camera 2D boxes. See that folder's README for the field meanings.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.classes import CLASS_TO_ID
from scenes.errors import DataError
from scenes.fileio import load_points, read_json, resolve_under
from scenes.structures import Boxes3D, CameraFrame, Sample, check_matrix


@dataclass(frozen=True)
class CameraBox:
    """A devkit 2D box of a visible 3D box: xyxy bounds, the projected 3D centre, its camera depth."""

    label: int
    bbox_xyxy: np.ndarray
    center_2d: np.ndarray
    depth: float


def _field(obj: dict, key: str, path: Path, where: str):
    if key not in obj:
        raise DataError(path, f"{where}.{key}", "missing field")
    return obj[key]


def load_sample_json(folder: str | Path, min_distance: float = 1.0) -> tuple[Sample, dict[str, list[CameraBox]]]:
    """The keyframe in ``folder`` and its devkit 2D boxes per camera."""
    folder = Path(folder)
    path = folder / "sample.json"
    meta = read_json(path, "sample")
    lidar = _field(meta, "lidar", path, "sample")
    pts = load_points(resolve_under(folder, _field(lidar, "file", path, "lidar"), "lidar.file", path),
                      dims=int(lidar.get("num_features", 5)))
    close = (np.abs(pts[:, 0]) < min_distance) & (np.abs(pts[:, 1]) < min_distance)
    points = np.zeros((int((~close).sum()), 5), np.float32)
    points[:, :4] = pts[~close, :4]           # the 5th stored channel is the ring index; time lag 0 here
    cameras = {}
    for name, c in _field(meta, "cameras", path, "sample").items():
        where = f"cameras.{name}"
        cameras[name] = CameraFrame(
            name=name, token=name, timestamp=int(round(float(_field(c, "timestamp", path, where)) * 1e6)),
            width=int(_field(c, "width", path, where)), height=int(_field(c, "height", path, where)),
            intrinsic=check_matrix(_field(c, "intrinsic", path, where), (3, 3), f"{where}.intrinsic", path),
            sensor2ego=check_matrix(_field(c, "cam2ego", path, where), (4, 4), f"{where}.cam2ego", path),
            ego2global=check_matrix(_field(c, "ego2global", path, where), (4, 4), f"{where}.ego2global", path),
            path=resolve_under(folder, _field(c, "file", path, where), f"{where}.file", path))
    boxes = _field(meta, "boxes", path, "sample")
    unknown = sorted({b["label"] for b in boxes} - set(CLASS_TO_ID))
    if unknown:
        raise DataError(path, "boxes.label", f"unknown detection classes {unknown}")
    sample = Sample(
        token=str(meta.get("sample_token", folder.name)), timestamp=int(round(float(meta["timestamp"]) * 1e6)),
        scene_name="", scene_token="", lidar_token="", lidar_path=folder / lidar["file"], points=points,
        lidar2ego=check_matrix(_field(lidar, "lidar2ego", path, "lidar"), (4, 4), "lidar.lidar2ego", path),
        ego2global=check_matrix(_field(lidar, "ego2global", path, "lidar"), (4, 4), "lidar.ego2global", path),
        cameras=cameras,
        boxes=Boxes3D.create(
            centers=[b["center"] for b in boxes], sizes=[b["size_wlh"] for b in boxes], yaws=[b["yaw"] for b in boxes],
            velocities=[b.get("velocity", [np.nan, np.nan]) for b in boxes], labels=[CLASS_TO_ID[b["label"]] for b in boxes],
            num_lidar_pts=[b.get("num_lidar_pts", -1) for b in boxes]))
    cam_boxes = {name: [CameraBox(CLASS_TO_ID[b["label"]], np.array(b["bbox_xyxy"], float), np.array(b["center_2d"], float),
                                  float(b["depth"])) for b in bs]
                 for name, bs in meta.get("camera_boxes", {}).items()}
    return sample, cam_boxes
