"""The score-map contract seg2d hands to painting, and its check (numpy only).

painting's ``ScoreSource`` (``painting.sources``) is the one protocol: ``seg2d.paint_source`` satisfies it
structurally, over :class:`seg2d.inference.SegmenterScoreSource` (images in, maps out). This module imports
only numpy and ``scenes``, so the ``seg2d`` package ``__init__`` stays torch-free.

A score map is NUM_SCORE_CHANNELS x h x w float32 (scenes.layout), channel 0 background then the nuScenes
detection classes in CONVENTIONS order, summing to 1 at every pixel. It covers the whole image it was computed
from, at that image's resolution (h, w) = (H, W) or a coarser one (painting.views maps image pixels to map
pixels by scale): seg2d can hand over its maps at the model's input resolution.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from scenes.classes import DETECTION_CLASSES, NUM_CLASSES
from scenes.layout import NUM_SCORE_CHANNELS

__all__ = ["CLASS_NAMES", "NUM_CLASSES", "NUM_SCORE_CHANNELS", "check_score_maps"]

CLASS_NAMES = DETECTION_CLASSES  # CONVENTIONS order; defined in scenes.classes, the layout in scenes.layout


def check_score_maps(images: Sequence[np.ndarray], maps: Sequence[np.ndarray], atol: float = 1e-4,
                     full_resolution: bool = True) -> None:
    """Raise ValueError unless ``maps`` honour the contract for ``images`` (shape, dtype, range, sum to 1);
    with ``full_resolution`` False a map may be coarser than its image (1 <= h <= H, 1 <= w <= W)."""
    if len(images) != len(maps):
        raise ValueError(f"{len(maps)} score maps for {len(images)} images")
    for i, (im, m) in enumerate(zip(images, maps)):
        h, w = im.shape[:2]
        if full_resolution and m.shape != (NUM_SCORE_CHANNELS, h, w):
            raise ValueError(f"map {i}: shape {m.shape}, expected {(NUM_SCORE_CHANNELS, h, w)}")
        if m.ndim != 3 or m.shape[0] != NUM_SCORE_CHANNELS or not (1 <= m.shape[1] <= h and 1 <= m.shape[2] <= w):
            raise ValueError(f"map {i}: shape {m.shape}, expected ({NUM_SCORE_CHANNELS}, <= {h}, <= {w})")
        if m.dtype != np.float32:
            raise ValueError(f"map {i}: dtype {m.dtype}, expected float32")
        if not np.isfinite(m).all() or m.min() < -atol or m.max() > 1 + atol:
            raise ValueError(f"map {i}: values outside [0, 1]")
        err = np.abs(m.sum(axis=0) - 1.0).max()
        if err > atol:
            raise ValueError(f"map {i}: channels sum to 1 only within {err:.2e}")
