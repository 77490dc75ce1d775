"""Sun shadows on the ground: every building, tree, distractor and object casts the shadow of its
box (or of a thin proxy for open shapes like bicycles and poles) onto the ground plane.

The static casters are drawn once per scene into a 0.2 m raster; moving objects are added per camera
timestamp. Shading samples it bilinearly (a soft edge) for ground-level hits and removes the sun term.
Shadows on other objects are not modelled (those are lit by their normals only).
"""
from __future__ import annotations

import cv2
import numpy as np

SHADOW_RES = 0.2
THIN = {"bicycle": 0.12, "motorcycle": 0.3, "pole": None, "sign": None, "bollard": None, "tree": None}


def caster(kind: str, size_wlh, z_center: float) -> list[tuple[float, float, float, float]]:
    """Boxes (length, width, z0, z1) in the object's frame that stand in for its shadow."""
    w, l, h = size_wlh
    z0, z1 = z_center - h / 2, z_center + h / 2
    if kind == "pedestrian":
        return [(0.3, 0.42, z0, z1)]
    if kind in ("bicycle", "motorcycle"):
        return [(l, THIN[kind], z0, z1)]
    if kind in ("pole", "sign", "bollard"):
        return [(min(w, 0.25), min(w, 0.25), z0, z1)]
    if kind == "tree":
        return [(0.3, 0.3, z0, z0 + 0.45 * h), (w * 0.8, w * 0.8, z0 + 0.45 * h, z1)]
    return [(l, w, z0, z1)]


class ShadowMap:
    def __init__(self, x0: float, y0: float, width_m: float, height_m: float, sun: np.ndarray):
        self.x0, self.y0 = x0, y0
        self.shape = (int(np.ceil(height_m / SHADOW_RES)), int(np.ceil(width_m / SHADOW_RES)))
        self.static = np.zeros(self.shape, np.uint8)
        s = np.asarray(sun, np.float64)
        self.shift = -s[:2] / max(s[2], 0.05)   # ground offset per metre of height

    def _poly(self, center, yaw, box) -> np.ndarray:
        length, width, z0, z1 = box
        c, s = np.cos(yaw), np.sin(yaw)
        local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
        foot = center[:2] + local @ np.array([[c, s], [-s, c]])
        pts = np.concatenate([foot + self.shift * max(z0, 0.0), foot + self.shift * z1])
        px = (pts - [self.x0, self.y0]) / SHADOW_RES
        return cv2.convexHull(np.round(px * 16).astype(np.int32))

    def draw(self, img: np.ndarray, kind: str, center, yaw: float, size_wlh) -> None:
        for box in caster(kind, size_wlh, center[2]):
            cv2.fillConvexPoly(img, self._poly(np.asarray(center, np.float64), yaw, box), 255, cv2.LINE_8, 4)

    def lit(self, img: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """[N] sunlit fraction in [0, 1] at ground points (bilinear, so the edges are soft)."""
        u = (xy[:, 0] - self.x0) / SHADOW_RES - 0.5
        v = (xy[:, 1] - self.y0) / SHADOW_RES - 0.5
        i0, j0 = np.floor(v).astype(np.int64), np.floor(u).astype(np.int64)
        a, b = (u - j0).astype(np.float32), (v - i0).astype(np.float32)
        h, w = self.shape
        i0c, i1c = np.clip(i0, 0, h - 1), np.clip(i0 + 1, 0, h - 1)
        j0c, j1c = np.clip(j0, 0, w - 1), np.clip(j0 + 1, 0, w - 1)
        f = img.astype(np.float32, copy=False) if img.dtype != np.uint8 else img
        s = ((f[i0c, j0c] * (1 - a) + f[i0c, j1c] * a) * (1 - b) + (f[i1c, j0c] * (1 - a) + f[i1c, j1c] * a) * b) / 255.0
        inside = (i0 >= 0) & (i0 < h - 1) & (j0 >= 0) & (j0 < w - 1)
        return np.where(inside, 1.0 - s, 1.0).astype(np.float32)
