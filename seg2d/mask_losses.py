"""The mask losses of the segmenter: which proposals, which targets, which weights.

Per image, the positive FCOS locations are the mask proposals; at most ``max_proposals_per_image`` of
them are kept, spread evenly over the ground-truth boxes and ranked by class probability * centerness
(CondInst's TOPK_PROPOSALS_PER_IM). Each proposal's mask is then supervised by its box (BoxInst
projection and colour pairwise terms) and, per variant, by the LiDAR points (PLA) and graph (GCR).

The Table-1 reference variants replace the box terms (``supervision``): "mask" is CondInst's dice loss
against the box's ground-truth mask on the stride-4 grid ("loss_mask"), "points" is PointSup's BCE at
GT-labelled points ("loss_gt_point") beside BoxInst's projection term ("loss_prj", which confines the mask
to its box as PointSup's RoI head does; without it the masks covered the image: 0.49 AP). Their targets
come from :mod:`seg2d.supervision` only. The shared box stage ("projection") keeps the projection term alone.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from trainbase.distributed import reduce_mean

from .boxinst_losses import (
    box_bitmasks, color_similarity, dice_loss, pairwise_loss_map, pairwise_weights, projection_loss,
)
from .config import BoxInstConfig, GCRConfig, GTConfig, PLAConfig
from .dynamic_mask_head import DynamicMaskHead
from .fcos import FCOSOutputs
from .fcos_targets import FCOSTargets
from .gcr import gcr_edges, gcr_loss
from .pla_loss import point_loss, propagate_labels, sample_point_logits, subsample_points
from .targets import ImageTargets

__all__ = ["SUPERVISIONS", "WeakMaskLoss", "gt_mask_cells", "select_proposals", "warmup_factor"]

SUPERVISIONS = ("box", "projection", "mask", "points")  # Seg2DConfig.mask_supervision


def warmup_factor(iteration: int, warmup_iters: int) -> float:
    return 1.0 if warmup_iters <= 0 else min(float(iteration) / warmup_iters, 1.0)


def select_proposals(out: FCOSOutputs, targets: FCOSTargets, per_image: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(image index [P], location index [P]) of the proposals that receive a mask loss."""
    quality = (out.cls_logits.detach().sigmoid().max(dim=2).values * out.ctrness.detach().sigmoid())  # [B, L]
    im_all, loc_all = [], []
    for b in range(targets.gt_inds.shape[0]):
        locs = (targets.gt_inds[b] >= 0).nonzero(as_tuple=True)[0]
        if len(locs) == 0:
            continue
        gts = targets.gt_inds[b, locs]
        per_gt = max(per_image // len(gts.unique()), 1)
        # Sort by quality, then stably by GT: each GT's proposals become a run ordered best first.
        order = quality[b, locs].argsort(descending=True)
        order = order[gts[order].argsort(stable=True)]
        g = gts[order]
        _, counts = torch.unique_consecutive(g, return_counts=True)
        starts = torch.repeat_interleave(torch.cumsum(counts, 0) - counts, counts)
        rank = torch.arange(len(g), device=g.device) - starts
        kept = locs[order[rank < per_gt]]
        im_all.append(torch.full_like(kept, b))
        loc_all.append(kept)
    if not loc_all:
        empty = torch.zeros(0, dtype=torch.long, device=targets.gt_inds.device)
        return empty, empty
    return torch.cat(im_all), torch.cat(loc_all)


def gt_mask_cells(masks: torch.Tensor, mask_hw: tuple[int, int], stride: int = 4) -> torch.Tensor:
    """[K, H, W] model-input masks -> [K, Hm, Wm] float {0, 1} on the stride grid of the padded batch.

    Cell k takes pixel k * stride + stride // 2 (where :func:`box_bitmasks` samples the boxes); cells over
    the padding are 0, as CondInst pads its GT bitmasks.
    """
    hm, wm = mask_hw
    start = stride // 2
    cells = masks[:, start::stride, start::stride][:, :hm, :wm].to(torch.float32)
    out = cells.new_zeros((masks.shape[0], hm, wm))
    out[:, : cells.shape[1], : cells.shape[2]] = cells
    return out


class WeakMaskLoss(nn.Module):
    """BoxInst projection + pairwise, and optionally the PLA point loss and the GCR loss.

    ``supervision`` "mask" or "points" (the reference variants, with ``gt`` their weights) replaces the
    projection + pairwise terms by CondInst's GT-mask dice or PointSup's GT point BCE; "projection" (the
    shared box stage) keeps the projection term alone.
    """

    def __init__(
        self,
        boxinst: BoxInstConfig,
        pla: PLAConfig | None = None,
        gcr: GCRConfig | None = None,
        gcr_use_img: bool = True,
        gcr_use_geo: bool = True,
        max_proposals_per_image: int = 64,
        mask_stride: int = 4,
        feat_stride: int = 8,
        supervision: str = "box",
        gt: GTConfig | None = None,
    ) -> None:
        super().__init__()
        if supervision not in SUPERVISIONS:
            raise ValueError(f"supervision must be one of {SUPERVISIONS}, got {supervision!r}")
        self.supervision, self.gt = supervision, gt if gt is not None else GTConfig()
        self.boxinst, self.pla, self.gcr = boxinst, pla, gcr
        self.gcr_use_img, self.gcr_use_geo = gcr_use_img, gcr_use_geo
        self.max_proposals = max_proposals_per_image
        self.mask_stride, self.feat_stride = mask_stride, feat_stride

    def forward(
        self,
        mask_head: DynamicMaskHead,
        mask_feats: torch.Tensor,
        guide_feats: torch.Tensor,
        fcos_out: FCOSOutputs,
        fcos_targets: FCOSTargets,
        images: torch.Tensor,
        image_sizes: list[tuple[int, int]],
        targets: list[ImageTargets],
        iteration: int,
        generator: torch.Generator | Sequence[torch.Generator] | None = None,
        gcr_feats: tuple[torch.Tensor, int] | None = None,
    ) -> dict[str, torch.Tensor]:
        """Mask losses of one batch.

        Args:
            mask_feats: [B, 8, H/s, W/s] mask-branch output (s = the head's feat_stride, 4 or 8).
            guide_feats: [B, C, H/8, W/8] detached P3, for PLA's label propagation.
            images: [B, 3, H, W] raw RGB in [0, 255] (padded), for the colour affinity.
            generator: randomness of the point draw: one generator, or one per image (what makes a DDP
                run draw exactly what a single process with the same global batch draws).
            gcr_feats: (features, stride) for GCR's S_img; default the detached P3 (guide_feats).

        Every normaliser (proposals, pairwise edges, labelled points, GCR edges) is averaged over DDP
        workers in one collective that every rank reaches, proposals or not.
        """
        im_inds, loc_inds = select_proposals(fcos_out, fcos_targets, self.max_proposals)
        params = fcos_out.params[im_inds, loc_inds]  # [P, num_params]
        logits = mask_head(mask_feats, im_inds, fcos_out.locations[loc_inds], fcos_out.loc_levels[loc_inds], params)
        if len(im_inds) == 0:
            reduce_mean(torch.zeros(4, device=mask_feats.device))
            # No positives: exact zeros that still touch every mask parameter, as DDP requires.
            zero = mask_feats.sum() * 0.0 + fcos_out.params.sum() * 0.0
            return {name: zero for name in self._loss_names()}
        hm, wm = logits.shape[-2:]
        logits = logits[:, 0]  # [P, Hm, Wm]
        # Per image ground truth at mask resolution, then gathered per proposal through a global GT index.
        offsets = torch.tensor([0] + [len(t.boxes) for t in targets], device=logits.device).cumsum(0)
        gt_glob = offsets[im_inds] + fcos_targets.gt_inds[im_inds, loc_inds]  # [P]
        cfg = self.boxinst
        if self.supervision != "mask":
            # PointSup keeps the box: its projection term is what confines the mask to the box (PointSup's own
            # RoI head predicts inside the box only; a full-image CondInst mask needs this term instead).
            bitmasks = torch.cat([box_bitmasks(t.boxes, (hm, wm), self.mask_stride) for t in targets])[gt_glob]
        if self.supervision == "box":
            valid = torch.zeros(images.shape[0], images.shape[2], images.shape[3], device=images.device)
            for b, (h, w) in enumerate(image_sizes):
                valid[b, :h, :w] = 1.0
            sims = torch.stack([
                color_similarity(images[b], valid[b], self.mask_stride, cfg.pairwise_size, cfg.pairwise_dilation)
                for b in range(images.shape[0])
            ])  # [B, 8, Hm, Wm]
            pw_weights = pairwise_weights(sims[im_inds], bitmasks, cfg.color_thresh)  # [P, 8, Hm, Wm]
            sup_count = pw_weights.sum()
        elif self.supervision == "mask":
            gt_cells = torch.cat([gt_mask_cells(self._require(t.gt_masks, "gt_masks"), (hm, wm), self.mask_stride)
                                  for t in targets])[gt_glob]  # [P, Hm, Wm]
            sup_count = logits.new_zeros(())  # the dice is a mean over proposals
        elif self.supervision == "points":
            gt_coords = torch.cat([self._require(t.gt_point_coords, "gt_point_coords") for t in targets])[gt_glob]
            gt_labels = torch.cat([self._require(t.gt_point_labels, "gt_point_labels") for t in targets])[gt_glob]
            sup_count = (gt_labels >= 0).sum().to(logits.dtype)
        else:  # projection: no term with a count of its own
            sup_count = logits.new_zeros(())
        point_t = self._point_targets(guide_feats, targets, image_sizes, gt_glob, generator) if self.pla else None
        if gcr_feats is None:
            gcr_feats = (guide_feats, self.feat_stride)
        gcr_t = self._gcr_targets(*gcr_feats, targets, gt_glob) if self.gcr else None
        zero_count = logits.new_zeros(())
        # Slot 1 normalises the supervision term: pairwise edges (box), labelled GT points (points).
        counts = torch.stack((
            logits.new_tensor(float(len(im_inds))), sup_count,
            (point_t[1] >= 0).sum().to(logits.dtype) if point_t is not None else zero_count,
            (gcr_t[0] > 0).sum().to(logits.dtype) if gcr_t is not None else zero_count,
        ))
        # A normaliser can only be 0 where its loss sums nothing, so any positive floor is exact.
        n_prop, n_pair, n_point, n_edge = reduce_mean(counts).clamp(min=1e-6).unbind()
        losses: dict[str, torch.Tensor] = {}
        if self.supervision != "mask":  # every box-supervised variant (and the box stage) has the projection term
            losses["loss_prj"] = cfg.projection_weight * projection_loss(logits.sigmoid(), bitmasks, n_prop)
        if self.supervision == "box":
            losses["loss_pairwise"] = cfg.pairwise_weight * warmup_factor(iteration, cfg.warmup_iters) * (
                (pairwise_loss_map(logits, cfg.pairwise_size, cfg.pairwise_dilation) * pw_weights).sum() / n_pair
            )
        elif self.supervision == "mask":
            # CondInst: dice between the stride-4 mask probabilities and the GT mask, mean over proposals.
            losses["loss_mask"] = self.gt.mask_weight * dice_loss(logits.sigmoid(), gt_cells).sum() / n_prop
        elif self.supervision == "points":
            gl = sample_point_logits(logits[:, None], gt_coords, self.mask_stride)
            losses["loss_gt_point"] = self.gt.point_weight * point_loss(gl, gt_labels, n_pair)
        if point_t is not None:
            pl = sample_point_logits(logits[:, None], point_t[0], self.mask_stride)
            losses["loss_point"] = (self.pla.loss_weight * warmup_factor(iteration, self.pla.warmup_iters)
                                    * point_loss(pl, point_t[1], n_point))
        if gcr_t is not None:
            node_logits = sample_point_logits(logits[:, None], gcr_t[1], self.mask_stride)
            losses["loss_gcr"] = (self.gcr.loss_weight * warmup_factor(iteration, self.gcr.warmup_iters)
                                  * gcr_loss(node_logits, gcr_t[0], n_edge, self.gcr.pair_term))
        return losses

    def _loss_names(self) -> list[str]:
        names = {"box": ["loss_prj", "loss_pairwise"], "projection": ["loss_prj"], "mask": ["loss_mask"],
                 "points": ["loss_prj", "loss_gt_point"]}[self.supervision]
        return names + (["loss_point"] if self.pla is not None else []) + (["loss_gcr"] if self.gcr is not None else [])

    def _require(self, value: torch.Tensor | None, name: str) -> torch.Tensor:
        if value is None:
            raise ValueError(f"supervision {self.supervision!r} needs ImageTargets.{name} (seg2d.supervision builds it)")
        return value

    def _point_targets(
        self,
        guide_feats: torch.Tensor,
        targets: list[ImageTargets],
        image_sizes: list[tuple[int, int]],
        gt_glob: torch.Tensor,
        generator: torch.Generator | Sequence[torch.Generator] | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """PLA points of each proposal ([P, S', 2] coords, [P, S'] labels), drawn and propagated per GT."""
        cfg = self.pla
        coords, labels = [], []
        for b, t in enumerate(targets):
            if t.point_coords is None or t.point_labels is None:
                raise ValueError("variant uses PLA but ImageTargets.point_coords / point_labels are missing")
            gen = generator[b] if isinstance(generator, (list, tuple)) else generator
            c, lab = subsample_points(t.point_coords, t.point_labels.to(torch.float32), cfg.train_points, gen)
            if cfg.propagate:
                c, lab = propagate_labels(guide_feats[b], self.feat_stride, c, lab, t.boxes, image_sizes[b],
                                          float(self.mask_stride), cfg.propagation_radius, cfg.propagation_tau)
            coords.append(c)
            labels.append(lab)
        return torch.cat(coords)[gt_glob], torch.cat(labels)[gt_glob]

    def _gcr_targets(
        self, guide_feats: torch.Tensor, guide_stride: int, targets: list[ImageTargets], gt_glob: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """GCR edges [P, G, G] (no gradient) and node coordinates [P, G, 2] of each proposal's GT."""
        cfg = self.gcr
        edges, coords = [], []
        for b, t in enumerate(targets):
            if t.gcr_coords is None or t.gcr_xyz is None or t.gcr_valid is None:
                raise ValueError("variant uses GCR but ImageTargets.gcr_coords / gcr_xyz / gcr_valid are missing")
            edges.append(gcr_edges(guide_feats[b], guide_stride, t.gcr_coords, t.gcr_xyz, t.gcr_valid.bool(),
                                   cfg, self.gcr_use_img, self.gcr_use_geo))
            coords.append(t.gcr_coords)
        return torch.cat(edges)[gt_glob], torch.cat(coords)[gt_glob]
