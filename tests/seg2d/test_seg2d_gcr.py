"""GCR: similarities, edges per variant, the loss value and the gradient at both endpoints of an edge."""
from __future__ import annotations

import math

import pytest
import torch

from seg2d.config import GCRConfig
from seg2d.gcr import gcr_edges, gcr_loss, geometric_similarity, median_nn_distance


def _sig(x):
    return 1.0 / (1.0 + math.exp(-x))


def test_gcr_loss_value():
    logits = torch.tensor([[0.5, -1.0, 3.0]])
    edges = torch.zeros(1, 3, 3)
    edges[0, 0, 1] = edges[0, 1, 0] = 1.0  # one undirected edge between nodes 0 and 1
    p0, p1 = _sig(0.5), _sig(-1.0)
    expected = -math.log(p0 * p1 + (1 - p0) * (1 - p1))
    assert gcr_loss(logits, edges).item() == pytest.approx(expected, rel=1e-6)
    # weighted edges ("separate" mode) scale their term; N counts edges
    edges[0, 0, 2] = 0.2
    p2 = _sig(3.0)
    term02 = -math.log(p0 * p2 + (1 - p0) * (1 - p2))
    assert gcr_loss(logits, edges).item() == pytest.approx((2 * expected + 0.2 * term02) / 3, rel=1e-6)


def test_gcr_gradient_reaches_both_endpoints():
    x = torch.tensor([[0.5, -1.0]], requires_grad=True)
    edges = torch.zeros(1, 2, 2)
    edges[0, 0, 1] = 1.0  # a single directed edge i=0 -> j=1
    gcr_loss(x, edges).backward()
    p0, p1 = _sig(0.5), _sig(-1.0)
    q = p0 * p1 + (1 - p0) * (1 - p1)
    # d/dx_i of -log(p_i p_j + (1-p_i)(1-p_j)) = -(2 p_j - 1) p_i (1 - p_i) / q, and symmetrically for j
    assert x.grad[0, 0].item() == pytest.approx(-(2 * p1 - 1) * p0 * (1 - p0) / q, rel=1e-5)
    assert x.grad[0, 1].item() == pytest.approx(-(2 * p0 - 1) * p1 * (1 - p1) / q, rel=1e-5)
    assert x.grad[0, 0] != 0 and x.grad[0, 1] != 0
    # descent pulls the two probabilities together
    assert x.grad[0, 0] > 0 and x.grad[0, 1] < 0


def test_the_released_pair_term_would_not_couple_the_endpoints():
    """The released code's broadcast makes the term p_j^2 + (1 - p_j)^2: no gradient reaches i."""
    x = torch.tensor([[0.5, -1.0]], requires_grad=True)
    p = torch.sigmoid(x)
    buggy = -torch.log(p[:, None, :] * p[:, None, :] + (1 - p[:, None, :]) * (1 - p[:, None, :]))  # [1, 1, G]
    edges = torch.zeros(1, 2, 2)
    edges[0, 0, 1] = 1.0
    (edges * buggy).sum().backward()
    assert x.grad[0, 0].item() == 0.0  # node i is untouched: what our test above rules out
    # and ours differs in value too
    assert gcr_loss(x.detach(), edges).item() != pytest.approx((edges * buggy).sum().item())


def test_geometric_similarity_uses_median_nearest_neighbour_distance():
    xyz = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [4.0, 0, 0], [9.0, 9, 9]]])
    valid = torch.tensor([[True, True, True, True, False]])
    # valid nearest-neighbour distances 1, 1, 1, 2 -> (lower) median 1
    d = torch.cdist(xyz, xyz)
    assert median_nn_distance(d, valid).item() == pytest.approx(1.0)
    s = geometric_similarity(xyz, valid)
    assert s[0, 0, 1].item() == pytest.approx(1.0)  # exp(-1/1 + 1)
    assert s[0, 0, 2].item() == pytest.approx(math.exp(-1.0))
    assert s[0, 0, 0].item() == pytest.approx(math.e)


def _graph():
    """Nodes 0-2: an equilateral triangle of side 0.3 m, image feature a. Node 3: 0.3 m from node 0 but
    with feature b. Node 4: padding. Every valid node's nearest neighbour is 0.3 m away, so m = 0.3."""
    feats = torch.zeros(2, 4, 8)
    feats[0, :, :4] = 1.0  # pixels x < 32: feature a
    feats[1, :, 4:] = 1.0  # x >= 32: feature b
    coords = torch.tensor([[[4.0, 4.0], [12.0, 4.0], [4.0, 12.0], [52.0, 20.0], [0.0, 0.0]]])
    xyz = torch.tensor([[[0.0, 0, 0], [0.3, 0, 0], [0.15, 0.3 * math.sqrt(3) / 2, 0], [0.0, -0.3, 0], [0.0, 0, 0]]])
    valid = torch.tensor([[True, True, True, True, False]])
    return feats, coords, xyz, valid


def test_combined_edges_need_both_cues():
    feats, coords, xyz, valid = _graph()
    e = gcr_edges(feats, 8, coords, xyz, valid, GCRConfig(mode="combined"), True, True)
    assert e.shape == (1, 5, 5) and not e.requires_grad
    # triangle: 0.15 * 1 + 0.2 * exp(1 - 0.3 / 0.3) = 0.35 > 0.3 -> a clique, no self-loops
    assert torch.equal(e[0, :3, :3], 1.0 - torch.eye(3))
    # node 3 is as close as the triangle's nodes but looks different: 0 + 0.2 = 0.2 -> isolated
    assert e[0, 3].sum() == 0 and e[0, :, 3].sum() == 0
    assert e[0, 4].sum() == 0 and e[0, :, 4].sum() == 0  # padding never joins


def test_combined_geometry_only_edges():
    # a line at x = 0, 0.5, 1.5, 2.5, 3.5: nearest-neighbour distances 0.5, 0.5, 1, 1, 1 -> m = 1;
    # 0.2 exp(1 - d) > 0.3 needs d < 1 - ln 1.5 = 0.59: only the 0.5 m pair joins
    xyz = torch.tensor([[[0.0, 0, 0], [0.5, 0, 0], [1.5, 0, 0], [2.5, 0, 0], [3.5, 0, 0]]])
    valid = torch.ones(1, 5, dtype=torch.bool)
    e = gcr_edges(torch.zeros(2, 4, 8), 8, torch.zeros(1, 5, 2), xyz, valid, GCRConfig(mode="combined"), False, True)
    expected = torch.zeros(1, 5, 5)
    expected[0, 0, 1] = expected[0, 1, 0] = 1.0
    assert torch.equal(e, expected)


def test_separate_edges_weight_each_cue():
    feats, coords, xyz, valid = _graph()
    cfg = GCRConfig(mode="separate")
    img = gcr_edges(feats, 8, coords, xyz, valid, cfg, True, False)
    geo = gcr_edges(feats, 8, coords, xyz, valid, cfg, False, True)
    both = gcr_edges(feats, 8, coords, xyz, valid, cfg, True, True)
    exp_img = torch.zeros(5, 5)
    exp_img[:3, :3] = 0.15 * (1 - torch.eye(3))  # cosine 1 > 0.3 inside the triangle, 0 to node 3
    # S_geo >= 0.5 <=> d <= 0.3 (1 + ln 2) = 0.51 m: the triangle, 3-0 (0.3 m) and 3-1 (0.42 m), not 3-2 (0.56 m)
    exp_geo = 0.2 * (1 - torch.eye(5))
    exp_geo[4, :] = exp_geo[:, 4] = 0.0
    exp_geo[2, 3] = exp_geo[3, 2] = 0.0
    assert torch.allclose(img[0], exp_img) and torch.allclose(geo[0], exp_geo)
    assert torch.allclose(both, img + geo)
    with pytest.raises(ValueError):
        gcr_edges(feats, 8, coords, xyz, valid, cfg, False, False)


def test_image_only_combined_rule_is_rejected_by_the_config():
    from seg2d.config import ConfigError, Seg2DConfig

    with pytest.raises(ConfigError) as err:
        Seg2DConfig(variant="boxinst_gcr_img", gcr=GCRConfig(mode="combined"))
    assert err.value.key == "gcr.tau"
    Seg2DConfig(variant="boxinst_gcr_img", gcr=GCRConfig(mode="separate"))
    Seg2DConfig(variant="boxinst_gcr_geo", gcr=GCRConfig(mode="combined"))  # 0.2 e > 0.3: can fire


def test_the_released_pair_term_option_reproduces_the_released_loss():
    """pair_term="released" equals the released code's term on every edge: value and gradient (i untouched)."""
    torch.manual_seed(0)
    logits = torch.randn(2, 5)
    edges = (torch.rand(2, 5, 5) > 0.5).float() * (1 - torch.eye(5))
    p = torch.sigmoid(logits)
    buggy = -torch.log(p[:, None, :] ** 2 + (1 - p[:, None, :]) ** 2).expand(-1, 5, -1)  # [P, G(i), G(j)]
    expected = (edges * buggy).sum() / (edges > 0).sum()
    assert gcr_loss(logits, edges, pair_term="released").item() == pytest.approx(expected.item(), rel=1e-5)
    x = torch.tensor([[0.5, -1.0]], requires_grad=True)
    one = torch.zeros(1, 2, 2)
    one[0, 0, 1] = 1.0
    gcr_loss(x, one, pair_term="released").backward()
    assert x.grad[0, 0].item() == 0.0 and x.grad[0, 1].item() != 0.0
    with pytest.raises(ValueError, match="pair_term"):
        gcr_loss(logits, edges, pair_term="other")
    with pytest.raises(Exception, match="pair_term"):
        GCRConfig(pair_term="other")
