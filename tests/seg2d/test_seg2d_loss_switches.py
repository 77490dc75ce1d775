"""Loss switches are config fields (seg2d.loss_config); the variant name is a label whose preset fills the
switches left out. Old configs (no ``losses`` section: every variant YAML, every checkpoint so far) resolve
to exactly the switches the old membership lists gave, and resume without a config difference."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from scenes.config import config_diff
from seg2d.config import ALL_VARIANTS, ConfigError, LossConfig
from seg2d.config_io import config_from_dict, config_to_dict, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "seg2d"

# What seg2d/config.py said before the switches, list by list (the oracle the presets must reproduce).
OLD_PLA = ("boxinst_pla", "boxinst_pla_gcr_img", "lwsis", "lwsis_pointsup")
OLD_GCR = ("boxinst_gcr_img", "boxinst_gcr_geo", "boxinst_pla_gcr_img", "lwsis", "lwsis_pointsup")
OLD_GCR_IMG = ("boxinst_gcr_img", "boxinst_pla_gcr_img", "lwsis", "lwsis_pointsup")
OLD_GCR_GEO = ("boxinst_gcr_geo", "lwsis", "lwsis_pointsup")
OLD_MASK = {"condinst_full": "mask", "pointsup": "points", "lwsis_pointsup": "points"}


@pytest.mark.parametrize("variant", ALL_VARIANTS)
def test_each_variant_yaml_resolves_to_the_old_switches(variant):
    text = (CONFIGS / f"{variant}.yaml").read_text()
    assert "losses" not in yaml.safe_load(text)   # the YAMLs are unchanged: the preset supplies the switches
    cfg = load_config(CONFIGS / f"{variant}.yaml")
    assert (cfg.use_pla, cfg.use_gcr, cfg.gcr_use_img, cfg.gcr_use_geo) == (
        variant in OLD_PLA, variant in OLD_GCR, variant in OLD_GCR_IMG, variant in OLD_GCR_GEO)
    assert cfg.mask_supervision == OLD_MASK.get(variant, "box")
    assert cfg.uses_gt_masks == (variant in OLD_MASK)
    assert None not in (cfg.losses.mask, cfg.losses.pla, cfg.losses.gcr)


@pytest.mark.parametrize("variant", ALL_VARIANTS)
def test_a_checkpoint_config_from_before_the_switches_resumes_unchanged(variant):
    cfg = load_config(CONFIGS / f"{variant}.yaml")
    saved = config_to_dict(cfg)
    assert set(saved["losses"]) == {"mask", "pla", "gcr"}   # new checkpoints store the resolved switches
    del saved["losses"]                                     # as every older one lacks them
    assert config_from_dict(saved) == cfg and config_diff(saved, cfg) == []


def test_explicit_switches_must_match_a_preset_variant():
    assert load_config(CONFIGS / "lwsis.yaml", ["losses.pla=true", "losses.gcr=img+geo"]).use_pla
    with pytest.raises(ConfigError, match=r"losses\.pla.*variant lwsis trains with pla True, got False"):
        load_config(CONFIGS / "lwsis.yaml", ["losses.pla=false"])
    with pytest.raises(ConfigError, match=r"losses\.gcr: must be one of off, img, geo, img\+geo"):
        load_config(CONFIGS / "lwsis.yaml", ["losses.gcr=both"])


def test_another_combination_is_its_own_label_and_states_every_switch():
    sets = ["variant=boxinst_pla_gcr_geo", "losses.mask=box", "losses.pla=true", "losses.gcr=geo"]
    cfg = load_config(CONFIGS / "boxinst.yaml", sets)
    assert (cfg.variant, cfg.use_pla, cfg.use_gcr, cfg.gcr_use_img, cfg.gcr_use_geo) == (
        "boxinst_pla_gcr_geo", True, True, False, True)
    assert not cfg.uses_gt_masks and cfg.needs_lidar_labels
    with pytest.raises(ConfigError, match=r"variant: 'mine' is not a preset .* missing losses\.gcr"):
        load_config(CONFIGS / "boxinst.yaml", ["variant=mine", "losses.mask=box", "losses.pla=false"])


def test_loss_config_alone_validates_its_values():
    assert LossConfig().resolved("pointsup") == LossConfig("points", False, "off")
    with pytest.raises(ConfigError, match="mask"):
        LossConfig(mask="boxes")
