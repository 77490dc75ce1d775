"""What one experiment preset runs differently from another (the demo against the benchmark).

A preset is more than its YAML: it names a world config, per-variant seg2d configs with ``--set``
overrides, a painting config and detector configs with their own overrides. Comparing the files would hide
an override that changes a schedule, so both presets are expanded into the settings every tool actually
runs with, flattened to dotted keys, and compared key by key.
"""
from __future__ import annotations

from typing import Any, Mapping

from det3d.config import load_detector_config
from experiment.config import ExperimentConfig, repo_path
from painting.config import load_paint_config
from scenes.config import to_dict
from scenes.synthetic.config import load_world_config
from seg2d.config_io import load_config as load_seg2d_config

# The recipe's own fields that name files or are expanded below; their content is compared instead.
_EXPANDED = ("name", "notes", "report", "data.world", "seg2d.overrides", "seg2d.config_dir", "paint.config",
             "paint.overrides", "det3d.raw", "det3d.painted", "det3d.overrides")


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; lists stay values."""
    if not isinstance(tree, Mapping):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def _dropped(key: str) -> bool:
    return any(key == e or key.startswith(e + ".") for e in _EXPANDED)


def effective_settings(cfg: ExperimentConfig) -> dict[str, Any]:
    """Every setting the recipe's tools run with, as ``{dotted key: value}``: ``recipe.*`` (seeds, rows,
    stage options), ``world.*``, ``seg2d.<variant>.*``, ``paint.*`` and ``det3d.{raw,painted}.*``."""
    out = {f"recipe.{k}": v for k, v in flatten(to_dict(cfg)).items() if not _dropped(k)}
    if cfg.data.world:
        out.update(flatten(to_dict(load_world_config(repo_path(cfg.data.world))), "world"))
    for v in cfg.seg2d.variants:
        path = repo_path(f"{cfg.seg2d.config_dir}/{v}.yaml")
        out.update(flatten(to_dict(load_seg2d_config(path, cfg.seg2d.overrides)), f"seg2d.{v}"))
    out.update(flatten(to_dict(load_paint_config(repo_path(cfg.paint.config), cfg.paint.overrides)), "paint"))
    for kind in ("raw", "painted"):
        path = getattr(cfg.det3d, kind) or cfg.det3d.raw
        out.update(flatten(to_dict(load_detector_config(repo_path(path), cfg.det3d.overrides)), f"det3d.{kind}"))
    return out


def differences(cfg: ExperimentConfig, reference: ExperimentConfig) -> list[tuple[str, Any, Any]]:
    """``(key, this preset's value, the reference's value)`` for every setting that differs, in key order;
    a setting only one side has shows ``None`` on the other (e.g. a seg2d variant the demo does not train)."""
    a, b = effective_settings(cfg), effective_settings(reference)
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def _folded(diffs: list[tuple[str, Any, Any]]) -> list[tuple[str, Any, Any]]:
    """A seg2d variant or detector present on one side only is one line, not one per setting."""
    out, absent = [], set()
    for key, mine, theirs in diffs:
        head = ".".join(key.split(".")[:2])
        if key.startswith(("seg2d.", "det3d.")) and (mine is None or theirs is None):
            if head not in absent:
                absent.add(head)
                out.append((head, "not run" if mine is None else "run", "not run" if theirs is None else "run"))
            continue
        out.append((key, mine, theirs))
    return out


def markdown(diffs: list[tuple[str, Any, Any]], this: str, reference: str) -> str:
    """The differences as a table; an empty list says so."""
    if not diffs:
        return f"`{this}` runs exactly the settings of `{reference}`."
    lines = [f"| setting | `{this}` | `{reference}` |", "|---|---|---|"]
    lines += [f"| `{k}` | {_cell(a)} | {_cell(b)} |" for k, a, b in _folded(diffs)]
    return "\n".join(lines)


def _cell(v: Any) -> str:
    return "—" if v is None else str(v).replace("|", "\\|")


__all__ = ["flatten", "effective_settings", "differences", "markdown"]
