"""The shared YAML -> frozen dataclass loader."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal, Optional

import pytest

from scenes.config import (ConfigError, config_diff, config_hash, load_config, old_spelling, old_spelling_override,
                           require, to_dict, upgrade_keys, upgrade_override)


@dataclass(frozen=True)
class Inner:
    lr: float = 0.1
    steps: tuple[int, ...] = (1, 2)

    def __post_init__(self):
        require(self.lr > 0, "lr", f"must be positive, got {self.lr}")


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    mode: Literal["a", "b"] = "a"
    size: tuple[int, int] = (4, 3)
    inner: Inner = field(default_factory=Inner)
    extra: Optional[int] = None


def test_load_with_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("name: y\ninner:\n  lr: 0.5\n  steps: [3]\n")
    cfg = load_config(p, Outer, ["inner.lr=0.25", "mode=b", "extra=7"])
    assert cfg == Outer(name="y", mode="b", inner=Inner(lr=0.25, steps=(3,)), extra=7)
    assert to_dict(cfg)["size"] == [4, 3]
    assert config_hash(cfg) == config_hash(load_config(p, Outer, ["inner.lr=0.25", "mode=b", "extra=7"]))
    assert config_hash(cfg) != config_hash(Outer())


@pytest.mark.parametrize("text,key,msg", [
    ("nmae: y", "nmae", "unknown key"),
    ("inner: {lrr: 1}", "inner.lrr", "unknown key"),
    ("inner: {lr: -1}", "inner.lr", "must be positive"),
    ("mode: c", "mode", "must be one of"),
    ("size: [1, 2, 3]", "size", "must have 2 items"),
    ("inner: {steps: [1, x]}", "inner.steps[1]", "must be an integer"),
])
def test_bad_values_name_file_and_key(tmp_path, text, key, msg):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=msg) as e:
        load_config(p, Outer)
    assert e.value.key == key and str(p) in str(e.value)


def test_config_diff_fills_fields_a_stored_config_predates():
    cfg = Outer(inner=Inner(lr=0.5))
    stored = to_dict(cfg)
    assert config_diff(stored, cfg) == []
    # A checkpoint written before `extra` and `inner.steps` existed: their defaults are filled in.
    del stored["extra"], stored["inner"]["steps"]
    assert config_diff(stored, cfg) == []
    # A real difference, a value the new code would reject, and a key it no longer knows all show.
    assert config_diff({**stored, "inner": {"lr": 0.25}}, cfg) == ["inner"]
    # These two cannot be rebuilt, so the comparison is raw and the predated sections show too.
    assert config_diff({**stored, "mode": "c"}, cfg) == ["inner", "mode"]
    assert config_diff({**stored, "gone": 1}, cfg) == ["gone", "inner"]


@dataclass(frozen=True)
class Moved:
    """``inner.lr`` used to be ``old.rate`` (a section of its own) and ``size`` used to be ``shape``."""

    RENAMED_KEYS: ClassVar[dict[str, str]] = {"old.rate": "inner.lr", "shape": "size"}
    size: tuple[int, int] = (4, 3)
    inner: Inner = field(default_factory=Inner)


def test_renamed_keys_load_under_their_new_names(tmp_path):
    p = tmp_path / "old.yaml"
    p.write_text("old: {rate: 0.5}\nshape: [1, 2]\ninner: {steps: [7]}\n")
    assert load_config(p, Moved) == Moved(size=(1, 2), inner=Inner(lr=0.5, steps=(7,)))
    # an override in either spelling beats the file in either spelling
    assert load_config(p, Moved, ["inner.lr=0.25"]).inner.lr == 0.25
    assert load_config(None, Moved, ["old.rate=0.25"]).inner.lr == 0.25
    # a stored config in the old spelling rebuilds to the same config: nothing to resume differently
    cfg = Moved(size=(1, 2), inner=Inner(lr=0.5, steps=(7,)))
    assert config_diff({"old": {"rate": 0.5}, "shape": [1, 2], "inner": {"steps": [7]}}, cfg) == []
    assert config_diff({"old": {"rate": 0.4}, "shape": [1, 2], "inner": {"steps": [7]}}, cfg) == ["inner"]


def test_both_spellings_with_different_values_name_the_old_key(tmp_path):
    p = tmp_path / "both.yaml"
    p.write_text("old: {rate: 0.5}\ninner: {lr: 0.25}\n")
    with pytest.raises(ConfigError, match="give only inner.lr") as e:
        load_config(p, Moved)
    assert e.value.key == "old.rate" and str(p) in str(e.value)
    p.write_text("old: {rate: 0.5}\ninner: {lr: 0.5}\n")
    assert load_config(p, Moved).inner.lr == 0.5


def test_old_spelling_inverts_the_move_for_digests():
    new = {"inner": {"lr": 0.5, "steps": [7]}, "size": [1, 2]}
    old = {"old": {"rate": 0.5}, "inner": {"steps": [7]}, "shape": [1, 2]}
    assert old_spelling(Moved, new) == old and upgrade_keys(Moved, old) == new
    assert old_spelling(Moved, {"inner": {"lr": 0.5}}) == {"old": {"rate": 0.5}}   # the emptied section goes
    assert old_spelling_override(Moved, "inner.lr=0.5") == "old.rate=0.5"
    assert upgrade_override(Moved, "old.rate=0.5") == "inner.lr=0.5"
    assert upgrade_override(Moved, "inner.steps=[1]") == "inner.steps=[1]"
    assert old_spelling(Outer, new) is new   # a class that renames nothing leaves data alone
