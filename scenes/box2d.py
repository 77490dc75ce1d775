"""2D image boxes of projected 3D boxes.

The nuScenes devkit's rule (``export_2d_annotations_as_json``): project the box corners that lie in front
of the camera (z > 0), take the convex hull of the projections, intersect it with the image canvas
[0, W] x [0, H], and return the bounds of the intersection (or nothing when they do not meet). We
implement the hull and the clipping ourselves (monotone chain + Sutherland-Hodgman) so that no shapely
is needed at run time.
"""
from __future__ import annotations

import numpy as np

from scenes.geometry import box_corners, transform_points


def convex_hull(points: np.ndarray) -> np.ndarray:
    """[K, 2] points -> [H, 2] counter-clockwise convex hull (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points, dtype=np.float64), axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def chain(seq):
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def clip_polygon_to_rect(poly: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Clip a convex polygon [K, 2] to the rectangle [x0, x1] x [y0, y1] (Sutherland-Hodgman)."""
    edges = ((0, x0, 1.0), (0, x1, -1.0), (1, y0, 1.0), (1, y1, -1.0))  # (axis, bound, keep-side sign)
    out = np.asarray(poly, dtype=np.float64)
    for axis, bound, sign in edges:
        if len(out) == 0:
            break
        nxt = np.roll(out, -1, axis=0)
        d_cur = sign * (out[:, axis] - bound)
        d_nxt = sign * (nxt[:, axis] - bound)
        kept: list[np.ndarray] = []
        for p, q, dp, dq in zip(out, nxt, d_cur, d_nxt):
            if dp >= 0:
                kept.append(p)
            if (dp >= 0) != (dq >= 0):
                kept.append(p + (q - p) * (dp / (dp - dq)))
        out = np.array(kept).reshape(-1, 2)
    return out


def polygon_area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def box2d_from_camera_corners(corners_cam: np.ndarray, intrinsic: np.ndarray, width: int, height: int,
                              near_clip: float | None = None) -> np.ndarray | None:
    """[8, 3] corners in the camera frame -> [x1, y1, x2, y2], or None if the box misses the image.

    ``near_clip=None`` reproduces the devkit exactly (drop corners with z <= 0, project the rest). With a
    positive ``near_clip`` the box's 12 edges are clipped at z = near_clip first, which gives tight boxes
    for objects that straddle the image plane (the devkit's rule inflates those).
    """
    pts = np.asarray(corners_cam, dtype=np.float64)
    if near_clip is None:
        pts = pts[pts[:, 2] > 0]
    else:
        pts = _clip_edges_at_depth(pts, near_clip)
    if len(pts) == 0:
        return None
    uv = (pts @ np.asarray(intrinsic, dtype=np.float64).T)
    uv = uv[:, :2] / uv[:, 2:3]
    hull = convex_hull(uv)
    if len(hull) < 3:
        return None
    clipped = clip_polygon_to_rect(hull, 0.0, 0.0, float(width), float(height))
    if len(clipped) < 3 or abs(polygon_area(clipped)) <= 0.0:
        return None
    return np.array([clipped[:, 0].min(), clipped[:, 1].min(), clipped[:, 0].max(), clipped[:, 1].max()])


_BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                       [0, 4], [1, 5], [2, 6], [3, 7]])


def _clip_edges_at_depth(corners: np.ndarray, near: float) -> np.ndarray:
    a, b = corners[_BOX_EDGES[:, 0]], corners[_BOX_EDGES[:, 1]]
    keep = [corners[corners[:, 2] >= near]]
    crosses = (a[:, 2] - near) * (b[:, 2] - near) < 0
    if crosses.any():
        t = (near - a[crosses, 2]) / (b[crosses, 2] - a[crosses, 2])
        keep.append(a[crosses] + t[:, None] * (b[crosses] - a[crosses]))
    return np.concatenate(keep, axis=0)


def boxes_to_image(centers: np.ndarray, sizes_wlh: np.ndarray, yaws: np.ndarray, lidar2cam: np.ndarray,
                   intrinsic: np.ndarray, width: int, height: int,
                   near_clip: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """2D boxes of M 3D boxes (given in the LiDAR frame) in one camera.

    Returns ``boxes`` [M, 4] xyxy (nan rows where not visible) and ``visible`` [M] bool.
    """
    corners = box_corners(centers, sizes_wlh, yaws)                      # [M, 8, 3]
    cam = transform_points(lidar2cam, corners.reshape(-1, 3)).reshape(-1, 8, 3)
    out = np.full((len(cam), 4), np.nan)
    # Cheap rejects, so the per-box hull and clipping run only for boxes that may show: a box entirely
    # behind the camera, and one wholly in front of it (nothing to clip at any near plane) whose corners
    # all project beyond one image edge. The margin keeps boxes that touch an edge for the exact test.
    z = cam[:, :, 2]
    uvw = cam @ np.asarray(intrinsic, dtype=np.float64).T                 # [M, 8, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = uvw[:, :, 0] / uvw[:, :, 2], uvw[:, :, 1] / uvw[:, :, 2]
    eps = 1e-6
    beyond = ((u < -eps).all(axis=1) | (u > width + eps).all(axis=1)
              | (v < -eps).all(axis=1) | (v > height + eps).all(axis=1))
    outside = (z > max(0.0, near_clip or 0.0)).all(axis=1) & beyond
    for i in np.flatnonzero((z > 0).any(axis=1) & ~outside):
        b = box2d_from_camera_corners(cam[i], intrinsic, width, height, near_clip)
        if b is not None:
            out[i] = b
    return out, ~np.isnan(out[:, 0])
