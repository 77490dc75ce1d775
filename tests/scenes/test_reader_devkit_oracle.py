"""Our reader against the nuScenes devkit on a dataset in the official schema: boxes, sweeps, classes."""
from __future__ import annotations

import numpy as np
import pytest

from scenes import NuScenesReader, category_to_detection_name
from scenes.classes import NUSCENES_CATEGORIES
from scenes.splits import resolve_split

nuscenes = pytest.importorskip("nuscenes.nuscenes", reason="the devkit is the oracle (make test installs it)")
from nuscenes.eval.common.utils import quaternion_yaw  # noqa: E402
from nuscenes.eval.detection.utils import category_to_detection_name as devkit_c2d  # noqa: E402
from nuscenes.utils.data_classes import LidarPointCloud  # noqa: E402
from nuscenes.utils.splits import get_scenes_of_split  # noqa: E402

from tests_common import FIXTURE_VERSION  # noqa: E402


@pytest.fixture(scope="module")
def nusc(fixture_root):
    return nuscenes.NuScenes(version=FIXTURE_VERSION, dataroot=str(fixture_root), verbose=False)


@pytest.fixture(scope="module")
def reader(fixture_root, tmp_path_factory):
    return NuScenesReader(fixture_root, FIXTURE_VERSION, nsweeps=10, cache_dir=tmp_path_factory.mktemp("c"))


def test_class_mapping_equals_devkit():
    for cat in NUSCENES_CATEGORIES + ("not.a.category",):
        assert category_to_detection_name(cat) == devkit_c2d(cat)


def test_custom_split_equals_devkit(nusc, fixture_root):
    for split in ("fixture_train", "fixture_val", "mini_val", "val"):
        assert list(resolve_split(split, fixture_root, FIXTURE_VERSION)) == list(get_scenes_of_split(split, nusc))


def test_boxes_in_lidar_frame_equal_devkit(nusc, reader):
    checked = 0
    for token in reader.sample_tokens:
        ours = reader.get(token).boxes
        rec = nusc.get("sample", token)
        sd = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
        _, boxes, _ = nusc.get_sample_data(sd["token"])
        boxes = [b for b in boxes if devkit_c2d(b.name) is not None]
        assert [b.token for b in boxes] == list(ours.tokens)
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        from pyquaternion import Quaternion
        g2l = Quaternion(cs["rotation"]).inverse.rotation_matrix @ Quaternion(pose["rotation"]).inverse.rotation_matrix
        for i, b in enumerate(boxes):
            np.testing.assert_allclose(ours.centers[i], b.center, rtol=0, atol=1e-6)
            np.testing.assert_allclose(ours.sizes[i], b.wlh, rtol=0, atol=1e-6)
            assert abs(np.angle(np.exp(1j * (ours.yaws[i] - quaternion_yaw(b.orientation))))) < 1e-6
            v = nusc.box_velocity(b.token)
            v = g2l @ np.array([v[0], v[1], 0.0])
            np.testing.assert_allclose(ours.velocities[i], v[:2], rtol=0, atol=1e-6, equal_nan=True)
            ann = nusc.get("sample_annotation", b.token)
            assert ours.num_lidar_pts[i] == ann["num_lidar_pts"]
            assert ours.names[i] == devkit_c2d(b.name)
            checked += 1
    assert checked > 20
    # the fixture holds an instance seen once: its velocity is nan, as the devkit says
    assert np.isnan(np.concatenate([reader.get(t).boxes.velocities for t in reader.sample_tokens])).any()


@pytest.mark.parametrize("nsweeps", [1, 3, 10])
def test_sweep_merge_equals_devkit(nusc, fixture_root, tmp_path, nsweeps):
    r = NuScenesReader(fixture_root, FIXTURE_VERSION, nsweeps=nsweeps, cache_dir=tmp_path)
    for token in r.sample_tokens:
        ours = r.get(token).points
        pc, times = LidarPointCloud.from_file_multisweep(nusc, nusc.get("sample", token), "LIDAR_TOP", "LIDAR_TOP",
                                                         nsweeps=nsweeps)
        ref = np.concatenate([pc.points.T, times.T], axis=1)
        assert ours.shape == ref.shape
        np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6)
    # sweeps really were merged: more than one time lag, and each dropped its close points
    assert len(np.unique(ours[:, 4])) == min(nsweeps, 10)
    assert not ((np.abs(ours[:, 0]) < 1) & (np.abs(ours[:, 1]) < 1) & (ours[:, 4] == 0)).any()
