"""Inference: images -> instances (boxes, scores, classes, masks) and -> per-pixel class score maps.

Score-map rule. With instance k of class c_k, score s_k and mask probability m_k(x):

    S_c(x) = max over instances k with c_k = c of  s_k * m_k(x)          (per foreground class)
    F(x)   = sum_c S_c(x)
    background(x) = max(0, 1 - F(x)) / max(1, F(x)),   class c(x) = S_c(x) / max(1, F(x))

So where instances of one class overlap, the most confident one speaks (no double counting); where
instances of different classes overlap so much that F > 1, the classes share the pixel in proportion and
the background gets 0; elsewhere the background takes what the instances leave. The channels sum to 1.
S_c is formed at the mask stride (4) and interpolated (bilinearly, straight from the cell grid) to the
output pixels before the rule is applied.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from .config import check_input_scale
from .data import resize_image
from .efficientnet import EfficientNetLite0
from .model import LWSISModel, RawPrediction
from .targets import batch_images

__all__ = ["BinaryInstances", "Instances", "SegmenterScoreSource", "binary_masks", "combine_scores", "inference_copy", "predict", "raw_to_outputs"]


@dataclass
class Instances:
    """One image's instances, in the pixel frame of the image passed in."""

    boxes: torch.Tensor  # [N, 4] xyxy
    scores: torch.Tensor  # [N]
    classes: torch.Tensor  # [N] class ids
    masks: torch.Tensor  # [N, H, W] mask probabilities

    def binary_masks(self, threshold: float = 0.5) -> torch.Tensor:
        return self.masks > threshold


@dataclass
class BinaryInstances:
    """One image's instances with binary masks in the layout pycocotools encodes."""

    boxes: torch.Tensor  # [N, 4] xyxy
    scores: torch.Tensor  # [N]
    classes: torch.Tensor  # [N]
    masks: np.ndarray  # [H, W, N] bool, Fortran order


def _cell_coords(out_len: int, model_len: int, stride: int, device: torch.device) -> torch.Tensor:
    """[out_len] continuous stride-``stride`` cell coordinate of each output pixel centre.

    Output pixel x sits at model-input pixel (x + 0.5) * model_len / out_len - 0.5 (pixel centres at
    integers), and cell k of a stride-s map at model pixel k * s + s // 2 (seg2d.layers).
    """
    x = torch.arange(out_len, device=device, dtype=torch.float32)
    return ((x + 0.5) * (model_len / out_len) - 0.5 - stride // 2) / stride


def _sample_cells(maps: torch.Tensor, cy: torch.Tensor, cx: torch.Tensor) -> torch.Tensor:
    """Bilinear values of [N, h, w] cell maps at rows ``cy`` x columns ``cx`` (cell units), clamped at the
    border -> [N, len(cy), len(cx)]. Each output depends on its own coordinates only, so a crop computed
    from slices of cy / cx equals the same crop of the dense result exactly."""
    n, h, w = maps.shape
    gx = cx / max(w - 1, 1) * 2.0 - 1.0
    gy = cy / max(h - 1, 1) * 2.0 - 1.0
    grid = torch.stack(torch.broadcast_tensors(gx[None, :], gy[:, None]), dim=-1)  # [Ho, Wo, 2] as (x, y)
    out = F.grid_sample(maps[:, None], grid[None].expand(n, -1, -1, -1), mode="bilinear", padding_mode="border",
                        align_corners=True)
    return out[:, 0]


def _to_image_frame(maps: torch.Tensor, stride: int, model_hw: tuple[int, int], out_hw: tuple[int, int]) -> torch.Tensor:
    """[N, Hm, Wm] stride-4 maps over the padded batch -> [N, H, W] over the original image.

    One bilinear interpolation from the cell grid straight to the output pixels (at input_scale 1 this is
    AdelaiDet's aligned bilinear upsampling; otherwise it avoids a second, resampling interpolation).
    """
    if maps.shape[0] == 0:
        return maps.new_zeros((0, *out_hw))
    cy = _cell_coords(out_hw[0], model_hw[0], stride, maps.device)
    cx = _cell_coords(out_hw[1], model_hw[1], stride, maps.device)
    return _sample_cells(maps, cy, cx)


def _interp_rows(coords: torch.Tensor, n: int) -> torch.Tensor:
    """[len(coords), n] bilinear weights of a length-n cell axis at continuous cell ``coords``, clamped at the
    border: the 1-D factor of ``_sample_cells`` (grid_sample, align_corners, border padding)."""
    t = coords.clamp(0, n - 1)
    i0 = t.floor().clamp(max=max(n - 2, 0)).long()
    frac = t - i0
    mat = coords.new_zeros((len(coords), n))
    rows = torch.arange(len(coords), device=coords.device)
    mat[rows, i0] = 1.0 - frac
    if n > 1:
        mat[rows, i0 + 1] += frac
    return mat


def _to_image_frame_separable(maps: torch.Tensor, stride: int, model_hw: tuple[int, int],
                              out_hw: tuple[int, int]) -> torch.Tensor:
    """``_to_image_frame`` as two matrix products (equal to float rounding): for a few dense channels at the
    full image resolution it is several times faster than grid_sample."""
    a_h = _interp_rows(_cell_coords(out_hw[0], model_hw[0], stride, maps.device), maps.shape[-2])  # [H, h]
    a_w = _interp_rows(_cell_coords(out_hw[1], model_hw[1], stride, maps.device), maps.shape[-1])  # [W, w]
    return a_h @ maps @ a_w.T  # [N, H, W]


def binary_masks(raw: RawPrediction, out_hw: tuple[int, int], threshold: float = 0.5) -> np.ndarray:
    """[H, W, N] bool (Fortran order, what pycocotools encodes) = ``_to_image_frame(...) > threshold``, exactly.

    Bilinear interpolation never exceeds its four source cells, so an output pixel can pass the
    threshold only within one cell of a cell that does: each instance is interpolated inside that
    window only, which at 800 x 450 is tens of times cheaper than the dense masks.
    """
    probs = raw.mask_probs
    n = probs.shape[0]
    out = np.zeros((*out_hw, n), dtype=bool, order="F")
    if n == 0:
        return out
    cy = _cell_coords(out_hw[0], raw.image_size[0], raw.mask_stride, probs.device)
    cx = _cell_coords(out_hw[1], raw.image_size[1], raw.mask_stride, probs.device)
    hot = probs > threshold  # [N, h, w]
    rows_any, cols_any = hot.any(dim=2), hot.any(dim=1)  # [N, h], [N, w]
    h, w = probs.shape[1:]
    ar_h, ar_w = torch.arange(h, device=probs.device), torch.arange(w, device=probs.device)
    # Hot window of every instance at once: first / last hot row and column (-1 / h for none).
    r0 = torch.where(rows_any, ar_h, h).min(dim=1).values
    r1 = torch.where(rows_any, ar_h, -1).max(dim=1).values
    c0 = torch.where(cols_any, ar_w, w).min(dim=1).values
    c1 = torch.where(cols_any, ar_w, -1).max(dim=1).values
    # Output pixels whose cell coordinate lies within one cell of the window (all of them towards a
    # border the window touches: coordinates beyond the last cell clamp onto it).
    y0 = torch.where(r0 == 0, 0, torch.searchsorted(cy, (r0 - 1).to(cy.dtype), right=False))
    y1 = torch.where(r1 == h - 1, len(cy), torch.searchsorted(cy, (r1 + 1).to(cy.dtype), right=True))
    x0 = torch.where(c0 == 0, 0, torch.searchsorted(cx, (c0 - 1).to(cx.dtype), right=False))
    x1 = torch.where(c1 == w - 1, len(cx), torch.searchsorted(cx, (c1 + 1).to(cx.dtype), right=True))
    live = rows_any.any(dim=1)
    for k, a, b, c, d in zip(*(t.tolist() for t in (torch.nonzero(live).flatten(), y0[live], y1[live], x0[live],
                                                     x1[live]))):
        if b > a and d > c:
            out[a:b, c:d, k] = (_sample_cells(probs[k : k + 1], cy[a:b], cx[c:d])[0] > threshold).cpu().numpy()
    return out


def combine_scores(raw: RawPrediction, num_classes: int, out_hw: tuple[int, int]) -> torch.Tensor:
    """The (1 + num_classes, H, W) score map of one prediction (see the module docstring for the rule)."""
    det = raw.detections
    hm, wm = raw.mask_probs.shape[-2:]
    if len(det.scores):
        vals = det.scores[:, None] * raw.mask_probs.reshape(len(det.scores), -1)  # [N, Hm*Wm]
        # The per-class max over the rows, 0 for a class without instances: rows grouped by class and reduced by
        # segment. Equal bit for bit to scatter_reduce_(amax, include_self) into zeros (a max is exact in any
        # order), and 2x faster on CPU (12 vs 26 ms at 100 instances on 80 x 48 cells, loaded machine).
        order = torch.argsort(det.classes)
        counts = torch.bincount(det.classes, minlength=num_classes)
        per_class = torch.segment_reduce(vals[order], "max", lengths=counts, axis=0, initial=0.0)
    else:
        per_class = raw.mask_probs.new_zeros((num_classes, hm * wm))
    per_class = _to_image_frame_separable(per_class.reshape(num_classes, hm, wm), raw.mask_stride, raw.image_size,
                                          out_hw)
    per_class = per_class.clamp(0.0, 1.0)
    fg = per_class.sum(dim=0, keepdim=True)
    denom = fg.clamp(min=1.0)
    return torch.cat(((1.0 - fg).clamp(min=0.0) / denom, per_class / denom), dim=0)


def raw_to_outputs(raw: RawPrediction, out_hw: tuple[int, int], with_masks: bool = True) -> Instances:
    """Rescale a prediction from the model frame to an image of size out_hw (masks left empty [N, 0, 0]
    when ``with_masks`` is False)."""
    sy = out_hw[0] / raw.image_size[0]
    sx = out_hw[1] / raw.image_size[1]
    scale = raw.detections.boxes.new_tensor([sx, sy, sx, sy])
    boxes = (raw.detections.boxes + 0.5) * scale - 0.5  # pixel centres at integers (seg2d.layers)
    if with_masks:
        masks = _to_image_frame(raw.mask_probs, raw.mask_stride, raw.image_size, out_hw)
    else:
        masks = raw.mask_probs.new_zeros((len(raw.detections.scores), 0, 0))
    return Instances(boxes, raw.detections.scores, raw.detections.classes, masks)


def _model_inputs(
    images: Sequence[np.ndarray], input_scale: float, size_divisibility: int
) -> tuple[torch.Tensor, list[tuple[int, int]]]:
    tensors = []
    for im in images:
        if im.ndim != 3 or im.shape[2] != 3 or im.dtype != np.uint8:
            raise ValueError(f"expected H x W x 3 uint8 RGB, got {im.shape} {im.dtype}")
        small = resize_image(im, input_scale)  # the training resize (seg2d.data)
        tensors.append(torch.from_numpy(np.ascontiguousarray(small)).permute(2, 0, 1).to(torch.float32))
    return batch_images(tensors, size_divisibility)


@torch.no_grad()
def predict(model: LWSISModel, images: Sequence[np.ndarray], input_scale: float = 1.0,
            min_score: float = 0.0, cross_class_iou: float = 1.0) -> list[RawPrediction]:
    """Run the model on H x W x 3 uint8 RGB images resized by ``input_scale`` (``min_score`` and
    ``cross_class_iou``: see :meth:`LWSISModel.predict`)."""
    device = next(model.parameters()).device
    batch, sizes = _model_inputs(images, input_scale, model.size_divisibility)
    was_training = model.training
    model.eval()
    try:
        return model.predict(batch.to(device), sizes, min_score, cross_class_iou)
    finally:
        model.train(was_training)


def inference_copy(model: LWSISModel) -> LWSISModel:
    """An eval-mode copy of ``model`` for inference: the Lite0 trunk's frozen BatchNorms folded into its convs
    (the same function to float rounding, ~1.5x faster) and no GCR guide trunk (training only)."""
    out = copy.deepcopy(model).eval()
    out.guide_trunk = None
    if isinstance(out.backbone, EfficientNetLite0) and out.backbone.frozen_bn:
        out.backbone.fold_batchnorm()
    return out


class SegmenterScoreSource:
    """Images -> score maps (the contract of :mod:`seg2d.score_source`) from a trained :class:`LWSISModel`;
    ``seg2d.paint_source`` adapts it to painting's ``ScoreSource``.

    Args:
        model: the trained model (not modified: inference runs on :func:`inference_copy` of it).
        input_scale: image resize before the model (the training scale, see ``from_checkpoint``).
        batch_size: images per forward.
        min_score: keep only detections scoring at least this (0: all the model returns, score >= its
            ``fcos.score_thresh``). Painting uses a higher one: fewer masks to compute, no faint ones painted.
        map_size: "image" gives score maps at each image's resolution; "model" at the model's input
            resolution (the image resized by ``input_scale``), which covers the same image: the masks are
            stride-4 cells of that input, so finer maps only interpolate, and at 800 x 450 the dense
            full-resolution maps cost more than the network.
        cross_class_iou: below 1, keep only the higher-scoring of two detections of different classes whose
            boxes overlap by more than this (``fcos_postprocess.cross_class_keep``; 1: off).
        depth_gate_margin: with :meth:`score_maps_and_windows`, the margin in metres of each map's depth
            windows (``seg2d.depth_gate``); None: no windows.
        depth_gate_quantile: the order statistic of an instance's depths its window centres on (0.5: median).
        ground_height: with :meth:`score_maps_and_windows`, drop the instances whose keyframe points lie below
            this many metres above the ego frame's ground (``seg2d.ground_filter``); None: keep them.
    """

    def __init__(self, model: LWSISModel, input_scale: float = 1.0, batch_size: int = 2,
                 min_score: float = 0.0, map_size: str = "image", cross_class_iou: float = 1.0,
                 depth_gate_margin: float | None = None, depth_gate_quantile: float = 0.5,
                 ground_height: float | None = None) -> None:
        check_input_scale(input_scale, "input_scale")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if map_size not in ("image", "model"):
            raise ValueError(f"map_size must be image or model, got {map_size!r}")
        self.map_size = map_size
        if not 0.0 <= min_score < 1.0:
            raise ValueError(f"min_score must be in [0, 1), got {min_score}")
        if not 0.0 < cross_class_iou <= 1.0:
            raise ValueError(f"cross_class_iou must be in (0, 1], got {cross_class_iou}")
        self.cross_class_iou = cross_class_iou
        if depth_gate_margin is not None and not depth_gate_margin >= 0:
            raise ValueError(f"depth_gate_margin must be >= 0 metres or None, got {depth_gate_margin}")
        if not 0.0 <= depth_gate_quantile <= 1.0:
            raise ValueError(f"depth_gate_quantile must be in [0, 1], got {depth_gate_quantile}")
        self.depth_gate_margin, self.depth_gate_quantile = depth_gate_margin, depth_gate_quantile
        if ground_height is not None and not ground_height >= 0:
            raise ValueError(f"ground_height must be >= 0 metres or None, got {ground_height}")
        self.ground_height = ground_height
        self.model = inference_copy(model)
        self.input_scale, self.batch_size, self.min_score = input_scale, batch_size, min_score
        self.num_classes = model.fcos.num_classes

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, input_scale: float | None = None, batch_size: int = 2, device: str = "cpu",
        min_score: float = 0.0, map_size: str = "image", precision: str | None = None,
        cross_class_iou: float = 1.0, depth_gate_margin: float | None = None, depth_gate_quantile: float = 0.5,
        ground_height: float | None = None,
    ) -> "SegmenterScoreSource":
        """``input_scale=None`` runs the model at the scale it was trained at (``input.scale``): the
        receptive fields and FCOS levels were learned at that object size, so full-resolution input shifts
        every object to a coarser level than it was trained on. ``precision`` (fp32, bf16 or auto,
        ``seg2d.precision``) overrides the checkpoint's ``compute.precision`` for inference alone: bf16 pays
        in inference on CPUs where it does not in training (docs/BENCHMARKS.md)."""
        from .checkpoint import load_segmenter
        from .precision import resolve_dtype

        if input_scale is not None:  # before the (slow) load: a bad scale needs no checkpoint to be named
            check_input_scale(input_scale, "input_scale")
        dtype = None if precision is None else resolve_dtype(precision, device)  # a bad value fails before the load
        model, cfg = load_segmenter(path, device)
        if dtype is not None:
            model.set_compute(dtype, cfg.compute.channels_last)
        return cls(model, cfg.input.scale if input_scale is None else input_scale, batch_size, min_score,
                   map_size, cross_class_iou, depth_gate_margin, depth_gate_quantile, ground_height)

    def _predictions(self, images: Sequence[np.ndarray]) -> Iterator[tuple[RawPrediction, np.ndarray]]:
        """(raw prediction, image) of each image, run ``batch_size`` images at a time."""
        for i in range(0, len(images), self.batch_size):
            chunk = images[i : i + self.batch_size]
            yield from zip(predict(self.model, chunk, self.input_scale, self.min_score, self.cross_class_iou), chunk)

    def instances(self, images: Sequence[np.ndarray]) -> list[Instances]:
        """Instances of each image, in that image's pixel frame."""
        return [raw_to_outputs(raw, im.shape[:2]) for raw, im in self._predictions(images)]

    def binary_instances(self, images: Sequence[np.ndarray], threshold: float = 0.5) -> list["BinaryInstances"]:
        """Instances with binary masks (probability > threshold), [H, W, N] bool, computed window-wise."""
        out: list[BinaryInstances] = []
        for raw, im in self._predictions(images):
            inst = raw_to_outputs(raw, im.shape[:2], with_masks=False)
            out.append(BinaryInstances(inst.boxes, inst.scores, inst.classes, binary_masks(raw, im.shape[:2], threshold)))
        return out

    def _map_hw(self, raw: RawPrediction, image: np.ndarray) -> tuple[int, int]:
        return image.shape[:2] if self.map_size == "image" else raw.image_size

    def _score_map(self, raw: RawPrediction, hw: tuple[int, int]) -> np.ndarray:
        return np.asarray(combine_scores(raw, self.num_classes, hw).cpu().numpy(), dtype=np.float32)  # no copy

    @property
    def needs_lidar(self) -> bool:
        """Whether the maps need each image's keyframe LiDAR points (:meth:`score_maps_and_windows`)."""
        return self.depth_gate_margin is not None or self.ground_height is not None

    def score_maps(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        """One (NUM_SCORE_CHANNELS, h, w) float32 map per image, at the resolution ``map_size`` names."""
        if self.ground_height is not None:
            raise ValueError("ground_height drops instances by their LiDAR points: use score_maps_and_windows")
        return [self._score_map(raw, self._map_hw(raw, im)) for raw, im in self._predictions(images)]

    def score_maps_and_windows(self, images: Sequence[np.ndarray],
                               points: Sequence[tuple[np.ndarray, np.ndarray]],
                               heights: Sequence[np.ndarray] | None = None,
                               ) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
        """``score_maps`` plus each map's (2, h, w) depth window (``seg2d.depth_gate``), from ``points``: per
        image, (uv [P, 2], depth [P]) of its keyframe LiDAR points in view, and with a ``ground_height``
        ``heights``: per image, those points' ego-frame heights [P] (``seg2d.ground_filter`` drops the
        instances lying on the ground first). Windows are None without a ``depth_gate_margin``."""
        from .depth_gate import depth_windows
        from .ground_filter import drop_ground_instances

        if len(points) != len(images):
            raise ValueError(f"{len(points)} point sets for {len(images)} images")
        if self.ground_height is not None and (heights is None or len(heights) != len(images)):
            raise ValueError(f"ground_height needs one height array per image, got "
                             f"{'none' if heights is None else len(heights)} for {len(images)} images")
        maps, windows = [], []
        for i, ((raw, im), (uv, depth)) in enumerate(zip(self._predictions(images), points)):
            if self.ground_height is not None:
                raw = drop_ground_instances(raw, uv, heights[i], im.shape[:2], self.ground_height)
            hw = self._map_hw(raw, im)
            maps.append(self._score_map(raw, hw))
            windows.append(None if self.depth_gate_margin is None else
                           depth_windows(raw, uv, depth, im.shape[:2], hw, self.depth_gate_margin,
                                         quantile=self.depth_gate_quantile))
        return maps, windows
