"""``CameraView``: one camera as the paint op sees it (projection, image size, score map).

The projection is the 4x4 ``lidar2img`` for the keyframe LiDAR pose, i.e. ``Sample.lidar2img(name)``: the
full chain LiDAR -> ego(t_lidar) -> global -> ego(t_cam) -> camera -> image, with the ego pose at the
camera's own timestamp (docs/CONVENTIONS.md, "Frames and transforms"). The merged sweep points are already in the keyframe LiDAR frame
(compensated through the global frame), so the same matrix follows LiDAR -> ego(t_sweep) -> global ->
ego(t_cam) -> camera for every static point of every sweep.

Pixel convention (as ``scenes.geometry``): the centre of image pixel (row r, col c) is at (u, v) = (c, r),
and a point at continuous (u, v) falls in pixel (floor(v + 0.5), floor(u + 0.5)). A score map of size
(h, w) covers the same image, its pixels scaled about pixel corners: image pixel coordinates (u, v) fall
in map pixel (floor((v + 0.5) * h / H), floor((u + 0.5) * w / W)). For a stride-s map this is map pixel
(row // s, col // s) of the image pixel — the block of s x s image pixels the map pixel summarises.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from scenes.layout import NUM_SCORE_CHANNELS
from scenes.errors import DataError
from scenes.structures import Sample, check_matrix


@dataclass(frozen=True, eq=False)
class CameraView:
    """A camera for painting.

    name: camera channel (e.g. ``CAM_FRONT``), used in error messages and for the ``seen_by`` bits' order.
    lidar2img: [4, 4] keyframe-LiDAR -> image (``Sample.lidar2img(name)``).
    width, height: image size in pixels (the projection's bounds).
    scores: (11, h, w) float16/float32 class scores, background first, summing to 1 per pixel; any
        resolution (see the module docstring) and any positive strides (a channel-last buffer seen through
        ``np.moveaxis(hwc, -1, 0)`` is read in place and gathers faster).
    depth_window: optional (2, h, w) [near, far] camera depths in metres, one pair per score-map pixel: the
        camera refuses a point whose depth lies outside its pixel's window (``PaintResult.gated_by``), as the
        occlusion filter refuses an occluded one. A source that knows at what depth its pixel's answer holds
        gives one (``seg2d.depth_gate``); (0, inf) leaves a pixel open. Stored as C-contiguous float32.
    """

    name: str
    lidar2img: np.ndarray
    width: int
    height: int
    scores: np.ndarray
    depth_window: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "lidar2img", check_matrix(self.lidar2img, (4, 4), f"{self.name}.lidar2img"))
        if int(self.width) < 1 or int(self.height) < 1:
            raise DataError(None, f"{self.name}.width/height", f"must be positive, got {self.width}x{self.height}")
        s = self.scores
        if not isinstance(s, np.ndarray) or s.ndim != 3 or s.shape[0] != NUM_SCORE_CHANNELS:
            raise DataError(None, f"{self.name}.scores",
                            f"expected a ({NUM_SCORE_CHANNELS}, h, w) array, got {getattr(s, 'shape', type(s))}")
        if s.shape[1] < 1 or s.shape[2] < 1:
            raise DataError(None, f"{self.name}.scores", f"empty score map {s.shape}")
        if s.dtype not in (np.float16, np.float32, np.float64):
            raise DataError(None, f"{self.name}.scores", f"expected float16/32/64 scores, got {s.dtype}")
        if self.depth_window is not None:
            object.__setattr__(self, "depth_window", _check_window(self.depth_window, s.shape[1:], self.name))

    @property
    def map_scale(self) -> tuple[float, float]:
        """(sx, sy): map pixels per image pixel."""
        return self.scores.shape[2] / self.width, self.scores.shape[1] / self.height


def _check_window(w: np.ndarray, hw: tuple[int, int], name: str) -> np.ndarray:
    """A (2, h, w) depth window as C-contiguous float32, or a DataError naming the camera's field."""
    field = f"{name}.depth_window"
    if not isinstance(w, np.ndarray) or w.shape != (2, *hw):
        raise DataError(None, field, f"expected a (2, {hw[0]}, {hw[1]}) array like the score map, got "
                                     f"{getattr(w, 'shape', type(w))}")
    w = np.ascontiguousarray(w, dtype=np.float32)
    if np.isnan(w).any() or (w[0] < 0).any() or (w[0] > w[1]).any():
        raise DataError(None, field, "needs 0 <= near <= far at every pixel (no NaN)")
    return w


def views_from_sample(sample: Sample, score_maps: Mapping[str, np.ndarray],
                      cameras: Sequence[str] | None = None,
                      depth_windows: Mapping[str, np.ndarray] | None = None) -> list[CameraView]:
    """One view per camera of ``sample`` (or of ``cameras``), with that camera's score map (and its depth
    window, where ``depth_windows`` has one)."""
    names = list(sample.cameras) if cameras is None else list(cameras)
    views = []
    for name in names:
        if name not in sample.cameras:
            raise DataError(sample.lidar_path, name, f"sample {sample.token!r} has no camera {name}")
        if name not in score_maps:
            raise DataError(None, f"score_maps[{name}]", f"no score map for camera {name} of sample {sample.token!r}")
        cam = sample.cameras[name]
        window = None if depth_windows is None else depth_windows.get(name)
        views.append(CameraView(name, sample.lidar2img(name), cam.width, cam.height, score_maps[name], window))
    return views
