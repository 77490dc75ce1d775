"""Ground instances: segmenter detections whose LiDAR points lie on the ground (a road patch is no vehicle).

A weak segmenter fires on texture: a patch of road or kerb painted "car", and every LiDAR point that lands
there paints the road a car (the demo's painted cameras, docs/RESULTS.md). The keyframe LiDAR says what the
patch is. Every detection class stands on the ground and rises above it (the shortest, a traffic cone, is
~1 m tall in nuScenes, ``scenes.classes.MEAN_SIZE_WLH``), so an object's points reach up from the road;
a road patch's stay on it.

- An instance's height is an upper order statistic (``quantile``, 0.9 by default: robust to a few points of
  whatever stands behind the patch) of the ego-frame heights of the keyframe points inside its own mask
  (probability > ``mask_threshold``), when at least ``min_points`` land there.
- The instance lies on the ground when that height is below ``ground_height`` metres. The ground is the ego
  frame's z = 0 plane (nuScenes puts the ego frame's origin on the ground under the vehicle; the synthetic
  world is flat). On a slope the plane and the road part with distance: a road that falls away by more than
  ``ground_height`` - (an object's height) below the ego can hide a real object there, so keep
  ``ground_height`` well under the smallest class's height. A far object the LiDAR hits with one low scan
  ring looks the same: on the real nuScenes keyframe in tests/data a car 75 m away has its 5 points at
  0.12-0.14 m (the road there lies 0.28 m below the ego plane), so 0.3 m would drop it.
- A ground instance is dropped before the score map is composed: its pixels are painted as though it had
  not been detected (background, or another instance beneath it), not refused as the depth gate refuses.

On the held-out training scenes (docs/BENCHMARKS.md, "Ground instances") instances with a 0.9-quantile
height below 0.3 m were nearly all false: 189 of the 3,133 instances lying outside every box, 2 of the 3,782
lying mostly in a box of their class.
"""
from __future__ import annotations

import numpy as np
import torch

from .depth_gate import instance_quantiles, point_cells
from .model import RawPrediction

__all__ = ["drop_ground_instances", "ground_instances"]


@torch.no_grad()
def ground_instances(raw: RawPrediction, uv: np.ndarray, height: np.ndarray, image_hw: tuple[int, int],
                     ground_height: float, min_points: int = 3, mask_threshold: float = 0.5,
                     quantile: float = 0.9) -> torch.Tensor:
    """[N] bool: the instances of ``raw`` that lie on the ground (module docstring).

    uv [P, 2] and height [P]: one image's keyframe LiDAR points in view, in the pixel frame of an ``image_hw``
    image, and their ego-frame heights (``Sample.keyframe_points_in_view`` / ``keyframe_heights_in_view``).
    An instance with fewer than ``min_points`` points inside its mask is kept: no evidence either way.
    """
    if not ground_height >= 0:
        raise ValueError(f"ground_height must be >= 0 metres, got {ground_height}")
    if len(uv) != len(height):
        raise ValueError(f"{len(uv)} points but {len(height)} heights")
    n = len(raw.detections.scores)
    if n == 0:
        return torch.zeros(0, dtype=torch.bool)
    flat = raw.mask_probs.reshape(n, -1).float()                                      # [N, Hm*Wm]
    inside = flat[:, point_cells(uv, image_hw, raw)] > mask_threshold                  # [N, P]
    top = instance_quantiles(inside, torch.from_numpy(np.asarray(height, np.float32)), min_points, quantile)  # [N]
    return torch.isfinite(top) & (top < ground_height)


def drop_ground_instances(raw: RawPrediction, uv: np.ndarray, height: np.ndarray, image_hw: tuple[int, int],
                          ground_height: float, **kwargs) -> RawPrediction:
    """``raw`` without its ground instances (:func:`ground_instances`; ``kwargs`` go there)."""
    keep = ~ground_instances(raw, uv, height, image_hw, ground_height, **kwargs)
    if bool(keep.all()):
        return raw
    return RawPrediction(raw.detections.select(keep), raw.mask_probs[keep], raw.image_size, raw.mask_stride)
