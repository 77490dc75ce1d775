"""Typed containers flowing through det3d: one prepared example (numpy), a batch (torch), predictions.

Detectron2-like: explicit fields, ``to(device)``, no mutable dict threaded through the modules.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from det3d.targets import TaskTargets
from det3d.voxelize import Voxels
from scenes.structures import Boxes3D


@dataclass(frozen=True)
class DetExample:
    """One prepared sample: its voxels, training targets (None at inference) and what evaluation needs.

    ``boxes`` are the ground truth in the (possibly augmented) LiDAR frame; ``lidar2global`` [4, 4] maps
    that frame to the global one (identity-augmented samples only: set at inference).
    """

    token: str
    voxels: Voxels
    targets: list[TaskTargets] | None
    boxes: Boxes3D
    lidar2global: np.ndarray
    num_points: int


@dataclass(frozen=True)
class BatchTargets:
    """One task's targets over a batch: heatmap [B, C_t, H, W]; ind, cat [B, M] long; mask [B, M] bool;
    reg [B, M, 10]; reg_mask [B, M, 10] bool."""

    heatmap: torch.Tensor
    ind: torch.Tensor
    mask: torch.Tensor
    cat: torch.Tensor
    reg: torch.Tensor
    reg_mask: torch.Tensor

    def to(self, device) -> "BatchTargets":
        return replace(self, **{f.name: getattr(self, f.name).to(device, non_blocking=True) for f in fields(self)})


@dataclass(frozen=True)
class DetBatch:
    """A collated batch. features [V, C] float32; coords [V, 4] int32 (batch, z, y, x); for the pointnet VFE
    point_features [P, C + 6] and point_voxel [P] int64 (an index into the batch's V voxels), else None."""

    features: torch.Tensor
    coords: torch.Tensor
    batch_size: int
    targets: list[BatchTargets] | None
    tokens: tuple[str, ...]
    boxes: tuple[Boxes3D, ...]
    lidar2global: tuple[np.ndarray, ...]
    point_features: torch.Tensor | None = None
    point_voxel: torch.Tensor | None = None

    @property
    def inputs(self) -> tuple:
        """The network's positional inputs: ``model(*batch.inputs)``."""
        return self.features, self.coords, self.batch_size, self.point_features, self.point_voxel

    def to(self, device) -> "DetBatch":
        def move(t):
            return None if t is None else t.to(device, non_blocking=True)
        return replace(self, features=move(self.features), coords=move(self.coords),
                       point_features=move(self.point_features), point_voxel=move(self.point_voxel),
                       targets=None if self.targets is None else [t.to(device) for t in self.targets])


@dataclass(frozen=True)
class TaskPrediction:
    """The head's raw output for one task: heatmap logits [B, C_t, H, W], regression [B, 10, H, W]."""

    heatmap: torch.Tensor
    regression: torch.Tensor


def collate(examples: list[DetExample]) -> DetBatch:
    """Stack examples; voxel coords get their batch index prepended."""
    coords = [np.concatenate([np.full((len(e.voxels), 1), b, np.int32), e.voxels.coords], axis=1)
              for b, e in enumerate(examples)]
    targets = None
    if examples and examples[0].targets is not None:
        targets = []
        for t in range(len(examples[0].targets)):
            per = [e.targets[t] for e in examples]
            targets.append(BatchTargets(**{f.name: torch.from_numpy(np.stack([getattr(p, f.name) for p in per]))
                                           for f in fields(TaskTargets)}))
    pf = pv = None
    if examples and examples[0].voxels.point_features is not None:
        starts = np.cumsum([0] + [len(e.voxels) for e in examples[:-1]])   # each cloud's first voxel in the batch
        pf = torch.from_numpy(np.concatenate([e.voxels.point_features for e in examples]))
        pv = torch.from_numpy(np.concatenate([e.voxels.point_voxel + s for e, s in zip(examples, starts)]))
    return DetBatch(
        features=torch.from_numpy(np.concatenate([e.voxels.features for e in examples])),
        coords=torch.from_numpy(np.concatenate(coords)), batch_size=len(examples), targets=targets,
        tokens=tuple(e.token for e in examples), boxes=tuple(e.boxes for e in examples),
        lidar2global=tuple(e.lidar2global for e in examples), point_features=pf, point_voxel=pv)
