"""YAML configs into frozen dataclasses, shared by every package and script.

``load_config(path, Cls, overrides)`` reads YAML with ``yaml.safe_load``, applies ``--set a.b=value``
overrides, and builds ``Cls`` recursively. Unknown keys and wrong types raise ``ConfigError`` naming the
dotted key (and the file), so a typo can never fall back silently to a default. Dataclasses validate
their own values in ``__post_init__`` (raise ``ConfigError(key, problem)``).

A field that moves keeps its files loading: the root dataclass lists it in a ``RENAMED_KEYS`` class
attribute (old dotted key -> new one), and ``build`` and the overrides of ``load_config`` read the old key
as the new one. Giving both with different values is an error, never a silent choice.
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


def _renamed(cls: type) -> Mapping[str, str]:
    return getattr(cls, "RENAMED_KEYS", {})


def _tree_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _tree_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def _pop(tree: dict[str, Any], parts: list[str]) -> tuple[bool, Any]:
    """(found, value) of the dotted key ``parts`` in ``tree``, removed from it when found; a section the
    removal leaves empty goes too (a moved key's old section may hold nothing else)."""
    if not isinstance(tree, dict) or parts[0] not in tree:
        return False, None
    if len(parts) == 1:
        return True, tree.pop(parts[0])
    found, value = _pop(tree[parts[0]], parts[1:])
    if found and tree[parts[0]] == {}:
        del tree[parts[0]]
    return found, value


def _move_keys(data: Mapping[str, Any], moves: Iterable[tuple[str, str]], prefix: str) -> Mapping[str, Any]:
    """``data`` with each dotted key ``src`` of ``moves`` at ``dst`` instead: a copy, or ``data`` itself
    when no ``src`` is present. ``src`` and ``dst`` both given with different values is a ConfigError."""
    out: dict[str, Any] | None = None
    for src, dst in moves:
        tree = _tree_copy(data) if out is None else out
        found, value = _pop(tree, src.split("."))
        if not found:
            continue
        out = tree
        *path, leaf = dst.split(".")
        section = out
        for part in path:
            section = section.setdefault(part, {})
            if not isinstance(section, dict):
                raise ConfigError(f"{prefix}{part}", f"must be a mapping (it holds {dst}), got {section!r}")
        if leaf in section and section[leaf] != value:
            raise ConfigError(f"{prefix}{src}", f"{src} and {dst} name one field, and both are given ({value!r} "
                                                f"and {section[leaf]!r}): give only {dst}")
        section[leaf] = value
    return data if out is None else out


def upgrade_keys(cls: type, data: Mapping[str, Any], prefix: str = "") -> Mapping[str, Any]:
    """``data`` with the old keys of ``cls.RENAMED_KEYS`` at their new place (what ``build`` reads)."""
    if not isinstance(data, Mapping):  # build reports a non-mapping itself
        return data
    return _move_keys(data, _renamed(cls).items(), prefix)


def old_spelling(cls: type, data: Mapping[str, Any]) -> Mapping[str, Any]:
    """The inverse of ``upgrade_keys``: renamed keys under their old names. For digests that must not
    change when a field only moves (the experiment's stage keys); never for building a config."""
    return _move_keys(data, [(new, old) for old, new in _renamed(cls).items()], "")


def _respell_override(item: str, moves: Iterable[tuple[str, str]]) -> str:
    key, sep, raw = item.partition("=")
    key = key.strip()
    for src, dst in moves:
        if key == src or key.startswith(src + "."):
            return dst + key[len(src):] + sep + raw
    return item


def upgrade_override(cls: type, item: str) -> str:
    """A ``key=value`` override whose key (or a key below it) was renamed, spelled by the new name."""
    return _respell_override(item, _renamed(cls).items())


def old_spelling_override(cls: type, item: str) -> str:
    """The inverse of ``upgrade_override`` (see ``old_spelling``)."""
    return _respell_override(item, [(new, old) for old, new in _renamed(cls).items()])


def build(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, recursively; missing keys take the field defaults."""
    where = prefix or "<root>"
    if not isinstance(data, Mapping):
        raise ConfigError(where, f"must be a mapping, got {data!r}")
    dot = f"{prefix}." if prefix else ""
    data = upgrade_keys(cls, data, dot)
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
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
        # Old keys move first, in the file and in the overrides, so either spelling overrides the other.
        data = upgrade_keys(cls, data)
        return build(cls, apply_overrides(data, [upgrade_override(cls, o) for o in overrides]))
    except ConfigError as e:
        raise ConfigError(e.key, e.problem, path) from None
