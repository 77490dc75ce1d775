"""The PLA point loss, point sampling of mask logits, per-iteration point draws and label propagation."""
from __future__ import annotations

import math

import pytest
import torch

from seg2d.layers import sample_at_pixels
from seg2d.pla_loss import point_loss, propagate_labels, sample_point_logits, subsample_points


def test_point_loss_matches_hand_computation():
    logits = torch.tensor([[0.0, 2.0, -1.0]])
    labels = torch.tensor([[1.0, 0.0, -1.0]])  # the third is ignored
    expected = (math.log(2.0) + math.log(1.0 + math.exp(2.0))) / 2
    assert point_loss(logits, labels).item() == pytest.approx(expected, rel=1e-6)


def test_point_loss_without_labels_is_a_connected_zero():
    logits = torch.randn(2, 4, requires_grad=True)
    loss = point_loss(logits, torch.full((2, 4), -1.0))
    loss.backward()
    assert loss.item() == 0.0 and torch.equal(logits.grad, torch.zeros(2, 4))


def test_mask_logits_are_sampled_bilinearly_at_image_pixels():
    # stride-4 cell (r, c) sits on pixel (4c + 2, 4r + 2)
    logits = torch.arange(12.0).reshape(1, 1, 3, 4)
    pts = torch.tensor([[[2.0, 2.0], [6.0, 2.0], [4.0, 2.0], [14.0, 10.0], [4.0, 4.0]]])
    got = sample_point_logits(logits, pts, 4)[0]
    assert got.tolist() == pytest.approx([0.0, 1.0, 0.5, 11.0, (0 + 1 + 4 + 5) / 4])


def test_stride8_sampling_uses_the_fcos_locations():
    fmap = torch.arange(6.0).reshape(1, 1, 2, 3)
    # stride-8 cell (r, c) at pixel (8c + 4, 8r + 4)
    got = sample_at_pixels(fmap, torch.tensor([[[4.0, 4.0], [20.0, 12.0], [8.0, 4.0]]]), 8)[0, 0]
    assert got.tolist() == pytest.approx([0.0, 5.0, 0.5])


def test_point_loss_gradient_reaches_only_the_cells_around_the_points():
    logits = torch.zeros(1, 1, 4, 4, requires_grad=True)
    pl = sample_point_logits(logits, torch.tensor([[[6.0, 6.0]]]), 4)  # exactly cell (1, 1)
    point_loss(pl, torch.ones(1, 1)).backward()
    g = logits.grad[0, 0]
    assert g[1, 1] < 0 and (g.abs() > 0).sum() == 1


def test_subsample_points_is_balanced():
    coords = torch.arange(200.0).reshape(1, 100, 2)
    labels = torch.cat([torch.ones(50), torch.zeros(50)])[None]
    gen = torch.Generator().manual_seed(0)
    c, lab = subsample_points(coords, labels, 20, gen)
    assert c.shape == (1, 20, 2) and (lab[0, :10] == 1).all() and (lab[0, 10:] == 0).all()
    # the drawn coordinates are stored points carrying their own label
    idx = (c[0, :, 0] / 2).long()
    assert torch.equal(labels[0, idx], lab[0])
    assert len(set(idx.tolist())) == 20
    # an instance without negatives gets ignored negative slots
    c2, lab2 = subsample_points(coords, torch.cat([torch.ones(50), -torch.ones(50)])[None], 20, gen)
    assert (lab2[0, :10] == 1).all() and (lab2[0, 10:] == -1).all()


def _two_region_features():
    """[C=2, 8, 16] stride-8 features: unit vector e0 left of x = 64 (columns 0-7), e1 right of it."""
    f = torch.zeros(2, 8, 16)
    f[0, :, :8] = 1.0
    f[1, :, 8:] = 1.0
    return f


def test_label_propagation_follows_feature_similarity():
    feats = _two_region_features()
    coords = torch.tensor([[[28.0, 36.0], [60.0, 36.0], [28.0, 12.0]]])
    labels = torch.tensor([[1.0, 0.0, -1.0]])
    boxes = torch.tensor([[0.0, 0.0, 127.0, 63.0]])
    c, lab = propagate_labels(feats, 8, coords, labels, boxes, (64, 128), spacing=4.0, radius=1, tau=0.9)
    assert c.shape == (1, 3 + 3 * 8, 2) and lab.shape == (1, 27)
    assert torch.equal(lab[0, :3], labels[0])  # originals first
    nb = lab[0, 3:].reshape(3, 8)
    assert (nb[0] == 1).all()  # deep in the left region: every neighbour inherits the positive
    # at x = 60, the neighbours at x = 64 lie between the regions' centres: features blend, similarity
    # drops below tau, no propagation; the neighbours at x = 56 and 60 do get the label
    nx = c[0, 3 + 8 : 3 + 16, 0]
    assert (nb[1][nx < 64] == 0).all() and (nb[1][nx >= 64] == -1).all()
    assert (nb[2] == -1).all()  # ignored points propagate nothing


def test_label_propagation_stays_inside_the_box():
    feats = _two_region_features()
    coords = torch.tensor([[[20.0, 20.0]]])
    boxes = torch.tensor([[18.0, 18.0, 40.0, 40.0]])
    c, lab = propagate_labels(feats, 8, coords, torch.ones(1, 1), boxes, (64, 128), 4.0, 1, 0.9)
    inside = (c[0, 1:, 0] >= 18) & (c[0, 1:, 1] >= 18)
    assert (lab[0, 1:][inside] == 1).all() and (lab[0, 1:][~inside] == -1).all()
    assert int(inside.sum()) == 3  # only (24, 20), (20, 24) and (24, 24)
