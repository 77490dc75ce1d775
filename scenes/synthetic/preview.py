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
    ok = (u >= 0) & (u < size_px) & (v >= 0) & (v < size_px)
    shade = np.clip(60 + 40 * (p[ok, 2] + 2), 60, 255).astype(np.uint8)
    img[v[ok], u[ok]] = np.stack([shade, shade, shade], 1)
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
