"""DetectionEvalConfig: the cvpr_2019 defaults equal the devkit's, and bad values name their key."""

from __future__ import annotations

import dataclasses

import pytest
from nuscenes.eval.common.config import config_factory

from det3d.eval.config import CVPR_2019, ConfigError, DetectionEvalConfig


def test_defaults_serialize_like_devkit_cvpr_2019():
    dk = config_factory("detection_cvpr_2019")
    assert CVPR_2019.serialize() == dk.serialize()
    assert list(CVPR_2019.class_names) == list(dk.class_names)


def test_from_dict_of_devkit_json_round_trips():
    content = config_factory("detection_cvpr_2019").serialize()
    assert DetectionEvalConfig.from_dict(content).serialize() == content


def test_frozen_and_class_range_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        CVPR_2019.min_recall = 0.2  # type: ignore[misc]
    with pytest.raises(TypeError):
        CVPR_2019.class_range["car"] = 10  # type: ignore[index]


@pytest.mark.parametrize("override,key", [
    ({"class_range": {"car": 50}}, "class_range"),
    ({"class_range": {**CVPR_2019.class_range, "car": -1}}, "class_range.car"),
    ({"dist_fcn": "iou"}, "dist_fcn"),
    ({"dist_ths": []}, "dist_ths"),
    ({"dist_ths": [1.0, 1.0]}, "dist_ths"),
    ({"dist_th_tp": 3.0}, "dist_th_tp"),
    ({"min_recall": 1.5}, "min_recall"),
    ({"min_precision": 1.0}, "min_precision"),
    ({"max_boxes_per_sample": 0}, "max_boxes_per_sample"),
    ({"mean_ap_weight": -1}, "mean_ap_weight"),
    ({"bogus": 1}, "bogus"),
])
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError, match=rf"^{key}[:.]?"):
        DetectionEvalConfig.from_dict({**CVPR_2019.serialize(), **override})


def test_from_yaml_partial_override_and_error_names_file(tmp_path):
    good = tmp_path / "eval.yaml"
    good.write_text("dist_ths: [1, 2]\ndist_th_tp: 2\nmin_recall: 0.2\n")
    cfg = DetectionEvalConfig.from_yaml(good)
    assert cfg.dist_ths == (1.0, 2.0) and cfg.min_recall == 0.2 and cfg.max_boxes_per_sample == 500
    bad = tmp_path / "bad.yaml"
    bad.write_text("min_precision: 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: min_precision"):
        DetectionEvalConfig.from_yaml(bad)
