"""CondInst dynamic mask head: per-instance 1x1-conv stacks whose weights the controller predicts.

Each instance's input is the shared mask features plus two channels of coordinates relative to the
location that predicted it (divided by its level's size of interest), so a single set of mask features
serves every instance. With 8 + 2 input channels, 8 hidden channels and 3 layers the head has
(10*8 + 8) + (8*8 + 8) + (8*1 + 1) = 169 parameters. The parameter vector is laid out as AdelaiDet's:
all weights (layer by layer, [out, in] row-major), then all biases.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .fcos_targets import make_locations
from .layers import gather_rows, upsample_cells

__all__ = ["DynamicMaskHead", "dynamic_param_layout"]


def dynamic_param_layout(
    in_channels: int = 8, channels: int = 8, num_layers: int = 3, rel_coords: bool = True
) -> tuple[list[int], list[int]]:
    """(weight counts, bias counts) per layer of the dynamic head."""
    c_in = in_channels + (2 if rel_coords else 0)
    weights, biases = [], []
    for layer in range(num_layers):
        c_out = 1 if layer == num_layers - 1 else channels
        c_prev = c_in if layer == 0 else channels
        weights.append(c_prev * c_out)
        biases.append(c_out)
    return weights, biases


class DynamicMaskHead(nn.Module):
    """Turns controller outputs into mask logits at stride ``out_stride`` (4) over the padded image."""

    def __init__(
        self,
        in_channels: int = 8,
        channels: int = 8,
        num_layers: int = 3,
        sizes_of_interest: tuple[float, ...] = (64.0, 128.0, 256.0),
        feat_stride: int = 8,
        out_stride: int = 4,
    ) -> None:
        super().__init__()
        if feat_stride % out_stride:
            raise ValueError("feat_stride must be a multiple of out_stride")
        self.in_channels, self.channels, self.num_layers = in_channels, channels, num_layers
        self.feat_stride, self.out_stride = feat_stride, out_stride
        self.weight_nums, self.bias_nums = dynamic_param_layout(in_channels, channels, num_layers)
        # Relative coordinates are divided by the level's size of interest, so they stay O(1) for objects
        # of the size that level handles.
        self.register_buffer("soi", torch.tensor(sizes_of_interest, dtype=torch.float32), persistent=False)

    @property
    def num_params(self) -> int:
        return sum(self.weight_nums) + sum(self.bias_nums)

    def _split(self, params: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        n = params.shape[0]
        parts = torch.split(params, self.weight_nums + self.bias_nums, dim=1)
        ws, bs = parts[: self.num_layers], parts[self.num_layers :]
        c_in = self.in_channels + 2
        weights, biases = [], []
        for layer in range(self.num_layers):
            c_out = 1 if layer == self.num_layers - 1 else self.channels
            c_prev = c_in if layer == 0 else self.channels
            weights.append(ws[layer].reshape(n, c_out, c_prev))  # [P, out, in]
            biases.append(bs[layer].reshape(n, c_out, 1))  # [P, out, 1]
        return weights, biases

    def forward(
        self,
        mask_feats: torch.Tensor,
        im_inds: torch.Tensor,
        locations: torch.Tensor,
        levels: torch.Tensor,
        params: torch.Tensor,
    ) -> torch.Tensor:
        """Mask logits of P instances.

        Args:
            mask_feats: [B, C, Hf, Wf] mask-branch output at ``feat_stride``.
            im_inds: [P] image of each instance.
            locations: [P, 2] (x, y) of the FCOS location that predicted it.
            levels: [P] FPN level index of that location.
            params: [P, num_params] controller output.
        Returns:
            [P, 1, Hf * feat_stride / out_stride, Wf * feat_stride / out_stride] logits.
        """
        b, c, hf, wf = mask_feats.shape
        p = params.shape[0]
        grid = make_locations([(hf, wf)], [self.feat_stride], mask_feats.device)[0]  # [Hf*Wf, 2]
        if p == 0:
            up = self.feat_stride // self.out_stride
            return mask_feats.new_zeros((0, 1, hf * up, wf * up))
        rel = (locations[:, None, :] - grid[None]) / self.soi[levels][:, None, None]  # [P, Hf*Wf, 2]
        x = torch.cat((rel.transpose(1, 2), gather_rows(mask_feats, im_inds).reshape(p, c, hf * wf)), dim=1)  # [P, C+2, Hf*Wf]
        weights, biases = self._split(params)
        for layer, (w, bias) in enumerate(zip(weights, biases)):
            x = torch.bmm(w, x) + bias  # [P, out, Hf*Wf]
            if layer < self.num_layers - 1:
                x = F.relu(x)
        logits = x.reshape(p, 1, hf, wf)
        return upsample_cells(logits, self.feat_stride, self.out_stride)  # [P, 1, Hm, Wm]

    @torch.no_grad()
    def predict_logits(
        self,
        mask_feats: torch.Tensor,
        im_inds: torch.Tensor,
        locations: torch.Tensor,
        levels: torch.Tensor,
        params: torch.Tensor,
    ) -> torch.Tensor:
        """What :meth:`forward` computes (same arguments and result, equal to float rounding), for inference.

        The first layer is linear in [rel coords; features], and the relative coordinates are affine in the
        cell grid: W_rel @ (loc - g) / soi = W_rel @ loc / soi - (W_rel / soi) @ g. So the first layer of
        every instance of image b is one GEMM against that image's [features; grid], shared by all of
        them, instead of building a [P, C + 2, H*W] input per instance (8x faster at ~80 instances).
        """
        b, c, hf, wf = mask_feats.shape
        p = params.shape[0]
        if p == 0:
            return self.forward(mask_feats, im_inds, locations, levels, params)
        grid = make_locations([(hf, wf)], [self.feat_stride], mask_feats.device)[0]  # [Hf*Wf, 2]
        weights, biases = self._split(params)
        w_rel = weights[0][:, :, :2] / self.soi[levels][:, None, None]  # [P, out, 2]
        w_first = torch.cat((weights[0][:, :, 2:], -w_rel), dim=2)  # [P, out, C + 2]
        b_first = biases[0] + w_rel @ locations[:, :, None]  # [P, out, 1]
        out = mask_feats.new_empty((p, 1, hf * wf))
        for img in torch.unique(im_inds).tolist():
            sel = torch.nonzero(im_inds == img).flatten()
            x_img = torch.cat((mask_feats[img].reshape(c, hf * wf), grid.T), dim=0)  # [C + 2, Hf*Wf]
            x = (w_first[sel].reshape(-1, c + 2) @ x_img).reshape(len(sel), -1, hf * wf) + b_first[sel]
            for layer in range(1, self.num_layers):
                x = torch.baddbmm(biases[layer][sel], weights[layer][sel], F.relu(x))  # [P_b, out, Hf*Wf]
            out[sel] = x
        return upsample_cells(out.reshape(p, 1, hf, wf), self.feat_stride, self.out_stride)
