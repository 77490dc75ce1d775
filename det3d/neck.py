"""The dense BEV neck: CenterPoint's RPN (SECOND-style multi-scale convs, upsampled and concatenated)."""
from __future__ import annotations

import torch
from torch import nn

from det3d.config import ConfigError, NeckConfig
from det3d.distributed import GlobalBatchNorm


def conv_bn_relu(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False),
                         GlobalBatchNorm(cout), nn.ReLU(inplace=True))


class BEVNeck(nn.Module):
    def __init__(self, in_channels: int, cfg: NeckConfig):
        super().__init__()
        self.stages = nn.ModuleList()
        self.ups = nn.ModuleList()
        cin = in_channels
        for i, (n, s, ch, us, uch) in enumerate(zip(cfg.layer_nums, cfg.strides, cfg.channels, cfg.upsample_strides,
                                                   cfg.upsample_channels)):
            if i == 0 and not cfg.first_conv:
                if ch != in_channels:
                    raise ConfigError("neck.channels", f"channels[0] {ch} must equal the BEV's {in_channels} "
                                                       "channels when first_conv is false")
                self.stages.append(nn.Identity())   # the encoder's BEV goes straight to the concat
            else:
                self.stages.append(nn.Sequential(conv_bn_relu(cin, ch, 3, s), *[conv_bn_relu(ch, ch) for _ in range(n)]))
            up = (nn.Conv2d(ch, uch, 1, bias=False) if us == 1
                  else nn.ConvTranspose2d(ch, uch, us, stride=us, bias=False))
            self.ups.append(nn.Sequential(up, GlobalBatchNorm(uch), nn.ReLU(inplace=True)))
            cin = ch
        self.out_channels = cfg.out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[B, C_in, H, W] -> [B, sum(upsample_channels), H, W]."""
        outs = []
        for stage, up in zip(self.stages, self.ups):
            x = stage(x)
            outs.append(up(x))
        return torch.cat(outs, dim=1)
