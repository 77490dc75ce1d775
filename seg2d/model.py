"""The LWSIS segmenter: ResNet + FPN + FCOS/CondInst, trained with BoxInst (+ PLA, + GCR) losses."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import nn

from .backbone import ResNetBackbone, load_torchvision_state_dict
from .config import Seg2DConfig
from .dynamic_mask_head import DynamicMaskHead
from .fcos import FCOSHead, FCOSOutputs
from .fcos_postprocess import Detections, decode_detections
from .fpn import FPN
from .mask_branch import MaskBranch
from .mask_losses import WeakMaskLoss
from .targets import ImageTargets

__all__ = ["LWSISModel", "RawPrediction", "build_model"]

# torchvision's ImageNet statistics (RGB, 0..255): what a torchvision-format checkpoint expects.
PIXEL_MEAN = (123.675, 116.28, 103.53)
PIXEL_STD = (58.395, 57.12, 57.375)


@dataclass
class RawPrediction:
    """One image's detections with their mask probabilities at stride 4 over the padded batch."""

    detections: Detections
    mask_probs: torch.Tensor  # [N, Hm, Wm]
    image_size: tuple[int, int]
    mask_stride: int


class LWSISModel(nn.Module):
    """Weakly supervised CondInst. ``forward`` returns the loss dict; ``predict`` runs inference."""

    def __init__(
        self,
        backbone: ResNetBackbone,
        fpn: FPN,
        fcos: FCOSHead,
        mask_branch: MaskBranch,
        mask_head: DynamicMaskHead,
        mask_loss: WeakMaskLoss,
        score_thresh: float = 0.05,
        pre_nms_topk: int = 1000,
        nms_thresh: float = 0.6,
        max_detections: int = 100,
        size_divisibility: int = 32,
    ) -> None:
        super().__init__()
        self.backbone, self.fpn, self.fcos = backbone, fpn, fcos
        self.mask_branch, self.mask_head, self.mask_loss = mask_branch, mask_head, mask_loss
        self.score_thresh, self.pre_nms_topk = score_thresh, pre_nms_topk
        self.nms_thresh, self.max_detections = nms_thresh, max_detections
        self.size_divisibility = size_divisibility
        self.register_buffer("pixel_mean", torch.tensor(PIXEL_MEAN).reshape(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(PIXEL_STD).reshape(1, 3, 1, 1), persistent=False)

    def _features(
        self, images: torch.Tensor, image_sizes: list[tuple[int, int]]
    ) -> tuple[dict[str, torch.Tensor], FCOSOutputs, torch.Tensor]:
        if images.shape[-2] % self.size_divisibility or images.shape[-1] % self.size_divisibility:
            raise ValueError(f"pad images to multiples of {self.size_divisibility} (seg2d.targets.batch_images)")
        valid = torch.zeros_like(images[:, :1])
        for b, (h, w) in enumerate(image_sizes):
            valid[b, :, :h, :w] = 1.0
        # Normalise, then zero the padding (AdelaiDet pads the normalised image with zeros).
        x = (images - self.pixel_mean) / self.pixel_std * valid
        feats = self.fpn(self.backbone(x))
        levels = [f"p{i}" for i in range(3, self.fpn.top_level + 1)]
        fcos_out = self.fcos([feats[k] for k in levels])
        mask_feats = self.mask_branch(feats)
        return feats, fcos_out, mask_feats

    def forward(
        self,
        images: torch.Tensor,
        image_sizes: list[tuple[int, int]],
        targets: list[ImageTargets],
        iteration: int = 0,
        generator: torch.Generator | Sequence[torch.Generator] | None = None,
    ) -> dict[str, torch.Tensor]:
        """Training losses.

        Args:
            images: [B, 3, H, W] float RGB in [0, 255], zero-padded to multiples of 32.
            image_sizes: the unpadded (H, W) of each image.
            targets: one :class:`ImageTargets` per image, in the same pixel frame.
            iteration: the training step, for the loss warm-ups.
            generator: randomness of the per-iteration point draw (one, or one per image).
        """
        feats, fcos_out, mask_feats = self._features(images, image_sizes)
        fcos_targets = self.fcos.targets(fcos_out, [t.boxes for t in targets], [t.labels for t in targets])
        losses = self.fcos.loss(fcos_out, fcos_targets)
        losses.update(
            self.mask_loss(self.mask_head, mask_feats, feats["p3"].detach(), fcos_out, fcos_targets, images,
                           image_sizes, targets, iteration, generator)
        )
        return losses

    @torch.no_grad()
    def predict(self, images: torch.Tensor, image_sizes: list[tuple[int, int]]) -> list[RawPrediction]:
        """Detections and their stride-4 mask probabilities for a padded batch."""
        _, fcos_out, mask_feats = self._features(images, image_sizes)
        dets = decode_detections(fcos_out, image_sizes, self.score_thresh, self.pre_nms_topk, self.nms_thresh,
                                 self.max_detections)
        im_inds = torch.cat([torch.full((len(d.scores),), b, dtype=torch.long, device=images.device)
                             for b, d in enumerate(dets)])
        logits = self.mask_head(mask_feats, im_inds, torch.cat([d.locations for d in dets]),
                                torch.cat([d.levels for d in dets]), torch.cat([d.params for d in dets]))
        probs = logits[:, 0].sigmoid().split([len(d.scores) for d in dets])
        return [RawPrediction(d, p, s, self.mask_head.out_stride) for d, p, s in zip(dets, probs, image_sizes)]


def build_model(cfg: Seg2DConfig) -> LWSISModel:
    """The model a config describes (loading the torchvision backbone weights it names)."""
    b = cfg.backbone
    backbone = ResNetBackbone(b.depth, b.width, b.norm)
    if b.pretrained:
        load_torchvision_state_dict(backbone, b.pretrained)
    fpn = FPN(backbone.out_channels, cfg.fpn.channels, cfg.fpn.top_level)
    ci = cfg.condinst
    mask_head = DynamicMaskHead(ci.mask_channels, ci.head_channels, ci.head_layers,
                                (*cfg.fcos.sizes_of_interest, 2.0 * cfg.fcos.sizes_of_interest[-1]))
    f = cfg.fcos
    fcos = FCOSHead(cfg.fpn.channels, cfg.num_classes, cfg.fpn.strides, mask_head.num_params, f.num_convs, f.norm,
                    f.prior_prob, f.sizes_of_interest, f.focal_alpha, f.focal_gamma, f.center_sample_radius)
    mask_branch = MaskBranch(cfg.fpn.channels, ci.mask_branch_channels, ci.mask_branch_convs, ci.mask_channels,
                             ci.mask_branch_levels, f.norm)
    mask_loss = WeakMaskLoss(cfg.boxinst, cfg.pla if cfg.use_pla else None, cfg.gcr if cfg.use_gcr else None,
                             cfg.gcr_use_img, cfg.gcr_use_geo, ci.max_proposals_per_image,
                             mask_head.out_stride, MaskBranch.stride)
    return LWSISModel(backbone, fpn, fcos, mask_branch, mask_head, mask_loss, f.score_thresh, f.pre_nms_topk,
                      f.nms_thresh, f.max_detections)
