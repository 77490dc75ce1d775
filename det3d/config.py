"""The detector's configuration: frozen dataclasses that validate themselves and name the bad key.

One :class:`DetectorConfig` describes a whole run: the point input (raw or painted, scenes.layout), the
voxel grid, the network, the targets, decoding, augmentation and the optimiser. YAML files under
``configs/det3d/`` load into it with :func:`load_detector_config` (the shared ``scenes.config`` loader:
unknown keys and wrong types are errors naming the dotted key and the file).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional

from scenes.classes import DETECTION_CLASSES
from scenes.config import ConfigError, build, load_config, require as _require, to_dict
from scenes.layout import PAINTED_DIMS, RAW_DIMS

# CenterPoint's nuScenes task groups (its released nuScenes configs): one heatmap head per group.
NUSCENES_TASKS: tuple[tuple[str, ...], ...] = (
    ("car",), ("truck", "construction_vehicle"), ("bus", "trailer"), ("barrier",),
    ("motorcycle", "bicycle"), ("pedestrian", "traffic_cone"),
)
# Regression layout, in this order: offset (2), z (1), log size w,l,h (3), sin/cos yaw (2), velocity (2).
REG_CHANNELS = 10
CODE_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2)


@dataclass(frozen=True)
class PointsConfig:
    """What a point of the input holds. ``channels``: None (the YAML default) takes the input's count, the raw
    layout's or the painted store manifest's (:func:`det3d.dataset.input_config`); an explicit value, as older YAMLs
    and every checkpoint carry, must match the input. A raw and a painted run differ in nothing else."""

    channels: Optional[int] = None
    nsweeps: int = 10                 # keyframe included (devkit semantics)
    intensity_scale: float = 1.0 / 255.0  # CenterPoint feeds intensity / 255

    def __post_init__(self):
        _require(self.channels in (None, RAW_DIMS, PAINTED_DIMS), "channels",
                 f"must be null (from the input), {RAW_DIMS} (raw) or {PAINTED_DIMS} (painted), got {self.channels}")
        _require(self.nsweeps >= 1, "nsweeps", "must be >= 1")

    @property
    def painted(self) -> bool:
        return self.channels == PAINTED_DIMS


@dataclass(frozen=True)
class VoxelConfig:
    """The voxel grid: ``point_range`` [xmin, ymin, zmin, xmax, ymax, zmax] m, ``voxel_size`` [dx, dy, dz] m."""

    point_range: tuple[float, ...] = (-54.0, -54.0, -5.0, 54.0, 54.0, 3.0)
    voxel_size: tuple[float, ...] = (0.075, 0.075, 0.2)
    max_points_per_voxel: int = 10
    max_voxels_train: int = 120000
    max_voxels_eval: int = 160000

    def __post_init__(self):
        _require(len(self.point_range) == 6, "point_range", "needs 6 numbers [xmin, ymin, zmin, xmax, ymax, zmax]")
        _require(len(self.voxel_size) == 3, "voxel_size", "needs 3 numbers [dx, dy, dz]")
        for a in range(3):
            lo, hi, v = self.point_range[a], self.point_range[a + 3], self.voxel_size[a]
            _require(v > 0, "voxel_size", "must be positive")
            _require(hi > lo, "point_range", f"axis {a}: max must exceed min")
            n = (hi - lo) / v
            _require(abs(n - round(n)) < 1e-6, "voxel_size", f"axis {a}: range {hi - lo} is not a whole number of voxels of {v}")
        _require(self.max_points_per_voxel >= 1, "max_points_per_voxel", "must be >= 1")
        _require(self.max_voxels_train >= 1 and self.max_voxels_eval >= 1, "max_voxels_train", "must be >= 1")

    @property
    def grid_size(self) -> tuple[int, int, int]:
        """(nx, ny, nz) voxels."""
        return tuple(int(round((self.point_range[a + 3] - self.point_range[a]) / self.voxel_size[a])) for a in range(3))


VFE_KINDS = ("mean", "pointnet")


@dataclass(frozen=True)
class VFEConfig:
    """How a voxel's points become its feature vector.

    ``mean`` (CenterPoint's): the mean of every channel of the kept points, computed in the data pipeline.
    ``pointnet`` (PointPillars' PFN): every kept point carries its channels (painted scores included) plus its
    offsets to the voxel's point mean and to the voxel centre; per-point layers ``channels`` (linear, BN, ReLU)
    are max-pooled per voxel, so the in-voxel height profile survives pooling instead of collapsing to a mean.
    """

    kind: str = "mean"
    channels: tuple[int, ...] = (32,)

    def __post_init__(self):
        _require(self.kind in VFE_KINDS, "kind", f"must be one of {', '.join(VFE_KINDS)}, got {self.kind!r}")
        _require(len(self.channels) >= 1 and all(c > 0 for c in self.channels), "channels",
                 "needs at least one positive width")


@dataclass(frozen=True)
class BackboneConfig:
    """Sparse 3D encoder: a subm stem, then per stage a stride-2 sparse conv (stage i > 0) and ``blocks[i]``
    blocks (a residual basic block of two subm convs, or one subm conv when ``residual`` is false).

    ``z_kernel`` 1 makes every kernel (1, 3, 3) and keeps z unstrided: the pillar-ish variant for
    grids with one or a few z cells. ``out_channels`` is the final conv that squeezes z before the BEV.
    """

    channels: tuple[int, ...] = (16, 32, 64, 128)
    blocks: tuple[int, ...] = (2, 2, 2, 2)
    z_kernel: int = 3
    out_channels: int = 128
    residual: bool = True   # blocks are sparse basic blocks (two subm convs + identity), CenterPoint's ResNet

    def __post_init__(self):
        _require(len(self.channels) >= 1 and len(self.channels) == len(self.blocks), "blocks",
                 "channels and blocks must have the same (non-zero) length")
        _require(all(c > 0 for c in self.channels) and all(b >= 0 for b in self.blocks), "channels", "must be positive")
        _require(self.z_kernel in (1, 3), "z_kernel", "must be 1 (pillar-ish) or 3")
        _require(self.out_channels > 0, "out_channels", "must be positive")

    @property
    def stride(self) -> int:
        return 2 ** (len(self.channels) - 1)


@dataclass(frozen=True)
class NeckConfig:
    """SECOND/CenterPoint RPN: per stage, a conv of ``strides[i]`` then ``layer_nums[i]`` 3x3 convs; each
    stage's output is brought back to the first stage's resolution by ``upsample_strides[i]`` and concatenated."""

    layer_nums: tuple[int, ...] = (5, 5)
    strides: tuple[int, ...] = (1, 2)
    channels: tuple[int, ...] = (128, 256)
    upsample_strides: tuple[int, ...] = (1, 2)
    upsample_channels: tuple[int, ...] = (256, 256)
    first_conv: bool = True   # false: stage 0 is the identity (channels[0] must equal the BEV channels)

    def __post_init__(self):
        n = len(self.layer_nums)
        _require(self.first_conv or self.layer_nums[0] == 0, "layer_nums",
                 "with first_conv false, stage 0 has no layers (layer_nums[0] must be 0)")
        _require(n >= 1 and all(len(t) == n for t in (self.strides, self.channels, self.upsample_strides,
                                                       self.upsample_channels)),
                 "layer_nums", "layer_nums, strides, channels, upsample_strides, upsample_channels need equal lengths")
        _require(self.strides[0] == 1, "strides", "the first stage must keep the backbone's resolution (stride 1)")
        total = 1
        for i in range(n):
            total *= self.strides[i]
            _require(self.upsample_strides[i] == total, "upsample_strides",
                     f"stage {i} is at stride {total}; its upsampling must bring it back by exactly {total}")

    @property
    def out_channels(self) -> int:
        return sum(self.upsample_channels)


@dataclass(frozen=True)
class HeadConfig:
    """CenterHead: a shared conv, then per task a heatmap branch and regression branches."""

    tasks: tuple[tuple[str, ...], ...] = NUSCENES_TASKS
    share_channels: int = 64
    head_channels: int = 64
    head_convs: int = 2               # convs per branch, the output conv included (1: all fused)
    final_kernel: int = 3             # the output conv's kernel (CenterPoint: 3)
    hm_bias: float = -2.19
    code_weights: tuple[float, ...] = CODE_WEIGHTS
    reg_weight: float = 0.25
    min_overlap: float = 0.1
    min_radius: int = 2
    max_objects: int = 500

    def __post_init__(self):
        seen: list[str] = []
        for t in self.tasks:
            _require(len(t) >= 1, "tasks", "every task needs at least one class")
            for name in t:
                _require(name in DETECTION_CLASSES, "tasks", f"unknown class {name!r} (known: {', '.join(DETECTION_CLASSES)})")
                _require(name not in seen, "tasks", f"class {name!r} appears in two tasks")
                seen.append(name)
        _require(len(self.code_weights) == REG_CHANNELS, "code_weights", f"needs {REG_CHANNELS} weights")
        _require(self.head_convs >= 1, "head_convs", "must be >= 1 (the output conv)")
        _require(self.final_kernel in (1, 3), "final_kernel", "must be 1 or 3")
        _require(0 < self.min_overlap < 1, "min_overlap", "must lie in (0, 1)")
        _require(self.min_radius >= 0 and self.max_objects >= 1, "min_radius", "must be >= 0")

    @property
    def task_labels(self) -> tuple[tuple[int, ...], ...]:
        """Detection class ids of each task."""
        return tuple(tuple(DETECTION_CLASSES.index(n) for n in t) for t in self.tasks)


@dataclass(frozen=True)
class DecodeConfig:
    """Score threshold, per-task NMS (``rotate``: BEV IoU; ``circle``: squared centre distance), caps."""

    score_threshold: float = 0.1
    nms: str = "rotate"
    nms_iou_threshold: float = 0.2
    circle_radius2: tuple[float, ...] = (4.0, 12.0, 10.0, 1.0, 0.85, 0.175)  # m^2, per task
    pre_max: int = 1000
    post_max: int = 83
    max_per_sample: int = 500         # the results JSON's limit
    center_range: tuple[float, ...] = (-61.2, -61.2, -10.0, 61.2, 61.2, 10.0)

    def __post_init__(self):
        _require(self.nms in ("rotate", "circle", "none"), "nms", f"must be rotate, circle or none, got {self.nms!r}")
        _require(0 <= self.score_threshold < 1, "score_threshold", "must lie in [0, 1)")
        _require(0 < self.nms_iou_threshold <= 1, "nms_iou_threshold", "must lie in (0, 1]")
        _require(self.pre_max >= 1 and self.post_max >= 1 and 1 <= self.max_per_sample <= 500, "max_per_sample",
                 "caps must be >= 1 and max_per_sample <= 500")
        _require(len(self.center_range) == 6, "center_range", "needs 6 numbers")


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation, CenterPoint's nuScenes defaults (GT sampling from boxes with >= 5 points, flips in
    x and y, rotation +-pi/4, scale [0.9, 1.1], translation sigma 0.5 m). ``gt_sample_counts``: class -> how many
    objects a training cloud should hold after pasting (only the shortfall is pasted)."""

    gt_sampling: bool = True
    db_min_points: int = 5
    gt_sample_counts: dict[str, int] = field(default_factory=lambda: {
        "car": 2, "truck": 3, "construction_vehicle": 7, "bus": 4, "trailer": 6, "barrier": 2,
        "motorcycle": 6, "bicycle": 6, "pedestrian": 2, "traffic_cone": 2})
    # Sizing to the database (0 = off, CenterPoint's behaviour): a class's count becomes
    # min(gt_sample_counts, floor(gt_sample_instance_fraction * distinct instances in the database)), so a world
    # with 3 distinct bicycles does not paste 6 per frame. gt_sample_max_repeats >= 1 draws distinct instances
    # first (not entries: an instance seen in 20 keyframes is not 20x likelier) and pastes one instance at most
    # that many times per frame, counting the frame's own objects; 0 draws database entries uniformly.
    gt_sample_instance_fraction: float = 0.0
    gt_sample_max_repeats: int = 0
    flip_x: bool = True
    flip_y: bool = True
    rotation: tuple[float, ...] = (-math.pi / 4, math.pi / 4)
    scale: tuple[float, ...] = (0.9, 1.1)
    translation_std: float = 0.5
    shuffle_points: bool = True

    def __post_init__(self):
        for name, n in self.gt_sample_counts.items():
            _require(name in DETECTION_CLASSES, "gt_sample_counts", f"unknown class {name!r}")
            _require(isinstance(n, int) and n >= 0, "gt_sample_counts", f"{name}: count must be an integer >= 0")
        _require(0.0 <= self.gt_sample_instance_fraction <= 1.0, "gt_sample_instance_fraction", "must lie in [0, 1]")
        _require(self.gt_sample_max_repeats >= 0, "gt_sample_max_repeats", "must be >= 0 (0: no cap)")
        _require(len(self.rotation) == 2 and self.rotation[0] <= self.rotation[1], "rotation", "needs [min, max]")
        _require(len(self.scale) == 2 and 0 < self.scale[0] <= self.scale[1], "scale", "needs [min, max] > 0")
        _require(self.translation_std >= 0 and self.db_min_points >= 1, "translation_std", "must be >= 0")

    @property
    def sample_counts(self) -> tuple[int, ...]:
        """Per detection class id."""
        return tuple(int(self.gt_sample_counts.get(n, 0)) for n in DETECTION_CLASSES)


@dataclass(frozen=True)
class TrainConfig:
    """AdamW with a one-cycle schedule (CenterPoint), gradient clipping; ``batch_size`` is the global batch."""

    epochs: int = 20
    batch_size: int = 4
    lr_max: float = 1e-3
    weight_decay: float = 0.01
    div_factor: float = 10.0
    pct_start: float = 0.4
    momentum: tuple[float, ...] = (0.85, 0.95)   # AdamW beta1 cycled between these
    grad_clip: float = 35.0
    seed: int = 0
    num_workers: int = 1
    log_every: int = 10
    # CBGS (Zhu et al. 2019, CenterPoint's nuScenes recipe): each epoch walks a fixed class-balanced list of
    # training frames, the frames holding class c duplicated by (1/C) / (share of frames holding c)
    cbgs: bool = False

    def __post_init__(self):
        _require(self.epochs >= 1, "epochs", "must be >= 1")
        _require(self.batch_size >= 1, "batch_size", "must be >= 1")
        _require(self.lr_max > 0 and self.div_factor >= 1, "lr_max", "must be positive (div_factor >= 1)")
        _require(0 < self.pct_start < 1, "pct_start", "must lie in (0, 1)")
        _require(len(self.momentum) == 2 and 0 < self.momentum[0] <= self.momentum[1] < 1, "momentum", "needs [low, high] in (0, 1)")
        _require(self.grad_clip > 0 and self.num_workers >= 0 and self.log_every >= 1, "grad_clip", "must be positive")


@dataclass(frozen=True)
class DetectorConfig:
    name: str = "det3d"
    points: PointsConfig = field(default_factory=PointsConfig)
    voxel: VoxelConfig = field(default_factory=VoxelConfig)
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    neck: NeckConfig = field(default_factory=NeckConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    vfe: VFEConfig = field(default_factory=VFEConfig)

    def __post_init__(self):
        nx, ny, _ = self.voxel.grid_size
        s = self.backbone.stride
        _require(nx % s == 0 and ny % s == 0, "voxel.voxel_size",
                 f"grid {nx}x{ny} is not divisible by the backbone stride {s}")
        if not self.neck.first_conv:
            _require(self.neck.channels[0] == self.backbone.out_channels, "neck.channels",
                     f"with neck.first_conv false, channels[0] must be the BEV's {self.backbone.out_channels} "
                     "(backbone.out_channels; pillar grids have one z cell left)")
        _require(len(self.decode.circle_radius2) == len(self.head.tasks), "decode.circle_radius2",
                 f"needs one radius per task ({len(self.head.tasks)})")

    @property
    def out_stride(self) -> int:
        """Voxels per BEV feature cell."""
        return self.backbone.stride

    @property
    def bev_shape(self) -> tuple[int, int]:
        """(H, W) = (ny, nx) of the head's feature map."""
        nx, ny, _ = self.voxel.grid_size
        return ny // self.out_stride, nx // self.out_stride


def load_detector_config(path: str | Path | None, overrides: Iterable[str] = ()) -> DetectorConfig:
    """A det3d YAML file (None: the defaults) with ``--set a.b=value`` overrides applied."""
    return load_config(path, DetectorConfig, overrides)


def config_from_dict(data: Mapping[str, Any] | None) -> DetectorConfig:
    return build(DetectorConfig, data or {})


def config_to_dict(cfg: DetectorConfig) -> dict:
    """Plain data (YAML/JSON and ``torch.load(weights_only=True)`` safe)."""
    return to_dict(cfg)


__all__ = ["ConfigError", "DetectorConfig", "load_detector_config", "config_from_dict", "config_to_dict"]
