"""Realism measures of a generated world, shared by the tests and the benchmark report.

- ``ring_bands``: how many distinct elevation bands the returns of a sweep form (32 for the HDL-32E).
- ``mask_agreement``: of an object's keyframe LiDAR points that the camera sees unoccluded (judged
  against the camera's own raycast depth), the share that lands inside that object's GT mask.
- parallax: keyframe points hidden from the camera (behind the visible surface) that project inside
  another object's mask: the points PLA's depth-guided refinement has to remove.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.geometry import project_points
from scenes.masks import MaskIndex


def returns(points: np.ndarray) -> np.ndarray:
    """Points outside the 1 m square that the devkit and our reader drop (real returns only)."""
    return points[(np.abs(points[:, 0]) >= 1.0) | (np.abs(points[:, 1]) >= 1.0)]


def ring_bands(points: np.ndarray, bin_deg: float = 0.05, min_count: int = 20) -> int:
    """Number of separated elevation bands (clusters of 0.05-degree bins each holding >= min_count points)."""
    p = returns(points)
    el = np.degrees(np.arctan2(p[:, 2], np.linalg.norm(p[:, :2], axis=1)))
    hist, _ = np.histogram(el, bins=np.arange(-45, 30 + bin_deg, bin_deg))
    occ = hist >= min_count
    return int(np.count_nonzero(occ[1:] & ~occ[:-1]) + int(occ[0]))


@dataclass
class MaskStats:
    static_in: int = 0        # unoccluded points of standing objects inside their own mask
    static_total: int = 0
    moving_in: int = 0        # the same for moving objects (they move between LiDAR and camera time)
    moving_total: int = 0
    parallax: int = 0         # occluded points projecting inside another object's mask

    @property
    def static_agreement(self) -> float:
        return self.static_in / max(self.static_total, 1)

    @property
    def moving_agreement(self) -> float:
        return self.moving_in / max(self.moving_total, 1)

    def add(self, o: "MaskStats") -> None:
        for f in ("static_in", "static_total", "moving_in", "moving_total", "parallax"):
            setattr(self, f, getattr(self, f) + getattr(o, f))


def mask_agreement(sample, key_points: np.ndarray, owner: np.ndarray, renders: dict, masks: MaskIndex,
                   ann_owner: dict[str, int], static_owner: set[int]) -> MaskStats:
    """Compare one keyframe's LiDAR (with simulator point owners) to its GT masks in every camera.

    ``sample`` is the Sample as read back (its lidar2img chains are the written calibration);
    ``ann_owner`` maps annotation tokens to simulator owner ids; ``static_owner`` lists owners that
    never move.
    """
    st = MaskStats()
    for name, cam in sample.cameras.items():
        uv, depth, valid = project_points(key_points[:, :3], sample.lidar2img(name), cam.width, cam.height, 1.0)
        idx = np.flatnonzero(valid)
        pix = np.floor(uv[idx] + 0.5).astype(np.int64)
        seen_depth = renders[name].depth[pix[:, 1], pix[:, 0]]
        d = depth[idx]
        unocc = d <= seen_depth + 0.1 + 0.01 * d
        hidden = d > seen_depth + 0.5
        label = np.full((cam.height, cam.width), -1, np.int64)
        for m in masks.for_image(cam.token):
            label[m.decode()] = ann_owner[m.ann_token]
        lab = label[pix[:, 1], pix[:, 0]]
        own = owner[idx]
        for o in np.unique(own[unocc & (own >= 0)]):
            if not (label == o).any():
                continue  # not annotated at this keyframe (out of range)
            sel = unocc & (own == o)
            n_in, n = int((lab[sel] == o).sum()), int(sel.sum())
            if int(o) in static_owner:
                st.static_in, st.static_total = st.static_in + n_in, st.static_total + n
            else:
                st.moving_in, st.moving_total = st.moving_in + n_in, st.moving_total + n
        st.parallax += int((hidden & (lab >= 0) & (lab != own)).sum())
    return st


def world_mask_stats(dataroot, version, summary) -> MaskStats:
    """``mask_agreement`` over every keyframe of a generated world (summary from a debug generation)."""
    from scenes.masks import masks_path
    from scenes.reader import NuScenesReader
    reader = NuScenesReader(dataroot, version, nsweeps=1, use_cache=False)
    masks = MaskIndex(masks_path(dataroot, version))
    total = MaskStats()
    for scene in summary["generated"]:
        world = scene["world"]
        static = {i for i, o in enumerate(world.objects) if o.traj.is_static()}
        for kd in scene["debug"]:
            total.add(mask_agreement(reader.get(kd.sample_token), kd.points, kd.owner, kd.renders, masks,
                                     kd.ann_owner, static))
    return total
