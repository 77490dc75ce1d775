"""PLA: LiDAR point-wise label assignment for one camera image (LWSIS), numpy only.

Input is a camera's projected keyframe LiDAR points (pixel uv, depth, 3D position) and, per instance,
which points lie in its 3D box and its 2D box (the rectangle enclosing the projected 3D box corners).
The steps follow LWSIS:

1. keep points with depth > min_depth that fall inside the image;
2. depth-guided refinement: remove far points that show through a nearer object (the LiDAR sits higher
   than the cameras, so points behind an object project onto it);
3. label per instance: 1 inside its 3D box, 0 outside the 3D box but inside its 2D box, -1 otherwise;
4. balanced sampling of ``store_points`` points per instance (half positive, half negative);
5. GCR graph nodes: up to 100 refined inside + 100 outside points per instance.

Step 5 of the paper (label propagation by feature similarity) needs the backbone, so it runs in the model:
see :func:`seg2d.pla_loss.propagate_labels`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .config import PLAConfig

__all__ = ["PLALabels", "assign_labels", "in_box_matrix", "pixel_index", "pla_labels", "refine_points",
           "sample_balanced", "sample_gcr_nodes", "scaled_window", "visible_points"]


def visible_points(uv: np.ndarray, depth: np.ndarray, image_hw: tuple[int, int], min_depth: float = 1.0) -> np.ndarray:
    """[N] bool: depth > min_depth and the pixel floor(uv + 0.5) lies in the image (scenes.geometry's test)."""
    h, w = image_hw
    pix = pixel_index(uv)
    return (depth > min_depth) & (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h)


def pixel_index(uv: np.ndarray) -> np.ndarray:
    """[N, 2] (u, v) -> integer (col, row): pixel centres are at integer coordinates (OpenCV, as scenes)."""
    return np.floor(np.asarray(uv) + 0.5).astype(np.int64)


def scaled_window(cfg: PLAConfig, height: int) -> tuple[int, int, int, int]:
    """(window, step_u, step_v, top_skip) scaled from cfg.ref_height rows to ``height`` rows."""
    s = height / cfg.ref_height
    return (max(2, round(cfg.window * s)), max(1, round(cfg.step_u * s)), max(1, round(cfg.step_v * s)),
            round(cfg.top_skip * s))


def refine_points(
    uv: np.ndarray,
    depth: np.ndarray,
    image_hw: tuple[int, int],
    window: int = 30,
    step_u: int = 10,
    step_v: int = 5,
    top_skip: int = 200,
    depth_ratio: float = 0.25,
) -> np.ndarray:
    """Depth-guided refinement by sliding window; returns [N] bool, True for points kept.

    Windows of window x window pixels start at rows top_skip, top_skip + step_v, ... and columns 0, step_u,
    ...; like the released code, a window must end at least one pixel before the image border. In a window
    with at least two points, a point is *near* if (d - d_min) / d_min < depth_ratio, else *far*. A far
    point whose column lies within the near points' column range widened by window / 2 on both sides is
    noise. Windows whose nearest point sits on their bottom row are skipped (released code: such a minimum
    is usually ground entering the window, not an occluder). A point is removed when any window calls it
    noise.

    **Ours:** every window judges the original depths, so the result does not depend on the visiting
    order; the released code removes points from the depth image as it slides, which can change the
    minimum of a later window.
    """
    h, w = image_hw
    n = len(depth)
    n_rows = max(0, -(-(h - window - 1 - top_skip) // step_v))
    n_cols = max(0, -(-(w - window - 1) // step_u))
    if n < 2 or n_rows == 0 or n_cols == 0:
        return np.ones(n, dtype=bool)
    pix = pixel_index(uv)
    return _refine_kernel(np.ascontiguousarray(pix[:, 0]), np.ascontiguousarray(pix[:, 1]),
                          np.ascontiguousarray(depth, dtype=np.float64), n_rows, n_cols, int(window), int(step_u),
                          int(step_v), int(top_skip), float(depth_ratio))


@numba.njit(cache=True, error_model="numpy")   # numpy's x / 0 (inf or nan), as the window rule was written
def _refine_kernel(px, py, depth, n_rows, n_cols, window, step_u, step_v, top_skip, depth_ratio):
    """refine_points over every (point, window) pair in three passes: [N] bool, True for points kept.

    A point lies in the windows whose start row a and column b satisfy start <= p < start + window; per
    point there are at most ceil(window / step) of each. Pass 1 takes each window's count and nearest
    depth, pass 2 the row of that nearest point and the near points' column range, pass 3 marks the noise.
    (A numpy version over the flattened pairs spent most of its time in ``ufunc.at``.)
    """
    n, n_win = len(depth), n_rows * n_cols
    ra, rb = -(-window // step_v), -(-window // step_u)
    count = np.zeros(n_win, np.int64)
    d_min = np.full(n_win, np.inf)
    min_row = np.full(n_win, window)
    u_lo = np.full(n_win, np.inf)
    u_hi = np.full(n_win, -np.inf)
    keep = np.ones(n, np.bool_)
    half = window / 2.0
    for stage in range(3):
        for i in range(n):
            a_lo = -((-(py[i] - window + 1 - top_skip)) // step_v)
            b_lo = -((-(px[i] - window + 1)) // step_u)
            for a in range(a_lo, a_lo + ra):
                row0 = top_skip + a * step_v
                if a < 0 or a >= n_rows or row0 > py[i]:
                    continue
                for b in range(b_lo, b_lo + rb):
                    if b < 0 or b >= n_cols or b * step_u > px[i]:
                        continue
                    k = a * n_cols + b
                    d = depth[i]
                    if stage == 0:
                        count[k] += 1
                        d_min[k] = min(d_min[k], d)
                        continue
                    near = (d - d_min[k]) / d_min[k] < depth_ratio
                    if stage == 1:
                        if d == d_min[k]:
                            min_row[k] = min(min_row[k], py[i] - row0)
                        if near:
                            u_lo[k] = min(u_lo[k], px[i])
                            u_hi[k] = max(u_hi[k], px[i])
                    elif (not near and count[k] >= 2 and min_row[k] != window - 1
                          and u_lo[k] - half <= px[i] <= u_hi[k] + half):
                        keep[i] = False
    return keep


def in_box_matrix(in_box: np.ndarray, num_instances: int) -> np.ndarray:
    """Accept [N, K] bool or [N] instance index (-1 for none) and return [N, K] bool."""
    in_box = np.asarray(in_box)
    if in_box.ndim == 2:
        if in_box.shape[1] != num_instances:
            raise ValueError(f"in_box has {in_box.shape[1]} columns for {num_instances} instances")
        return in_box.astype(bool)
    if in_box.min(initial=-1) < -1 or in_box.max(initial=-1) >= num_instances:
        raise ValueError("in_box indices must be -1 or in [0, num_instances)")
    return in_box[:, None] == np.arange(num_instances)[None]


def assign_labels(uv: np.ndarray, in_box: np.ndarray, boxes2d: np.ndarray) -> np.ndarray:
    """[K, N] int8: 1 in the instance's 3D box, 0 outside it but inside its 2D box (x1, y1, x2, y2), -1 else."""
    inside2d = ((uv[None, :, 0] >= boxes2d[:, 0:1]) & (uv[None, :, 0] <= boxes2d[:, 2:3])
                & (uv[None, :, 1] >= boxes2d[:, 1:2]) & (uv[None, :, 1] <= boxes2d[:, 3:4]))  # [K, N]
    return np.where(in_box.T, 1, np.where(inside2d, 0, -1)).astype(np.int8)


def _random_members(is_member: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the member columns in random order first ([K, N] indices) and the member counts [K]."""
    keys = np.where(is_member, rng.random(is_member.shape), np.inf)
    return np.argsort(keys, axis=1, kind="stable"), is_member.sum(axis=1)


def sample_balanced(
    labels: np.ndarray, uv: np.ndarray, num: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """num/2 positives then num/2 negatives per instance -> coords [K, num, 2] float32, labels [K, num] float32.

    Sampled without replacement while there are enough points, then padded by re-drawing random points of
    the same label (so the balance holds, as in the released code). **Ours:** an instance with no point of a
    label gets -1 (ignored) slots instead of the released code's made-up points near the box centre/corner.
    """
    k, n = labels.shape
    half = num // 2
    coords = np.zeros((k, num, 2), dtype=np.float32)
    out = np.full((k, num), -1.0, dtype=np.float32)
    if n == 0 or k == 0:
        return coords, out
    slots = np.arange(half)[None]
    for value, start in ((1, 0), (0, half)):
        order, count = _random_members(labels == value, rng)
        redraw = np.floor(rng.random((k, half)) * np.maximum(count, 1)[:, None]).astype(np.int64)
        pick = np.where(slots < count[:, None], slots, redraw)
        idx = np.take_along_axis(order, np.minimum(pick, n - 1), axis=1)  # [K, half]
        has = count > 0
        coords[:, start:start + half] = np.where(has[:, None, None], uv[idx], 0.0)
        out[:, start:start + half] = np.where(has[:, None], float(value), -1.0)
    return coords, out


def sample_gcr_nodes(
    labels: np.ndarray, uv: np.ndarray, xyz: np.ndarray, max_inside: int, max_outside: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to max_inside label-1 and max_outside label-0 points per instance, without replacement.

    Returns coords [K, G, 2], xyz [K, G, 3] (float32) and valid [K, G] bool, G = max_inside + max_outside.
    """
    k, n = labels.shape
    g = max_inside + max_outside
    coords = np.zeros((k, g, 2), dtype=np.float32)
    pos = np.zeros((k, g, 3), dtype=np.float32)
    valid = np.zeros((k, g), dtype=bool)
    if n == 0 or k == 0:
        return coords, pos, valid
    for value, start, cap in ((1, 0, max_inside), (0, max_inside, max_outside)):
        if cap == 0:
            continue
        order, count = _random_members(labels == value, rng)
        idx = order[:, : min(cap, n)]
        m = idx.shape[1]
        ok = np.arange(m)[None] < count[:, None]
        coords[:, start:start + m] = np.where(ok[..., None], uv[idx], 0.0)
        pos[:, start:start + m] = np.where(ok[..., None], xyz[idx], 0.0)
        valid[:, start:start + m] = ok
    return coords, pos, valid


@dataclass
class PLALabels:
    """LiDAR supervision of one image's K instances."""

    point_coords: np.ndarray  # [K, S, 2] float32 (u, v) pixels
    point_labels: np.ndarray  # [K, S] float32: 1, 0, or -1 (ignore)
    gcr_coords: np.ndarray  # [K, G, 2] float32
    gcr_xyz: np.ndarray  # [K, G, 3] float32
    gcr_valid: np.ndarray  # [K, G] bool
    refined: np.ndarray  # [N] bool: input points that are visible and survive refinement


def pla_labels(
    uv: np.ndarray,
    depth: np.ndarray,
    xyz: np.ndarray,
    in_box: np.ndarray,
    boxes2d: np.ndarray,
    image_hw: tuple[int, int],
    cfg: PLAConfig,
    rng: np.random.Generator,
    gcr_max_inside: int = 100,
    gcr_max_outside: int = 100,
) -> PLALabels:
    """The whole PLA pipeline for one camera image.

    Args:
        uv: [N, 2] projected pixel coordinates of the keyframe LiDAR points.
        depth: [N] camera-frame depth (metres).
        xyz: [N, 3] the points' 3D positions (any metric frame; GCR uses distances only).
        in_box: [N, K] bool "inside the 3D box of instance k", or [N] instance index / -1.
        boxes2d: [K, 4] x1, y1, x2, y2 of each instance's projected 3D box.
        image_hw: (H, W) of the image the uv refer to.
    """
    boxes2d = np.asarray(boxes2d, dtype=np.float64).reshape(-1, 4)
    in_box = in_box_matrix(in_box, len(boxes2d))
    vis = visible_points(uv, depth, image_hw, cfg.min_depth)
    idx = np.nonzero(vis)[0]
    window, step_u, step_v, top = scaled_window(cfg, image_hw[0])
    keep = refine_points(uv[idx], depth[idx], image_hw, window, step_u, step_v, top, cfg.depth_ratio)
    idx = idx[keep]
    refined = np.zeros(len(depth), dtype=bool)
    refined[idx] = True
    labels = assign_labels(uv[idx], in_box[idx], boxes2d)
    coords, point_labels = sample_balanced(labels, uv[idx].astype(np.float32), cfg.store_points, rng)
    g_coords, g_xyz, g_valid = sample_gcr_nodes(labels, uv[idx].astype(np.float32), xyz[idx].astype(np.float32),
                                                gcr_max_inside, gcr_max_outside, rng)
    return PLALabels(coords, point_labels, g_coords, g_xyz, g_valid, refined)
