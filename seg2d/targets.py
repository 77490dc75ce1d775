"""Plain-tensor inputs of the segmenter: padded image batches and per-image weak targets.

The data layer (phase 2) fills these from ``scenes`` samples; nothing here knows about datasets.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Sequence

import numpy as np
import torch

from .pla import PLALabels

__all__ = ["ImageTargets", "batch_images"]


def batch_images(
    images: Sequence[np.ndarray | torch.Tensor], size_divisibility: int = 32
) -> tuple[torch.Tensor, list[tuple[int, int]]]:
    """Stack H x W x 3 uint8 RGB arrays (or 3 x H x W tensors) into a zero-padded float batch.

    Returns ([B, 3, Hp, Wp] float32 in [0, 255], [(H, W)] per image); Hp and Wp are the largest sizes
    rounded up to ``size_divisibility`` so every FPN level and the stride-4 masks tile the batch exactly.
    """
    tensors = []
    for im in images:
        t = torch.as_tensor(np.ascontiguousarray(im)) if isinstance(im, np.ndarray) else im
        if t.ndim != 3:
            raise ValueError(f"expected an image with 3 dimensions, got shape {tuple(t.shape)}")
        if isinstance(im, np.ndarray):
            if t.shape[2] != 3:
                raise ValueError(f"expected H x W x 3 RGB, got shape {tuple(t.shape)}")
            t = t.permute(2, 0, 1)
        tensors.append(t.to(torch.float32))
    sizes = [(int(t.shape[1]), int(t.shape[2])) for t in tensors]
    d = size_divisibility
    hp = -(-max(h for h, _ in sizes) // d) * d
    wp = -(-max(w for _, w in sizes) // d) * d
    batch = tensors[0].new_zeros((len(tensors), 3, hp, wp))
    for i, t in enumerate(tensors):
        batch[i, :, : t.shape[1], : t.shape[2]] = t
    return batch, sizes


@dataclass
class ImageTargets:
    """Supervision of one image: 2D boxes and classes, the LiDAR-derived PLA / GCR inputs and, for the
    reference variants only (``Seg2DConfig.uses_gt_masks``, built by :mod:`seg2d.supervision`), the
    ground-truth mask of each box or its GT-labelled points."""

    boxes: torch.Tensor  # [K, 4] x1, y1, x2, y2 pixels of the model input
    labels: torch.Tensor  # [K] class ids (CONVENTIONS order)
    point_coords: torch.Tensor | None = None  # [K, S, 2] PLA points
    point_labels: torch.Tensor | None = None  # [K, S] 1 / 0 / -1
    gcr_coords: torch.Tensor | None = None  # [K, G, 2]
    gcr_xyz: torch.Tensor | None = None  # [K, G, 3]
    gcr_valid: torch.Tensor | None = None  # [K, G] bool
    gt_masks: torch.Tensor | None = None  # [K, H, W] bool, GT mask of each box at the model input (condinst_full)
    gt_point_coords: torch.Tensor | None = None  # [K, P, 2] points drawn in each box (pointsup)
    gt_point_labels: torch.Tensor | None = None  # [K, P] 1 / 0 from the GT mask

    def __post_init__(self) -> None:
        k = self.boxes.shape[0]
        if self.boxes.shape != (k, 4) or self.labels.shape != (k,):
            raise ValueError(
                f"boxes must be [K, 4] and labels [K], got {tuple(self.boxes.shape)}, {tuple(self.labels.shape)}"
            )
        for f in fields(self)[2:]:
            value = getattr(self, f.name)
            if value is not None and value.shape[0] != k:
                raise ValueError(f"{f.name} has {value.shape[0]} instances, boxes have {k}")

    def to(self, device: torch.device | str) -> "ImageTargets":
        moved = {f.name: getattr(self, f.name).to(device) for f in fields(self) if getattr(self, f.name) is not None}
        return replace(self, **moved)

    def scaled(self, factor: float) -> "ImageTargets":
        """The targets of the image resized by ``factor`` (pixel quantities scale; 3D positions do not).

        With pixel centres at integer coordinates a resize maps x to (x + 0.5) * factor - 0.5, the mapping
        of bilinear resizing without aligned corners (cv2.resize, F.interpolate).
        """
        def f(t: torch.Tensor) -> torch.Tensor:
            return (t + 0.5) * factor - 0.5

        if self.gt_masks is not None:
            raise ValueError("ImageTargets.scaled: gt_masks are bitmasks at the model input; resize the image "
                             "and rebuild them with seg2d.supervision instead")

        out = {"boxes": f(self.boxes)}
        if self.point_coords is not None:
            out["point_coords"] = f(self.point_coords)
        if self.gcr_coords is not None:
            out["gcr_coords"] = f(self.gcr_coords)
        if self.gt_point_coords is not None:
            out["gt_point_coords"] = f(self.gt_point_coords)
        return replace(self, **out)

    @classmethod
    def from_arrays(cls, boxes: np.ndarray, labels: np.ndarray, pla: PLALabels | None = None) -> "ImageTargets":
        """Build from numpy boxes / labels and, optionally, :func:`seg2d.pla.pla_labels` output."""
        kw: dict[str, torch.Tensor] = {
            "boxes": torch.as_tensor(np.asarray(boxes, dtype=np.float32).reshape(-1, 4)),
            "labels": torch.as_tensor(np.asarray(labels, dtype=np.int64).reshape(-1)),
        }
        if pla is not None:
            kw.update(
                point_coords=torch.from_numpy(pla.point_coords), point_labels=torch.from_numpy(pla.point_labels),
                gcr_coords=torch.from_numpy(pla.gcr_coords), gcr_xyz=torch.from_numpy(pla.gcr_xyz),
                gcr_valid=torch.from_numpy(pla.gcr_valid),
            )
        return cls(**kw)
