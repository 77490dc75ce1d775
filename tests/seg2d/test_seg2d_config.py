"""Configs: the six ablation YAMLs, validation naming the bad key, overrides, round trip."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from seg2d.config import ALL_VARIANTS, REFERENCE_VARIANTS, STAGE_VARIANTS, VARIANTS, ConfigError, Seg2DConfig
from seg2d.config_io import config_from_dict, config_to_dict, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "seg2d"


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_ablation_yaml_loads_as_its_variant(variant):
    cfg = load_config(CONFIGS / f"{variant}.yaml")
    assert cfg.variant == variant
    assert cfg.use_pla == ("pla" in variant or variant == "lwsis")
    assert cfg.use_gcr == ("gcr" in variant or variant == "lwsis")
    assert cfg.gcr_use_geo == (variant in ("boxinst_gcr_geo", "lwsis"))
    assert cfg.gcr_use_img == (variant in ("boxinst_gcr_img", "boxinst_pla_gcr_img", "lwsis"))
    assert cfg.pla.loss_weight == 0.1 and cfg.pla.store_points == 100 and cfg.pla.train_points == 20
    assert cfg.boxinst.color_thresh == 0.3
    # LWSIS's released ratio: the loss warm-ups last a tenth of the schedule.
    assert cfg.boxinst.warmup_iters * 10 == cfg.train.iterations
    if cfg.use_pla:
        assert cfg.pla.warmup_iters == cfg.boxinst.warmup_iters
    if cfg.use_gcr:
        assert cfg.gcr.warmup_iters == cfg.boxinst.warmup_iters
    # The ablation changes only the losses: every variant trains and labels the same way.
    base = load_config(CONFIGS / "boxinst.yaml")
    assert (cfg.train, cfg.data, cfg.backbone, cfg.fcos, cfg.condinst) == (
        base.train, base.data, base.backbone, base.fcos, base.condinst)


@pytest.mark.parametrize("variant", REFERENCE_VARIANTS)
def test_each_reference_yaml_is_labelled_and_differs_only_in_the_losses(variant):
    path = CONFIGS / f"{variant}.yaml"
    assert "READS THE" in path.read_text().split("variant:")[0]  # the header says it trains on GT masks
    cfg = load_config(path)
    assert cfg.variant == variant and cfg.uses_gt_masks and cfg.gt.points_per_box == 10
    assert cfg.mask_supervision == ("mask" if variant == "condinst_full" else "points")
    lidar = variant == "lwsis_pointsup"
    assert (cfg.use_pla, cfg.use_gcr, cfg.gcr_use_img, cfg.gcr_use_geo) == (lidar,) * 4
    base = load_config(CONFIGS / ("lwsis.yaml" if lidar else "boxinst.yaml"))
    assert (cfg.train, cfg.data, cfg.backbone, cfg.fpn, cfg.fcos, cfg.condinst, cfg.compute, cfg.pla, cfg.gcr) == (
        base.train, base.data, base.backbone, base.fpn, base.fcos, base.condinst, base.compute, base.pla, base.gcr)


def test_weak_variants_read_no_gt_masks():
    cfgs = [load_config(CONFIGS / f"{v}.yaml") for v in VARIANTS]
    assert not any(c.uses_gt_masks for c in cfgs) and {c.mask_supervision for c in cfgs} == {"box"}


def test_the_box_stage_yaml_is_boxinst_with_the_projection_term_alone():
    cfg, base = load_config(CONFIGS / "box_stage.yaml"), load_config(CONFIGS / "boxinst.yaml")
    assert cfg.variant == "box_stage" and cfg.variant in STAGE_VARIANTS and cfg.variant not in ALL_VARIANTS
    assert cfg.mask_supervision == "projection" and not (cfg.uses_gt_masks or cfg.needs_lidar_labels)
    assert cfg.boxinst.projection_weight == base.boxinst.projection_weight
    # Every variant's weights load from it and see the same images: one model, data and schedule, whose
    # length the ablation script sets.
    assert (cfg.input, cfg.backbone, cfg.fpn, cfg.fcos, cfg.condinst, cfg.compute, cfg.data) == (
        base.input, base.backbone, base.fpn, base.fcos, base.condinst, base.compute, base.data)
    assert cfg.train == dataclasses.replace(base.train, iterations=cfg.train.iterations)
    assert cfg.train.init_from is None and cfg.train.data_offset == 0


def test_the_lwsis_yaml_uses_the_paper_gcr_rule():
    cfg = load_config(CONFIGS / "lwsis.yaml")
    assert (cfg.gcr.mode, cfg.gcr.w_img, cfg.gcr.w_geo, cfg.gcr.tau) == ("combined", 0.15, 0.2, 0.3)


@pytest.mark.parametrize("data,key", [
    ({"fcos": {"focal_alfa": 0.25}}, "fcos.focal_alfa"),
    ({"varient": "lwsis"}, "varient"),
    ({"boxinst": {"color_thresh": 1.5}}, "boxinst.color_thresh"),
    ({"backbone": {"depth": 19}}, "backbone.depth"),
    ({"backbone": {"width": "wide"}}, "backbone.width"),
    ({"pla": {"propagate": "yes"}}, "pla.propagate"),
    ({"pla": {"train_points": 200}}, "pla.train_points"),
    ({"fcos": {"sizes_of_interest": [64]}}, "fcos.sizes_of_interest"),
    ({"fpn": {"top_level": 7}}, "fcos.sizes_of_interest"),  # P3..P7 needs four bounds
    ({"variant": "boxinst_gcr_img", "gcr": {"mode": "combined"}}, "gcr.tau"),
    ({"variant": "maskrcnn"}, "variant"),
    ({"condinst": {"mask_branch_levels": ["p4"]}}, "condinst.mask_branch_levels"),
    ({"train": {"init_from": ""}}, "train.init_from"),
    ({"train": {"data_offset": -1}}, "train.data_offset"),
    ({"variant": "box_stage", "losses": {"mask": "box"}}, "losses.mask"),  # the stage has no pairwise term
])
def test_bad_values_name_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert err.value.key == key
    assert key in str(err.value)


def test_overrides_and_round_trip(tmp_path):
    overrides = ["backbone.width=16", "fcos.sizes_of_interest=[32, 96]", "pla.propagate=false"]
    cfg = load_config(CONFIGS / "lwsis.yaml", overrides)
    assert cfg.backbone.width == 16 and cfg.fcos.sizes_of_interest == (32.0, 96.0) and cfg.pla.propagate is False
    assert config_from_dict(config_to_dict(cfg)) == cfg
    with pytest.raises(ConfigError):
        load_config(CONFIGS / "lwsis.yaml", ["fcos.nope=1"])


def test_configs_are_frozen_and_default_to_lwsis():
    cfg = Seg2DConfig()
    assert cfg.variant == "lwsis" and cfg.num_classes == 10
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.variant = "boxinst"  # type: ignore[misc]


def test_pretrained_weights_require_batchnorm_and_width_64():
    with pytest.raises(ConfigError) as err:
        config_from_dict({"backbone": {"pretrained": "r18.pth", "norm": "gn", "width": 64}})
    assert err.value.key == "backbone.norm"
    with pytest.raises(ConfigError) as err:
        config_from_dict({"backbone": {"pretrained": "r18.pth", "norm": "frozen_bn", "width": 32}})
    assert err.value.key == "backbone.width"


def test_errors_from_a_yaml_file_name_the_file_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("variant: lwsis\ngcr:\n  tau: -0.5\n  moed: combined\n")
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert err.value.key == "gcr.moed" and "bad.yaml" in str(err.value)
