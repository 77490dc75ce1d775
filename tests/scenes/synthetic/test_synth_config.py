"""World presets: they load, they sample all 10 classes with nuScenes-like ordering, bad keys are named."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from scenes.classes import DETECTION_CLASSES
from scenes.config import ConfigError
from scenes.synthetic.config import NUSCENES_CLASS_SHARES, load_world_config
from scenes.synthetic.world import build_world

REPO = Path(__file__).resolve().parents[3]
WORLDS = REPO / "configs" / "world"


def _class_counts(cfg, scenes) -> Counter:
    c = Counter()
    for i in scenes:
        c.update(o.model.kind for o in build_world(cfg, 0, i).objects)
    return c


def test_quick_samples_all_classes_in_train_and_val():
    cfg = load_world_config(WORLDS / "quick.yaml")
    train = _class_counts(cfg, range(cfg.train_scenes))
    val = _class_counts(cfg, range(cfg.train_scenes, cfg.num_scenes))
    assert all(train[c] > 0 for c in DETECTION_CLASSES), train
    assert all(val[c] > 0 for c in DETECTION_CLASSES), val
    both = train + val
    assert both["car"] == max(both.values())
    rare = ("bus", "trailer", "construction_vehicle", "motorcycle", "bicycle")
    common = ("car", "pedestrian", "barrier", "traffic_cone", "truck")
    assert min(both[c] for c in common) > max(both[c] for c in rare) * 0.9


def test_benchmark_val_holds_all_classes():
    cfg = load_world_config(WORLDS / "benchmark.yaml")
    assert cfg.num_scenes * cfg.scene.keyframes >= 600 and cfg.val_scenes / cfg.num_scenes == 0.25
    val = _class_counts(cfg, range(cfg.train_scenes, cfg.num_scenes))
    assert all(val[c] >= 3 for c in DETECTION_CLASSES), val


def test_class_probabilities_keep_the_nuscenes_order():
    cfg = load_world_config(WORLDS / "benchmark.yaml")
    p = dict(zip(DETECTION_CLASSES, cfg.traffic.class_probabilities()))
    order = sorted(NUSCENES_CLASS_SHARES, key=NUSCENES_CLASS_SHARES.get, reverse=True)
    assert sorted(p, key=p.get, reverse=True) == order
    assert abs(sum(p.values()) - 1) < 1e-9


def test_bad_keys_and_values_are_named(tmp_path):
    with pytest.raises(ConfigError, match="lidar.ringz"):
        load_world_config(WORLDS / "tiny.yaml", ["lidar.ringz=3"])
    with pytest.raises(ConfigError, match="camera.height"):
        load_world_config(WORLDS / "tiny.yaml", ["camera.height=200"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("traffic:\n  class_shares:\n    bicycle: -1\n")
    with pytest.raises(ConfigError, match=r"traffic.class_shares.bicycle"):
        load_world_config(bad)
