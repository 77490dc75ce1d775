"""GT from a dataset (det3d.eval.gt_loader over scenes) against the devkit on a real NuScenes DB.

The dataset is written with ``scenes.writer`` under the v1.0-mini version, with scenes named after
mini_val/mini_train scenes, so that both the official-split path (load_gt) and a custom split
(load_gt_of_sample_tokens) of the devkit are exercised. It holds what the filters act on: boxes
beyond range, zero-point boxes, bicycles and motorcycles standing in bicycle racks, a non-detection
category, annotations without attribute, instances seen once (nan velocity) or across a long gap.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from nuscenes import NuScenes
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.loaders import (
    add_center_dist, filter_eval_boxes, get_samples_of_custom_split, load_gt, load_gt_of_sample_tokens,
)
from nuscenes.eval.detection.data_classes import DetectionBox
from nuscenes.eval.detection.evaluate import DetectionEval

from _eval_oracle import assert_summaries_equal
from det3d.eval.boxes import DetectionBoxes
from det3d.eval.evaluate import evaluate_results_file
from det3d.eval.filtering import filter_boxes, in_bike_rack
from det3d.eval.gt_loader import load_ground_truth
from det3d.eval.results_json import make_meta, write_results
from scenes.writer import NuScenesWriter

VERSION = "v1.0-mini"
SCENES = ("scene-0103", "scene-0916", "scene-0061")  # two of mini_val, one of mini_train
CUSTOM = {"my_val": ["scene-0916", "scene-0103"]}
ATTR = {"vehicle": ["vehicle.moving", "vehicle.parked", "vehicle.stopped"],
        "human": ["pedestrian.moving", "pedestrian.standing"], "cycle": ["cycle.with_rider", "cycle.without_rider"]}


def _yaw_q(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _write_dataset(root) -> None:
    rng = np.random.default_rng(0)
    w = NuScenesWriter(root, VERSION)
    lidar = w.add_sensor("LIDAR_TOP", "lidar")
    cs = w.add_calibrated_sensor(lidar, [0.94, 0.0, 1.84], _yaw_q(-math.pi / 2))
    log = w.add_log("log-0", "car-0", "2026-01-01", "singapore-onenorth")
    w.add_map("maps/m.png", [log])
    cats = (["vehicle.car"] * 6 + ["vehicle.truck", "vehicle.bus.rigid", "vehicle.trailer", "vehicle.construction",
             "human.pedestrian.adult", "human.pedestrian.child", "movable_object.trafficcone",
             "movable_object.barrier", "animal", "human.pedestrian.wheelchair"])
    for sc, name in enumerate(SCENES):
        scene = w.add_scene(name, log)
        origin = rng.uniform(-800, 800, 3) * [1, 1, 0]
        racks = [origin + [rng.uniform(-20, 20), rng.uniform(-20, 20), 0.5] for _ in range(2)]
        objs = []
        for i, cat in enumerate(cats):
            r = rng.uniform(5, 65)  # some beyond their class range
            a = rng.uniform(-math.pi, math.pi)
            objs.append(dict(cat=cat, p=origin + [r * math.cos(a), r * math.sin(a), 0.8], v=rng.normal(0, 2, 3) * [1, 1, 0],
                             size=rng.uniform(0.5, 5, 3), yaw=rng.uniform(-3, 3)))
        for j, rc in enumerate(racks):  # the racks, a bike in each, a motorcycle beside one
            objs.append(dict(cat="static_object.bicycle_rack", p=rc, v=np.zeros(3), size=np.array([2.0, 5.0, 1.2]), yaw=0.4))
            objs.append(dict(cat="vehicle.bicycle", p=rc + [0.3, -0.5, 0.0], v=np.zeros(3), size=np.array([0.6, 1.7, 1.3]), yaw=0.4))
        objs.append(dict(cat="vehicle.motorcycle", p=racks[0] + [0.2, 0.2, 0.1], v=np.zeros(3), size=np.array([0.8, 2.1, 1.4]), yaw=1.0))
        objs.append(dict(cat="vehicle.motorcycle", p=racks[1] + [6.0, 0.0, 0.0], v=np.zeros(3), size=np.array([0.8, 2.1, 1.4]), yaw=1.0))
        objs.append(dict(cat="vehicle.bicycle", p=racks[1] + [0.0, 0.0, 3.0], v=np.zeros(3), size=np.array([0.6, 1.7, 1.3]), yaw=0.0))
        for i, o in enumerate(objs):
            o["inst"] = w.add_instance(o["cat"], f"{name}-{i}")
            kind = o["cat"].split(".")[0] if not o["cat"].startswith("vehicle.bi") and "motorcycle" not in o["cat"] else "cycle"
            o["attr"] = [] if (kind not in ATTR or rng.random() < 0.15) else [str(rng.choice(ATTR[kind]))]
            o["seen"] = [True, True, rng.random() > 0.3, True] if i % 5 else [k == 1 for k in range(4)]
        t0 = 1_600_000_000_000_000 + sc * 100_000_000
        for k, dt in enumerate((0.0, 0.5, 1.0, 3.0)):  # the last gap exceeds the devkit's velocity window
            ts = t0 + int(dt * 1e6)
            sample = w.add_sample(scene, ts)
            ego = origin + [4.0 * dt, 1.0 * dt, 0.0]
            pose = w.add_ego_pose(ts, ego, _yaw_q(0.1 * dt), key=name)
            w.add_sample_data(sample, pose, cs, ts, f"samples/LIDAR_TOP/{name}__{ts}.pcd.bin", True)
            for o in objs:
                if o["seen"][k]:
                    w.add_sample_annotation(sample, o["inst"], o["p"] + o["v"] * dt, o["size"], _yaw_q(o["yaw"]),
                                            num_lidar_pts=int(rng.choice([0, 3, 40])), num_radar_pts=int(rng.choice([0, 0, 2])),
                                            attributes=o["attr"])
    w.write(splits=CUSTOM)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("gtds") / "data"
    _write_dataset(root)
    return root, NuScenes(version=VERSION, dataroot=str(root), verbose=False)


def _devkit_gt(nusc, split):
    if split in CUSTOM:
        return load_gt_of_sample_tokens(nusc, get_samples_of_custom_split(split, nusc), DetectionBox)
    return load_gt(nusc, split, DetectionBox)


def _rows(eb):
    return [(b.sample_token, tuple(b.translation), tuple(b.size), tuple(b.rotation),
             tuple(np.nan_to_num(np.asarray(b.velocity, float), nan=1e300)), b.num_pts, b.detection_name,
             b.attribute_name) for b in eb.all]


def _our_rows(boxes: DetectionBoxes):
    names, attrs = boxes.detection_names, boxes.attribute_names
    return [(boxes.sample_tokens[s], tuple(boxes.translation[i].tolist()), tuple(boxes.size[i].tolist()),
             tuple(boxes.rotation[i].tolist()), tuple(np.nan_to_num(boxes.velocity[i], nan=1e300).tolist()),
             int(boxes.num_pts[i]), names[i], attrs[i]) for i, s in enumerate(boxes.sample_idx)]


@pytest.mark.parametrize("split", ["mini_val", "my_val"])
def test_gt_equals_devkit_load_gt(dataset, split, tmp_path):
    root, nusc = dataset
    gt = load_ground_truth(root, VERSION, split, cache_dir=tmp_path)
    dk = _devkit_gt(nusc, split)
    assert list(gt.sample_tokens) == dk.sample_tokens
    assert _our_rows(gt.boxes) == _rows(dk)
    assert np.isnan(gt.boxes.velocity).any() and (gt.boxes.attribute == -1).any()
    # add_center_dist: ego_translation = box - ego of the LIDAR_TOP keyframe.
    dk = add_center_dist(nusc, dk)
    ours = gt.boxes.translation - gt.ego_xyz[gt.boxes.sample_idx]
    np.testing.assert_array_equal(ours, np.array([b.ego_translation for b in dk.all]))


@pytest.mark.parametrize("split", ["mini_val", "my_val"])
def test_filtered_gt_equals_devkit(dataset, split, tmp_path):
    root, nusc = dataset
    cfg = config_factory("detection_cvpr_2019")
    gt = load_ground_truth(root, VERSION, split, cache_dir=tmp_path)
    dk = filter_eval_boxes(nusc, add_center_dist(nusc, _devkit_gt(nusc, split)), cfg.class_range)
    ours = filter_boxes(gt.boxes, gt.ego_xyz, gt.racks, cfg.class_range)
    assert _our_rows(ours) == _rows(dk)
    assert len(gt.racks) >= 8 and in_bike_rack(gt.boxes, gt.racks).sum() >= 6  # bikes (and a motorcycle) in racks


def _predictions(gt, seed: int) -> DetectionBoxes:
    """Noisy copies of the GT (all classes, some in racks) plus false positives, random row order."""
    rng = np.random.default_rng(seed)
    b = gt.boxes
    keep = rng.random(len(b)) < 0.85
    n = int(keep.sum())
    fp = rng.choice(len(b), size=len(b) // 3)
    idx = np.concatenate([np.flatnonzero(keep), fp])
    t = b.translation[idx] + rng.normal(0, 0.4, (idx.size, 3))
    t[n:] += rng.uniform(-6, 6, (idx.size - n, 3)) * [1, 1, 0]
    order = rng.permutation(idx.size)
    vel = np.nan_to_num(b.velocity[idx]) + rng.normal(0, 0.5, (idx.size, 2))
    attr = np.where(rng.random(idx.size) < 0.8, b.attribute[idx], -1)
    return DetectionBoxes(b.sample_tokens, b.sample_idx[idx][order], t[order], (b.size[idx] * 1.1)[order],
                          b.rotation[idx][order], vel[order], b.label[idx][order],
                          np.round(rng.random(idx.size), 2)[order], attr[order], np.full(idx.size, -1))


@pytest.mark.parametrize("split", ["mini_val", "my_val"])
def test_results_file_metrics_equal_devkit_detection_eval(dataset, split, tmp_path):
    """End to end: the devkit's DetectionEval on the DB vs ours on the same results file."""
    root, nusc = dataset
    gt = load_ground_truth(root, VERSION, split, cache_dir=tmp_path / "cache")
    path = tmp_path / "results.json"
    write_results(path, _predictions(gt, 3), make_meta())
    dk_eval = DetectionEval(nusc, config_factory("detection_cvpr_2019"), str(path), eval_set=split,
                            output_dir=str(tmp_path / "dk"), verbose=False)
    dk_metrics, _ = dk_eval.evaluate()
    import json
    expected = json.loads(json.dumps(dk_metrics.serialize()))
    expected["meta"] = make_meta()
    ours = evaluate_results_file(path, gt)
    assert_summaries_equal(ours, expected, tol=1e-9)
    assert ours["mean_ap"] > 0.1


def test_official_split_on_wrong_version_is_refused(dataset):
    root, _ = dataset
    with pytest.raises(ValueError, match="'val' does not belong to dataset version 'v1.0-mini'"):
        load_ground_truth(root, VERSION, "val")
