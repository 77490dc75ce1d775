"""GCR: graph consistency regularisation over an instance's LiDAR points (LWSIS).

Nodes are the instance's refined points (up to 100 inside its 3D box plus 100 outside it within its 2D
box). Edges join points that look alike (cosine similarity of detached backbone features, S_img) and/or
lie close in 3D (S_geo = exp(1 - ||p_i - p_j|| / m), m the median nearest-neighbour distance). The loss
asks the mask to give joined points the same label:

    L_g = -(1 / N) sum_ij e_ij log(p_i p_j + (1 - p_i)(1 - p_j)),   N = number of edges.

**Ours:** both endpoints are coupled. The released code broadcasts one operand wrongly, which turns the
pair term into p_j^2 + (1 - p_j)^2 and never relates i to j.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .config import GCRConfig
from .layers import sample_at_pixels

__all__ = ["gcr_edges", "gcr_loss", "geometric_similarity", "image_similarity", "median_nn_distance"]


def image_similarity(features: torch.Tensor, feat_stride: int, coords: torch.Tensor) -> torch.Tensor:
    """S_img = f_i . f_j of L2-normalised, detached features at the nodes: coords [K, G, 2] -> [K, G, G]."""
    k, g, _ = coords.shape
    with torch.no_grad():
        f = sample_at_pixels(features.detach()[None], coords.reshape(1, k * g, 2), feat_stride)[0]  # [C, K*G]
        f = F.normalize(f, dim=0).T.reshape(k, g, features.shape[0])
        return f @ f.transpose(1, 2)


def median_nn_distance(dist: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per graph, the (lower) median over valid nodes of the distance to their nearest valid neighbour.

    dist: [K, G, G]; valid: [K, G]. Graphs with fewer than two valid nodes get 1 (they have no edges).
    """
    k, g, _ = dist.shape
    pair_ok = valid[:, :, None] & valid[:, None, :] & ~torch.eye(g, dtype=torch.bool, device=dist.device)[None]
    nn_d = torch.where(pair_ok, dist, torch.full_like(dist, float("inf"))).min(dim=2).values  # [K, G]
    sorted_d = torch.sort(torch.where(valid, nn_d, torch.full_like(nn_d, float("inf"))), dim=1).values
    n = valid.sum(dim=1)
    med = sorted_d.gather(1, ((n - 1).clamp(min=0) // 2)[:, None])[:, 0]
    return torch.where(n >= 2, med, torch.ones_like(med)).clamp(min=1e-6)


def geometric_similarity(xyz: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """S_geo = exp(-||p_i - p_j|| / m + 1) with m the median nearest-neighbour distance: [K, G, 3] -> [K, G, G]."""
    dist = torch.cdist(xyz, xyz)
    m = median_nn_distance(dist, valid)
    return torch.exp(-dist / m[:, None, None] + 1.0)


def gcr_edges(
    features: torch.Tensor,
    feat_stride: int,
    coords: torch.Tensor,
    xyz: torch.Tensor,
    valid: torch.Tensor,
    cfg: GCRConfig,
    use_img: bool = True,
    use_geo: bool = True,
) -> torch.Tensor:
    """Edge weights e_ij [K, G, G] (no gradient): no self-loops, nothing at padded nodes.

    "combined" (paper): e_ij = [w_img S_img + w_geo S_geo > tau] with the enabled cues; "separate" (released
    code): e_ij = w_img [S_img > tau_img] + w_geo [S_geo >= tau_geo].
    """
    if not (use_img or use_geo):
        raise ValueError("GCR needs image similarity, geometry, or both")
    k, g, _ = coords.shape
    with torch.no_grad():
        s_img = image_similarity(features, feat_stride, coords) if use_img else None
        s_geo = geometric_similarity(xyz.detach().to(torch.float32), valid) if use_geo else None
        zero = coords.new_zeros((k, g, g))
        if cfg.mode == "combined":
            w = zero
            if s_img is not None:
                w = w + cfg.w_img * s_img
            if s_geo is not None:
                w = w + cfg.w_geo * s_geo
            edges = (w > cfg.tau).to(coords.dtype)
        else:
            edges = zero
            if s_img is not None:
                edges = edges + cfg.w_img * (s_img > cfg.tau_img).to(coords.dtype)
            if s_geo is not None:
                edges = edges + cfg.w_geo * (s_geo >= cfg.tau_geo).to(coords.dtype)
        pair_ok = valid[:, :, None] & valid[:, None, :] & ~torch.eye(g, dtype=torch.bool, device=coords.device)[None]
        return edges * pair_ok


def gcr_loss(
    node_logits: torch.Tensor,
    edges: torch.Tensor,
    normaliser: torch.Tensor | float | None = None,
    pair_term: str = "coupled",
) -> torch.Tensor:
    """L_g of P graphs: node_logits [P, G] (mask logits at the nodes), edges [P, G, G] -> scalar.

    log(p_i p_j + (1 - p_i)(1 - p_j)) is evaluated as logaddexp of the both-foreground and
    both-background log-probabilities, with i and j taken from the two different axes. ``normaliser``
    replaces the number of edges (DDP: the mean count over workers). ``pair_term="released"`` takes both
    factors from node j, as the released code does (see GCRConfig).
    """
    log_fg = F.logsigmoid(node_logits)  # [P, G]
    log_bg = F.logsigmoid(-node_logits)
    if pair_term == "coupled":
        log_same = torch.logaddexp(log_fg[:, :, None] + log_fg[:, None, :], log_bg[:, :, None] + log_bg[:, None, :])
    elif pair_term == "released":
        log_same = torch.logaddexp(2 * log_fg[:, None, :], 2 * log_bg[:, None, :]).expand(-1, node_logits.shape[1], -1)
    else:
        raise ValueError(f"pair_term must be coupled or released, got {pair_term!r}")
    n_edges = (edges > 0).sum().clamp(min=1) if normaliser is None else normaliser
    return -(edges * log_same).sum() / n_edges
