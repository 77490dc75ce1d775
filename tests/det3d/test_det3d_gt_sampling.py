"""GT-sampling database: built with every channel (painted scores survive), pasted without collisions."""
import numpy as np
from hypothesis import given, settings, strategies as st

from det3d.gt_sampling import GTDatabase, build_database, sample_ground_truth
from det3d.nms import bev_intersections
from det3d_testlib import paint_by_boxes, points_inside
from scenes.geometry import points_in_boxes
from scenes.structures import Boxes3D


def _painted_sample(rng, n_boxes, per_box=20, token="s"):
    centers = np.c_[rng.uniform(-25, 25, (n_boxes, 2)), rng.uniform(-1, 0, n_boxes)]
    boxes = Boxes3D.create(centers, rng.uniform(0.5, 4.0, (n_boxes, 3)), rng.uniform(-np.pi, np.pi, n_boxes),
                           rng.integers(0, 10, n_boxes))
    pts = np.zeros((n_boxes * per_box + 400, 5), np.float32)
    pts[: n_boxes * per_box, :3] = points_inside(boxes, per_box, rng)
    pts[n_boxes * per_box:, :3] = rng.uniform(-30, 30, (400, 3)) * [1, 1, 0.05]
    pts[:, 3] = rng.uniform(0, 255, len(pts))
    pts[:, 4] = rng.choice([0.0, 0.05, 0.1], len(pts))
    return token, paint_by_boxes(pts, boxes), boxes


def _db(seed=0, samples=6):
    rng = np.random.default_rng(seed)
    data = [_painted_sample(rng, 10, token=f"s{i}") for i in range(samples)]
    # one box with only 3 points: below the database's minimum of 5
    tok, pts, boxes = data[0]
    small = Boxes3D.create([[40.0, 40.0, 0.0]], [[1.0, 1.0, 1.0]], [0.0], [3])
    extra = np.zeros((3, 5), np.float32)
    extra[:, :3] = points_inside(small, 3, rng)
    data[0] = (tok, np.r_[pts, paint_by_boxes(extra, small)], Boxes3D.concat([boxes, small]))
    return build_database(data, min_points=5), data


def test_database_keeps_painted_channels_and_min_points(tmp_path):
    db, data = _db()
    assert db.channels == 16 and len(db) == 60                      # the 3-point box is left out
    assert (db.boxes.num_lidar_pts >= 5).all()
    for k in range(len(db)):
        p = db.points[db.offsets[k]:db.offsets[k + 1]]
        assert len(p) == db.boxes.num_lidar_pts[k]
        # every point lies in its box and is painted with a foreground class (one-hot of some box)
        assert points_in_boxes(p[:, :3], db.boxes.centers[k:k + 1], db.boxes.sizes[k:k + 1], db.boxes.yaws[k:k + 1]).all()
        assert (p[:, 5] == 0).all() and np.allclose(p[:, 5:].sum(axis=1), 1.0)
    db.save(tmp_path / "db", {"source": "test"})
    back = GTDatabase.load(tmp_path / "db")
    np.testing.assert_array_equal(back.points, db.points)
    np.testing.assert_array_equal(back.boxes.labels, db.boxes.labels)
    assert list(back.source_tokens) == list(db.source_tokens)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_pasting_never_collides_and_keeps_channels(seed):
    db, _ = _db(seed % 7)
    rng = np.random.default_rng(seed)
    _, pts, boxes = _painted_sample(rng, 8, token="scene")
    counts = tuple(int(c) for c in rng.integers(0, 8, 10))
    out_pts, out_boxes = sample_ground_truth(pts, boxes, db, counts, np.random.default_rng(seed))
    n_new = len(out_boxes) - len(boxes)
    assert np.array_equal(out_boxes.centers[: len(boxes)], boxes.centers)
    for c in range(10):   # never beyond the target, never removing existing boxes
        have = int((boxes.labels == c).sum())
        assert (out_boxes.labels == c).sum() <= max(have, counts[c])
    inter, _, _ = bev_intersections(out_boxes.centers, out_boxes.sizes, out_boxes.yaws,
                                    out_boxes.centers, out_boxes.sizes, out_boxes.yaws)
    np.fill_diagonal(inter, 0.0)
    assert inter[len(boxes):].max(initial=0.0) <= 1e-9                # pasted boxes touch nothing
    assert out_pts.shape[1] == 16
    if n_new:
        pasted = out_boxes[np.arange(len(boxes), len(out_boxes))]
        inside = points_in_boxes(out_pts[:, :3], pasted.centers, pasted.sizes, pasted.yaws)
        got = out_pts[inside.any(axis=1)]
        # exactly the database's points of those objects, painted channels included
        match = [np.flatnonzero((db.boxes.centers == c).all(axis=1))[0] for c in pasted.centers]
        want = db.object_points(match)
        assert len(got) == len(want)
        np.testing.assert_array_equal(got[np.lexsort(got.T)], want[np.lexsort(want.T)])
        # the scene's own points inside pasted boxes were removed, all others kept
        scene_inside = points_in_boxes(pts[:, :3], pasted.centers, pasted.sizes, pasted.yaws).any(axis=1)
        assert len(out_pts) == (~scene_inside).sum() + len(want)
    else:
        np.testing.assert_array_equal(out_pts, pts)


def test_a_colliding_candidate_is_rejected():
    rng = np.random.default_rng(3)
    db, data = _db()
    tok, pts, boxes = data[1]
    # the scene *is* a database source: every candidate of its own sample sits on an existing box
    own = np.flatnonzero(db.source_tokens == tok)
    assert len(own) >= 5
    only_own = GTDatabase(points=db.object_points(own), offsets=np.r_[0, np.cumsum(np.diff(db.offsets)[own])],
                          boxes=db.boxes[own], source_tokens=db.source_tokens[own],
                          instance_tokens=db.instance_tokens[own])
    out_pts, out_boxes = sample_ground_truth(pts, boxes, only_own, (20,) * 10, rng)
    assert len(out_boxes) == len(boxes)
    np.testing.assert_array_equal(out_pts, pts)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_points_in_any_box_matches_points_in_boxes(seed):
    from det3d.gt_sampling import points_in_any_box
    rng = np.random.default_rng(seed)
    _, pts, boxes = _painted_sample(rng, int(rng.integers(0, 12)))
    ref = points_in_boxes(pts[:, :3], boxes.centers, boxes.sizes, boxes.yaws).any(axis=1) if len(boxes) \
        else np.zeros(len(pts), bool)
    np.testing.assert_array_equal(points_in_any_box(pts, boxes), ref)
