"""seg2d.ground_filter: instances whose keyframe LiDAR points lie on the ground, on hand-made predictions (known
answers) and through the paint source on the tiny world."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from scenes.classes import CLASS_TO_ID
from seg2d.fcos_postprocess import Detections
from seg2d.ground_filter import drop_ground_instances, ground_instances
from seg2d.model import RawPrediction

CAR, CONE = CLASS_TO_ID["car"], CLASS_TO_ID["traffic_cone"]


def _raw(probs, scores, classes):
    n = len(scores)
    det = Detections(torch.arange(4 * n, dtype=torch.float32).reshape(n, 4), torch.tensor(scores),
                     torch.tensor(classes), torch.zeros(n, 2), torch.zeros(n, dtype=torch.long), torch.zeros(n, 169))
    return RawPrediction(det, torch.tensor(np.asarray(probs, np.float32)), (16, 16), 4)


def _uv(cells_rc):
    """uv at the centres of stride-4 mask cells (model frame = image frame)."""
    return np.array([(4 * c + 2, 4 * r + 2) for r, c in cells_rc], np.float64)


def test_an_instance_on_the_road_is_ground_and_one_rising_above_it_is_not():
    probs = np.zeros((3, 4, 4), np.float32)
    probs[0, :2, :2] = 0.9          # a "car" on the road: its points lie at 0-0.1 m
    probs[1, :2, 2:] = 0.9          # a car: its points rise to 1.4 m
    probs[2, 2:, :2] = 0.9          # two points only: no evidence, kept
    raw = _raw(probs, [0.8, 0.7, 0.6], [CAR, CAR, CONE])
    cells = [(0, 0), (0, 1), (1, 0), (1, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 0), (3, 1)]
    height = np.array([0.0, 0.05, 0.1, 0.02, 0.1, 0.8, 1.2, 1.4, 0.0, 0.0])
    assert ground_instances(raw, _uv(cells), height, (16, 16), 0.3).tolist() == [True, False, False]
    # the car's 0.9 quantile (index floor(3 * 0.9) = 2 of its 4 sorted heights) is 1.2 m: ground only below that
    assert ground_instances(raw, _uv(cells), height, (16, 16), 1.25).tolist() == [True, True, False]
    assert ground_instances(raw, _uv(cells), height, (16, 16), 1.2).tolist() == [True, False, False]
    assert ground_instances(raw, _uv(cells), height, (16, 16), 0.3, min_points=2).tolist() == [True, False, True]
    kept = drop_ground_instances(raw, _uv(cells), height, (16, 16), 0.3)
    assert kept.detections.scores.tolist() == pytest.approx([0.7, 0.6])
    assert torch.equal(kept.mask_probs, raw.mask_probs[1:]) and torch.equal(kept.detections.boxes, raw.detections.boxes[1:])
    # nothing dropped: the very prediction comes back
    assert drop_ground_instances(raw, _uv(cells), height, (16, 16), 0.0) is raw


def test_a_tenth_of_points_above_the_ground_does_not_lift_a_road_patch():
    probs = np.zeros((1, 4, 4), np.float32)
    probs[0] = 0.9
    cells = [(r, c) for r in range(4) for c in range(4)] * 2                # 32 points
    height = np.zeros(32)
    height[:3] = 2.5                                                         # a kerb-side pole behind the patch
    raw = _raw(probs, [0.8], [CAR])
    assert ground_instances(raw, _uv(cells), height, (16, 16), 0.3).tolist() == [True]
    height[:4] = 2.5
    assert ground_instances(raw, _uv(cells), height, (16, 16), 0.3).tolist() == [True]
    height[:5] = 2.5                                     # sorted index floor(31 * 0.9) = 27: the fifth lifts it
    assert ground_instances(raw, _uv(cells), height, (16, 16), 0.3).tolist() == [False]


def test_bad_input_and_empty_predictions():
    raw = _raw(np.full((1, 4, 4), 0.9, np.float32), [0.8], [CAR])
    with pytest.raises(ValueError, match="ground_height"):
        ground_instances(raw, _uv([(0, 0)]), np.zeros(1), (16, 16), -0.1)
    with pytest.raises(ValueError, match="heights"):
        ground_instances(raw, _uv([(0, 0)]), np.zeros(2), (16, 16), 0.3)
    empty = _raw(np.zeros((0, 4, 4), np.float32), [], [])
    assert ground_instances(empty, _uv([(0, 0)]), np.zeros(1), (16, 16), 0.3).shape == (0,)
    # no points in view (an empty cloud, NaN points): no evidence, nothing dropped
    assert ground_instances(raw, np.zeros((0, 2)), np.zeros(0), (16, 16), 0.3).tolist() == [False]


def test_heights_in_view_follow_the_points_in_view(seg2d_tiny_world):
    from scenes import NuScenesReader
    from scenes.geometry import transform_points
    from scenes.synthetic import VAL_SPLIT, VERSION

    sample = NuScenesReader(seg2d_tiny_world, VERSION, VAL_SPLIT, nsweeps=1)[0]
    name = next(iter(sample.cameras))
    uv, depth = sample.keyframe_points_in_view(name)
    z = sample.keyframe_heights_in_view(name)
    assert z.shape == depth.shape and len(z) > 0
    # the synthetic world is flat at the ego frame's z = 0: the points stand on it or above it
    assert z.min() > -0.2 and z.max() > 1.0
    key = sample.points[sample.points[:, 4] == 0]
    ego = transform_points(sample.lidar2ego, key[:, :3].astype(np.float64))
    # every height is a keyframe point's ego z (the same points, in order, as keyframe_points_in_view's)
    assert np.isin(z, ego[:, 2]).all()
    empty = dataclasses.replace(sample, points=sample.points[:0])
    assert empty.keyframe_heights_in_view(name).shape == (0,)


def test_the_paint_source_drops_ground_instances_from_its_maps(seg2d_tiny_world, tmp_path):
    """With the ground filter, the source's maps are the plain maps of the prediction less its ground instances,
    and its identity names the height (a store painted without the filter keeps its hash)."""
    from painting.config import load_paint_config
    from painting.job import paint_sample
    from scenes import NuScenesReader
    from scenes.synthetic import VAL_SPLIT, VERSION
    from seg2d.checkpoint import save_segmenter
    from seg2d.inference import combine_scores, predict
    from seg2d.paint_source import SegmenterPaintSource

    from helpers_seg2d import tiny_config, tiny_model

    accepting = ("fcos.score_thresh=0.0", "fcos.max_detections=20", "fcos.prior_prob=0.999")
    ckpt = tmp_path / "seg.pt"
    save_segmenter(ckpt, tiny_model("lwsis", accepting), tiny_config("lwsis", accepting), {})
    sample = NuScenesReader(seg2d_tiny_world, VERSION, VAL_SPLIT, nsweeps=1)[0]
    plain = SegmenterPaintSource(ckpt)
    high = SegmenterPaintSource(ckpt, ground_height=100.0)   # every instance with points lies "below" 100 m
    zero = SegmenterPaintSource(ckpt, ground_height=0.0)     # none lies below the ground
    assert "ground_height" not in plain.describe() and high.describe()["ground_height"] == 100.0
    names = list(sample.cameras)
    base = plain.score_maps(sample)
    assert all(np.array_equal(base[n], m) for n, m in zero.score_maps(sample).items())
    maps, windows = high.score_maps_and_depth_windows(sample)
    assert windows is None and list(maps) == names
    dropped = 0
    for n in names:
        raw = predict(high.seg.model, [sample.cameras[n].image], high.seg.input_scale)[0]
        keep = ~ground_instances(raw, *[sample.keyframe_points_in_view(n)[0]], sample.keyframe_heights_in_view(n),
                                 sample.cameras[n].image.shape[:2], 100.0)
        dropped += int((~keep).sum())
        sub = RawPrediction(raw.detections.select(keep), raw.mask_probs[keep], raw.image_size, raw.mask_stride)
        want = combine_scores(sub, high.seg.num_classes, raw.image_size).numpy()
        assert np.allclose(maps[n], want, atol=1e-6)
    assert dropped > 0
    # fewer instances: more background mass everywhere
    assert all((maps[n][0] >= base[n][0] - 1e-6).all() for n in names)
    assert any((maps[n][0] > base[n][0] + 1e-3).any() for n in names)
    cfg = load_paint_config()
    assert np.array_equal(paint_sample(sample, plain, cfg), paint_sample(sample, zero, cfg))
    with pytest.raises(ValueError, match="ground_height"):
        SegmenterPaintSource(ckpt, ground_height=-1.0)
    with pytest.raises(ValueError, match="ground_height"):
        high.seg.score_maps([sample.cameras[names[0]].image])


def test_on_the_real_keyframe_the_ground_is_the_ego_plane_and_a_sparse_far_car_lies_below_0_3_m(real_sample_dir):
    """The filter's two assumptions, on real nuScenes: the road lies at the ego frame's z = 0, and an object
    rises above it. The second fails for a sparse, far object: of the 38 GT boxes holding >= 3 keyframe
    points, one car has a 0.9-quantile height below 0.3 m: 75 m away, 5 points on one scan ring 0.12-0.14 m up, its box's
    bottom 0.28 m below the ego plane. A perfect mask of it would be dropped at ground_height 0.3
    (docs/BENCHMARKS.md, "Ground instances")."""
    from scenes.geometry import points_in_boxes, transform_points
    from scenes.sample_json import load_sample_json
    from seg2d.depth_gate import instance_quantiles

    sample, _ = load_sample_json(real_sample_dir)
    key = sample.points[sample.points[:, 4] == 0]
    ego = transform_points(sample.lidar2ego, key[:, :3].astype(np.float64))
    near = (np.hypot(ego[:, 0], ego[:, 1]) > 3) & (np.hypot(ego[:, 0], ego[:, 1]) < 20)
    counts, edges = np.histogram(ego[near, 2], bins=np.arange(-1.0, 3.0, 0.05))
    assert abs(edges[counts.argmax()]) <= 0.05                   # the densest 5 cm of height: the road, at z = 0
    inside = torch.from_numpy(points_in_boxes(key[:, :3], sample.boxes.centers, sample.boxes.sizes,
                                              sample.boxes.yaws).T.copy())   # [boxes, points]
    top = instance_quantiles(inside, torch.from_numpy(ego[:, 2].astype(np.float32)), min_points=3, quantile=0.9)
    held = torch.isfinite(top)
    low = held & (top < 0.3)
    assert int(held.sum()) == 38 and int(low.sum()) == 1
    j = int(torch.nonzero(low)[0, 0])
    assert sample.boxes.names[j] == "car" and int(inside[j].sum()) == 5
