"""FCOS head with the CondInst controller; it computes its own detection losses."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from trainbase.distributed import reduce_mean as _reduce_mean

from .fcos_losses import giou_loss, sigmoid_focal_loss
from .fcos_targets import FCOSTargets, assign_targets, centerness_targets, level_size_ranges, make_locations
from .layers import Scale, make_norm

__all__ = ["FCOSHead", "FCOSOutputs"]


@dataclass
class FCOSOutputs:
    """Per-location predictions, levels concatenated P3..Pn, each level row-major."""

    cls_logits: torch.Tensor  # [B, L, C]
    reg: torch.Tensor  # [B, L, 4] ltrb in units of the level stride (non-negative)
    ctrness: torch.Tensor  # [B, L]
    params: torch.Tensor  # [B, L, P] dynamic mask head parameters
    locations: torch.Tensor  # [L, 2] (x, y) pixels
    loc_levels: torch.Tensor  # [L] level index (0 = P3)
    loc_strides: torch.Tensor  # [L]


def _tower(channels: int, num_convs: int, norm: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for _ in range(num_convs):
        layers += [nn.Conv2d(channels, channels, 3, padding=1, bias=norm == "none"), make_norm(norm, channels), nn.ReLU()]
    return nn.Sequential(*layers)


class FCOSHead(nn.Module):
    """Classification, ltrb regression, centerness and the CondInst controller, shared over levels."""

    def __init__(
        self,
        in_channels: int,
        num_classes: int,
        strides: tuple[int, ...],
        num_params: int,
        num_convs: int = 2,
        norm: str = "gn",
        prior_prob: float = 0.01,
        sizes_of_interest: tuple[float, ...] = (64.0, 128.0),
        focal_alpha: float = 0.25,
        focal_gamma: float = 2.0,
        center_sample_radius: float = 1.5,
    ) -> None:
        super().__init__()
        if len(sizes_of_interest) != len(strides) - 1:
            raise ValueError("sizes_of_interest needs one value fewer than there are levels")
        self.num_classes = num_classes
        self.strides = tuple(strides)
        self.size_ranges = level_size_ranges(sizes_of_interest)
        self.focal_alpha, self.focal_gamma = focal_alpha, focal_gamma
        self.radius = center_sample_radius
        self.cls_tower = _tower(in_channels, num_convs, norm)
        self.bbox_tower = _tower(in_channels, num_convs, norm)
        self.cls_logits = nn.Conv2d(in_channels, num_classes, 3, padding=1)
        self.bbox_pred = nn.Conv2d(in_channels, 4, 3, padding=1)
        self.ctrness = nn.Conv2d(in_channels, 1, 3, padding=1)
        # CondInst puts the controller on the box tower: instance-level geometry lives there.
        self.controller = nn.Conv2d(in_channels, num_params, 3, padding=1)
        self.scales = nn.ModuleList([Scale(1.0) for _ in strides])
        for m in [*self.cls_tower, *self.bbox_tower, self.cls_logits, self.bbox_pred, self.ctrness, self.controller]:
            if isinstance(m, nn.Conv2d):
                nn.init.normal_(m.weight, std=0.01)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        # Focal-loss prior: every location starts at p = prior_prob, so the many negatives don't swamp
        # the first iterations.
        nn.init.constant_(self.cls_logits.bias, -math.log((1 - prior_prob) / prior_prob))

    def forward(self, features: list[torch.Tensor]) -> FCOSOutputs:
        cls_all, reg_all, ctr_all, par_all, shapes = [], [], [], [], []
        for level, x in enumerate(features):
            b, _, h, w = x.shape
            shapes.append((h, w))
            cls_t = self.cls_tower(x)
            box_t = self.bbox_tower(x)
            cls_all.append(self.cls_logits(cls_t).flatten(2).transpose(1, 2))  # [B, H*W, C]
            # FCOS with normalised targets: ltrb in strides, kept >= 0 by relu.
            reg_all.append(F.relu(self.scales[level](self.bbox_pred(box_t))).flatten(2).transpose(1, 2))  # [B, H*W, 4]
            ctr_all.append(self.ctrness(box_t).flatten(1))  # [B, H*W]
            par_all.append(self.controller(box_t).flatten(2).transpose(1, 2))  # [B, H*W, P]
        device = features[0].device
        locs = make_locations(shapes, list(self.strides), device)
        levels = torch.cat([torch.full((len(l),), i, dtype=torch.long, device=device) for i, l in enumerate(locs)])
        strides = torch.tensor(self.strides, dtype=torch.float32, device=device)[levels]
        return FCOSOutputs(
            cls_logits=torch.cat(cls_all, 1),
            reg=torch.cat(reg_all, 1),
            ctrness=torch.cat(ctr_all, 1),
            params=torch.cat(par_all, 1),
            locations=torch.cat(locs, 0),
            loc_levels=levels,
            loc_strides=strides,
        )

    def targets(self, out: FCOSOutputs, gt_boxes: list[torch.Tensor], gt_labels: list[torch.Tensor]) -> FCOSTargets:
        ranges = torch.tensor(self.size_ranges, dtype=torch.float32, device=out.locations.device)[out.loc_levels]
        return assign_targets(out.locations, out.loc_strides, ranges, gt_boxes, gt_labels, self.num_classes, self.radius)

    def loss(self, out: FCOSOutputs, targets: FCOSTargets) -> dict[str, torch.Tensor]:
        """Focal loss / #pos, GIoU weighted by centerness target / sum of centerness targets, centerness BCE / #pos."""
        labels = targets.labels.reshape(-1)
        pos = labels != self.num_classes
        num_pos = _reduce_mean(pos.sum().to(torch.float32)).clamp(min=1.0)
        cls_logits = out.cls_logits.reshape(-1, self.num_classes)
        cls_target = torch.zeros_like(cls_logits)
        cls_target[pos, labels[pos]] = 1.0
        loss_cls = sigmoid_focal_loss(cls_logits, cls_target, self.focal_alpha, self.focal_gamma) / num_pos

        strides = out.loc_strides[None].expand(targets.labels.shape).reshape(-1)
        reg_t = (targets.reg_targets.reshape(-1, 4) / strides[:, None])[pos]  # in strides, like the prediction
        reg_p = out.reg.reshape(-1, 4)[pos]
        ctr_p = out.ctrness.reshape(-1)[pos]
        ctr_t = centerness_targets(reg_t)
        ctr_norm = _reduce_mean(ctr_t.sum()).clamp(min=1e-6)
        loss_loc = giou_loss(reg_p, reg_t, ctr_t) / ctr_norm
        loss_ctr = F.binary_cross_entropy_with_logits(ctr_p, ctr_t, reduction="sum") / num_pos
        if not pos.any():
            # Keep every head in the graph (DDP needs all parameters to receive a gradient).
            zero = out.reg.sum() * 0 + out.ctrness.sum() * 0
            loss_loc, loss_ctr = zero, zero
        return {"loss_fcos_cls": loss_cls, "loss_fcos_loc": loss_loc, "loss_fcos_ctr": loss_ctr}
