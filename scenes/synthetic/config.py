"""World configuration: YAML (``yaml.safe_load``) into frozen dataclasses that validate themselves.

Every error names the dotted key at fault (``lidar.rings: must be >= 1``); ``--set a.b=value`` overrides
go through the same checks. The presets live in ``configs/world/{tiny,quick,benchmark}.yaml``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

from scenes.classes import DETECTION_CLASSES
from scenes.config import ConfigError, build, config_hash, load_config, require, to_dict  # noqa: F401
from scenes.fileio import MAX_RING

# nuScenes trainval annotation shares of the 10 detection classes (per cent, rounded). Car dominates,
# then pedestrian, barrier, traffic cone and truck; the other five are rare.
NUSCENES_CLASS_SHARES = {"car": 43.7, "truck": 7.8, "bus": 1.4, "trailer": 2.2, "construction_vehicle": 1.3,
                         "pedestrian": 18.5, "motorcycle": 1.1, "bicycle": 1.06, "traffic_cone": 8.6,
                         "barrier": 13.5}


_check = require


@dataclass(frozen=True)
class SceneConfig:
    keyframes: int = 40                 # per scene; 2 Hz keyframes -> 40 = 20 s
    sweeps_per_keyframe: int = 10       # LiDAR at 20 Hz: 10 sweeps per 0.5 s keyframe interval
    sweeps_before_first: bool = True    # give the first keyframe its 9 earlier sweeps too (ours, see docs)
    ego_speed_min: float = 0.0          # m/s
    ego_speed_max: float = 12.0
    ego_stop_prob: float = 0.15         # scenes where the ego waits (speed 0) part of the time
    intersection_prob: float = 0.6      # scenes with a crossing road
    annotation_range_m: float = 80.0    # objects further than this from the ego get no annotation

    def __post_init__(self):
        _check(self.keyframes >= 1, "keyframes", "must be >= 1")
        _check(self.sweeps_per_keyframe >= 1, "sweeps_per_keyframe", "must be >= 1")
        _check(0 <= self.ego_speed_min <= self.ego_speed_max <= 30, "ego_speed_max", "need 0 <= min <= max <= 30")
        _check(0 <= self.ego_stop_prob <= 1, "ego_stop_prob", "must be in [0, 1]")
        _check(0 <= self.intersection_prob <= 1, "intersection_prob", "must be in [0, 1]")
        _check(self.annotation_range_m > 0, "annotation_range_m", "must be > 0")


@dataclass(frozen=True)
class LidarConfig:
    rings: int = 32
    elevation_min_deg: float = -30.67
    elevation_max_deg: float = 10.67
    azimuth_steps: int = 1084
    max_range_m: float = 100.0
    range_noise_m: float = 0.02         # HDL-32E: +-2 cm
    dropout: float = 0.01               # random missing returns
    min_return_energy: float = 0.0004   # reflectivity * cos / (r / 10 m)^2 below this -> no return
    glass_pass_prob: float = 0.6        # a beam hitting glass goes through with this probability
    intensity_noise: float = 0.15       # relative
    no_return_points: bool = True       # write rays without a return as points near the sensor, like nuScenes
    ego_body: bool = True               # the ego roof shadows the low rings (their hits fall within 1 m)

    def __post_init__(self):
        # the written ring index must pass the reader's layout check (scenes.fileio.MAX_RING)
        _check(1 <= self.rings <= MAX_RING + 1, "rings", f"must be in 1..{MAX_RING + 1}")
        _check(self.azimuth_steps >= 8, "azimuth_steps", "must be >= 8")
        _check(-90 < self.elevation_min_deg < self.elevation_max_deg < 90, "elevation_max_deg",
               "need -90 < elevation_min_deg < elevation_max_deg < 90")
        _check(self.max_range_m > 1, "max_range_m", "must be > 1")
        _check(self.range_noise_m >= 0, "range_noise_m", "must be >= 0")
        for k in ("dropout", "glass_pass_prob"):
            _check(0 <= getattr(self, k) <= 1, k, "must be in [0, 1]")


@dataclass(frozen=True)
class CameraConfig:
    width: int = 800
    height: int = 450
    jpeg_quality: int = 90
    noise_sigma: float = 2.0            # read noise, 8-bit units
    shot_noise: float = 0.6             # photon noise scale: sigma = shot_noise * sqrt(value)
    blur_sigma: float = 0.5             # lens blur in pixels (0 = none)
    exposure_jitter: float = 0.08       # per-image relative exposure variation

    def __post_init__(self):
        _check(self.width >= 16 and self.height >= 9, "width", "image must be at least 16 x 9")
        _check(abs(self.width / self.height - 16 / 9) < 1e-2, "height", "the rig is 16:9: height = width * 9 / 16")
        _check(1 <= self.jpeg_quality <= 100, "jpeg_quality", "must be in [1, 100]")
        for k in ("noise_sigma", "shot_noise", "blur_sigma", "exposure_jitter"):
            _check(getattr(self, k) >= 0, k, "must be >= 0")


@dataclass(frozen=True)
class ClassShares:
    """Relative frequency of each detection class among sampled objects (any positive scale)."""
    car: float = NUSCENES_CLASS_SHARES["car"]
    truck: float = NUSCENES_CLASS_SHARES["truck"]
    bus: float = NUSCENES_CLASS_SHARES["bus"]
    trailer: float = NUSCENES_CLASS_SHARES["trailer"]
    construction_vehicle: float = NUSCENES_CLASS_SHARES["construction_vehicle"]
    pedestrian: float = NUSCENES_CLASS_SHARES["pedestrian"]
    motorcycle: float = NUSCENES_CLASS_SHARES["motorcycle"]
    bicycle: float = NUSCENES_CLASS_SHARES["bicycle"]
    traffic_cone: float = NUSCENES_CLASS_SHARES["traffic_cone"]
    barrier: float = NUSCENES_CLASS_SHARES["barrier"]

    def __post_init__(self):
        for c in DETECTION_CLASSES:
            _check(getattr(self, c) > 0, c, "must be > 0")

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, c) for c in DETECTION_CLASSES)


@dataclass(frozen=True)
class TrafficConfig:
    objects_per_100m: float = 16.0      # annotated objects per 100 m of road (both sides, all roads)
    class_shares: ClassShares = field(default_factory=ClassShares)
    share_temper: float = 0.5           # sampling probability ~ share ** temper (1 = nuScenes' imbalance)
    moving_vehicle_fraction: float = 0.45
    crossing_pedestrian_fraction: float = 0.25
    distractors_per_100m: float = 10.0  # poles, bollards, bins, containers, low walls, signs
    trees_per_100m: float = 6.0
    construction_zone_prob: float = 0.5  # scenes with a lane-side work zone (barriers, cones, machines)

    def __post_init__(self):
        for k in ("objects_per_100m", "distractors_per_100m", "trees_per_100m"):
            _check(getattr(self, k) >= 0, k, "must be >= 0")
        _check(0 < self.share_temper <= 1, "share_temper", "must be in (0, 1]")
        for k in ("moving_vehicle_fraction", "crossing_pedestrian_fraction", "construction_zone_prob"):
            _check(0 <= getattr(self, k) <= 1, k, "must be in [0, 1]")

    def class_probabilities(self) -> tuple[float, ...]:
        w = [s ** self.share_temper for s in self.class_shares.as_tuple()]
        return tuple(x / sum(w) for x in w)


@dataclass(frozen=True)
class WorldConfig:
    name: str = "world"
    train_scenes: int = 12
    val_scenes: int = 4
    scene: SceneConfig = field(default_factory=SceneConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)

    def __post_init__(self):
        _check(self.train_scenes >= 0 and self.val_scenes >= 0, "train_scenes", "must be >= 0")
        _check(self.train_scenes + self.val_scenes >= 1, "train_scenes", "need at least one scene")
        _check(bool(self.name) and all(c.isalnum() or c in "-_" for c in self.name), "name",
               "must be a non-empty [A-Za-z0-9_-] string")

    @property
    def num_scenes(self) -> int:
        return self.train_scenes + self.val_scenes

    def to_dict(self) -> dict:
        return to_dict(self)

    def digest(self) -> str:
        """A hash of the resolved config: generated parts are reused only when it matches."""
        return config_hash(self)


# ------------------------------------------------------------------------------------------- loading
def world_config_from_dict(data: Mapping | None) -> WorldConfig:
    return build(WorldConfig, data or {})


def load_world_config(path: str | Path, overrides: Iterable[str] = ()) -> WorldConfig:
    """Read a world YAML, apply ``--set`` overrides, validate. Errors name the file and the dotted key."""
    return load_config(path, WorldConfig, overrides)
