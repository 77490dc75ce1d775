"""painting.metrics.bleed_sources: where the points painted a class outside every GT box come from."""
from __future__ import annotations

import numpy as np
import pytest

from painting.metrics import BLEED_SOURCES, bleed_sources, gt_channels, same_points
from scenes.layout import PAINTED_DIMS, SCORES_START
from scenes.structures import Boxes3D

REF, NEAR, FAR = (BLEED_SOURCES.index(n) for n in ("reference", "near", "far"))


def _painted(xyz: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Points at ``xyz`` whose top channel is ``top`` (-1: seen by no camera, all scores 0)."""
    out = np.zeros((len(xyz), PAINTED_DIMS), np.float32)
    out[:, :3] = xyz
    seen = top >= 0
    out[np.flatnonzero(seen), SCORES_START + top[seen]] = 1.0
    return out


def _one_car() -> Boxes3D:
    # a 2 m wide, 4 m long, 1.5 m high car at the origin, axis-aligned (length along x)
    return Boxes3D.create(np.zeros((1, 3)), np.array([[2.0, 4.0, 1.5]]), np.zeros(1), np.zeros(1, np.int64))


def test_each_bleeding_point_gets_one_source_and_the_rest_none():
    xyz = np.array([[0.0, 0.0, 0.0],    # inside the car: not background
                    [2.5, 0.0, 0.0],    # 0.5 m beyond its front face
                    [0.0, 1.9, 0.0],    # 0.9 m beside it
                    [0.0, 2.2, 0.0],    # 1.2 m beside it
                    [9.0, 9.0, 0.0],    # far away
                    [9.0, 9.0, 0.0],    # far away, painted background
                    [9.0, 9.0, 0.0]])   # far away, seen by no camera
    top = np.array([1, 1, 3, 1, 1, 0, -1])
    painted, boxes = _painted(xyz, top), _one_car()
    gt, _ = gt_channels(painted, boxes)
    src = bleed_sources(painted, gt, boxes, margin=1.0)
    assert src.tolist() == [-1, NEAR, NEAR, FAR, FAR, -1, -1]
    assert bleed_sources(painted, gt, boxes, margin=1.5).tolist() == [-1, NEAR, NEAR, NEAR, FAR, -1, -1]
    # a reference that paints the far point a class too takes it; one painting it background leaves it
    ref = _painted(xyz, np.array([1, 0, 0, 0, 2, 0, 0]))
    assert bleed_sources(painted, gt, boxes, 1.0, ref).tolist() == [-1, NEAR, NEAR, FAR, REF, -1, -1]
    with pytest.raises(ValueError, match="not the same points"):
        bleed_sources(painted, gt, boxes, 1.0, ref[:-1])


def test_sources_partition_the_bleed_on_random_scenes():
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = int(rng.integers(0, 6))
        boxes = Boxes3D.create(rng.uniform(-20, 20, (m, 3)), rng.uniform(0.5, 6.0, (m, 3)), rng.uniform(-3, 3, m),
                               rng.integers(0, 10, m))
        xyz = rng.uniform(-25, 25, (500, 3))
        painted = _painted(xyz, rng.integers(-1, 11, 500))
        gt, _ = gt_channels(painted, boxes)
        ref = _painted(xyz, rng.integers(-1, 11, 500))
        src = bleed_sources(painted, gt, boxes, 1.0, ref)
        top = painted[:, SCORES_START:].argmax(axis=1)
        bleeding = (gt == 0) & (painted[:, SCORES_START:].sum(axis=1) > 0) & (top > 0)
        assert np.array_equal(src >= 0, bleeding)
        # without a reference, its points fall to near or far; the others keep their source
        alone = bleed_sources(painted, gt, boxes, 1.0)
        assert np.array_equal(alone[src != REF], src[src != REF]) and not (alone == REF).any()
        # a near point lies within the margin of a box: a larger margin only moves far points to near
        wider = bleed_sources(painted, gt, boxes, 3.0)
        assert not ((alone == NEAR) & (wider == FAR)).any()


def test_gt_channels_of_a_frame_without_boxes_is_all_background():
    boxes = Boxes3D.create(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))
    gt, inside = gt_channels(_painted(np.ones((4, 3)), np.zeros(4, np.int64)), boxes)
    assert gt.tolist() == [0, 0, 0, 0] and inside.shape == (4, 0)


def test_same_points_compares_positions_in_order_not_scores():
    a = _painted(np.arange(12, dtype=np.float32).reshape(4, 3), np.array([0, 1, 2, -1]))
    b = _painted(a[:, :3].copy(), np.array([3, 3, 0, 0]))
    assert same_points(a, b) and same_points(a, a)
    assert not same_points(a, b[:-1]) and not same_points(a, b[::-1])
    b[2, 1] += 0.01
    assert not same_points(a, b)
