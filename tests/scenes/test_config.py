"""The shared YAML -> frozen dataclass loader."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest

from scenes.config import ConfigError, config_diff, config_hash, load_config, require, to_dict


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
