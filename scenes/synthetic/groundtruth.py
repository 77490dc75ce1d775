"""Ground truth: annotation boxes, attributes, LiDAR point counts, visibility levels and 2D masks.

- Boxes are the objects' poses at the keyframe's LiDAR time; ``num_lidar_pts`` counts the keyframe sweep's
  points inside the box (``scenes.geometry.points_in_boxes``, as nuScenes counts them).
- Visibility (nuScenes: the visible share of the object over the six images) is estimated by casting
  rays from each camera to points sampled on the object's surface: the share whose first hit is the
  object itself (points hidden only by the object's own front count as visible).
- Masks are the occlusion-resolved pixels each object owns in the camera's render.
"""
from __future__ import annotations

import numpy as np

from scenes.geometry import points_in_boxes, project_points
from scenes.synthetic.mesh import RayWorld, posed_vertices

VISIBILITY_BINS = (0.4, 0.6, 0.8)  # -> tokens "1" (0-40 %), "2", "3", "4" (80-100 %)


def visibility_token(fraction: float) -> str:
    return str(1 + int(np.searchsorted(VISIBILITY_BINS, fraction, side="right")))


def attributes(kind: str, mode: str, speed: float, rider: bool) -> list[str]:
    """nuScenes attributes from the object's motion (and whether a cycle carries a rider)."""
    if kind in ("bicycle", "motorcycle"):
        return ["cycle.with_rider" if rider else "cycle.without_rider"]
    if kind == "pedestrian":
        return ["pedestrian.moving" if speed > 0.2 else "pedestrian.standing"]
    if kind in ("traffic_cone", "barrier"):
        return []
    if speed > 0.5:
        return ["vehicle.moving"]
    return ["vehicle.parked" if mode == "parked" else "vehicle.stopped"]


def surface_samples(vertices: np.ndarray, triangles: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-weighted random points on a mesh (local frame) as (triangle index [n], barycentrics [n, 2])."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    tri = rng.choice(len(triangles), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1, r2 = np.where(flip, 1 - r1, r1), np.where(flip, 1 - r2, r2)
    return tri, np.stack([r1, r2], 1)


def sample_points(vertices: np.ndarray, triangles: np.ndarray, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    a, b, c = (vertices[triangles[tri, k]] for k in range(3))
    return a + bary[:, :1] * (b - a) + bary[:, 1:] * (c - a)


def visible_counts(world: RayWorld, owners: list[int], points_world: list[np.ndarray], cam_origin: np.ndarray,
                   world2img: np.ndarray, width: int, height: int) -> np.ndarray:
    """[len(owners), 2] (first hit is the object, in image) counts for one camera."""
    out = np.zeros((len(owners), 2), np.int64)
    if not owners:
        return out
    pts = np.concatenate(points_world)
    who = np.repeat(np.arange(len(owners)), [len(p) for p in points_world])
    _, _, valid = project_points(pts, world2img, width, height, min_depth=0.5)
    if not valid.any():
        return out
    p, w = pts[valid], who[valid]
    d = p - cam_origin
    dist = np.linalg.norm(d, axis=1)
    hits = world.cast(np.broadcast_to(cam_origin, d.shape), d / dist[:, None])
    self_first = hits.owner == np.asarray(owners, np.int32)[w]
    np.add.at(out[:, 0], w, self_first.astype(np.int64))
    np.add.at(out[:, 1], w, 1)
    return out


def object_world_points(obj, t: float, local_pts: np.ndarray, gait: float | None) -> np.ndarray:
    """Local surface points of a scene object moved to its pose at time ``t``."""
    pos, yaw = obj.traj.pose(t)
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = local_pts[:, 0], local_pts[:, 1]
    return np.stack([c * x - s * y + pos[0], s * x + c * y + pos[1], local_pts[:, 2] + pos[2]], 1)


def count_points(points_lidar: np.ndarray, centers: np.ndarray, sizes: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """[M] keyframe points inside each box (all in the LiDAR frame), computed on the float32 points as written."""
    if not len(centers):
        return np.zeros(0, np.int64)
    return points_in_boxes(points_lidar[:, :3], centers, sizes, yaws).sum(axis=0)


def instance_masks(owner: np.ndarray, wanted: dict[int, object]) -> list[tuple[int, np.ndarray]]:
    """(owner, bool mask) for every annotated owner visible in a render, in owner order."""
    ids = np.unique(owner)
    return [(int(i), owner == i) for i in ids if i >= 0 and int(i) in wanted]


__all__ = ["visibility_token", "attributes", "surface_samples", "sample_points", "visible_counts",
           "object_world_points", "count_points", "instance_masks", "posed_vertices"]
