"""BoxInst losses: Lab colour, colour affinity, pairwise and projection terms, box bitmasks."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from seg2d.boxinst_losses import box_bitmasks, color_similarity, pairwise_loss, pairwise_loss_map, projection_loss
from seg2d.color import rgb_to_lab
from seg2d.layers import unfold_wo_center


def _lab(rgb):
    return rgb_to_lab(torch.tensor(rgb, dtype=torch.float32).reshape(3, 1, 1)).flatten().numpy()


def test_rgb_to_lab_reference_colours():
    np.testing.assert_allclose(_lab([255, 255, 255]), [100.0, 0.0, 0.0], atol=0.01)
    np.testing.assert_allclose(_lab([0, 0, 0]), [0.0, 0.0, 0.0], atol=1e-4)
    # sRGB primaries, CIE Lab D65 textbook values
    np.testing.assert_allclose(_lab([255, 0, 0]), [53.24, 80.09, 67.20], atol=0.02)
    np.testing.assert_allclose(_lab([0, 255, 0]), [87.73, -86.18, 83.18], atol=0.02)
    np.testing.assert_allclose(_lab([0, 0, 255]), [32.30, 79.19, -107.86], atol=0.02)


def test_rgb_to_lab_agrees_with_opencv():
    rgb = np.random.default_rng(0).integers(0, 256, (8, 9, 3)).astype(np.uint8)
    ref = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    ours = rgb_to_lab(torch.from_numpy(rgb).permute(2, 0, 1).float()).permute(1, 2, 0).numpy()
    assert np.abs(ours - ref).max() < 0.5  # OpenCV rounds its constants slightly differently


def test_unfold_wo_center_neighbour_order_and_padding():
    x = torch.arange(25.0).reshape(1, 1, 5, 5)
    nb = unfold_wo_center(x, 3, 2)  # [1, 1, 8, 5, 5]
    assert nb.shape == (1, 1, 8, 5, 5)
    # centre pixel (2, 2) = 12: neighbours at offsets (-2,-2), (-2,0), (-2,2), (0,-2), (0,2), (2,-2), (2,0), (2,2)
    assert nb[0, 0, :, 2, 2].tolist() == [0, 2, 4, 10, 14, 20, 22, 24]
    assert nb[0, 0, 0, 0, 0].item() == 0.0 and nb[0, 0, 7, 4, 4].item() == 0.0  # off-image -> zero padding
    assert nb[0, 0, 7, 0, 0].item() == 12.0


def test_box_bitmasks_sample_pixel_centres_at_4k_plus_2():
    # stride-4 cells sample pixels x in {2, 6, 10, 14}, y in {2, 6, 10}: the box [2, 2, 9, 5] holds x 2, 6 and y 2.
    m = box_bitmasks(torch.tensor([[2.0, 2.0, 9.0, 5.0]]), (3, 4), 4)
    expected = torch.zeros(3, 4)
    expected[0, :2] = 1
    assert torch.equal(m[0], expected)


def test_projection_loss_matches_hand_computation():
    probs = torch.tensor([[[0.9, 0.2, 0.3], [0.1, 0.5, 0.0]]])
    box = torch.tensor([[[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]]])
    eps = 1e-5
    # columns: max over y = [0.9, 0.5, 0.3] vs [1, 1, 0]; rows: max over x = [0.9, 0.5] vs [1, 1]
    dice_x = 1 - 2 * 1.4 / (0.81 + 0.25 + 0.09 + 2 + eps)
    dice_y = 1 - 2 * 1.4 / (0.81 + 0.25 + 2 + eps)
    assert projection_loss(probs, box).item() == pytest.approx(dice_x + dice_y, rel=1e-5)
    # a mask equal to its box has (almost) zero loss; one spilling outside is penalised
    assert projection_loss(box, box).item() == pytest.approx(0.0, abs=1e-4)
    assert projection_loss(torch.ones_like(box), box).item() > 0.1


def _three_block_image(c0, c1, c2):
    """A 4 x 12 image made of three 4 x 4 colour blocks -> a 1 x 3 map at stride 4."""
    im = np.zeros((4, 12, 3), dtype=np.float32)
    for i, c in enumerate((c0, c1, c2)):
        im[:, 4 * i : 4 * i + 4] = c
    return torch.from_numpy(im).permute(2, 0, 1)


def test_color_similarity_is_exp_of_half_lab_distance():
    image = _three_block_image((200, 30, 30), (20, 20, 200), (190, 40, 35))
    sim = color_similarity(image, torch.ones(4, 12), stride=4, kernel_size=3, dilation=2)
    assert sim.shape == (8, 1, 3)
    d = np.linalg.norm(_lab([200, 30, 30]) - _lab([190, 40, 35]))
    # with dilation 2 on a 1 x 3 map, cell 0's only neighbour is cell 2 (offset (0, +2), index 4)
    assert sim[4, 0, 0].item() == pytest.approx(math.exp(-d / 2), rel=1e-4)
    assert sim[3, 0, 2].item() == pytest.approx(math.exp(-d / 2), rel=1e-4)
    others = [k for k in range(8) if k != 4]
    assert sim[others, 0, 0].abs().max().item() == 0.0  # off-image neighbours have no affinity
    # padding (invalid pixels) removes the affinity of its neighbours
    valid = torch.ones(4, 12)
    valid[:, 8:] = 0
    assert color_similarity(image, valid)[4, 0, 0].item() == 0.0


def test_pairwise_loss_matches_hand_computation_with_lab_affinity():
    logits = torch.tensor([[[0.5, -3.0, -1.0]]])  # [P=1, 1, 3]
    p0, p2 = 1 / (1 + math.exp(-0.5)), 1 / (1 + math.exp(1.0))
    edge = -math.log(p0 * p2 + (1 - p0) * (1 - p2))
    box = torch.ones(1, 1, 3)
    similar = color_similarity(_three_block_image((200, 30, 30), (20, 20, 200), (201, 30, 30)), torch.ones(4, 12))
    # the two edges (0 -> 2 and 2 -> 0) are similar enough (>= 0.3), cell 1 has no neighbour on the map
    loss = pairwise_loss(logits, similar[None], box, 0.3, 3, 2)
    assert loss.item() == pytest.approx(edge, rel=1e-5)
    # only edges centred inside the box count: drop cell 0 from the box -> only 2 -> 0 remains (same value)
    box0 = torch.tensor([[[0.0, 1.0, 1.0]]])
    assert pairwise_loss(logits, similar[None], box0, 0.3, 3, 2).item() == pytest.approx(edge, rel=1e-5)
    # dissimilar colours (red vs green) fall below the threshold: no edge, loss 0
    different = color_similarity(_three_block_image((200, 30, 30), (20, 20, 200), (30, 200, 30)), torch.ones(4, 12))
    assert different.max().item() < 0.3
    assert pairwise_loss(logits, different[None], box, 0.3, 3, 2).item() == 0.0


def test_pairwise_loss_map_is_stable_for_confident_logits():
    logits = torch.tensor([[[60.0, 0.0, 60.0]]])
    m = pairwise_loss_map(logits, 3, 2)  # [1, 8, 1, 3]
    assert torch.isfinite(m).all()
    assert m[0, 4, 0, 0].item() == pytest.approx(0.0, abs=1e-6)  # both certainly foreground: agreement


def test_pairwise_gradient_pulls_similar_neighbours_together():
    logits = torch.tensor([[[2.0, 0.0, -2.0]]], requires_grad=True)
    sim = color_similarity(_three_block_image((200, 30, 30), (0, 0, 0), (201, 30, 30)), torch.ones(4, 12))
    pairwise_loss(logits, sim[None], torch.ones(1, 1, 3)).backward()
    g = logits.grad[0, 0]
    assert g[0] > 0 and g[2] < 0 and g[1] == 0  # descent moves cells 0 and 2 towards each other
