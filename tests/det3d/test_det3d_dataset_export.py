"""Dataset (raw vs painted input, determinism per (seed, epoch, index), sweep selection) and export
(global frame, quaternions, CenterPoint attributes, the official results JSON)."""
import numpy as np
import pytest

from det3d.config import config_from_dict
from det3d.dataset import DetectionDataset, EpochBatchSampler, select_sweeps
from det3d.eval import read_results
from det3d.eval.constants import ATTRIBUTE_NAMES
from det3d.export import attribute_ids, predictions_to_boxes, write_predictions
from det3d.inference import Prediction
from det3d_testlib import SMALL_CFG, InTestPaintedStore, write_box_world
from scenes.errors import DataError
from scenes.geometry import quaternion_yaw, rotz, transform_matrix
from scenes.reader import NuScenesReader
from scenes.structures import Boxes3D

VERSION = "v1.0-fixture"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return write_box_world(tmp_path_factory.mktemp("det3d_ds") / "data", VERSION, seed=5)


def test_raw_and_painted_datasets_differ_only_in_channels(world):
    reader = NuScenesReader(world, VERSION, "fixture_train", nsweeps=1, cameras=())
    raw_cfg = config_from_dict(SMALL_CFG)
    painted_cfg = config_from_dict({**SMALL_CFG, "points": {"channels": 16, "nsweeps": 1}})
    raw = DetectionDataset(reader, raw_cfg, train=False)
    painted = DetectionDataset(reader, painted_cfg, train=False, painted=InTestPaintedStore(reader))
    a, b = raw[0], painted[0]
    assert a.voxels.features.shape[1] == 5 and b.voxels.features.shape[1] == 16
    np.testing.assert_array_equal(a.voxels.coords, b.voxels.coords)
    np.testing.assert_allclose(a.voxels.features, b.voxels.features[:, :5], rtol=1e-6)
    assert a.targets is None and len(a.boxes) == len(reader[0].boxes)
    with pytest.raises(DataError, match="points.channels"):
        DetectionDataset(reader, painted_cfg, train=False)
    with pytest.raises(DataError, match="points.channels"):
        DetectionDataset(reader, raw_cfg, train=False, painted=InTestPaintedStore(reader))
    with pytest.raises(DataError, match="points.nsweeps"):
        DetectionDataset(NuScenesReader(world, VERSION, "fixture_train", nsweeps=3, cameras=()), raw_cfg, train=False)


def test_examples_are_a_function_of_seed_epoch_index(world):
    reader = NuScenesReader(world, VERSION, "fixture_train", nsweeps=1, cameras=())
    cfg = config_from_dict({**SMALL_CFG, "augment": {"gt_sampling": False}})
    ds = DetectionDataset(reader, cfg, train=True, seed=7)
    a, b, c = ds[(3, 1)], ds[(3, 1)], ds[(4, 1)]
    np.testing.assert_array_equal(a.voxels.features, b.voxels.features)
    np.testing.assert_array_equal(a.boxes.centers, b.boxes.centers)
    assert not np.array_equal(a.boxes.centers, c.boxes.centers)            # another epoch, another draw
    s0 = EpochBatchSampler(10, 4, seed=7)
    halves = [EpochBatchSampler(10, 4, seed=7, rank=r, world_size=2) for r in (0, 1)]
    for s in [s0, *halves]:
        s.set_epoch(2)
    full = list(s0)
    split = [x + y for x, y in zip(*[list(h) for h in halves])]
    assert full == split and len(full) == 2 and all(e == 2 for batch in full for e, _ in batch)


def test_select_sweeps_keeps_the_newest():
    pts = np.zeros((6, 5), np.float32)
    pts[:, 4] = [0.0, 0.05, 0.05, 0.1, 0.15, 0.0]
    np.testing.assert_array_equal(select_sweeps(pts, 2)[:, 4], np.float32([0.0, 0.05, 0.05, 0.0]))
    assert len(select_sweeps(pts, 10)) == 6


def test_attributes_follow_centerpoint():
    labels = np.array([0, 0, 2, 2, 5, 5, 7, 7, 8, 9])
    speed = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0])
    names = ["" if i < 0 else ATTRIBUTE_NAMES[i] for i in attribute_ids(labels, np.c_[speed, np.zeros(10)])]
    assert names == ["vehicle.moving", "vehicle.parked", "vehicle.moving", "vehicle.stopped", "pedestrian.moving",
                     "pedestrian.standing", "cycle.with_rider", "cycle.without_rider", "", ""]


def test_predictions_go_to_the_global_frame(tmp_path):
    l2g = transform_matrix([100.0, -50.0, 2.0], rotz(np.pi / 2))
    b = Boxes3D.create([[1.0, 0.0, 0.5]], [[2.0, 4.0, 1.5]], [0.1], [0], velocities=[[3.0, 0.0]], scores=[0.8])
    preds = [Prediction("tok_a", b, l2g), Prediction("tok_b", Boxes3D.empty(), np.eye(4))]
    boxes = predictions_to_boxes(preds, ["tok_b", "tok_a"])
    assert boxes.sample_tokens == ("tok_b", "tok_a") and boxes.sample_idx.tolist() == [1]
    np.testing.assert_allclose(boxes.translation[0], [100.0, -49.0, 2.5], atol=1e-12)
    assert quaternion_yaw(boxes.rotation[0]) == pytest.approx(0.1 + np.pi / 2)
    np.testing.assert_allclose(boxes.velocity[0], [0.0, 3.0], atol=1e-12)
    assert boxes.attribute_names == ["vehicle.moving"] and boxes.score.tolist() == [0.8]
    write_predictions(tmp_path / "r.json", preds, ["tok_a", "tok_b"], painted=True)
    back, meta = read_results(tmp_path / "r.json", ["tok_a", "tok_b"])
    assert meta["use_camera"] and len(back) == 1
    np.testing.assert_allclose(back.translation, boxes.translation)
