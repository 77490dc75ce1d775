"""A straightforward numpy reference of the paint op: the oracle the numba kernels are checked against.

Per camera it projects every point, masks, gathers the map pixels and normalises, with full-size temporaries
and the same float32 operations in the same order as :func:`painting.paint.paint`, so the two agree bit for
bit. ``tests/painting/test_paint_properties.py`` checks that on random rigs and clouds and
``scripts/bench_painting.py`` times both. It is written for clarity, not speed; nothing else should call it.
:func:`reference_decode` is the same for the painted store's sample decoder (``painting.store.decode_painted``).
"""
from __future__ import annotations

import numpy as np

from painting.config import OcclusionConfig
from painting.paint import zbuffer_cells
from painting.store import POINT_DTYPE
from painting.views import CameraView
from scenes.layout import NUM_SCORE_CHANNELS, PAINTED_DIMS, RAW_DIMS, SCORES_START

__all__ = ["reference_decode", "reference_paint"]

F32 = np.float32


def _lex_better(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[M, NUM_SCORE_CHANNELS] rows: a ranks before b (lower background, then higher class scores in channel order)."""
    res = np.zeros(len(a), bool)
    for c in range(a.shape[1] - 1, 0, -1):
        res = (a[:, c] > b[:, c]) | ((a[:, c] == b[:, c]) & res)
    return (a[:, 0] < b[:, 0]) | ((a[:, 0] == b[:, 0]) & res)


def reference_paint(points: np.ndarray, views: list[CameraView], policy: str = "max_foreground",
                    occlusion: OcclusionConfig | None = None, min_depth: float = 1.0) -> np.ndarray:
    """Per camera: project all points, mask, gather the map pixels, normalise; then combine the cameras.

    Plain numpy with full-size temporaries, written for clarity. ``mean`` sums in camera order: it equals the
    kernel's rank-order sum exactly where at most two cameras see a point (true for the nuScenes rig).
    """
    n = len(points)
    x, y, z = (points[:, k].astype(F32) for k in range(3))
    md = F32(min_depth)
    per_cam = []
    for view in views:
        m = view.lidar2img[:3, :4].astype(F32)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            d = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3]
            inv = F32(1.0) / d
            uh = (m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3]) * inv + F32(0.5)
            wh = (m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3]) * inv + F32(0.5)
            fu, fw = np.floor(uh), np.floor(wh)
            ok = (d > md) & (fu >= 0) & (fu < F32(view.width)) & (fw >= 0) & (fw < F32(view.height))
        idx = np.flatnonzero(ok)
        if occlusion is not None and occlusion.enabled:
            idx = idx[~_occluded(d[idx], fu[idx], fw[idx], view, occlusion)]
        sx, sy = (F32(s) for s in view.map_scale)
        h, w = view.scores.shape[1:]
        mc = np.minimum(np.floor(uh[idx] * sx).astype(np.int64), w - 1)
        mr = np.minimum(np.floor(wh[idx] * sy).astype(np.int64), h - 1)
        if view.depth_window is not None:   # refused outside [near, far] of its map pixel
            inside = (d[idx] >= view.depth_window[0, mr, mc]) & (d[idx] <= view.depth_window[1, mr, mc])
            idx, mc, mr = idx[inside], mc[inside], mr[inside]
        g = view.scores[:, mr, mc].T.astype(F32)                       # [M, NUM_SCORE_CHANNELS]
        s = g[:, 0].copy()
        for c in range(1, g.shape[1]):
            s = s + g[:, c]
        good = (g >= 0).all(axis=1) & (s > 0) & np.isfinite(s)
        per_cam.append((idx[good], g[good] * (F32(1.0) / s[good])[:, None]))
    out = np.zeros((n, PAINTED_DIMS), F32)
    out[:, :SCORES_START] = points[:, :RAW_DIMS]
    count = np.zeros(n, np.int64)
    for idx, _ in per_cam:
        count[idx] += 1
    acc = np.zeros((n, NUM_SCORE_CHANNELS), F32)
    have = np.zeros(n, bool)
    for idx, rows in per_cam:
        if policy == "max_foreground":
            take = ~have[idx] | _lex_better(rows, acc[idx])
            acc[idx[take]] = rows[take]
        elif policy == "mean":
            acc[idx] = np.where(have[idx, None], acc[idx] + rows, rows)
        else:
            acc[idx] = np.where(have[idx, None], np.maximum(acc[idx], rows), rows)
        have[idx] = True
    multi = count > 1
    if policy == "mean":
        acc[multi] = acc[multi] / count[multi, None].astype(F32)
    elif policy == "elementwise_max":
        s = acc[multi, 0].copy()
        for c in range(1, NUM_SCORE_CHANNELS):
            s = s + acc[multi, c]
        acc[multi] = acc[multi] * (F32(1.0) / s)[:, None]
    out[:, SCORES_START:] = acc
    return out


def _occluded(d, fu, fw, view: CameraView, occ: OcclusionConfig) -> np.ndarray:
    """The z-buffer test for the in-view points of one camera (np.minimum.at + a shifted-window min)."""
    cell = int(zbuffer_cells([view], occ)[0])
    gw, gh = -(-view.width // cell), -(-view.height // cell)
    ci = (fw.astype(np.int64) // cell) * gw + fu.astype(np.int64) // cell
    zb = np.full(gw * gh, F32(3.0e38), F32)
    np.minimum.at(zb, ci, d)
    zb = zb.reshape(gh, gw)
    rx, ry = occ.window_x, occ.window_y
    pad = np.pad(zb, ((0, 0), (rx, rx)), constant_values=F32(3.0e38))
    zb = np.min([pad[:, k:k + gw] for k in range(2 * rx + 1)], axis=0)
    pad = np.pad(zb, ((ry, ry), (0, 0)), constant_values=F32(3.0e38))
    zb = np.min([pad[k:k + gh] for k in range(2 * ry + 1)], axis=0).reshape(-1)
    return d > zb[ci] * (F32(1.0) + F32(occ.rel_tol)) + F32(occ.abs_tol)


def reference_encode(painted: np.ndarray) -> np.ndarray:
    """float32 [N, PAINTED_DIMS] painted points -> a store sample's records (``painting.store.POINT_DTYPE``)
    with numpy: field copies, the scores cast to float16. ``encode_painted``'s records must equal it bit for
    bit wherever no score is NaN."""
    rec = np.empty(len(painted), POINT_DTYPE)
    rec["xyz"], rec["intensity"], rec["time_lag"] = painted[:, :3], painted[:, 3], painted[:, 4]
    with np.errstate(over="ignore"):   # beyond float16's range is inf, as in the kernel
        rec["scores"] = painted[:, SCORES_START:]
    return rec


def reference_decode(rec: np.ndarray) -> np.ndarray:
    """A store sample's records (``painting.store.POINT_DTYPE``) -> float32 [N, PAINTED_DIMS] with numpy:
    field copies, the float16 scores widened, then divided by their row sum (numpy's) where it is > 0.
    ``decode_painted`` must equal it bit for bit."""
    out = np.empty((len(rec), PAINTED_DIMS), F32)
    out[:, :3], out[:, 3], out[:, 4] = rec["xyz"], rec["intensity"], rec["time_lag"]
    scores = out[:, SCORES_START:]
    scores[:] = rec["scores"]
    total = scores.sum(axis=1)
    seen = total > 0
    scores[seen] /= total[seen, None]
    return out
