"""YAML configs into frozen dataclasses, shared by every package and script.

``load_config(path, Cls, overrides)`` reads YAML with ``yaml.safe_load``, applies ``--set a.b=value``
overrides, and builds ``Cls`` recursively. Unknown keys and wrong types raise ``ConfigError`` naming the
dotted key (and the file), so a typo can never fall back silently to a default. Dataclasses validate
their own values in ``__post_init__`` (raise ``ConfigError(key, problem)``).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A bad configuration value; ``key`` is the dotted path of the field."""

    def __init__(self, key: str, problem: str, path: str | Path | None = None):
        self.key, self.problem, self.path = key, problem, path
        super().__init__(f"{path}: {key}: {problem}" if path else f"{key}: {problem}")


def require(ok: bool, key: str, problem: str) -> None:
    """Validation helper for ``__post_init__``: raise ConfigError(key, problem) unless ``ok``."""
    if not ok:
        raise ConfigError(key, problem)


def _coerce(value: Any, hint: Any, key: str) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, arg, key)
            except ConfigError as e:
                errors.append(e.problem)
        raise ConfigError(key, "; ".join(errors))
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(key, f"must be one of {list(args)}, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"must be a list, got {value!r}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis or origin is list:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(key, f"must have {len(args)} items, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(key, f"must be a mapping, got {value!r}")
        return {str(k): _coerce(v, args[1], f"{key}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(hint):
        return build(hint, value if value is not None else {}, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}")
        return value
    raise ConfigError(key, f"unsupported field type {hint!r}")


def build(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, recursively; missing keys take the field defaults."""
    where = prefix or "<root>"
    if not isinstance(data, Mapping):
        raise ConfigError(where, f"must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    dot = f"{prefix}." if prefix else ""
    for key in data:
        if key not in names:
            raise ConfigError(f"{dot}{key}", f"unknown key (known: {', '.join(names)})")
    kwargs = {name: _coerce(value, hints[name], f"{dot}{name}") for name, value in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise ConfigError(e.key if e.key.startswith(dot) else f"{dot}{e.key}", e.problem) from None
    except TypeError as e:  # a required field without a value
        raise ConfigError(where, str(e)) from None


def to_dict(cfg: Any) -> Any:
    """A dataclass config as plain YAML/JSON-safe data (tuples become lists)."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg) if f.init}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg


def config_diff(saved: Mapping[str, Any], cfg: Any) -> list[str]:
    """Top-level sections in which a stored config (e.g. a checkpoint's) differs from ``cfg``.

    The stored one is rebuilt first, so a field added to the code after it was written takes its default:
    upgrading the code must not make every checkpoint unresumable. That is sound because a new field's
    default keeps the old behaviour (the rule for adding one). A stored key the code no longer knows
    compares as it is, and so shows as a difference.
    """
    current = to_dict(cfg)
    try:
        saved = to_dict(build(type(cfg), saved))
    except ConfigError:
        saved = dict(saved)
    return sorted(k for k in set(saved) | set(current) if saved.get(k) != current.get(k))


def config_hash(cfg: Any) -> str:
    """A stable digest of a config (or any JSON-safe data), for resumable stages and manifests."""
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()[:16]


def apply_overrides(data: dict, overrides: Iterable[str]) -> dict:
    """Apply ``a.b=value`` strings (values parsed as YAML) to a nested mapping, returning a new one."""
    out = json.loads(json.dumps(data)) if data else {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(item, "an override must look like key.sub=value")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(key, f"{p!r} is not a section")
        node[parts[-1]] = yaml.safe_load(raw)
    return out


def load_config(path: str | Path | None, cls: type[T], overrides: Iterable[str] = ()) -> T:
    """Read YAML ``path`` (or nothing), apply overrides, build ``cls``; errors name the file and key."""
    data: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError("<file>", "config file not found", path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise ConfigError("<file>", f"invalid YAML: {e}", path) from None
    try:
        return build(cls, apply_overrides(data, overrides))
    except ConfigError as e:
        raise ConfigError(e.key, e.problem, path) from None
