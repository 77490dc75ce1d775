"""Rotated BEV IoU and NMS (rotated IoU or circle), vectorised numpy with a numba greedy pass.

The IoU of two convex quadrilaterals is computed for many pairs at once: the intersection polygon's
vertices are the corners of each box inside the other plus the edge-edge crossings (at most 24
candidates); they are ordered by angle about their centroid and the shoelace formula gives the area.
Only pairs whose circumscribed circles overlap are evaluated; all others have IoU 0.
"""
from __future__ import annotations

import numba
import numpy as np

from scenes.geometry import bev_corners

_EPS = 1e-9
_CHUNK = 65536


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """points [P, K, 2] inside the CCW convex polygons poly [P, 4, 2] (boundary included) -> [P, K]."""
    edges = np.roll(poly, -1, axis=1) - poly                                     # [P, 4, 2]
    rel = points[:, :, None, :] - poly[:, None, :, :]                            # [P, K, 4, 2]
    return np.all(_cross(edges[:, None], rel) >= -_EPS, axis=2)


def polygon_intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Areas of the intersections of CCW convex quadrilaterals a[i] and b[i] ([P, 4, 2] each) -> [P]."""
    out = np.empty(len(a))
    for s in range(0, len(a), _CHUNK):
        out[s:s + _CHUNK] = _intersection_chunk(a[s:s + _CHUNK], b[s:s + _CHUNK])
    return out


def _intersection_chunk(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    p = len(a)
    if p == 0:
        return np.zeros(0)
    ra = np.roll(a, -1, axis=1) - a                                              # [P, 4, 2] edges of a
    rb = np.roll(b, -1, axis=1) - b
    denom = _cross(ra[:, :, None], rb[:, None, :])                               # [P, 4, 4]
    qp = b[:, None, :, :] - a[:, :, None, :]                                     # [P, 4, 4, 2]
    safe = np.where(np.abs(denom) > _EPS, denom, 1.0)
    t = _cross(qp, rb[:, None, :, :]) / safe
    u = _cross(qp, ra[:, :, None, :]) / safe
    hit = (np.abs(denom) > _EPS) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    cross_pts = a[:, :, None, :] + t[..., None] * ra[:, :, None, :]              # [P, 4, 4, 2]
    pts = np.concatenate([a, b, cross_pts.reshape(p, 16, 2)], axis=1)           # [P, 24, 2]
    valid = np.concatenate([_inside(a, b), _inside(b, a), hit.reshape(p, 16)], axis=1)
    n = valid.sum(axis=1)
    centroid = (pts * valid[..., None]).sum(axis=1) / np.maximum(n, 1)[:, None]
    rel = pts - centroid[:, None, :]
    ang = np.where(valid, np.arctan2(rel[..., 1], rel[..., 0]), np.inf)
    order = np.argsort(ang, axis=1)
    sp = np.take_along_axis(pts, order[..., None], axis=1)
    sv = np.take_along_axis(valid, order, axis=1)
    sp = np.where(sv[..., None], sp, sp[:, :1, :])   # pad with the first vertex: zero-area edges
    nxt = np.roll(sp, -1, axis=1)
    area = 0.5 * np.abs(_cross(sp, nxt).sum(axis=1))
    return np.where(n >= 3, area, 0.0)


def _as_bev(centers, sizes, yaws):
    c = np.asarray(centers, np.float64)[:, :2]
    sz = np.asarray(sizes, np.float64)
    return c, sz, np.asarray(yaws, np.float64).reshape(-1)


def candidate_pairs(ca: np.ndarray, ra: np.ndarray, cb: np.ndarray, rb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) whose circles (centres ca/cb, radii ra/rb) overlap."""
    d2 = ((ca[:, None, :] - cb[None, :, :]) ** 2).sum(-1)
    return np.nonzero(d2 < (ra[:, None] + rb[None, :]) ** 2)


def bev_iou(centers_a, sizes_a, yaws_a, centers_b, sizes_b, yaws_b) -> np.ndarray:
    """[N, M] rotated BEV IoU. sizes are [w, l, ...] (wlh as Boxes3D holds them)."""
    inter, area_a, area_b = bev_intersections(centers_a, sizes_a, yaws_a, centers_b, sizes_b, yaws_b)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def bev_intersections(centers_a, sizes_a, yaws_a, centers_b, sizes_b, yaws_b):
    """[N, M] BEV intersection areas, and the [N] and [M] box areas."""
    ca, sa, ya = _as_bev(centers_a, sizes_a, yaws_a)
    cb, sb, yb = _as_bev(centers_b, sizes_b, yaws_b)
    inter = np.zeros((len(ca), len(cb)))
    if len(ca) and len(cb):
        i, j = candidate_pairs(ca, 0.5 * np.hypot(sa[:, 0], sa[:, 1]), cb, 0.5 * np.hypot(sb[:, 0], sb[:, 1]))
        if len(i):
            pa = bev_corners(np.c_[ca, np.zeros(len(ca))], np.c_[sa[:, :2], np.ones(len(ca))], ya)
            pb = bev_corners(np.c_[cb, np.zeros(len(cb))], np.c_[sb[:, :2], np.ones(len(cb))], yb)
            inter[i, j] = polygon_intersection_area(pa[i], pb[j])
    return inter, sa[:, 0] * sa[:, 1], sb[:, 0] * sb[:, 1]


@numba.njit(cache=True)
def _greedy(n, starts, nbrs):
    """Greedy suppression over score-sorted candidates; nbrs[starts[i]:starts[i+1]] are the later
    candidates that candidate i suppresses. Returns the kept positions."""
    suppressed = np.zeros(n, np.bool_)
    keep = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        if suppressed[i]:
            continue
        keep[k] = i
        k += 1
        for e in range(starts[i], starts[i + 1]):
            suppressed[nbrs[e]] = True
    return keep[:k]


def _greedy_from_pairs(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    later = j > i
    i, j = i[later], j[later]
    order = np.argsort(i, kind="stable")
    i, j = i[order], j[order]
    starts = np.searchsorted(i, np.arange(n + 1))
    return _greedy(n, starts.astype(np.int64), j.astype(np.int64))


def nms_rotated(centers, sizes, yaws, scores, iou_threshold: float, pre_max: int | None = None,
                post_max: int | None = None) -> np.ndarray:
    """Indices kept by greedy NMS on rotated BEV IoU (suppress when IoU > threshold), best first."""
    scores = np.asarray(scores, np.float64)
    order = np.argsort(-scores, kind="stable")[:pre_max]
    c, s, y = _as_bev(centers, sizes, yaws)
    c, s, y = c[order], s[order], y[order]
    iou = bev_iou(c, s, y, c, s, y)
    i, j = np.nonzero(iou > iou_threshold)
    return order[_greedy_from_pairs(len(order), i, j)][:post_max]


def nms_circle(centers, scores, radius2: float, pre_max: int | None = None, post_max: int | None = None) -> np.ndarray:
    """CenterPoint's circle NMS: suppress a lower-scored centre within squared distance <= radius2."""
    scores = np.asarray(scores, np.float64)
    order = np.argsort(-scores, kind="stable")[:pre_max]
    c = np.asarray(centers, np.float64)[order, :2]
    d2 = ((c[:, None, :] - c[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero(d2 <= radius2)
    return order[_greedy_from_pairs(len(order), i, j)][:post_max]
