"""The official devkit loads the tiny synthetic world, and our reader agrees with it."""
from __future__ import annotations

import numpy as np
import pytest

from scenes import NuScenesReader
from scenes.fileio import load_points
from scenes.geometry import points_in_boxes, quaternion_yaw
from scenes.schema import CAMERAS, LIDAR
from scenes.synthetic import TRAIN_SPLIT, VAL_SPLIT, VERSION

nuscenes = pytest.importorskip("nuscenes.nuscenes", reason="the devkit is the oracle (make test installs it)")
from nuscenes.eval.detection.utils import category_to_detection_name  # noqa: E402
from nuscenes.utils.data_classes import LidarPointCloud  # noqa: E402


@pytest.fixture(scope="module")
def nusc(tiny_world):
    return nuscenes.NuScenes(version=VERSION, dataroot=str(tiny_world[0]), verbose=False)


@pytest.fixture(scope="module")
def reader(tiny_world, tmp_path_factory):
    return NuScenesReader(tiny_world[0], VERSION, nsweeps=10, cache_dir=tmp_path_factory.mktemp("cache"))


def test_devkit_loads_every_channel(nusc, tiny_cfg):
    assert len(nusc.scene) == tiny_cfg.num_scenes
    assert len(nusc.sample) == tiny_cfg.num_scenes * tiny_cfg.scene.keyframes
    for s in nusc.sample:
        assert set(s["data"]) == set(CAMERAS) | {LIDAR}
        for ch, tok in s["data"].items():
            path, boxes, k = nusc.get_sample_data(tok)
            assert path.endswith(".pcd.bin" if ch == LIDAR else ".jpg")
            if ch != LIDAR:
                assert k.shape == (3, 3)
        assert len(s["anns"]) > 0


def test_multisweep_equals_reader(nusc, reader):
    for token in reader.sample_tokens:
        ours = reader.get(token)
        pc, times = LidarPointCloud.from_file_multisweep(nusc, nusc.get("sample", token), LIDAR, LIDAR, nsweeps=10)
        assert ours.points.shape == (pc.points.shape[1], 5)
        assert pc.points.shape[1] > 9 * 20_000  # ten real sweeps
        np.testing.assert_allclose(ours.points[:, :4], pc.points.T, rtol=0, atol=1e-5)
        np.testing.assert_allclose(ours.points[:, 4], times[0], rtol=0, atol=1e-6)


def test_boxes_equal_devkit_and_counts_match(nusc, reader, tiny_world):
    checked = 0
    for token in reader.sample_tokens:
        ours = reader.get(token).boxes
        sd = nusc.get("sample_data", nusc.get("sample", token)["data"][LIDAR])
        path, boxes, _ = nusc.get_sample_data(sd["token"])
        boxes = [b for b in boxes if category_to_detection_name(b.name) is not None]
        assert [b.token for b in boxes] == list(ours.tokens)
        for i, b in enumerate(boxes):
            np.testing.assert_allclose(ours.centers[i], b.center, atol=1e-6)
            np.testing.assert_allclose(ours.sizes[i], b.wlh, atol=1e-9)
            assert abs(np.angle(np.exp(1j * (ours.yaws[i] - quaternion_yaw(np.array(list(b.orientation))))))) < 1e-6
        # num_lidar_pts is our own points-in-boxes count on the keyframe sweep as written
        pts = load_points(path)
        counts = points_in_boxes(pts[:, :3], ours.centers, ours.sizes, ours.yaws).sum(0)
        np.testing.assert_array_equal(counts, ours.num_lidar_pts)
        checked += int((counts > 0).sum())
    assert checked > 50


def test_velocities_from_tracks_and_attributes(nusc, reader):
    moving = 0
    for token in reader.sample_tokens:
        b = reader.get(token).boxes
        for i, t in enumerate(b.tokens):
            ann = nusc.get("sample_annotation", t)
            v = nusc.box_velocity(t)
            assert np.isnan(v[0]) == np.isnan(b.velocities[i, 0])
            attrs = [nusc.get("attribute", a)["name"] for a in ann["attribute_tokens"]]
            speed = np.linalg.norm(b.velocities[i])
            if "vehicle.moving" in attrs and ann["prev"] and ann["next"]:
                assert speed > 0.3
                moving += 1
            if "vehicle.parked" in attrs:
                assert not speed > 0.05
    assert moving > 0


def test_splits(tiny_world, tiny_cfg):
    from scenes.splits import resolve_split
    root = tiny_world[0]
    train, val = resolve_split(TRAIN_SPLIT, root, VERSION), resolve_split(VAL_SPLIT, root, VERSION)
    assert len(train) == tiny_cfg.train_scenes and len(val) == tiny_cfg.val_scenes and not set(train) & set(val)
    assert len(NuScenesReader(root, VERSION, split=VAL_SPLIT, use_cache=False)) == tiny_cfg.val_scenes * tiny_cfg.scene.keyframes
