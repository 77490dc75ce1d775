"""The LWSIS segmenter: ResNet or EfficientNet-Lite0 + FPN + FCOS/CondInst, trained with BoxInst (+ PLA, + GCR) losses
(or, for the Table-1 reference variants, CondInst's GT-mask dice or PointSup's GT-point loss)."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

import torch
from torch import nn

from .backbone import ResNetBackbone, load_torchvision_state_dict
from .config import Seg2DConfig
from .dynamic_mask_head import DynamicMaskHead
from .efficientnet import EfficientNetLite0, load_lite0_weights
from .fcos import FCOSHead, FCOSOutputs
from .fcos_postprocess import Detections, decode_detections, painting_keep
from .fpn import FPN
from .mask_branch import MaskBranch
from .mask_losses import WeakMaskLoss
from .precision import autocast, resolve_dtype
from .targets import ImageTargets

__all__ = ["LWSISModel", "RawPrediction", "build_model"]

GUIDE_STRIDE = 8  # the detached P3 that guides PLA's label propagation (and GCR's S_img with guide "fpn")

@dataclass
class RawPrediction:
    """One image's detections with their mask probabilities at stride 4 over the padded batch."""

    detections: Detections
    mask_probs: torch.Tensor  # [N, Hm, Wm]
    image_size: tuple[int, int]
    mask_stride: int


class LWSISModel(nn.Module):
    """Weakly supervised CondInst. ``forward`` returns the loss dict; ``predict`` runs inference.

    ``guide_trunk`` (optional) is a frozen copy of the ImageNet trunk whose ``guide_level`` features give
    GCR's S_img. ``compute_dtype`` bf16 runs the network under autocast; its outputs are cast back to fp32.
    """

    def __init__(
        self,
        backbone: ResNetBackbone | EfficientNetLite0,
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
        guide_trunk: EfficientNetLite0 | None = None,
        guide_level: str = "c3",
    ) -> None:
        super().__init__()
        self.backbone, self.fpn, self.fcos = backbone, fpn, fcos
        self.mask_branch, self.mask_head, self.mask_loss = mask_branch, mask_head, mask_loss
        self.score_thresh, self.pre_nms_topk = score_thresh, pre_nms_topk
        self.nms_thresh, self.max_detections = nms_thresh, max_detections
        self.size_divisibility = size_divisibility
        self.guide_trunk, self.guide_level = guide_trunk, guide_level
        if guide_trunk is not None:
            guide_trunk.requires_grad_(False)
        self.compute_dtype = self.trunk_dtype = torch.float32
        self.channels_last = False
        mean, std = backbone.pixel_mean, backbone.pixel_std
        self.register_buffer("pixel_mean", torch.tensor(mean).reshape(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(std).reshape(1, 3, 1, 1), persistent=False)

    def set_compute(
        self, dtype: torch.dtype, channels_last: bool = False, trunk_dtype: torch.dtype | None = None
    ) -> "LWSISModel":
        """Run the network in ``dtype`` (fp32 or bf16 autocast), optionally with NHWC convolutions.

        ``trunk_dtype`` (default ``dtype``) applies to the backbone alone: EfficientNet's depthwise
        convolutions gain nothing from bf16 matrix units and lose time to the casts.
        """
        self.compute_dtype, self.channels_last = dtype, channels_last
        self.trunk_dtype = dtype if trunk_dtype is None else trunk_dtype
        if channels_last:
            self.to(memory_format=torch.channels_last)
        return self

    def train(self, mode: bool = True) -> "LWSISModel":
        super().train(mode)
        if self.guide_trunk is not None:
            self.guide_trunk.eval()  # frozen: its BN statistics never move
        return self

    def _normalise(self, images: torch.Tensor, image_sizes: list[tuple[int, int]]) -> torch.Tensor:
        """The trunk's input normalisation, then zero padding (AdelaiDet pads the normalised image with zeros)."""
        valid = torch.zeros_like(images[:, :1])
        for b, (h, w) in enumerate(image_sizes):
            valid[b, :, :h, :w] = 1.0
        return (images - self.pixel_mean) / self.pixel_std * valid

    def _features(
        self, images: torch.Tensor, image_sizes: list[tuple[int, int]]
    ) -> tuple[dict[str, torch.Tensor], FCOSOutputs, torch.Tensor]:
        """FPN features, FCOS outputs and mask features, in fp32 whatever the compute dtype."""
        if images.shape[-2] % self.size_divisibility or images.shape[-1] % self.size_divisibility:
            raise ValueError(f"pad images to multiples of {self.size_divisibility} (seg2d.targets.batch_images)")
        x = self._normalise(images, image_sizes)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with autocast(self.trunk_dtype, x.device.type):
            trunk = self.backbone(x)
        with autocast(self.compute_dtype, x.device.type):
            feats = self.fpn(trunk)
            levels = [f"p{i}" for i in range(3, self.fpn.top_level + 1)]
            fcos_out = self.fcos([feats[k] for k in levels])
            mask_feats = self.mask_branch(feats)
        if self.compute_dtype != torch.float32:
            feats = {k: v.float() for k, v in feats.items()}
            fcos_out = FCOSOutputs(**{f.name: _to_f32(getattr(fcos_out, f.name)) for f in fields(FCOSOutputs)})
            mask_feats = mask_feats.float()
        return feats, fcos_out, mask_feats.contiguous()

    @torch.no_grad()
    def _guide_features(self, images: torch.Tensor, image_sizes: list[tuple[int, int]],
                        feats: dict[str, torch.Tensor]) -> tuple[torch.Tensor, int]:
        """(features, stride) for GCR's S_img: the frozen ImageNet trunk's, or the detached P3."""
        if self.guide_trunk is None:
            return feats["p3"].detach(), GUIDE_STRIDE
        x = self._normalise(images, image_sizes)
        with autocast(self.trunk_dtype, x.device.type):
            out = self.guide_trunk(x, upto=self.guide_level)[self.guide_level]
        return out.float(), 2 ** (int(self.guide_level[1:]))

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
        gcr_feats = self._guide_features(images, image_sizes, feats) if self.mask_loss.gcr is not None else None
        losses.update(
            self.mask_loss(self.mask_head, mask_feats, feats["p3"].detach(), fcos_out, fcos_targets, images,
                           image_sizes, targets, iteration, generator, gcr_feats)
        )
        return losses

    @torch.no_grad()
    def predict(self, images: torch.Tensor, image_sizes: list[tuple[int, int]],
                min_score: float = 0.0, cross_class_iou: float = 1.0) -> list[RawPrediction]:
        """Detections and their stride-4 mask probabilities for a padded batch.

        ``min_score`` drops detections scoring below it after NMS, before their masks are computed (painting
        keeps only confident instances; the kept ones are exactly those of the unfiltered prediction).
        ``cross_class_iou`` < 1 then also suppresses across classes (``fcos_postprocess.painting_keep``).
        Masks are computed per detection, so either filter equals selecting from the unfiltered prediction.
        """
        _, fcos_out, mask_feats = self._features(images, image_sizes)
        dets = decode_detections(fcos_out, image_sizes, self.score_thresh, self.pre_nms_topk, self.nms_thresh,
                                 self.max_detections)
        if min_score > 0.0 or cross_class_iou < 1.0:
            dets = [d.select(painting_keep(d, min_score, cross_class_iou)) for d in dets]
        im_inds = torch.cat([torch.full((len(d.scores),), b, dtype=torch.long, device=images.device)
                             for b, d in enumerate(dets)])
        logits = self.mask_head.predict_logits(mask_feats, im_inds, torch.cat([d.locations for d in dets]),
                                               torch.cat([d.levels for d in dets]), torch.cat([d.params for d in dets]))
        probs = logits[:, 0].sigmoid().split([len(d.scores) for d in dets])
        return [RawPrediction(d, p, s, self.mask_head.out_stride) for d, p, s in zip(dets, probs, image_sizes)]


def _to_f32(x):
    return x.float() if isinstance(x, torch.Tensor) and x.is_floating_point() else x


def build_backbone(cfg: Seg2DConfig) -> ResNetBackbone | EfficientNetLite0:
    """The trunk a config describes, with the pretrained weights it names loaded."""
    b = cfg.backbone
    if b.kind == "efficientnet_lite0":
        backbone = EfficientNetLite0(frozen_bn=b.norm == "frozen_bn", freeze_blocks=b.freeze_blocks)
        if b.imagenet:
            load_lite0_weights(backbone)
        return backbone
    backbone = ResNetBackbone(b.depth, b.width, b.norm)
    if b.pretrained:
        load_torchvision_state_dict(backbone, b.pretrained)
    return backbone


def build_model(cfg: Seg2DConfig) -> LWSISModel:
    """The model a config describes (loading the pretrained backbone weights it names)."""
    backbone = build_backbone(cfg)
    guide = None
    if cfg.use_gcr and cfg.gcr_use_img and cfg.gcr.guide == "imagenet":
        guide = EfficientNetLite0(frozen_bn=True)
        load_lite0_weights(guide)
    ci = cfg.condinst
    fpn = FPN(backbone.out_channels, cfg.fpn.channels, cfg.fpn.top_level, with_p2=ci.mask_branch_levels[0] == "p2")
    mask_branch = MaskBranch(cfg.fpn.channels, ci.mask_branch_channels, ci.mask_branch_convs, ci.mask_channels,
                             ci.mask_branch_levels, cfg.fcos.norm)
    mask_head = DynamicMaskHead(ci.mask_channels, ci.head_channels, ci.head_layers,
                                (*cfg.fcos.sizes_of_interest, 2.0 * cfg.fcos.sizes_of_interest[-1]),
                                feat_stride=mask_branch.stride, out_stride=4)
    f = cfg.fcos
    fcos = FCOSHead(cfg.fpn.channels, cfg.num_classes, cfg.fpn.strides, mask_head.num_params, f.num_convs, f.norm,
                    f.prior_prob, f.sizes_of_interest, f.focal_alpha, f.focal_gamma, f.center_sample_radius)
    mask_loss = WeakMaskLoss(cfg.boxinst, cfg.pla if cfg.use_pla else None, cfg.gcr if cfg.use_gcr else None,
                             cfg.gcr_use_img, cfg.gcr_use_geo, ci.max_proposals_per_image,
                             mask_head.out_stride, GUIDE_STRIDE, cfg.mask_supervision, cfg.gt)
    model = LWSISModel(backbone, fpn, fcos, mask_branch, mask_head, mask_loss, f.score_thresh, f.pre_nms_topk,
                       f.nms_thresh, f.max_detections, guide_trunk=guide, guide_level=cfg.gcr.guide_level)
    # The CPU numerics the config asks for; training and loading call set_compute again for their device.
    return model.set_compute(resolve_dtype(cfg.compute.precision, "cpu"), cfg.compute.channels_last)
