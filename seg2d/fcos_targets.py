"""FCOS target assignment: which FPN location regresses which ground-truth box.

A location is positive for a box when it lies in the box's centre region (the box centre +- radius *
stride, clipped to the box) and the box's largest ltrb distance from it falls in the level's size range;
ties go to the smallest box. Location i of a stride-s level is pixel i * s + s // 2 (see :mod:`seg2d.layers`).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["FCOSTargets", "assign_targets", "centerness_targets", "level_size_ranges", "make_locations"]

INF = 1e8


def make_locations(
    shapes: list[tuple[int, int]], strides: list[int], device: torch.device | None = None
) -> list[torch.Tensor]:
    """(x, y) image coordinates of every location, per level: [H_l * W_l, 2], row-major like ``flatten``."""
    out = []
    for (h, w), s in zip(shapes, strides):
        ys = torch.arange(h, device=device, dtype=torch.float32) * s + s // 2
        xs = torch.arange(w, device=device, dtype=torch.float32) * s + s // 2
        yy, xx = torch.meshgrid(ys, xs, indexing="ij")
        out.append(torch.stack((xx.reshape(-1), yy.reshape(-1)), dim=1))
    return out


def level_size_ranges(sizes_of_interest: tuple[float, ...]) -> list[tuple[float, float]]:
    """(64, 128) -> [(-1, 64), (64, 128), (128, INF)]: one (lo, hi] range of max-ltrb per level."""
    bounds = [-1.0, *[float(s) for s in sizes_of_interest], INF]
    return list(zip(bounds[:-1], bounds[1:]))


def centerness_targets(reg: torch.Tensor) -> torch.Tensor:
    """sqrt(min(l, r) / max(l, r) * min(t, b) / max(t, b)) for ltrb targets [N, 4] -> [N]."""
    if reg.numel() == 0:
        return reg.new_zeros(reg.shape[0])
    lr = reg[:, [0, 2]]
    tb = reg[:, [1, 3]]
    ratio = (lr.min(dim=1).values / lr.max(dim=1).values) * (tb.min(dim=1).values / tb.max(dim=1).values)
    return ratio.clamp(min=0).sqrt()


@dataclass
class FCOSTargets:
    """Targets of every location of every image, levels concatenated in P3..Pn order."""

    labels: torch.Tensor  # [B, L] class id, num_classes for background
    reg_targets: torch.Tensor  # [B, L, 4] ltrb distances in pixels
    gt_inds: torch.Tensor  # [B, L] index into the image's boxes, -1 for background


def assign_targets(
    locations: torch.Tensor,
    loc_strides: torch.Tensor,
    loc_ranges: torch.Tensor,
    gt_boxes: list[torch.Tensor],
    gt_labels: list[torch.Tensor],
    num_classes: int,
    radius: float = 1.5,
) -> FCOSTargets:
    """Assign FCOS targets.

    Args:
        locations: [L, 2] (x, y) of all levels' locations, concatenated.
        loc_strides: [L] stride of each location's level.
        loc_ranges: [L, 2] (lo, hi) max-ltrb size range of each location's level.
        gt_boxes: per image [K, 4] x1, y1, x2, y2 in pixels.
        gt_labels: per image [K] class ids in [0, num_classes).
        num_classes: background label value.
        radius: centre-sampling radius in strides.
    """
    n_loc = locations.shape[0]
    xs, ys = locations[:, 0:1], locations[:, 1:2]  # [L, 1]
    labels, regs, inds = [], [], []
    for boxes, cls in zip(gt_boxes, gt_labels):
        if boxes.numel() == 0:
            labels.append(torch.full((n_loc,), num_classes, dtype=torch.long, device=locations.device))
            regs.append(locations.new_zeros((n_loc, 4)))
            inds.append(torch.full((n_loc,), -1, dtype=torch.long, device=locations.device))
            continue
        boxes = boxes.to(locations.dtype)
        reg = torch.stack(
            (xs - boxes[None, :, 0], ys - boxes[None, :, 1], boxes[None, :, 2] - xs, boxes[None, :, 3] - ys), dim=2
        )  # [L, K, 4]
        cx = (boxes[:, 0] + boxes[:, 2]) * 0.5
        cy = (boxes[:, 1] + boxes[:, 3]) * 0.5
        r = loc_strides[:, None].to(boxes.dtype) * radius  # [L, 1]
        x0 = torch.maximum(cx[None] - r, boxes[None, :, 0])
        y0 = torch.maximum(cy[None] - r, boxes[None, :, 1])
        x1 = torch.minimum(cx[None] + r, boxes[None, :, 2])
        y1 = torch.minimum(cy[None] + r, boxes[None, :, 3])
        in_centre = torch.stack((xs - x0, ys - y0, x1 - xs, y1 - ys), dim=2).min(dim=2).values > 0  # [L, K]
        max_reg = reg.max(dim=2).values
        in_range = (max_reg >= loc_ranges[:, 0:1]) & (max_reg <= loc_ranges[:, 1:2])
        area = ((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]))[None].expand(n_loc, -1)
        area = torch.where(in_centre & in_range, area, torch.full_like(area, INF))
        min_area, gt_ind = area.min(dim=1)  # [L]
        is_pos = min_area < INF
        lab = torch.where(is_pos, cls.to(torch.long)[gt_ind], torch.full_like(gt_ind, num_classes))
        labels.append(lab)
        regs.append(reg[torch.arange(n_loc, device=locations.device), gt_ind])
        inds.append(torch.where(is_pos, gt_ind, torch.full_like(gt_ind, -1)))
    return FCOSTargets(torch.stack(labels), torch.stack(regs), torch.stack(inds))
