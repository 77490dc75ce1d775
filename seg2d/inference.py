"""Inference: images -> instances (boxes, scores, classes, masks) and -> per-pixel class score maps.

Score-map rule. With instance k of class c_k, score s_k and mask probability m_k(x):

    S_c(x) = max over instances k with c_k = c of  s_k * m_k(x)          (per foreground class)
    F(x)   = sum_c S_c(x)
    background(x) = max(0, 1 - F(x)) / max(1, F(x)),   class c(x) = S_c(x) / max(1, F(x))

So where instances of one class overlap, the most confident one speaks (no double counting); where
instances of different classes overlap so much that F > 1, the classes share the pixel in proportion and
the background gets 0; elsewhere the background takes what the instances leave. The channels sum to 1.
S_c is formed at the mask stride (4) and upsampled (aligned bilinear) before the rule is applied.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from .layers import aligned_bilinear
from .model import LWSISModel, RawPrediction
from .targets import batch_images

__all__ = ["Instances", "SegmenterScoreSource", "combine_scores", "predict", "raw_to_outputs"]


@dataclass
class Instances:
    """One image's instances, in the pixel frame of the image passed in."""

    boxes: torch.Tensor  # [N, 4] xyxy
    scores: torch.Tensor  # [N]
    classes: torch.Tensor  # [N] class ids
    masks: torch.Tensor  # [N, H, W] mask probabilities

    def binary_masks(self, threshold: float = 0.5) -> torch.Tensor:
        return self.masks > threshold


def _to_image_frame(maps: torch.Tensor, stride: int, model_hw: tuple[int, int], out_hw: tuple[int, int]) -> torch.Tensor:
    """[N, Hm, Wm] stride-4 maps over the padded batch -> [N, H, W] over the original image."""
    if maps.shape[0] == 0:  # no detections: interpolation refuses empty channel dimensions
        return maps.new_zeros((0, *out_hw))
    up = aligned_bilinear(maps[None], stride)[0, :, : model_hw[0], : model_hw[1]]
    if tuple(model_hw) != tuple(out_hw):
        up = F.interpolate(up[None], size=out_hw, mode="bilinear", align_corners=False)[0]
    return up


def combine_scores(raw: RawPrediction, num_classes: int, out_hw: tuple[int, int]) -> torch.Tensor:
    """The (1 + num_classes, H, W) score map of one prediction (see the module docstring for the rule)."""
    det = raw.detections
    hm, wm = raw.mask_probs.shape[-2:]
    per_class = raw.mask_probs.new_zeros((num_classes, hm * wm))
    if len(det.scores):
        vals = det.scores[:, None] * raw.mask_probs.reshape(len(det.scores), -1)  # [N, Hm*Wm]
        index = det.classes[:, None].expand_as(vals)
        per_class.scatter_reduce_(0, index, vals, reduce="amax", include_self=True)
    per_class = _to_image_frame(per_class.reshape(num_classes, hm, wm), raw.mask_stride, raw.image_size, out_hw)
    per_class = per_class.clamp(0.0, 1.0)
    fg = per_class.sum(dim=0, keepdim=True)
    denom = fg.clamp(min=1.0)
    return torch.cat(((1.0 - fg).clamp(min=0.0) / denom, per_class / denom), dim=0)


def raw_to_outputs(raw: RawPrediction, out_hw: tuple[int, int]) -> Instances:
    """Rescale a prediction from the model frame to an image of size out_hw."""
    sy = out_hw[0] / raw.image_size[0]
    sx = out_hw[1] / raw.image_size[1]
    scale = raw.detections.boxes.new_tensor([sx, sy, sx, sy])
    boxes = (raw.detections.boxes + 0.5) * scale - 0.5  # pixel centres at integers (seg2d.layers)
    masks = _to_image_frame(raw.mask_probs, raw.mask_stride, raw.image_size, out_hw)
    return Instances(boxes, raw.detections.scores, raw.detections.classes, masks)


def _model_inputs(
    images: Sequence[np.ndarray], input_scale: float, size_divisibility: int
) -> tuple[torch.Tensor, list[tuple[int, int]]]:
    tensors = []
    for im in images:
        if im.ndim != 3 or im.shape[2] != 3 or im.dtype != np.uint8:
            raise ValueError(f"expected H x W x 3 uint8 RGB, got {im.shape} {im.dtype}")
        t = torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1).to(torch.float32)
        if input_scale != 1.0:
            size = (max(1, round(im.shape[0] * input_scale)), max(1, round(im.shape[1] * input_scale)))
            t = F.interpolate(t[None], size=size, mode="bilinear", align_corners=False, antialias=True)[0]
        tensors.append(t)
    return batch_images(tensors, size_divisibility)


@torch.no_grad()
def predict(model: LWSISModel, images: Sequence[np.ndarray], input_scale: float = 1.0) -> list[RawPrediction]:
    """Run the model on H x W x 3 uint8 RGB images resized by ``input_scale``."""
    device = next(model.parameters()).device
    batch, sizes = _model_inputs(images, input_scale, model.size_divisibility)
    was_training = model.training
    model.eval()
    try:
        return model.predict(batch.to(device), sizes)
    finally:
        model.train(was_training)


class SegmenterScoreSource:
    """:class:`seg2d.score_source.ScoreMapSource` backed by a trained :class:`LWSISModel`."""

    def __init__(self, model: LWSISModel, input_scale: float = 1.0, batch_size: int = 2) -> None:
        if input_scale <= 0 or batch_size < 1:
            raise ValueError("input_scale must be > 0 and batch_size >= 1")
        self.model = model.eval()
        self.input_scale, self.batch_size = input_scale, batch_size
        self.num_classes = model.fcos.num_classes

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, input_scale: float = 1.0, batch_size: int = 2, device: str = "cpu"
    ) -> "SegmenterScoreSource":
        from .checkpoint import load_checkpoint

        model, _cfg = load_checkpoint(path, device)
        return cls(model, input_scale, batch_size)

    def instances(self, images: Sequence[np.ndarray]) -> list[Instances]:
        """Instances of each image, in that image's pixel frame."""
        out: list[Instances] = []
        for i in range(0, len(images), self.batch_size):
            chunk = images[i : i + self.batch_size]
            for raw, im in zip(predict(self.model, chunk, self.input_scale), chunk):
                out.append(raw_to_outputs(raw, im.shape[:2]))
        return out

    def score_maps(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for i in range(0, len(images), self.batch_size):
            chunk = images[i : i + self.batch_size]
            for raw, im in zip(predict(self.model, chunk, self.input_scale), chunk):
                out.append(combine_scores(raw, self.num_classes, im.shape[:2]).cpu().numpy().astype(np.float32))
        return out
