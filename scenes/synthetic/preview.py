"""A picture of one sample, read back through the data layer: the six cameras with the keyframe LiDAR
projected (coloured by depth) and the ground-truth masks outlined, and a bird's-eye view of the merged
sweeps with the annotation boxes.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scenes.fileio import atomic_write_bytes
from scenes.geometry import project_points
from scenes.masks import MaskIndex, masks_path
from scenes.reader import NuScenesReader

LAYOUT = (("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"), ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"))
CLASS_BGR = [(60, 180, 255), (0, 100, 255), (0, 220, 220), (180, 120, 0), (0, 200, 120), (255, 60, 60),
             (255, 0, 200), (200, 0, 255), (0, 140, 255), (80, 80, 220)]


def _depth_bgr(depth: np.ndarray, far: float = 60.0) -> np.ndarray:
    v = np.clip(depth / far, 0, 1)
    lut = cv2.applyColorMap((255 * (1 - v)).astype(np.uint8)[:, None], cv2.COLORMAP_JET)[:, 0]
    return lut


def camera_panel(sample, name: str, masks: MaskIndex | None, key_points: np.ndarray) -> np.ndarray:
    cam = sample.cameras[name]
    img = cv2.cvtColor(cam.image, cv2.COLOR_RGB2BGR)
    uv, depth, valid = project_points(key_points[:, :3], sample.lidar2img(name), cam.width, cam.height, min_depth=1.0)
    pix = np.floor(uv[valid] + 0.5).astype(int)
    img[pix[:, 1], pix[:, 0]] = _depth_bgr(depth[valid])
    if masks is not None and cam.token in masks:
        for m in masks.for_image(cam.token):
            contours, _ = cv2.findContours(m.decode().astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(img, contours, -1, CLASS_BGR[m.label], 1)
    cv2.putText(img, name, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def bev_panel(sample, size_px: int, extent_m: float = 60.0) -> np.ndarray:
    img = np.zeros((size_px, size_px, 3), np.uint8)
    s = size_px / (2 * extent_m)
    p = sample.points
    u = ((p[:, 0] + extent_m) * s).astype(int)
    v = ((extent_m - p[:, 1]) * s).astype(int)
    for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):  # 2x2 dots, coloured by height above the ground
        ok = (u + du >= 0) & (u + du < size_px) & (v + dv >= 0) & (v + dv < size_px)
        z = np.clip((p[ok, 2] + 1.84) / 4.0, 0, 1)
        img[v[ok] + dv, u[ok] + du] = cv2.applyColorMap((80 + 175 * z).astype(np.uint8)[:, None], cv2.COLORMAP_VIRIDIS)[:, 0]
    b = sample.boxes
    for poly, lab in zip(b.bev_polygons(), b.labels):
        q = np.stack([(poly[:, 0] + extent_m) * s, (extent_m - poly[:, 1]) * s], 1).astype(np.int32)
        cv2.polylines(img, [q], True, CLASS_BGR[int(lab)], 1, cv2.LINE_AA)
        cv2.line(img, tuple(q[0]), tuple(q[1]), (255, 255, 255), 1)  # front edge
    cv2.putText(img, f"BEV +-{extent_m:.0f} m, {len(p)} pts, {len(b.labels)} boxes", (4, 14),
                cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_preview(dataroot: str | Path, version: str, out_png: str | Path, sample_index: int = 0,
                  split: str | None = None) -> Path:
    reader = NuScenesReader(dataroot, version, split=split, nsweeps=10)
    sample = reader[sample_index]
    key = NuScenesReader(dataroot, version, split=split, nsweeps=1)[sample_index].points
    mp = masks_path(dataroot, version)
    masks = MaskIndex(mp) if mp.is_file() else None
    rows = [np.concatenate([camera_panel(sample, n, masks, key) for n in row], axis=1) for row in LAYOUT]
    grid = np.concatenate(rows, axis=0)
    bev = bev_panel(sample, grid.shape[0])
    out = np.concatenate([grid, bev], axis=1)
    out_png = Path(out_png)
    atomic_write_bytes(out_png, cv2.imencode(".png", out)[1].tobytes())
    return out_png


CATALOGUE_ROWS = (("car", "truck", "bus", "trailer", "construction_vehicle"),
                  ("pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier", "pedestrian", "bicycle"),
                  ("pole", "sign", "bollard", "bin", "container", "low_wall", "container"))


def _catalogue_row(kinds, rng, width):
    from scenes.rig import nuscenes_rig
    from scenes.synthetic.camera import Camera
    from scenes.synthetic.catalogue import MEAN_LWH, make_distractor, make_object
    from scenes.synthetic.config import CameraConfig
    from scenes.synthetic.layout import GroundRaster
    from scenes.synthetic.materials import MAT
    from scenes.synthetic.mesh import MeshAccumulator, RayWorld
    from scenes.synthetic.shading import Lighting
    acc = MeshAccumulator()
    f0 = acc.add_frame((0, 0, 0), 0.0, (1, 1, 1))
    acc.add(np.array([[-500, -500, 0], [500, -500, 0], [500, 500, 0], [-500, 500, 0]], float),
            np.array([[0, 1, 2], [0, 2, 3]]), np.full(2, MAT["sidewalk"], np.int16), (0, 0, 0), 0.0, -1, f0)
    x, top = 0.0, 1.0
    for k, kind in enumerate(kinds):
        if kind in MEAN_LWH:
            m = make_object(rng, kind, rider=kind in ("bicycle", "motorcycle") and k < 4)
        else:
            m = make_distractor(rng, kind)
        length = m.size[0] if kind == "barrier" else m.size[1]
        x += max(length, 0.6) / 2 + 0.6
        yaw = np.pi / 2 if kind == "barrier" else 0.0
        pos = (x, 0.0, m.size[2] / 2)
        fr = acc.add_frame(pos, yaw, m.size, m.colors, 31 * k + 3)
        acc.add(m.vertices, m.triangles, m.materials, pos, yaw, k, fr)
        x += max(length, 0.6) / 2
        top = max(top, m.size[2])
    world = RayWorld(acc.build(), MeshAccumulator().build())
    cfg = CameraConfig(width=width, height=width * 9 // 16, noise_sigma=0.0, shot_noise=0.0, exposure_jitter=0.0)
    calib = nuscenes_rig(cfg.width, cfg.height).cameras["CAM_FRONT"]
    cam = Camera(calib, cfg)
    half_fov = np.arctan(cfg.width / 2 / calib.intrinsic[0, 0])
    dist = 0.55 * (x + 1.0) / np.tan(half_fov)
    eye = np.array([x / 2, -dist, 0.6 * top + 0.5])
    fwd = np.array([0.0, dist, 0.4 * top - eye[2]])
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    cam2world = np.eye(4)
    cam2world[:3, :3] = np.stack([right, np.cross(fwd, right), fwd], axis=1)
    cam2world[:3, 3] = eye
    sun = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    light = Lighting(sun, np.array([1.0, 0.95, 0.85]), np.array([0.36, 0.42, 0.52]), np.array([0.25, 0.42, 0.75]),
                     np.array([0.72, 0.80, 0.90]), 1e4)
    ground = GroundRaster(np.full((1, 1), MAT["sidewalk"], np.uint8), -1e6, -1e6, 1.0)
    img = cam.render(world, cam2world, light, ground, rng).image
    h = img.shape[0]
    return cv2.cvtColor(img[int(0.3 * h):int(0.75 * h)], cv2.COLOR_RGB2BGR)


def write_catalogue(out_png: str | Path, seed: int = 0, width: int = 1600) -> Path:
    """Every class (top two rows) and distractor (bottom row) side by side, rendered like a camera sees
    them: the appearance cues that separate the classes that are confusable in sparse LiDAR."""
    rng = np.random.default_rng(seed)
    img = np.concatenate([_catalogue_row(r, rng, width) for r in CATALOGUE_ROWS], axis=0)
    atomic_write_bytes(Path(out_png), cv2.imencode(".png", img)[1].tobytes())
    return Path(out_png)
