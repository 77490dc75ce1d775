"""The training data path: 2D boxes from 3D boxes, LiDAR PLA labels, box filtering, flips, the prepared cache."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from scenes import NuScenesReader
from scenes.box2d import boxes_to_image
from scenes.geometry import intrinsic_to_4x4, points_in_boxes, project_points
from scenes.sample_json import load_sample_json
from seg2d.data import DataSource, TrainImage, collate, prepare_sample, scaled_intrinsic
from seg2d.dataset import PreparedImages

from helpers_seg2d import tiny_train_config

VERSION = "v1.0-synthetic"


def test_scaled_intrinsic_maps_pixel_centres_like_a_resize():
    rng = np.random.default_rng(0)
    k = np.array([[1266.0, 0, 816.3], [0, 1266.0, 491.5], [0, 0, 1]])
    xyz = np.c_[rng.uniform(-5, 5, (50, 2)), rng.uniform(3, 40, 50)]
    uv = xyz @ k.T
    uv = uv[:, :2] / uv[:, 2:]
    k2 = scaled_intrinsic(k, 0.25, 0.5)
    uv2 = xyz @ k2.T
    uv2 = uv2[:, :2] / uv2[:, 2:]
    np.testing.assert_allclose(uv2, (uv + 0.5) * [0.25, 0.5] - 0.5, atol=1e-9)


def test_near_clip_box_is_the_projection_of_the_box_part_in_front_of_the_camera():
    """A box beside the camera, straddling its plane: the devkit rule drops the corners behind the camera
    and so loses the part of the box running towards them; clipping the edges at a small depth is exact.

    The box is axis-aligned in the camera frame, so its part with z >= near is the cuboid whose corners
    are known in closed form; the oracle is shapely's hull of their projections, cut to the canvas.
    """
    from shapely.geometry import MultiPoint, box as rect

    k = np.array([[200.0, 0, 160], [0, 200.0, 90], [0, 0, 1]])
    lidar2cam = np.eye(4)
    lidar2cam[:3, :3] = [[0, -1, 0], [0, 0, -1], [1, 0, 0]]  # camera z = LiDAR x, x = -y, y = -z
    center, size, yaw = np.array([[0.25, -1.9, 0.25]]), np.array([[1.8, 4.5, 1.5]]), np.array([0.0])
    near = 0.05
    # In the camera frame: x in [1.0, 2.8], y in [-1.0, 0.5], z in [-2.0, 2.5].
    cuboid = np.array([[x, y, z] for x in (1.0, 2.8) for y in (-1.0, 0.5) for z in (near, 2.5)])
    uv = cuboid @ k.T
    truth = MultiPoint(uv[:, :2] / uv[:, 2:]).convex_hull.intersection(rect(0, 0, 320, 180)).bounds
    clipped, vis = boxes_to_image(center, size, yaw, lidar2cam, k, 320, 180, near_clip=near)
    devkit, vis_d = boxes_to_image(center, size, yaw, lidar2cam, k, 320, 180, near_clip=None)
    assert vis[0] and vis_d[0]
    np.testing.assert_allclose(clipped[0], truth, atol=1e-6)
    assert np.abs(devkit[0] - np.array(truth)).max() > 5.0  # the devkit box is wrong for this object


@pytest.fixture(scope="module")
def tiny_train(seg2d_tiny_world):
    cfg = tiny_train_config("lwsis")
    reader = NuScenesReader(seg2d_tiny_world, VERSION, "synthetic_train", nsweeps=1)
    return cfg, reader, [prepare_sample(s, cfg) for s in reader]


def test_tiny_world_boxes_and_pla_labels(tiny_train):
    cfg, reader, prepared = tiny_train
    n_boxes = 0
    for sample, items in zip(reader, prepared):
        assert [it.camera for it in items] == list(cfg.data.cameras)
        pts = sample.points[:, :3]
        inside = points_in_boxes(pts, sample.boxes.centers, sample.boxes.sizes, sample.boxes.yaws)
        for it in items:
            h, w = it.image.shape[:2]
            cam = sample.cameras[it.camera]
            assert (h, w) == (round(cam.height * 0.5), round(cam.width * 0.5))
            k = len(it.boxes)
            n_boxes += k
            assert it.point_coords.shape == (k, cfg.pla.store_points, 2) and it.labels.shape == (k,)
            assert it.gcr_xyz.shape == (k, cfg.gcr.max_inside + cfg.gcr.max_outside, 3)
            b = it.boxes
            assert (b[:, 0] >= -0.5).all() and (b[:, 2] <= w - 0.5).all() and (b[:, 1] >= -0.5).all()
            assert (np.minimum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) >= cfg.data.min_box_size).all()
            assert ((it.labels >= 0) & (it.labels < 10)).all()
            # Every kept box holds a positive (the LiDAR visibility filter) and the positives are LiDAR
            # points of that 3D box, seen by this camera, inside the 2D box.
            pos = it.point_labels == 1
            assert pos.any(axis=1).all()
            k_img = scaled_intrinsic(cam.intrinsic, w / cam.width, h / cam.height)
            uv, _, valid = project_points(pts, intrinsic_to_4x4(k_img) @ sample.lidar2cam(it.camera), w, h, 1.0)
            uv_tree, xyz_tree = cKDTree(uv[valid]), cKDTree(pts)
            in_cam = inside[valid]
            for j in range(k):
                coords = it.point_coords[j][pos[j]]
                dist, nearest = uv_tree.query(coords)
                assert dist.max() < 1e-3 and in_cam[nearest].any(axis=1).all()
                x1, y1, x2, y2 = b[j]
                assert ((coords[:, 0] >= x1) & (coords[:, 0] <= x2) & (coords[:, 1] >= y1) & (coords[:, 1] <= y2)).all()
                # The GCR nodes' 3D positions are the points the pixels came from.
                g = it.gcr_valid[j]
                assert g.sum() >= 1 and xyz_tree.query(it.gcr_xyz[j][g])[0].max() < 1e-3
    assert n_boxes >= 40


def test_box_filter_drops_hidden_objects_only_through_lidar(tiny_train):
    """With the filter off, more boxes survive (objects hidden behind others have no LiDAR points)."""
    cfg, reader, prepared = tiny_train
    loose = tiny_train_config("lwsis", ("data.min_box_points=0",))
    kept = sum(len(it.boxes) for items in prepared for it in items)
    all_boxes = sum(len(it.boxes) for it in prepare_sample(reader[0], loose))
    kept0 = sum(len(it.boxes) for it in prepared[0])
    assert all_boxes > kept0 and kept > 0


def test_flip_mirrors_boxes_points_and_pixels(tiny_train):
    it = next(i for items in tiny_train[2] for i in items if len(i.boxes))
    f = it.flipped()
    w = it.image.shape[1]
    np.testing.assert_array_equal(f.image[:, ::-1], it.image)
    np.testing.assert_allclose(f.boxes[:, 0], w - 1 - it.boxes[:, 2])
    np.testing.assert_allclose(f.point_coords[..., 0], w - 1 - it.point_coords[..., 0])
    np.testing.assert_array_equal(f.gcr_xyz, it.gcr_xyz)
    ff = f.flipped()
    np.testing.assert_allclose(ff.boxes, it.boxes, atol=1e-4)
    np.testing.assert_array_equal(ff.image, it.image)
    images, sizes, targets = collate([it, it], [False, True])
    assert images.shape[2] % 32 == 0 and sizes == [it.image.shape[:2]] * 2
    np.testing.assert_allclose(targets[1].boxes.numpy(), f.boxes)


def test_prepared_cache_round_trips_and_keys_on_the_labelling_rules(seg2d_tiny_world, tmp_path, tiny_train):
    cfg, _, prepared = tiny_train
    src = DataSource(seg2d_tiny_world, VERSION, "synthetic_train")
    ds = PreparedImages(src, cfg, tmp_path, progress=False)
    assert len(ds) == 18 and ds.num_boxes == sum(len(i.boxes) for items in prepared for i in items)
    first = prepared[0][0]
    got = ds[0]
    assert isinstance(got, TrainImage) and (got.sample_token, got.camera) == (first.sample_token, first.camera)
    for name in TrainImage.ARRAYS:
        np.testing.assert_array_equal(getattr(got, name), getattr(first, name))
    again = PreparedImages(src, cfg, tmp_path, progress=False)  # reuses the cache
    assert again.folder == ds.folder
    # The same scenes named by a file share the cache: the key follows the samples, not the split's name.
    scenes_file = tmp_path / "train_scenes.json"
    splits = json.loads((seg2d_tiny_world / VERSION / "splits.json").read_text())
    scenes_file.write_text(json.dumps(splits["synthetic_train"]))
    by_file = PreparedImages(DataSource(seg2d_tiny_world, VERSION, str(scenes_file)), cfg, tmp_path, progress=False)
    assert by_file.folder == ds.folder and len(by_file) == len(ds)
    val = PreparedImages(DataSource(seg2d_tiny_world, VERSION, "synthetic_val"), cfg, tmp_path, progress=False)
    assert val.folder != ds.folder
    other = PreparedImages(src, tiny_train_config("lwsis", ("data.min_box_size=8",)), tmp_path, progress=False)
    assert other.folder != ds.folder and other.num_boxes < ds.num_boxes
    no_empty = PreparedImages(src, tiny_train_config("lwsis", ("data.keep_empty_images=false",)), tmp_path,
                              progress=False)
    assert all(e["num_boxes"] > 0 for e in no_empty.entries)


def test_real_keyframe_boxes_match_the_devkit_and_carry_lidar_positives(real_sample_dir):
    """On the real nuScenes keyframe the scaled 2D boxes are the devkit's boxes scaled, and every kept box
    holds refined LiDAR positives."""
    sample, cam_boxes = load_sample_json(real_sample_dir)
    cfg = tiny_train_config("lwsis", ("data.min_box_points=0", "data.min_box_size=0"))
    items = prepare_sample(sample, cfg)
    errors = []
    for it in items:
        devkit = np.array([b.bbox_xyxy for b in cam_boxes[it.camera]]).reshape(-1, 4)
        scaled = (devkit + 0.5) * 0.5 - 0.5  # the devkit's canvas is [0, W]: see seg2d.data
        for d in scaled:
            errors.append(np.abs(it.boxes - d).max(axis=1).min())
    errors = np.array(errors)
    assert len(errors) == 84
    # scenes' own test allows a 2 px median at full resolution (the exported boxes are rounded); one box
    # straddles the CAM_FRONT_LEFT image plane, where near_clip deliberately departs from the devkit.
    assert np.median(errors) <= 1.0 and (errors < 2.0).mean() >= 0.95
    strict = prepare_sample(sample, tiny_train_config("lwsis"))
    with_pos = sum(int((it.point_labels == 1).any(axis=1).sum()) for it in strict)
    assert with_pos == sum(len(it.boxes) for it in strict) >= 40


def test_training_images_come_from_the_training_split_only(seg2d_tiny_world, tmp_path):
    cfg = tiny_train_config("boxinst")
    ds = PreparedImages(DataSource(seg2d_tiny_world, VERSION, "synthetic_train"), cfg, tmp_path, progress=False)
    train_tokens = set(NuScenesReader(seg2d_tiny_world, VERSION, "synthetic_train").sample_tokens)
    val = NuScenesReader(seg2d_tiny_world, VERSION, "synthetic_val")
    used = {e["sample_token"] for e in ds.entries}
    assert used == train_tokens and not used & set(val.sample_tokens)
    val_cams = {c.token for s in val.sample_tokens for c in val.camera_frames(val.index.sample_lookup[s]).values()}
    assert not {e["camera_token"] for e in ds.entries} & val_cams


def test_a_real_keyframe_without_boxes_trains_on_background_only(real_sample_dir):
    """The real keyframe with its boxes taken away: every camera gives an image with no instance (K = 0 in
    every label array, the pixels unchanged), and one training step on them is finite, with zero mask losses
    and the classification loss still pushing towards background."""
    import dataclasses

    import torch

    from scenes.structures import Boxes3D
    from helpers_seg2d import tiny_model

    sample, _ = load_sample_json(real_sample_dir)
    extra = ("input.scale=0.1",)
    cfg = tiny_train_config("lwsis", extra)
    with_boxes = prepare_sample(sample, cfg)
    items = prepare_sample(dataclasses.replace(sample, boxes=Boxes3D.empty()), cfg)
    assert [it.camera for it in items] == [it.camera for it in with_boxes] and len(items) == 6
    assert sum(len(it.boxes) for it in with_boxes) > 0
    for it, ref in zip(items, with_boxes):
        np.testing.assert_array_equal(it.image, ref.image)
        assert it.boxes.shape == (0, 4) and it.labels.shape == (0,) and it.box_tokens.shape == (0,)
        for name in ("point_coords", "point_labels", "gcr_coords", "gcr_xyz", "gcr_valid"):
            got, want = getattr(it, name), getattr(ref, name)
            assert got.shape == (0, *want.shape[1:]) and got.dtype == want.dtype, name
    model = tiny_model("lwsis", (*extra,))
    images, sizes, targets = collate(items[:2])
    losses = model(images, sizes, targets, iteration=2000, generator=torch.Generator().manual_seed(0))
    assert all(torch.isfinite(v) for v in losses.values())
    for k in ("loss_prj", "loss_pairwise", "loss_point", "loss_gcr", "loss_fcos_loc"):
        assert losses[k].item() == 0.0, k
    assert losses["loss_fcos_cls"].item() > 0
    sum(losses.values()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
