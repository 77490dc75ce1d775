"""The paint op: every LiDAR point gets the class scores of the pixel it lands on, in every camera.

Output (docs/CONVENTIONS.md, "Points"): float32 [N, PAINTED_DIMS] (scenes.layout) = the raw channels, then [background, car, ..., barrier].
A point is *seen* by a camera when its camera depth exceeds ``min_depth`` (no point behind or at a camera is
ever painted), its pixel floor(uv + 0.5) lies inside the image, its map pixel's scores are valid, and (with
the occlusion filter on) the camera's dilated z-buffer has no much nearer surface at that pixel, and (where the
view has a depth window) its depth lies inside its map pixel's window. Each seen
camera's scores are renormalised to sum to 1; the cameras that see a point are combined by the policy:

- ``max_foreground`` (default): the camera with the highest foreground confidence 1 - background wins;
  equal backgrounds are resolved by the class scores (higher first, in channel order), never by camera
  order. Keeps one camera's confident answer instead of blurring two views of an overlap.
- ``mean``: the mean of the seeing cameras' rows (summed in the same value order, so order-independent).
- ``elementwise_max``: the per-channel maximum over the cameras, renormalised (MVP's rule).

Points no camera sees get all zeros, background included. Sweeps: see ``painting.views`` — every point,
keyframe or sweep, is painted with the sample's keyframe camera images (docs/PAINTING.md gives the error
this makes for moving objects).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numba as nb
import numpy as np

from painting import kernels
from painting.config import POLICIES, DEFAULT_POLICY, OcclusionConfig, PaintConfig
from painting.views import CameraView
from scenes.layout import PAINTED_DIMS, RAW_DIMS
from scenes.errors import DataError

MAX_CAMERAS = 32   # the seen_by bit masks are uint32


@dataclass(frozen=True, eq=False)
class PaintResult:
    """painted [N, PAINTED_DIMS] float32; seen_by / occluded_by / gated_by [N] uint32: bit v set when ``views[v]``
    painted the point / refused it as occluded / refused it as outside its depth window; cameras: the view names
    in bit order."""

    painted: np.ndarray
    seen_by: np.ndarray
    occluded_by: np.ndarray
    cameras: tuple[str, ...]
    gated_by: np.ndarray


def _flat_map(scores: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int]]:
    """A 1-D view over a score map's memory (no copy for any positive-stride layout) + element strides."""
    if scores.dtype == np.float64:
        scores = scores.astype(np.float32)
    if any(s <= 0 for s in scores.strides):
        scores = np.ascontiguousarray(scores)
    item = scores.itemsize
    if any(s % item for s in scores.strides):
        scores = np.ascontiguousarray(scores)
    strides = tuple(s // item for s in scores.strides)
    extent = sum((n - 1) * s for n, s in zip(scores.shape, strides)) + 1
    flat = np.lib.stride_tricks.as_strided(scores, shape=(extent,), strides=(item,), writeable=False)
    if flat.dtype == np.float16:
        flat = flat.view(np.uint16)
    return flat, strides  # type: ignore[return-value]


def frustum_planes(p34: np.ndarray, width: int, height: int, min_depth: float) -> np.ndarray:
    """[5, 4] half-spaces (n . [x, y, z, 1] > 0 inside) whose intersection is exactly the in-view set of
    ``_project_chunk``: depth > min_depth, u + 0.5 >= 0, u + 0.5 < W, v + 0.5 >= 0, v + 0.5 < H (times depth)."""
    p = np.asarray(p34, np.float64)
    x, y, d = p[0], p[1], p[2]
    return np.stack([d - np.array([0, 0, 0, min_depth]), x + 0.5 * d, (width - 0.5) * d - x,
                     y + 0.5 * d, (height - 0.5) * d - y])


def _check_points(points: np.ndarray) -> np.ndarray:
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] < RAW_DIMS:
        raise DataError(None, "points", f"expected [N, {RAW_DIMS}] points, got {getattr(points, 'shape', type(points))}")
    # No copy for the reader's float32 [N, RAW_DIMS]; no finiteness scan either: the kernels never paint a
    # point with a NaN/inf coordinate (its depth or pixel test fails), so it simply stays unseen.
    return np.ascontiguousarray(points[:, :RAW_DIMS], dtype=np.float32)


@dataclass(frozen=True, eq=False)
class _KernelCameras:
    """The views packed as the kernels' flat arrays (see ``kernels.paint_kernel``)."""

    mats: np.ndarray       # [V, 12] float32
    planes: np.ndarray     # [V, 5, 4] float64
    bounds: np.ndarray     # [V, 2] float32
    mscale: np.ndarray     # [V, 2] float32
    mshape: np.ndarray     # [V, 2] int64
    mstride: np.ndarray    # [V, 3] int64
    flats: tuple           # the 1-D map buffers: holding them keeps map_addr valid
    map_addr: np.ndarray   # [V] int64
    map_len: np.ndarray    # [V] int64
    map_half: np.ndarray   # [V] bool: float16 bits (else float32)
    windows: tuple         # the depth windows (None where a view has none): holding them keeps win_addr valid
    win_addr: np.ndarray   # [V] int64, 0 for no window

    @staticmethod
    def pack(views: Sequence[CameraView], min_depth: float) -> "_KernelCameras":
        nv = len(views)
        mats = np.zeros((nv, 12), np.float32)
        planes = np.zeros((nv, 5, 4), np.float64)
        mstride = np.zeros((nv, 3), np.int64)
        flats = []
        for v, view in enumerate(views):
            mats[v] = view.lidar2img[:3, :4].reshape(12)
            # from the float32 matrix the kernel uses, so that culling agrees with the exact test
            planes[v] = frustum_planes(mats[v].reshape(3, 4), view.width, view.height, min_depth)
            flat, mstride[v] = _flat_map(view.scores)
            flats.append(flat)
        return _KernelCameras(
            mats, planes, np.array([(v.width, v.height) for v in views], np.float32).reshape(nv, 2),
            np.array([v.map_scale for v in views], np.float32).reshape(nv, 2),
            np.array([v.scores.shape[1:] for v in views], np.int64).reshape(nv, 2), mstride, tuple(flats),
            np.array([f.ctypes.data for f in flats], np.int64), np.array([len(f) for f in flats], np.int64),
            np.array([f.dtype == np.uint16 for f in flats], np.bool_), tuple(v.depth_window for v in views),
            np.array([0 if v.depth_window is None else v.depth_window.ctypes.data for v in views] or [0], np.int64))


def focal_length_px(lidar2img: np.ndarray) -> float:
    """Mean focal length in pixels of K @ [R | t] (zero skew): K K^T = M M^T for M = lidar2img[:3, :3]."""
    m = np.asarray(lidar2img, np.float64)[:3, :3]
    a = m @ m.T
    a = a / a[2, 2]
    cx, cy = a[0, 2], a[1, 2]
    return float(0.5 * (np.sqrt(max(a[0, 0] - cx * cx, 0.0)) + np.sqrt(max(a[1, 1] - cy * cy, 0.0))))


def zbuffer_cells(views: Sequence[CameraView], occ: OcclusionConfig) -> np.ndarray:
    """[V] z-buffer cell size in pixels per camera: ``occ.cell_deg`` through the camera's focal length."""
    return np.array([max(1, int(round(np.radians(occ.cell_deg) * focal_length_px(v.lidar2img)))) for v in views],
                    np.int64)


@dataclass(frozen=True, eq=False)
class _ZBuffers:
    """The dilated z-buffers (flat, camera v at zoff[v], zgw[v] cells wide) and the pixel -> cell tables."""

    zbuf: np.ndarray
    zoff: np.ndarray
    zgw: np.ndarray
    ccol: np.ndarray   # cell column of each pixel column, cameras concatenated (camera v at coff[v])
    crow: np.ndarray
    coff: np.ndarray
    roff: np.ndarray


def _zbuffers(pts: np.ndarray, cams: _KernelCameras, views: Sequence[CameraView], occ: OcclusionConfig,
              md: np.float32) -> _ZBuffers:
    """Build and dilate the per-camera z-buffers; 1-element dummies when the filter is off."""
    nv = len(views)
    z = np.zeros(max(nv, 1), np.int64)
    if not (occ.enabled and nv):
        return _ZBuffers(np.zeros(1, np.float32), z, z, np.zeros(1, np.int64), np.zeros(1, np.int64), z, z)
    cell = zbuffer_cells(views, occ)
    zgw = np.array([-(-v.width // c) for v, c in zip(views, cell)], np.int64)
    zgh = np.array([-(-v.height // c) for v, c in zip(views, cell)], np.int64)
    zoff = np.concatenate([[0], np.cumsum(zgw * zgh)[:-1]]).astype(np.int64)
    ccol = np.concatenate([np.arange(v.width) // c for v, c in zip(views, cell)]).astype(np.int64)
    crow = np.concatenate([np.arange(v.height) // c for v, c in zip(views, cell)]).astype(np.int64)
    coff = np.concatenate([[0], np.cumsum([v.width for v in views])[:-1]]).astype(np.int64)
    roff = np.concatenate([[0], np.cumsum([v.height for v in views])[:-1]]).astype(np.int64)
    threads = nb.get_num_threads()
    raw = np.full((threads, int((zgw * zgh).sum())), kernels.BIG, np.float32)
    kernels.zbuffer_kernel(pts, cams.mats, cams.planes, cams.bounds, md, zoff, zgw, ccol, crow, coff, roff, threads,
                           raw)
    zbuf = np.empty(raw.shape[1], np.float32)
    kernels.min_filter_kernel(raw, zoff, zgw, zgh, int(occ.window_x), int(occ.window_y), zbuf)
    return _ZBuffers(zbuf, zoff, zgw, ccol, crow, coff, roff)


def _check_out(out: np.ndarray | None, n: int) -> np.ndarray:
    if out is None:
        return np.empty((n, PAINTED_DIMS), np.float32)
    if out.shape != (n, PAINTED_DIMS) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise DataError(None, "out", f"expected a C-contiguous float32 [{n}, {PAINTED_DIMS}] buffer, got "
                                     f"{out.dtype} {out.shape}")
    return out


def paint_detailed(points: np.ndarray, views: Sequence[CameraView], policy: str = DEFAULT_POLICY,
                   occlusion: OcclusionConfig | bool | None = None, min_depth: float = 1.0,
                   out: np.ndarray | None = None) -> PaintResult:
    """``paint`` plus which camera painted (or refused) each point."""
    if policy not in POLICIES:
        raise DataError(None, "policy", f"unknown policy {policy!r}; choose one of {list(POLICIES)}")
    occ = OcclusionConfig(enabled=True) if occlusion is True else (occlusion or OcclusionConfig())
    pts = _check_points(points)
    views = list(views)
    if len(views) > MAX_CAMERAS:
        raise DataError(None, "views", f"at most {MAX_CAMERAS} cameras, got {len(views)}")
    nv, n = len(views), len(pts)
    md = np.float32(min_depth)
    cams = _KernelCameras.pack(views, min_depth)
    zb = _zbuffers(pts, cams, views, occ, md)
    out = _check_out(out, n)
    seen = np.empty(n, np.uint32)
    occluded = np.empty(n, np.uint32)
    gated = np.empty(n, np.uint32)
    bad = np.zeros(max(nv, 1), np.uint8)
    kernels.paint_kernel(pts, cams.mats, cams.planes, cams.bounds, cams.mscale, cams.mshape, cams.mstride,
                         cams.map_addr, cams.map_len, cams.map_half, md, POLICIES.index(policy), bool(occ.enabled),
                         zb.zbuf, zb.zoff, zb.zgw, zb.ccol, zb.crow, zb.coff, zb.roff, np.float32(occ.rel_tol),
                         np.float32(occ.abs_tol), cams.win_addr, nb.get_num_threads(), out, seen, occluded, gated, bad)
    if bad[:nv].any():
        names = [views[v].name for v in np.flatnonzero(bad[:nv])]
        raise DataError(None, f"scores[{', '.join(names)}]",
                        "score map holds pixels that are negative, NaN/inf or sum to <= 0 where points land")
    return PaintResult(out, seen, occluded, tuple(v.name for v in views), gated)


def paint(points: np.ndarray, views: Sequence[CameraView], policy: str = DEFAULT_POLICY,
          occlusion: OcclusionConfig | bool | None = None, min_depth: float = 1.0,
          out: np.ndarray | None = None) -> np.ndarray:
    """Painted points float32 [N, PAINTED_DIMS] (module docstring). ``occlusion``: an ``OcclusionConfig``, True for
    the default filter, or None/False for none. ``out``: an optional float32 [N, PAINTED_DIMS] buffer to fill (a
    reused buffer saves the page faults of a fresh 22 MB array on a 10-sweep cloud)."""
    return paint_detailed(points, views, policy, occlusion, min_depth, out).painted


def paint_with_config(points: np.ndarray, views: Sequence[CameraView], config: PaintConfig) -> PaintResult:
    return paint_detailed(points, views, config.policy, config.occlusion, config.min_depth)


def set_threads(n: int | None) -> int:
    """Limit numba's threads (e.g. per worker process); returns the number in use.

    numba runs these kernels on its own workqueue threads, not OpenMP (painting.kernels), so the count
    does not reach torch's in a process that runs both."""
    if n is not None:
        nb.set_num_threads(max(1, min(int(n), nb.config.NUMBA_NUM_THREADS)))
    return nb.get_num_threads()
