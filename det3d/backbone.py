"""The sparse 3D encoder (spconv): voxel features -> dense BEV feature map.

CenterPoint's VoxelNet encoder (SpMiddleResNetFHD), sized by config: a subm conv stem, then per stage a
stride-2 sparse conv and blocks (residual basic blocks of two subm convs, or single subm convs), then a
conv that strides z down before the dense BEV view [B, C * D, H, W]. ``z_kernel=1`` builds the
pillar-ish variant: kernels (1, 3, 3), z never strided.
"""
from __future__ import annotations

import spconv.pytorch as spconv
import torch
from torch import nn

from det3d.config import BackboneConfig
from det3d.distributed import GlobalBatchNorm
from det3d.spconv_compat import sparse_conv, subm_conv
from scenes.errors import DataError
from trainbase.distributed import world_size


def _conv_out(n: int, k: int, s: int, p: int) -> int:
    return (n + 2 * p - k) // s + 1


def _conv_bn_relu(conv: nn.Module, ch: int) -> spconv.SparseSequential:
    return spconv.SparseSequential(conv, GlobalBatchNorm(ch), nn.ReLU(inplace=True))


class SparseBasicBlock(spconv.SparseModule):
    """subm conv-BN-ReLU, subm conv-BN, plus the input, ReLU (indices unchanged, so features add)."""

    def __init__(self, ch: int, kernel, key: str):
        super().__init__()
        self.a = _conv_bn_relu(subm_conv(ch, ch, kernel, key), ch)
        self.b = spconv.SparseSequential(subm_conv(ch, ch, kernel, key), GlobalBatchNorm(ch))

    def forward(self, x: spconv.SparseConvTensor) -> spconv.SparseConvTensor:
        out = self.b(self.a(x))
        return out.replace_feature(torch.relu(out.features + x.features))


class SparseEncoder(nn.Module):
    """Args: in_channels of the VFE features; grid (nx, ny, nz); the backbone config."""

    def __init__(self, in_channels: int, grid: tuple[int, int, int], cfg: BackboneConfig):
        super().__init__()
        nx, ny, nz = grid
        kz = cfg.z_kernel
        k = (kz, 3, 3)
        self.spatial_shape = [nz, ny, nx]                         # spconv wants (z, y, x)
        layers: list[nn.Module] = [_conv_bn_relu(subm_conv(in_channels, cfg.channels[0], k, "subm0"), cfg.channels[0])]
        cin, depth, h, w = cfg.channels[0], nz, ny, nx
        for i, (ch, nb) in enumerate(zip(cfg.channels, cfg.blocks)):
            key = f"subm{i}"
            if i > 0:
                sz = 2 if (kz == 3 and depth > 1) else 1
                pz = 1 if kz == 3 else 0
                layers.append(_conv_bn_relu(sparse_conv(cin, ch, k, (sz, 2, 2), (pz, 1, 1), f"down{i}"), ch))
                depth, h, w = _conv_out(depth, kz, sz, pz), _conv_out(h, 3, 2, 1), _conv_out(w, 3, 2, 1)
            for _ in range(nb):
                layers.append(SparseBasicBlock(ch, k, key) if cfg.residual
                              else _conv_bn_relu(subm_conv(ch, ch, k, key), ch))
            cin = ch
        # squeeze z (CenterPoint: kernel (3, 1, 1), stride (2, 1, 1)); a 1x1x1 conv when little z is left
        kz_out, sz_out = (3, 2) if depth >= 3 else (1, 1)
        layers.append(_conv_bn_relu(sparse_conv(cin, cfg.out_channels, (kz_out, 1, 1), (sz_out, 1, 1), 0, "out"),
                                    cfg.out_channels))
        self.bev_depth = _conv_out(depth, kz_out, sz_out, 0)
        self.net = spconv.SparseSequential(*layers)
        self.out_channels = cfg.out_channels * self.bev_depth
        self.bev_hw = (h, w)
        self.stride = cfg.stride

    def forward(self, features: torch.Tensor, coords: torch.Tensor, batch_size: int) -> torch.Tensor:
        """features [V, C], coords [V, 4] int32 (batch, z, y, x) -> BEV [B, C_out * D, H, W].

        A batch without a voxel (every point outside ``voxel.point_range``) has the empty tensor's dense view,
        zeros: spconv's convolutions reject empty indices, so it is returned without them. Under DDP training
        the sparse BatchNorms' all-reduces cannot be skipped on one rank, so there it is an error.
        """
        if features.shape[0] == 0:
            if self.training and world_size() > 1:
                raise DataError(None, "voxel.point_range", "this rank's batch has no voxel inside the point range; "
                                                           "under DDP every rank's sparse BatchNorm must run")
            return features.new_zeros((batch_size, self.out_channels, *self.bev_hw))
        x = spconv.SparseConvTensor(features, coords, self.spatial_shape, batch_size)
        dense = self.net(x).dense()                                  # [B, C, D, H, W]
        b, c, d, h, w = dense.shape
        return dense.reshape(b, c * d, h, w)
