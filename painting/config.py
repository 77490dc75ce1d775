"""Frozen configuration of the paint op (overlap policy, near plane, occlusion filter).

Loaded from YAML (``configs/painting/*.yaml``) with ``--set a.b=value`` overrides through the shared
``scenes.config`` loader: unknown keys and wrong types raise ``ConfigError`` naming the dotted key.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from scenes.config import ConfigError, config_hash, load_config as _load_config, require, to_dict

__all__ = ["POLICIES", "DEFAULT_POLICY", "OcclusionConfig", "PaintConfig", "ConfigError", "config_hash",
           "load_paint_config"]

POLICIES: tuple[str, ...] = ("max_foreground", "mean", "elementwise_max")
DEFAULT_POLICY = "max_foreground"


@dataclass(frozen=True)
class OcclusionConfig:
    """Per-camera z-buffer occlusion filter (docs/PAINTING.md).

    A camera builds a min-depth buffer on a grid of square cells ``cell_deg`` degrees wide (converted to
    pixels with the camera's focal length, so the filter behaves the same at any image resolution) from
    every point it sees, dilates it with a (2 ``window_x`` + 1) x (2 ``window_y`` + 1)-cell min filter, and
    does not paint a point whose depth d exceeds the window minimum d_min by more than
    ``rel_tol`` * d_min + ``abs_tol`` metres: in that camera the point lies behind a nearer surface. The point
    stays unpainted by that camera (another camera that sees it may still paint it). For scale: the real
    rig's LiDAR rings are 1.33 deg apart, its azimuth step 0.33 deg; 1 px of a 1600 x 900 nuScenes image
    is 0.045 deg.
    """

    enabled: bool = False
    cell_deg: float = 0.25
    window_x: int = 1
    window_y: int = 2
    rel_tol: float = 0.25
    abs_tol: float = 0.5

    def __post_init__(self):
        require(self.cell_deg > 0, "cell_deg", f"must be > 0, got {self.cell_deg}")
        require(self.window_x >= 0, "window_x", f"must be >= 0, got {self.window_x}")
        require(self.window_y >= 0, "window_y", f"must be >= 0, got {self.window_y}")
        require(self.rel_tol >= 0, "rel_tol", f"must be >= 0, got {self.rel_tol}")
        require(self.abs_tol >= 0, "abs_tol", f"must be >= 0, got {self.abs_tol}")


@dataclass(frozen=True)
class PaintConfig:
    """How points are painted.

    policy: how the cameras that see a point are combined (``POLICIES``; see ``painting.paint``).
    min_depth: near plane in metres (camera z); nearer points are not painted by that camera (1 m, the
        devkit's ``map_pointcloud_to_image`` default and PLA's).
    occlusion: the z-buffer filter.
    """

    policy: str = DEFAULT_POLICY
    min_depth: float = 1.0
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)

    def __post_init__(self):
        require(self.policy in POLICIES, "policy", f"unknown policy {self.policy!r}; choose one of {list(POLICIES)}")
        require(self.min_depth > 0, "min_depth", f"must be > 0, got {self.min_depth}")

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


def load_paint_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> PaintConfig:
    """A YAML file (or the defaults when ``path`` is None) with ``--set`` style overrides applied."""
    return _load_config(path, PaintConfig, overrides)
