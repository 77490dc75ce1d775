"""painting: LiDAR points get the class scores of the pixels they land on (PointPainting), numpy + numba only.

No torch and no seg2d here: score maps come through the torch-free ``painting.sources.ScoreSource`` protocol
(seg2d is adapted to it in ``scripts/paint_dataset.py``). docs/PAINTING.md gives the design and the measured
numbers; the decisions in brief:

- Output (docs/CONVENTIONS.md, "Points"): float32 N x PAINTED_DIMS (scenes.layout) = the raw channels, then [background, car, ..., barrier].
  A point some camera sees has scores summing to 1; a point no camera sees is all zeros.
- ``paint(points [N, 5], views: Sequence[CameraView], policy=..., occlusion=...) -> [N, 16]``. A
  ``CameraView`` holds the camera name, the keyframe ``lidar2img`` (``Sample.lidar2img``: LiDAR -> ego(t_lidar)
  -> global -> ego(t_cam) -> camera -> image), the image size and an (11, h, w) float16/float32 score map of
  any resolution. Pixel convention as ``scenes.geometry``: pixel = floor(uv + 0.5); a map of size (h, w) is
  indexed at floor((uv + 0.5) * (w/W, h/H)). Depth must exceed ``min_depth`` (1 m): nothing behind a camera
  is ever painted.
- Sweeps: the merged sweep points are already in the keyframe LiDAR frame (through the global frame), so the
  keyframe ``lidar2img`` follows LiDAR -> ego(t_sweep) -> global -> ego(t_cam) -> camera exactly for static
  points. Every point is painted with the sample's keyframe camera images (real nuScenes has 12 Hz camera
  sweeps; the reader offers only keyframe images and nothing is faked). Moving objects' older sweep points
  then land beside the object: measured on the tiny world in docs/PAINTING.md.
- Camera overlaps: ``max_foreground`` (default; highest 1 - background wins), ``mean``, ``elementwise_max``,
  all order-independent (ties broken by the score values, never by camera order).
- Occlusion: an optional per-camera z-buffer (min depth per angular cell, dilated, relative + absolute
  tolerance): points behind a nearer surface in a camera's view are not painted by that camera.
- Store (``painting.store``): one structured .npy per sample (float32 xyz/intensity/time + float16 scores),
  a manifest with configuration hash and per-sample sha256, ``PaintedStore(root).load(token)`` for det3d;
  the 5 raw channels are the reader's points bit for bit.
- Job (``painting.job``, ``scripts/paint_dataset.py``): resumable after a kill (same bytes), shards, worker
  processes, progress bar, preview PNG.
"""
from painting.config import DEFAULT_POLICY, POLICIES, OcclusionConfig, PaintConfig, load_paint_config
from painting.paint import PaintResult, paint, paint_detailed, paint_with_config
from painting.sources import DirectorySource, OracleSource, ScoreMapWriter, ScoreSource, boxes_to_score_maps
from painting.store import PaintedStore
from painting.views import CameraView, views_from_sample

__all__ = [
    "paint", "paint_detailed", "paint_with_config", "PaintResult", "CameraView", "views_from_sample",
    "PaintConfig", "OcclusionConfig", "load_paint_config", "POLICIES", "DEFAULT_POLICY",
    "ScoreSource", "OracleSource", "DirectorySource", "ScoreMapWriter", "boxes_to_score_maps", "PaintedStore",
]
