"""YAML <-> :class:`~seg2d.config.Seg2DConfig`, with ``--set a.b=value`` overrides.

A thin layer over the project's shared loader (:mod:`scenes.config`): unknown keys, wrong types and bad
values are :class:`~scenes.config.ConfigError` naming the dotted key (and the file), so a typo in a YAML
file cannot silently fall back to a default.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

from scenes import config as shared

from .config import Seg2DConfig

__all__ = ["apply_overrides", "config_from_dict", "config_to_dict", "load_config"]

apply_overrides = shared.apply_overrides


def config_from_dict(data: Mapping[str, Any] | None) -> Seg2DConfig:
    return shared.build(Seg2DConfig, data or {})


def config_to_dict(cfg: Seg2DConfig) -> dict[str, Any]:
    """Plain-python (YAML/JSON-safe) form, e.g. to store the resolved config in a checkpoint."""
    return shared.to_dict(cfg)


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Seg2DConfig:
    """Load a seg2d YAML file (or the defaults when path is None) and apply ``--set`` style overrides."""
    return shared.load_config(path, Seg2DConfig, overrides)
