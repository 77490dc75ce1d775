"""Frozen, validated configuration of seg2d training and of its weak labels (the ``train:`` and ``data:`` sections).

Kept apart from :mod:`seg2d.config` (the model) so that the model config stays what inference needs;
:class:`seg2d.config.Seg2DConfig` carries both sections so one YAML file describes one run. The image
scale is not here: inference reads it too, so it is the model's ``input.scale``.
"""
from __future__ import annotations

from dataclasses import dataclass

from scenes.config import require
from scenes.schema import CAMERAS

__all__ = ["DataConfig", "TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation schedule of one training run.

    The learning rate ramps linearly from ``lr * warmup_factor`` to ``lr`` over ``warmup_iters``, then
    follows ``schedule``: "cosine" decays to ``lr * min_lr_factor`` at ``iterations``; "step" multiplies by
    ``gamma`` at each of ``steps``. ``batch_size`` is the global batch (split evenly over DDP workers).

    ``init_from`` (a seg2d checkpoint path) starts the run from that run's model weights: the model only,
    with a fresh optimizer and schedule at iteration 0 (``seg2d.checkpoint.init_from_checkpoint``; the
    file's sha256 is recorded in the run). ``data_offset`` shifts the data stream alone: iteration ``it``
    trains on the images, flips and point draws of iteration ``it + data_offset`` (``seg2d.schedule.batch_plan``),
    so a fine-tune of a ``data_offset``-iteration stage sees the batches an end-to-end run would see next,
    while its learning rate and loss warm-ups start afresh.
    """

    iterations: int = 2000
    batch_size: int = 2
    optimizer: str = "adamw"  # "sgd" (momentum) or "adamw"
    lr: float = 1e-3
    momentum: float = 0.9  # SGD only
    weight_decay: float = 1e-4
    schedule: str = "cosine"  # "cosine" or "step"
    steps: tuple[int, ...] = ()
    gamma: float = 0.1
    min_lr_factor: float = 0.01
    warmup_iters: int = 100
    warmup_factor: float = 0.001
    grad_clip: float = 0.0  # max gradient L2 norm; 0 disables
    hflip_prob: float = 0.5
    checkpoint_interval: int = 500
    snapshot_interval: int = 0  # also keep the weights every N iterations (snapshots/, for learning curves); 0: off
    log_interval: int = 10
    seed: int = 0
    init_from: str | None = None  # a seg2d checkpoint whose model weights start this run
    data_offset: int = 0

    def __post_init__(self) -> None:
        require(self.iterations >= 1, "iterations", f"must be >= 1, got {self.iterations!r}")
        require(self.batch_size >= 1, "batch_size", f"must be >= 1, got {self.batch_size!r}")
        require(self.optimizer in ("sgd", "adamw"), "optimizer", f"must be sgd or adamw, got {self.optimizer!r}")
        require(self.lr > 0, "lr", f"must be > 0, got {self.lr!r}")
        require(0.0 <= self.momentum < 1.0, "momentum", f"must be in [0, 1), got {self.momentum!r}")
        require(self.weight_decay >= 0, "weight_decay", "must be >= 0")
        require(self.schedule in ("cosine", "step"), "schedule", f"must be cosine or step, got {self.schedule!r}")
        steps = tuple(self.steps)
        require(all(b > a for a, b in zip(steps, steps[1:])), "steps", f"must increase, got {steps!r}")
        require(all(0 < s < self.iterations for s in steps), "steps", "must lie in (0, iterations)")
        require(0.0 < self.gamma <= 1.0, "gamma", f"must be in (0, 1], got {self.gamma!r}")
        require(0.0 <= self.min_lr_factor <= 1.0, "min_lr_factor", "must be in [0, 1]")
        require(0 <= self.warmup_iters < self.iterations, "warmup_iters", "must be in [0, iterations)")
        require(0.0 < self.warmup_factor <= 1.0, "warmup_factor", "must be in (0, 1]")
        require(self.grad_clip >= 0, "grad_clip", "must be >= 0")
        require(0.0 <= self.hflip_prob <= 1.0, "hflip_prob", "must be in [0, 1]")
        require(self.checkpoint_interval >= 1, "checkpoint_interval", "must be >= 1")
        require(self.snapshot_interval >= 0, "snapshot_interval", "must be >= 0")
        require(self.log_interval >= 1, "log_interval", "must be >= 1")
        require(self.seed >= 0, "seed", "must be >= 0")
        require(self.init_from is None or (isinstance(self.init_from, str) and self.init_from.strip() != ""),
                "init_from", f"must be a checkpoint path or null, got {self.init_from!r}")
        require(self.data_offset >= 0, "data_offset", f"must be >= 0, got {self.data_offset!r}")


@dataclass(frozen=True)
class DataConfig:
    """How camera images of ``scenes`` samples become weakly labelled training images.

    - ``near_clip`` (metres): a box's 2D box is the projection of its 3D box with the edges clipped at
      this camera depth (``scenes.box2d``). None selects the devkit's rule, which drops corners behind the
      camera and so truncates boxes of objects beside the ego; both agree for boxes fully in front.
    - ``min_box_size`` (pixels of the model input): boxes with a shorter side are dropped (too small to
      carry a stride-4 mask).
    - ``min_box_points``: boxes with fewer refined keyframe LiDAR points inside the 3D box and visible in
      this camera are dropped: the LiDAR visibility test replaces nuScenes' 2D labels, which exist for
      visible objects only (a projected 3D box is drawn even when a wall hides the object).
    - ``keep_empty_images``: images left without boxes stay in the training set as pure negatives.
    - ``label_seed``: seed of the stored PLA points (the released code samples them once, offline).
    """

    cameras: tuple[str, ...] = CAMERAS
    near_clip: float | None = 0.1
    min_box_size: float = 4.0
    min_box_points: int = 1
    keep_empty_images: bool = True
    label_seed: int = 0

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        require(len(cams) > 0 and all(c in CAMERAS for c in cams), "cameras",
                f"must be a non-empty subset of {list(CAMERAS)}, got {list(cams)}")
        require(len(set(cams)) == len(cams), "cameras", "must not repeat a camera")
        require(self.near_clip is None or self.near_clip > 0, "near_clip", "must be > 0 or null (devkit rule)")
        require(self.min_box_size >= 0, "min_box_size", "must be >= 0")
        require(self.min_box_points >= 0, "min_box_points", "must be >= 0")
        require(self.label_seed >= 0, "label_seed", "must be >= 0")
