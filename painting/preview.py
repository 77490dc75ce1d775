"""A picture of painted points: every camera image with the points it sees, coloured by argmax class.

numpy only: returns the RGB mosaic and where the captions go; ``scripts/paint_dataset.py --preview``
writes the captions and the PNG. Foreground points are drawn as squares in their class colour, seen
background points as small grey dots, unseen points not at all; far points first so near ones stay on top.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from scenes.layout import SCORE_CHANNELS
from scenes.geometry import project_points
from scenes.structures import Sample

LAYOUT = (("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"), ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"))
CLASS_COLOURS = np.array([
    [150, 150, 150],   # background
    [255, 158, 0],     # car
    [0, 90, 255],      # truck
    [255, 230, 0],     # bus
    [160, 60, 255],    # trailer
    [170, 110, 40],    # construction_vehicle
    [255, 0, 0],       # pedestrian
    [255, 0, 200],     # motorcycle
    [0, 255, 255],     # bicycle
    [120, 255, 0],     # traffic_cone
    [255, 255, 255],   # barrier
], np.uint8)
LEGEND_ROW_H = 22
LEGEND_ITEM_W = 190


def _rescale(img: np.ndarray, scale: float) -> np.ndarray:
    """Box-average down by an integer factor, or repeat pixels up by one."""
    if scale < 1:
        f = int(round(1 / scale))
        h, w = img.shape[0] // f * f, img.shape[1] // f * f
        return img[:h, :w].reshape(h // f, f, w // f, f, 3).mean(axis=(1, 3)).astype(np.uint8)
    k = int(round(scale))
    return np.repeat(np.repeat(img, k, axis=0), k, axis=1) if k > 1 else img.copy()


def _scale_for(width: int, target_width: int) -> float:
    if width >= target_width:
        return 1.0 / max(1, int(round(width / target_width)))
    return float(max(1, int(round(target_width / width))))


def draw_camera(image: np.ndarray, painted: np.ndarray, lidar2img: np.ndarray, min_depth: float = 1.0,
                target_width: int = 800, dot: int = 1) -> np.ndarray:
    """One camera's image (rescaled by an integer factor to about ``target_width``) with its painted points."""
    h, w = image.shape[:2]
    scale = _scale_for(w, target_width)
    canvas = _rescale(image, scale)
    ch, cw = canvas.shape[:2]
    scores = painted[:, 5:]
    seen = scores.sum(axis=1) > 0
    uv, depth, valid = project_points(painted[:, :3], lidar2img, w, h, min_depth)
    keep = np.flatnonzero(valid & seen)
    keep = keep[np.argsort(-depth[keep], kind="stable")]                 # far first
    cls = scores[keep].argmax(axis=1)
    px = np.floor((uv[keep] + 0.5) * scale).astype(np.int64)             # canvas pixel (col, row)
    for fg in (False, True):
        sel = (cls > 0) == fg
        r = dot if fg else 0
        cols, rows, colours = px[sel, 0], px[sel, 1], CLASS_COLOURS[cls[sel]]
        for dr in range(-r, r + 1):
            for dc in range(-r, r + 1):
                rr, cc = rows + dr, cols + dc
                ok = (rr >= 0) & (rr < ch) & (cc >= 0) & (cc < cw)
                canvas[rr[ok], cc[ok]] = colours[ok]
    return canvas


def render_preview(sample: Sample, painted: np.ndarray, images: Mapping[str, np.ndarray] | None = None,
                   min_depth: float = 1.0, target_width: int = 800) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """The 2 x 3 camera mosaic plus a legend strip; returns (RGB uint8 image, [(caption, x, y)])."""
    names = [n for row in LAYOUT for n in row if n in sample.cameras]
    names += [n for n in sample.cameras if n not in names]
    tiles = []
    for name in names:
        img = images[name] if images is not None else sample.cameras[name].image
        tiles.append(draw_camera(img, painted, sample.lidar2img(name), min_depth, target_width))
    th = max(t.shape[0] for t in tiles)
    tw = max(t.shape[1] for t in tiles)
    ncol = min(3, len(tiles))
    nrow = -(-len(tiles) // ncol)
    per_row = max(1, (ncol * tw) // LEGEND_ITEM_W)
    legend_rows = -(-len(SCORE_CHANNELS) // per_row)
    mosaic = np.zeros((nrow * th + legend_rows * LEGEND_ROW_H + 6, ncol * tw, 3), np.uint8)
    captions = []
    for k, (name, tile) in enumerate(zip(names, tiles)):
        r, c = divmod(k, ncol)
        mosaic[r * th:r * th + tile.shape[0], c * tw:c * tw + tile.shape[1]] = tile
        captions.append((name, c * tw + 6, r * th + 20))
    for k, name in enumerate(SCORE_CHANNELS):
        r, c = divmod(k, per_row)
        x0, y0 = c * LEGEND_ITEM_W + 6, nrow * th + r * LEGEND_ROW_H + 6
        mosaic[y0 + 3:y0 + 15, x0:x0 + 12] = CLASS_COLOURS[k]
        captions.append((name, x0 + 18, y0 + 14))
    return mosaic, captions
