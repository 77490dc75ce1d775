"""A seg2d checkpoint as painting's score source (``painting.sources.ScoreSource``), satisfied structurally.

painting never imports seg2d or torch, and seg2d does not import painting: this class simply has the two
methods painting calls, ``score_maps(sample)`` and ``describe()`` (and the optional ``prepare(sample)``,
which painting's job calls in its reader thread, and ``score_maps_and_depth_windows(sample)``, which it calls
instead of ``score_maps`` when the source has one). Scripts and the experiment recipe
build it; painting's job runs it (one per worker process).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from scenes.errors import DataError
from scenes.fileio import file_sha256
from scenes.structures import Sample

__all__ = ["SegmenterPaintSource"]


class SegmenterPaintSource:
    """Per-camera score maps of a sample from a trained segmenter checkpoint.

    Args:
        checkpoint: a seg2d checkpoint (``seg2d.checkpoint``).
        input_scale: image resize before the model (None: the checkpoint's ``input.scale``).
        device: torch device.
        min_score: paint only instances scoring at least this (``SegmenterScoreSource``).
        map_size: "model" (default) hands painting maps at the model's input resolution, "image" at the
            camera's (``SegmenterScoreSource``; painting maps pixels by scale).
        precision: the network's inference precision, fp32, bf16 or auto (None: the checkpoint's
            ``compute.precision``; ``SegmenterScoreSource.from_checkpoint``).
        cross_class_iou: below 1, suppress detections across classes at this box IoU (``SegmenterScoreSource``).
        depth_gate_margin: metres; gate each camera's painting by the depth windows of ``seg2d.depth_gate``,
            from the sample's keyframe LiDAR (None: no gate).
        depth_gate_quantile: the order statistic the windows centre on (0.5: the median).
        ground_height: metres; drop the instances whose keyframe LiDAR points lie on the ground
            (``seg2d.ground_filter``; None: keep them).
    """

    def __init__(self, checkpoint: str | Path, input_scale: float | None = None, device: str = "cpu",
                 min_score: float = 0.0, map_size: str = "model", precision: str | None = None,
                 cross_class_iou: float = 1.0, depth_gate_margin: float | None = None,
                 depth_gate_quantile: float = 0.5, ground_height: float | None = None) -> None:
        from .inference import SegmenterScoreSource

        self.checkpoint = Path(checkpoint)
        if not self.checkpoint.is_file():
            raise DataError(self.checkpoint, "--seg", "checkpoint not found")
        self.seg = SegmenterScoreSource.from_checkpoint(self.checkpoint, input_scale=input_scale, device=device,
                                                        batch_size=6, min_score=min_score, map_size=map_size,
                                                        precision=precision, cross_class_iou=cross_class_iou,
                                                        depth_gate_margin=depth_gate_margin,
                                                        depth_gate_quantile=depth_gate_quantile,
                                                        ground_height=ground_height)
        self.precision = None if precision is None else str(self.seg.model.compute_dtype).removeprefix("torch.")
        self._sha = file_sha256(self.checkpoint)

    def describe(self) -> dict[str, Any]:
        """What identifies the maps (recorded in the painted store's manifest and its configuration hash)."""
        out = {"kind": "seg2d", "checkpoint": str(self.checkpoint.resolve()), "checkpoint_sha256": self._sha,
               "input_scale": self.seg.input_scale, "map_size": self.seg.map_size}
        if self.seg.min_score > 0:  # only then, so stores painted before the option keep their hash
            out["min_score"] = self.seg.min_score
        if self.seg.cross_class_iou < 1:  # likewise
            out["cross_class_iou"] = self.seg.cross_class_iou
        if self.seg.depth_gate_margin is not None:  # likewise
            out["depth_gate_margin"] = self.seg.depth_gate_margin
            if self.seg.depth_gate_quantile != 0.5:  # likewise
                out["depth_gate_quantile"] = self.seg.depth_gate_quantile
        if self.seg.ground_height is not None:  # likewise
            out["ground_height"] = self.seg.ground_height
        if self.precision is not None:  # the dtype resolved on this machine ("auto" names what it ran)
            out["precision"] = self.precision
        return out

    def prepare(self, sample: Sample) -> None:
        """Decode the sample's camera images now (painting's job calls this in its reader thread, ahead of
        ``score_maps``; ``cv2.imdecode`` releases the GIL, so it overlaps with the previous sample's forward)."""
        for cam in sample.cameras.values():
            cam.image

    def score_maps(self, sample: Sample) -> Mapping[str, np.ndarray]:
        """{camera name: (NUM_SCORE_CHANNELS, H, W) float32} for every camera of the sample, one forward."""
        if self.seg.needs_lidar:
            return self.score_maps_and_depth_windows(sample)[0]
        names = list(sample.cameras)
        return dict(zip(names, self.seg.score_maps([sample.cameras[n].image for n in names])))

    def score_maps_and_depth_windows(self, sample: Sample) -> tuple[Mapping[str, np.ndarray],
                                                                    Mapping[str, np.ndarray] | None]:
        """``score_maps`` and, with a depth gate, {camera name: (2, h, w) depth window} (else None), one
        forward."""
        names = list(sample.cameras)
        images = [sample.cameras[n].image for n in names]
        if not self.seg.needs_lidar:
            return dict(zip(names, self.seg.score_maps(images))), None
        points, heights = sample.keyframe_views(names, heights=self.seg.ground_height is not None)
        maps, windows = self.seg.score_maps_and_windows(images, points, heights)
        return dict(zip(names, maps)), (None if self.seg.depth_gate_margin is None else dict(zip(names, windows)))

