"""Sampling sized to the world (issue 13): GT-sampling counts from the database's distinct instances, instances
drawn before entries, the per-frame repeat cap on a rare class; CBGS frame resampling frequencies."""
import numpy as np
import pytest

from det3d.config import ConfigError, config_from_dict
from det3d.dataset import DetectionDataset, cbgs_order, instance_map, training_boxes
from det3d.gt_sampling import GTDatabase, build_database, derived_sample_counts, draw_candidates, sample_ground_truth
from det3d_testlib import SMALL_CFG, points_inside, write_box_world
from scenes.reader import NuScenesReader
from scenes.structures import Boxes3D

BIKE = 7
# a rare class's database: one bicycle seen in 40 keyframes, two seen once each; plus 5 distinct cars
ENTRIES = ["bikeA"] * 40 + ["bikeB", "bikeC"] + [f"car{i}" for i in range(5)]


def _rare_db(tmp_path=None) -> GTDatabase:
    rng = np.random.default_rng(0)
    n = len(ENTRIES)
    grid = np.stack(np.meshgrid(np.arange(8), np.arange(8)), -1).reshape(-1, 2)[:n] * 6.0 - 21.0   # 6 m apart
    labels = [BIKE if t.startswith("bike") else 0 for t in ENTRIES]
    boxes = Boxes3D.create(np.c_[grid, np.zeros(n)], [[0.6, 1.8, 1.2]] * n, np.zeros(n), labels,
                           tokens=[f"ann{k}" for k in range(n)])
    pts = np.zeros((n * 12, 5), np.float32)
    pts[:, :3] = points_inside(boxes, 12, rng)
    db = build_database([("s0", pts, boxes)], min_points=5,
                        instance_of={f"ann{k}": t for k, t in enumerate(ENTRIES)})
    if tmp_path is not None:
        db.save(tmp_path / "db")
        db = GTDatabase.load(tmp_path / "db")
    return db


def _counts(bikes: int) -> tuple[int, ...]:
    c = [0] * 10
    c[BIKE] = bikes
    return tuple(c)


def _instances(db: GTDatabase, entries: np.ndarray) -> list[str]:
    return [str(db.instance_tokens[k]) for k in entries]


def test_database_records_instances_and_counts_derive_from_them(tmp_path):
    db = _rare_db(tmp_path)                                               # through save/load
    assert db.distinct_instances()[BIKE] == 3 and db.distinct_instances()[0] == 5
    assert list(db.boxes.tokens[:2]) == ["ann0", "ann1"]
    nus = (2, 3, 4, 6, 7, 2, 6, 6, 2, 2)
    got = derived_sample_counts(nus, db, 0.5)
    assert got[BIKE] == 1 and got[0] == 2 and got[1] == 0                 # floor(1.5); min(2, 2); no trucks
    assert derived_sample_counts(nus, db, 1.0)[BIKE] == 3
    assert derived_sample_counts(nus, db, 0.0) == nus                     # off: CenterPoint's counts


def test_without_a_map_every_entry_is_its_own_instance():
    db = _rare_db()
    plain = build_database([("s0", db.points.copy(), db.boxes)], min_points=5)
    assert plain.distinct_instances()[BIKE] == 42


def test_repeat_cap_and_distinct_instances_on_a_rare_class():
    db = _rare_db()
    empty = Boxes3D.create(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))
    for seed in range(20):
        rng = np.random.default_rng(seed)
        once = _instances(db, draw_candidates(empty, db, _counts(6), rng, max_repeats=1))
        assert sorted(once) == ["bikeA", "bikeB", "bikeC"]               # asked for 6, only 3 distinct
        twice = _instances(db, draw_candidates(empty, db, _counts(6), rng, max_repeats=2))
        assert sorted(twice) == sorted(["bikeA", "bikeB", "bikeC"] * 2)
        # the frame's own bicycle (instance bikeA) counts towards the cap
        own = _instances(db, draw_candidates(empty, db, _counts(6), rng, 1, present_instances=["bikeA", "car0"]))
        assert sorted(own) == ["bikeB", "bikeC"]


def test_instances_are_drawn_uniformly_not_by_entry_count():
    db = _rare_db()
    empty = Boxes3D.create(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))
    rng = np.random.default_rng(1)
    by_instance = [_instances(db, draw_candidates(empty, db, _counts(1), rng, 1))[0] for _ in range(600)]
    by_entry = [_instances(db, draw_candidates(empty, db, _counts(1), rng, 0))[0] for _ in range(600)]
    share = {t: by_instance.count(t) / 600 for t in ("bikeA", "bikeB", "bikeC")}
    assert all(0.25 < s < 0.42 for s in share.values()), share
    assert by_entry.count("bikeA") / 600 > 0.85                           # CenterPoint's draw: 40 of 42 entries


def test_pasting_respects_the_cap():
    db = _rare_db()
    scene = Boxes3D.create([[30.0, 30.0, 0.0]], [[0.6, 1.8, 1.2]], [0.0], [BIKE], tokens=["x"])
    pts = np.zeros((12, 5), np.float32)
    pts[:, :3] = points_inside(scene, 12, np.random.default_rng(2))
    for seed in range(10):
        _, out = sample_ground_truth(pts, scene, db, _counts(8), np.random.default_rng(seed), max_repeats=2)
        pasted = out[np.arange(1, len(out))]
        entry = [int(np.flatnonzero((db.boxes.centers == c).all(axis=1))[0]) for c in pasted.centers]
        names = _instances(db, np.asarray(entry))
        # never more than 2 of one instance; bikeB and bikeC have one entry each, so their second copy would
        # sit on the first and the collision check drops it; bikeA's 40 entries lie apart
        assert all(names.count(t) <= 2 for t in set(names)) and names.count("bikeB") == names.count("bikeC") == 1
        assert names.count("bikeA") >= 1 and len(names) <= 4


def test_sampling_config_is_validated():
    with pytest.raises(ConfigError, match="gt_sample_instance_fraction"):
        config_from_dict({"augment": {"gt_sample_instance_fraction": 1.5}})
    with pytest.raises(ConfigError, match="gt_sample_max_repeats"):
        config_from_dict({"augment": {"gt_sample_max_repeats": -1}})


def test_cbgs_balances_frame_frequencies():
    # 90 frames with cars only, 10 with cars and a bicycle: bicycles are in 10 of 110 class-frames
    labels = [np.array([0, 0])] * 90 + [np.array([0, BIKE])] * 10
    order = cbgs_order(labels, np.random.default_rng(0))
    assert len(order) == 55 + 55                         # each class: int(len * (1/2) / (len / 110))
    has_bike = np.array([BIKE in labels[i] for i in order])
    assert has_bike[55:].all()                           # the bicycle block draws only bicycle frames
    assert has_bike.mean() >= 0.5 > 10 / 100             # a bicycle is now in half the epoch, not a tenth
    counts = np.bincount(order, minlength=100)
    assert counts[90:].sum() >= 55 and counts[90:].min() >= 1
    assert np.array_equal(cbgs_order(labels, np.random.default_rng(0)), order)
    assert np.array_equal(cbgs_order([np.zeros(0, np.int64)] * 3, np.random.default_rng(0)), np.arange(3))


def test_cbgs_dataset_walks_the_resampled_frames(tmp_path):
    root = write_box_world(tmp_path / "data", "v1.0-fixture", seed=3)
    reader = NuScenesReader(root, "v1.0-fixture", "fixture_train", nsweeps=1, cameras=())
    cfg = config_from_dict({**SMALL_CFG, "train": {**SMALL_CFG["train"], "cbgs": True}})
    ds = DetectionDataset(reader, cfg, train=True, seed=4)
    labels = [training_boxes(reader.boxes(reader.index.sample_lookup[t])).labels for t in reader.sample_tokens]
    assert len(ds) == len(cbgs_order(labels, np.random.default_rng([4, 0x6B65]))) != len(reader.sample_tokens)
    first = {}
    for j, i in enumerate(ds.order):
        first.setdefault(int(i), j)
    dup = next(j for j, i in enumerate(ds.order) if first[int(i)] != j)
    a, b = ds[(0, first[int(ds.order[dup])])], ds[(0, dup)]
    assert a.token == b.token and not np.array_equal(a.boxes.centers, b.boxes.centers)   # own augmentation
    amap = instance_map(reader)
    tok = reader.boxes(0).tokens
    assert all(amap[t] for t in tok)
