"""The segmenter's input scale is the model's ``input.scale`` (issue 16): one field that training, evaluation,
inference and painting read, one valid range, and the old spelling ``train.image_scale`` (YAML files, --set
overrides, the configs inside older checkpoints, experiment stage keys) still loads to the same config."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from experiment.config import load_experiment
from experiment.recipe import Recipe
from scenes.config import ConfigError, config_diff, to_dict
from seg2d.config import INPUT_SCALE_MAX, InputConfig, check_input_scale
from seg2d.config_io import config_from_dict, load_config

from helpers_seg2d import CONFIGS

VARIANT_YAMLS = sorted(CONFIGS.glob("*.yaml"))
PRESETS = Path(__file__).resolve().parents[2] / "configs" / "experiment"


def _old_spelling(data: dict) -> dict:
    """A seg2d YAML's content as it was written before the move: the scale under train.image_scale."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    out.setdefault("train", {})["image_scale"] = out.pop("input")["scale"]
    return out


def _write_old(path: Path, tmp: Path) -> Path:
    old = tmp / path.name
    old.write_text(yaml.safe_dump(_old_spelling(yaml.safe_load(path.read_text()))))
    return old


@pytest.mark.parametrize("path", VARIANT_YAMLS, ids=lambda p: p.stem)
def test_every_variant_yaml_says_its_scale_once_and_its_old_spelling_loads_the_same(path, tmp_path):
    data = yaml.safe_load(path.read_text())
    assert "image_scale" not in data.get("train", {}) and data["input"] == {"scale": 0.5}
    old = _write_old(path, tmp_path)
    assert load_config(old) == load_config(path) and load_config(old).input.scale == 0.5


@pytest.mark.parametrize("override", ["input.scale=0.25", "train.image_scale=0.25"])
def test_either_spelling_overrides_either_file(override, tmp_path):
    new = CONFIGS / "boxinst.yaml"
    old = _write_old(new, tmp_path)
    assert load_config(new, [override]).input.scale == load_config(old, [override]).input.scale == 0.25


def test_both_spellings_with_different_values_are_an_error_naming_the_old_key(tmp_path):
    both = tmp_path / "both.yaml"
    both.write_text("input: {scale: 0.4}\ntrain: {image_scale: 0.5}\n")
    with pytest.raises(ConfigError, match="give only input.scale") as e:
        load_config(both)
    assert e.value.key == "train.image_scale" and str(both) in str(e.value)
    both.write_text("input: {scale: 0.4}\ntrain: {image_scale: 0.4}\n")  # saying the same twice is harmless
    assert load_config(both).input.scale == 0.4


def test_a_checkpoint_config_from_before_the_move_rebuilds_and_resumes():
    cfg = load_config(CONFIGS / "lwsis.yaml", ["input.scale=0.3"])
    saved = _old_spelling(to_dict(cfg))   # what a checkpoint written before the move holds
    assert saved["train"]["image_scale"] == 0.3 and "input" not in saved
    assert config_from_dict(saved) == cfg and config_diff(saved, cfg) == []
    assert config_diff(saved, load_config(CONFIGS / "lwsis.yaml", ["input.scale=0.4"])) == ["input"]
    assert to_dict(cfg)["input"] == {"scale": 0.3} and "image_scale" not in to_dict(cfg)["train"]


@pytest.mark.parametrize("value, ok", [(0.0, False), (-0.1, False), (1e-3, True), (1.0, True), (2.0, True),
                                       (INPUT_SCALE_MAX, True), (INPUT_SCALE_MAX + 0.01, False)])
def test_one_range_for_the_model_the_painting_override_and_the_experiment(value, ok):
    problems = []
    for check in (lambda: InputConfig(scale=value), lambda: check_input_scale(value, "input_scale"),
                  lambda: load_experiment(PRESETS / "tiny.yaml", [f"paint.seg_input_scale={value}"])):
        try:
            check()
        except ConfigError as e:
            problems.append(e.problem)
    assert problems == ([] if ok else [f"must be in (0, {INPUT_SCALE_MAX:g}], got {value!r}"] * 3)


def test_painting_at_a_scale_out_of_range_fails_before_the_checkpoint_is_read(tmp_path):
    pytest.importorskip("torch")
    from seg2d.inference import SegmenterScoreSource

    with pytest.raises(ConfigError) as e:
        SegmenterScoreSource.from_checkpoint(tmp_path / "never_read.pt", input_scale=INPUT_SCALE_MAX * 2)
    assert e.value.key == "input_scale"


def test_experiment_stage_keys_do_not_depend_on_the_spelling(tmp_path):
    """A seg2d stage keyed before the move (old YAMLs, old override) keeps its key, so it is not rerun."""
    for path in VARIANT_YAMLS:
        _write_old(path, tmp_path)
    preset = PRESETS / "quick.yaml"
    spelled = yaml.safe_load(preset.read_text())["seg2d"]["overrides"]
    scale_set = next(o for o in spelled if o.startswith("input.scale="))    # the preset's own value
    old_sets = [o.replace("input.scale=", "train.image_scale=") for o in spelled]
    new = load_experiment(preset)
    old = load_experiment(preset, [f"seg2d.config_dir={tmp_path}", f"seg2d.overrides=[{', '.join(old_sets)}]"])

    def seg2d_keys(cfg) -> dict[str, str]:
        return {s.name: s.key_hash for s in Recipe(cfg, tmp_path / "run").stages()
                if s.name.startswith("seg2d") and not s.name.startswith("seg2d eval")}    # the trainings

    assert seg2d_keys(new) == seg2d_keys(old) and len(seg2d_keys(new)) == len(new.seg2d.variants)
    # ... while a real change of the scale still changes the key
    moved = load_experiment(preset, [f"seg2d.overrides=[{', '.join(spelled).replace(scale_set, 'input.scale=0.3')}]"])
    assert set(seg2d_keys(moved).values()).isdisjoint(seg2d_keys(new).values())

