"""Depth windows: at what camera depth each score-map pixel's instance answer holds (LiDAR-gated painting).

A weak mask reaches past its object's outline: onto the road in front of it, onto the wall behind it. The
LiDAR points that land there are painted the object's class (docs/RESULTS.md, "Where the bleed comes from").
The keyframe LiDAR also says where the object is:

- An instance's depth is the median camera depth of the keyframe points inside its own mask (probability >
  ``mask_threshold``; the lower middle value for an even count), when at least ``min_points`` land there;
  with fewer it has no window. ``quantile`` takes another order statistic instead (a lower one leans on the
  object's front, for thin objects whose mask holds more of the wall behind them than of themselves).
- A point is consistent with an instance when its depth lies within ``allowance`` of that median: half the
  class's mean box diagonal in the ground plane (``scenes.classes.MEAN_SIZE_WLH``: the farthest a side of the
  box can be from its centre, seen from any direction), plus ``margin`` metres.
- A score-map pixel takes the window of the instance that dominates it (the highest score x mask probability,
  whose class is the pixel's top class) where that instance's own mask probability exceeds
  ``mask_threshold``; every other pixel stays open, (0, inf).

Painting refuses a point outside its pixel's window (``painting.views.CameraView.depth_window``), as the
occlusion filter refuses an occluded one. The windows are formed on the mask's stride-4 cells and read at the
score map's pixels by their cell (a map pixel's centre, in the model frame, divided by the stride).
"""
from __future__ import annotations

import numpy as np
import torch

from scenes.classes import depth_allowance

from .model import RawPrediction

__all__ = ["class_allowance", "depth_windows", "instance_quantiles", "point_cells"]


def class_allowance(margin: float) -> torch.Tensor:
    """[num classes] metres: half each class's mean ground-plane box diagonal, plus ``margin``
    (``scenes.classes.depth_allowance``)."""
    return torch.from_numpy(depth_allowance(margin))


def point_cells(uv: np.ndarray, image_hw: tuple[int, int], raw: RawPrediction) -> torch.Tensor:
    """[P] flat mask-cell index of each image point (continuous (u, v), pixel centres at integers)."""
    hm, wm = raw.mask_probs.shape[-2:]
    sy, sx = raw.image_size[0] / image_hw[0], raw.image_size[1] / image_hw[1]
    col = np.clip(np.floor((uv[:, 0] + 0.5) * sx / raw.mask_stride), 0, wm - 1).astype(np.int64)
    row = np.clip(np.floor((uv[:, 1] + 0.5) * sy / raw.mask_stride), 0, hm - 1).astype(np.int64)
    return torch.from_numpy(row * wm + col)


def instance_quantiles(inside: torch.Tensor, values: torch.Tensor, min_points: int,
                       quantile: float = 0.5) -> torch.Tensor:
    """[N] the ``quantile`` of ``values`` [P] (point depths here, heights in ``seg2d.ground_filter``) over the
    points ``inside`` [N, P] each instance's mask: the sorted value at index floor((n - 1) * quantile) of its
    n points (0.5: the lower median); NaN where fewer than ``min_points`` are inside."""
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"quantile must be in [0, 1], got {quantile}")
    n = inside.sum(dim=1)
    if inside.shape[1] == 0:
        return torch.full((inside.shape[0],), float("nan"))
    ordered = torch.where(inside, values[None, :], torch.tensor(float("inf"))).sort(dim=1).values   # [N, P]
    at = torch.floor((n - 1).clamp(min=0).double() * quantile).long()
    value = ordered.gather(1, at[:, None])[:, 0]
    return torch.where(n >= min_points, value, torch.tensor(float("nan")))


@torch.no_grad()
def depth_windows(raw: RawPrediction, uv: np.ndarray, depth: np.ndarray, image_hw: tuple[int, int],
                  map_hw: tuple[int, int], margin: float, min_points: int = 3,
                  mask_threshold: float = 0.5, quantile: float = 0.5) -> np.ndarray:
    """(2, h, w) float32 [near, far] per pixel of a ``map_hw`` score map of one image (module docstring).

    uv [P, 2] and depth [P]: the image's keyframe LiDAR points in view (``Sample.keyframe_points_in_view``)
    in the pixel frame of an ``image_hw`` image. ``quantile``: see :func:`instance_quantiles` (painting uses the
    median).
    """
    hm, wm = raw.mask_probs.shape[-2:]
    cells = torch.full((2, hm * wm), float("inf"))
    cells[0] = 0.0
    n = len(raw.detections.scores)
    if n:
        flat = raw.mask_probs.reshape(n, -1).float()                                 # [N, Hm*Wm]
        cell = point_cells(uv, image_hw, raw)
        d = torch.from_numpy(np.asarray(depth, np.float32))
        med = instance_quantiles(flat[:, cell] > mask_threshold, d, min_points, quantile)  # [N]
        allow = class_allowance(margin)[raw.detections.classes]                       # [N]
        dom = (raw.detections.scores[:, None].float() * flat).argmax(dim=0)           # [Hm*Wm]
        own = flat.gather(0, dom[None])[0] > mask_threshold
        gated = own & torch.isfinite(med[dom])
        cells[0, gated] = (med[dom] - allow[dom]).clamp(min=0.0)[gated]
        cells[1, gated] = (med[dom] + allow[dom])[gated]
    rows = _map_cells(map_hw[0], raw.image_size[0], raw.mask_stride, hm)
    cols = _map_cells(map_hw[1], raw.image_size[1], raw.mask_stride, wm)
    win = cells.reshape(2, hm, wm)[:, rows[:, None], cols[None, :]]
    return np.ascontiguousarray(win.numpy(), dtype=np.float32)


def _map_cells(map_len: int, model_len: int, stride: int, cells: int) -> torch.Tensor:
    """[map_len] the mask cell under each map pixel's centre (the map covers the model input's extent)."""
    centre = (torch.arange(map_len, dtype=torch.float64) + 0.5) * (model_len / map_len)
    return torch.clamp(torch.floor(centre / stride).long(), 0, cells - 1)
