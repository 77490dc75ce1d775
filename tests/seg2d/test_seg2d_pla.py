"""PLA label generation: depth-guided refinement, label assignment, balanced sampling, GCR nodes."""
from __future__ import annotations

import numpy as np
import pytest

from seg2d.config import PLAConfig
from seg2d.pla import (assign_labels, in_box_matrix, pla_labels, refine_points, sample_balanced, sample_gcr_nodes,
                       scaled_window, visible_points)


def _grid(u0, u1, v0, v1, step, depth, offset=0.0):
    u, v = np.meshgrid(np.arange(u0, u1, step) + offset, np.arange(v0, v1, step) + offset)
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)
    return uv, np.full(len(uv), depth)


def _wall_and_object():
    """A far wall (30 m) over the whole image and a near object (8 m) at columns 600-800, rows 400-600.

    The wall points interleaved with the object's are the ones the LiDAR, mounted higher than the camera,
    sees past the object's top edge: in the image they land on the object.
    """
    wall_uv, wall_d = _grid(0, 1600, 0, 900, 8, 30.0)
    obj_uv, obj_d = _grid(600, 801, 400, 601, 8, 8.0, offset=4.0)
    uv = np.concatenate([wall_uv, obj_uv])
    depth = np.concatenate([wall_d, obj_d])
    is_obj = np.r_[np.zeros(len(wall_d), bool), np.ones(len(obj_d), bool)]
    return uv, depth, is_obj


def test_refinement_removes_far_points_showing_through_a_near_object():
    uv, depth, is_obj = _wall_and_object()
    keep = refine_points(uv, depth, (900, 1600), window=30, step_u=10, step_v=5, top_skip=200, depth_ratio=0.25)
    assert keep[is_obj].all(), "the near object's own points are kept"
    u, v = uv[:, 0], uv[:, 1]
    on_object = ~is_obj & (u >= 604) & (u <= 804) & (v >= 404) & (v <= 604)
    assert on_object.sum() > 500 and not keep[on_object].any(), "wall points within the object's extent go"
    # wall points a window plus half a window away from the object are untouched
    far_away = ~is_obj & ((u < 600 - 45) | (u > 805 + 45) | (v < 400 - 30) | (v > 605 + 30))
    assert keep[far_away].all()
    # above row 200 the released code never looks
    assert keep[v < 200].all()


def test_refinement_keeps_a_plain_wall():
    uv, depth = _grid(0, 1600, 0, 900, 8, 30.0)
    depth = depth + np.random.default_rng(0).uniform(0, 3, len(depth))  # within the 25 % ratio
    assert refine_points(uv, depth, (900, 1600)).all()


def _one_window(points):
    uv = np.array([p[:2] for p in points], float)
    depth = np.array([p[2] for p in points], float)
    # a 32 x 32 image with top_skip 0 holds exactly one 30 x 30 window, [0, 30) x [0, 30)
    return refine_points(uv, depth, (32, 32), window=30, step_u=10, step_v=5, top_skip=0)


def test_refinement_window_rules():
    # far point inside the near points' horizontal extent widened by half a window -> removed
    assert _one_window([(10, 20, 5.0), (24, 5, 20.0)]).tolist() == [True, False]
    # ... but not beyond it (29 > 0 + 15)
    assert _one_window([(0, 20, 5.0), (29, 5, 20.0)]).tolist() == [True, True]
    # released-code quirk: a window whose nearest point is on its bottom row is skipped
    assert _one_window([(10, 29, 5.0), (12, 5, 20.0)]).tolist() == [True, True]
    # a depth ratio below 0.25 makes both points near
    assert _one_window([(10, 20, 10.0), (12, 5, 12.4)]).tolist() == [True, True]


def _reference_refine(uv, depth, hw, window, step_u, step_v, top, ratio):
    """Straightforward window loop of the released algorithm, judging every window on the original depths."""
    h, w = hw
    px = np.floor(uv[:, 0] + 0.5).astype(int)
    py = np.floor(uv[:, 1] + 0.5).astype(int)
    noise = np.zeros(len(depth), bool)
    for i in range(top, h, step_v):
        for j in range(0, w, step_u):
            if i >= h - window - 1 or j >= w - window - 1:
                continue
            inside = np.flatnonzero((py >= i) & (py < i + window) & (px >= j) & (px < j + window))
            if len(inside) <= 1:
                continue
            d = depth[inside]
            dmin = d.min()
            if (py[inside][d == dmin] - i).min() == window - 1:
                continue
            near = (d - dmin) / dmin < ratio
            if not near.any():       # a ratio <= 0: no near point, so no column range to be noise in
                continue
            lo = px[inside][near].min() - window / 2
            hi = px[inside][near].max() + window / 2
            far = inside[~near]
            noise[far[(px[far] >= lo) & (px[far] <= hi)]] = True
    return ~noise


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refinement_kernel_equals_the_window_loop(seed):
    rng = np.random.default_rng(seed)
    n = 600
    uv = rng.uniform(-0.4, [160, 120], (n, 2))
    depth = rng.choice([5.0, 9.0, 30.0], n) * rng.uniform(0.9, 1.1, n)
    args = ((120, 160), 30, 10, 5, 20, 0.25)
    got = refine_points(uv, depth, *args)
    ref = _reference_refine(uv, depth, *args)
    assert 0 < (~got).sum() < n
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("seed", range(6))
def test_refinement_kernel_equals_the_window_loop_on_ties_and_other_windows(seed):
    """float32 depths from a few values (so windows tie on their nearest point), windows and steps that do
    not divide each other, and a depth ratio that makes no point near."""
    rng = np.random.default_rng(100 + seed)
    h, w = [(180, 320), (90, 160), (45, 80)][seed % 3]
    n = int(rng.integers(50, 1500))
    uv = rng.uniform(-0.6, [w + 0.4, h + 0.4], (n, 2))
    depth = rng.choice([1.5, 5.0, 9.0, 30.0], n).astype(np.float32)
    window, step_u, step_v = int(rng.integers(3, 31)), int(rng.integers(1, 12)), int(rng.integers(1, 8))
    top, ratio = int(rng.integers(0, h // 3)), [0.25, 1.0, 0.0][seed % 3]
    args = ((h, w), window, step_u, step_v, top, ratio)
    assert np.array_equal(refine_points(uv, depth, *args), _reference_refine(uv, depth, *args))


def test_scaled_window_follows_the_image_height():
    cfg = PLAConfig()
    assert scaled_window(cfg, 900) == (30, 10, 5, 200)
    assert scaled_window(cfg, 450) == (15, 5, 2, 100)  # round(2.5) -> 2 (banker's rounding)


def test_visibility_uses_depth_and_pixel_centres():
    uv = np.array([[10.0, 10.0], [-0.4, 5.0], [-0.6, 5.0], [99.4, 5.0], [99.6, 5.0], [10.0, 10.0]])
    depth = np.array([5.0, 5.0, 5.0, 5.0, 5.0, 0.9])
    assert visible_points(uv, depth, (50, 100), 1.0).tolist() == [True, True, False, True, False, False]


def test_label_assignment():
    uv = np.array([[5.0, 5.0], [15.0, 5.0], [50.0, 50.0], [6.0, 6.0]])
    in_box = np.array([[True, False], [False, False], [False, True], [False, False]])
    boxes = np.array([[0, 0, 20, 10], [40, 40, 60, 60]], float)
    labels = assign_labels(uv, in_box, boxes)
    assert labels.tolist() == [[1, 0, -1, 0], [-1, -1, 1, -1]]
    # the instance-index form gives the same matrix
    assert np.array_equal(in_box_matrix(np.array([0, -1, 1, -1]), 2), in_box)
    with pytest.raises(ValueError):
        in_box_matrix(np.array([0, 2]), 2)


def test_balanced_sampling_and_padding():
    rng = np.random.default_rng(0)
    n = 400
    uv = np.stack([np.arange(n), np.zeros(n)], 1).astype(np.float32)  # u identifies the point
    labels = np.full((3, n), -1, np.int8)
    labels[0, :300] = 1
    labels[0, 300:305] = 0  # only 5 negatives
    labels[1, :7] = 1  # no negative at all
    # instance 2: nothing
    coords, lab = sample_balanced(labels, uv, 100, rng)
    assert coords.shape == (3, 100, 2) and lab.shape == (3, 100)
    assert (lab[0, :50] == 1).all() and (lab[0, 50:] == 0).all()
    pos_u = coords[0, :50, 0].astype(int)
    assert len(set(pos_u)) == 50 and (pos_u < 300).all()  # enough positives: no duplicates
    neg_u = coords[0, 50:, 0].astype(int)
    assert set(neg_u) == {300, 301, 302, 303, 304}  # all five used, padded by re-drawing them
    assert (lab[1, :50] == 1).all() and set(coords[1, :50, 0].astype(int)) <= set(range(7))
    assert (lab[1, 50:] == -1).all()  # no negatives: ignored slots, not invented points
    assert (lab[2] == -1).all()
    # reproducible from the generator, and different for another seed
    again = sample_balanced(labels, uv, 100, np.random.default_rng(0))[0]
    other = sample_balanced(labels, uv, 100, np.random.default_rng(1))[0]
    assert np.array_equal(coords, again) and not np.array_equal(coords, other)


def test_gcr_nodes_caps_and_validity():
    n = 300
    uv = np.stack([np.arange(n), np.zeros(n)], 1).astype(np.float32)
    xyz = np.stack([np.arange(n), np.ones(n), np.zeros(n)], 1).astype(np.float32)
    labels = np.full((2, n), -1, np.int8)
    labels[0, :250] = 1
    labels[0, 250:260] = 0
    coords, pos, valid = sample_gcr_nodes(labels, uv, xyz, 100, 100, np.random.default_rng(0))
    assert coords.shape == (2, 200, 2) and pos.shape == (2, 200, 3)
    assert valid[0, :100].all() and valid[0, 100:110].all() and not valid[0, 110:].any()
    assert len(set(coords[0, :100, 0].astype(int))) == 100  # without replacement
    assert set(coords[0, 100:110, 0].astype(int)) == set(range(250, 260))
    np.testing.assert_array_equal(pos[0, valid[0], 0], coords[0, valid[0], 0])  # xyz travels with its point
    assert not valid[1].any()


def test_pla_pipeline_on_the_crafted_scene():
    uv, depth, is_obj = _wall_and_object()
    xyz = np.c_[uv / 100.0, depth]
    box2d = np.array([[540.0, 340.0, 870.0, 660.0]])  # a loose 2D box: wall around the object gives negatives
    cfg = PLAConfig()
    out = pla_labels(uv, depth, xyz, is_obj.astype(np.int64) - 1, box2d, (900, 1600), cfg, np.random.default_rng(0))
    assert out.point_coords.shape == (1, 100, 2)
    pos = out.point_coords[0][out.point_labels[0] == 1]
    assert len(pos) == 50
    assert ((pos[:, 0] >= 604) & (pos[:, 0] <= 804) & (pos[:, 1] >= 404) & (pos[:, 1] <= 604)).all()
    # without refinement, 625 see-through wall points would be negatives lying on the object; refined,
    # the 50 negatives all come from the wall around it
    unrefined = assign_labels(uv, is_obj[:, None], box2d)[0] == 0
    inside_obj = (uv[:, 0] > 600) & (uv[:, 0] < 804) & (uv[:, 1] > 400) & (uv[:, 1] < 604)
    assert (unrefined & inside_obj).sum() == 625
    neg = out.point_coords[0][out.point_labels[0] == 0]
    assert len(neg) == 50
    assert not ((neg[:, 0] > 600) & (neg[:, 0] < 804) & (neg[:, 1] > 400) & (neg[:, 1] < 604)).any()
    assert out.refined[is_obj].all() and not out.refined.all()
    assert out.gcr_valid[0, :100].all()
