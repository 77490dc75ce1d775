"""Voxel feature encoders: a voxel's points -> one feature vector per voxel, the sparse encoder's input.

``MeanVFE`` passes through the per-voxel channel means that the data pipeline computed (CenterPoint).
``PointNetVFE`` is PointPillars' learned point feature net, applied to 3D voxels: every kept point enters with
its own channels (raw or painted, the same way) and its offsets to the voxel's point mean and centre
(:func:`det3d.voxelize.point_features`); linear-BN-ReLU layers run per point and a max over each voxel's
points pools them. Between layers the voxel's max is appended to each of its points, as PointPillars does.
"""
from __future__ import annotations

import torch
from torch import nn

from det3d.config import VFEConfig
from det3d.distributed import GlobalBatchNorm

# per-point decoration added to the input channels: offsets to the voxel mean (3) and centre (3)
POINT_DECORATION = 6


def voxel_max(x: torch.Tensor, point_voxel: torch.Tensor, num_voxels: int) -> torch.Tensor:
    """[P, C] point features -> [V, C], the max over each voxel's points; ``point_voxel`` must be sorted (the
    data pipeline sorts points by voxel) and every voxel must have a point. A segment reduction, because
    scatter_reduce's amax backward took 4 of 6 s per step on a 900k-point batch (segment_reduce: 0.7 s)."""
    if x.shape[0] == 0:  # no point, so no voxel; segment_reduce cannot reduce an empty input
        return x.new_zeros((num_voxels, x.shape[1]))
    lengths = torch.bincount(point_voxel, minlength=num_voxels)
    return torch.segment_reduce(x, "max", lengths=lengths, axis=0)


class MeanVFE(nn.Module):
    """The identity on the pipeline's voxel means; ``out_channels`` = the input's channels."""

    def __init__(self, channels: int):
        super().__init__()
        self.out_channels = channels

    def forward(self, voxel_features: torch.Tensor, point_features: torch.Tensor | None,
                point_voxel: torch.Tensor | None) -> torch.Tensor:
        return voxel_features


class PointNetVFE(nn.Module):
    """Args: channels of a point in the input (scenes.layout's raw or painted count); the VFE config."""

    def __init__(self, channels: int, cfg: VFEConfig):
        super().__init__()
        cin = channels + POINT_DECORATION
        layers = []
        for i, width in enumerate(cfg.channels):
            # the doubled width of later inputs is the per-voxel max concatenated to each point
            layers.append(nn.ModuleDict({"linear": nn.Linear(cin if i == 0 else 2 * cin, width, bias=False),
                                         "norm": GlobalBatchNorm(width)}))
            cin = width
        self.layers = nn.ModuleList(layers)
        self.out_channels = cfg.channels[-1]

    def forward(self, voxel_features: torch.Tensor, point_features: torch.Tensor | None,
                point_voxel: torch.Tensor | None) -> torch.Tensor:
        if point_features is None or point_voxel is None:
            raise ValueError("the pointnet VFE needs the batch's point features (voxelize(..., with_points=True))")
        n_vox = voxel_features.shape[0]
        if len(point_voxel) > 1 and not bool((point_voxel[1:] >= point_voxel[:-1]).all()):
            raise ValueError("point_voxel must be sorted (det3d.voxelize.point_features sorts the points by voxel)")
        x = point_features
        for i, layer in enumerate(self.layers):
            if i > 0:
                x = torch.cat([x, voxel_max(x, point_voxel, n_vox)[point_voxel]], dim=1)
            x = torch.relu(layer["norm"](layer["linear"](x)))
        return voxel_max(x, point_voxel, n_vox)


def build_vfe(channels: int, cfg: VFEConfig) -> nn.Module:
    return PointNetVFE(channels, cfg) if cfg.kind == "pointnet" else MeanVFE(channels)
