"""CenterPoint training targets: Gaussian heatmaps and per-object regression targets, per task group.

Per box (CenterPoint's rule): its centre in feature cells is ``c = (xy - range_min) / voxel / stride``; the peak
is drawn at the integer cell ``floor(c)`` and the offset target is the fractional part ``c - floor(c)``;
the Gaussian radius is CornerNet's for the box's (l, w) in cells at ``min_overlap``, at least
``min_radius``. Regression targets, in :data:`det3d.config.REG_CHANNELS` order: offset (2), z (1),
log w, l, h (3), sin/cos yaw (2), vx, vy (2). A nan velocity is masked out of the loss.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from det3d.config import REG_CHANNELS, DetectorConfig
from scenes.structures import Boxes3D


@dataclass(frozen=True)
class TaskTargets:
    """One task of one sample. heatmap [C_t, H, W]; ind [M] flat cell y*W+x; mask [M] bool (slot used);
    cat [M] class index within the task; reg [M, 10]; reg_mask [M, 10] bool (False: nan velocity)."""

    heatmap: np.ndarray
    ind: np.ndarray
    mask: np.ndarray
    cat: np.ndarray
    reg: np.ndarray
    reg_mask: np.ndarray


def gaussian_radius(height, width, min_overlap: float = 0.1) -> np.ndarray:
    """CornerNet's radius for boxes of ``height`` x ``width`` cells (vectorised).

    The smallest of the three corner-shift cases of CornerNet (its released formula, including its
    ``(b + sqrt(b^2 - 4ac)) / 2`` form, which CenterPoint uses as is).
    """
    h, w = np.asarray(height, np.float64), np.asarray(width, np.float64)
    b1 = h + w
    c1 = w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + np.sqrt(b1 ** 2 - 4 * c1)) / 2
    b2 = 2 * (h + w)
    c2 = (1 - min_overlap) * w * h
    r2 = (b2 + np.sqrt(b2 ** 2 - 16 * c2)) / 2
    a3 = 4 * min_overlap
    b3 = -2 * min_overlap * (h + w)
    c3 = (min_overlap - 1) * w * h
    r3 = (b3 + np.sqrt(b3 ** 2 - 4 * a3 * c3)) / 2
    return np.minimum(np.minimum(r1, r2), r3)


@numba.njit(cache=True)
def _draw_gaussians(heatmap, cls, cx, cy, radius):
    """Element-wise max of each object's Gaussian (sigma = diameter / 6) into heatmap [C, H, W]."""
    _, hgt, wid = heatmap.shape
    eps = np.finfo(np.float64).eps
    for j in range(len(cls)):
        r = radius[j]
        sigma = (2 * r + 1) / 6.0
        for dy in range(-r, r + 1):
            y = cy[j] + dy
            if y < 0 or y >= hgt:
                continue
            for dx in range(-r, r + 1):
                x = cx[j] + dx
                if x < 0 or x >= wid:
                    continue
                g = np.exp(-(dx * dx + dy * dy) / (2 * sigma * sigma))
                if g < eps:  # CenterPoint zeroes values below eps * max (max = 1)
                    g = 0.0
                if g > heatmap[cls[j], y, x]:
                    heatmap[cls[j], y, x] = g


def box_cells(boxes: Boxes3D, cfg: DetectorConfig) -> np.ndarray:
    """[N, 2] continuous (x, y) feature-map coordinates of the box centres."""
    pr, vs, s = cfg.voxel.point_range, cfg.voxel.voxel_size, cfg.out_stride
    return np.stack([(boxes.centers[:, 0] - pr[0]) / (vs[0] * s), (boxes.centers[:, 1] - pr[1]) / (vs[1] * s)], axis=1)


def encode_targets(boxes: Boxes3D, cfg: DetectorConfig) -> list[TaskTargets]:
    """Targets for every task of one sample. Boxes whose peak cell falls outside the map are skipped."""
    hgt, wid = cfg.bev_shape
    vs, s = cfg.voxel.voxel_size, cfg.out_stride
    m = cfg.head.max_objects
    cells = box_cells(boxes, cfg)
    ci = np.floor(cells).astype(np.int64)
    on_map = (ci[:, 0] >= 0) & (ci[:, 0] < wid) & (ci[:, 1] >= 0) & (ci[:, 1] < hgt)
    w_cells = boxes.sizes[:, 0] / (vs[0] * s)
    l_cells = boxes.sizes[:, 1] / (vs[1] * s)
    radius = np.maximum(cfg.head.min_radius, gaussian_radius(l_cells, w_cells, cfg.head.min_overlap).astype(np.int64))
    reg = np.concatenate([
        cells - ci, boxes.centers[:, 2:3], np.log(boxes.sizes),
        np.sin(boxes.yaws)[:, None], np.cos(boxes.yaws)[:, None], boxes.velocities], axis=1)   # [N, 10]
    reg_mask = np.ones_like(reg, dtype=bool)
    reg_mask[:, 8:10] = np.isfinite(boxes.velocities).all(axis=1)[:, None]
    reg = np.where(reg_mask, reg, 0.0)
    out = []
    for labels in cfg.head.task_labels:
        sel = np.flatnonzero(on_map & np.isin(boxes.labels, labels))[:m]
        lut = np.zeros(int(max(labels)) + 1, np.int64)
        lut[list(labels)] = np.arange(len(labels))
        cat = lut[boxes.labels[sel]]
        hm = np.zeros((len(labels), hgt, wid), np.float32)
        _draw_gaussians(hm, cat.astype(np.int64), ci[sel, 0], ci[sel, 1], radius[sel])
        t = TaskTargets(heatmap=hm, ind=np.zeros(m, np.int64), mask=np.zeros(m, bool), cat=np.zeros(m, np.int64),
                        reg=np.zeros((m, REG_CHANNELS), np.float32), reg_mask=np.zeros((m, REG_CHANNELS), bool))
        k = len(sel)
        t.ind[:k] = ci[sel, 1] * wid + ci[sel, 0]
        t.mask[:k] = True
        t.cat[:k] = cat
        t.reg[:k] = reg[sel]
        t.reg_mask[:k] = reg_mask[sel]
        out.append(t)
    return out
