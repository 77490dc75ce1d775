"""Inference over a split: boxes per sample, in the LiDAR frame and in the global frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from det3d.dataset import DetectionDataset, EpochBatchSampler
from det3d.model import CenterPoint
from det3d.structures import collate
from scenes.structures import Boxes3D


@dataclass(frozen=True)
class Prediction:
    token: str
    boxes: Boxes3D            # LiDAR frame of the keyframe
    lidar2global: np.ndarray  # [4, 4]

    def global_boxes(self) -> Boxes3D:
        """The boxes in the global frame (centres, yaws and velocities moved; nuScenes' results frame)."""
        return self.boxes.transform(self.lidar2global)


@torch.no_grad()
def predict(model: CenterPoint, dataset: DetectionDataset, device: str = "cpu", batch_size: int = 1,
            num_workers: int = 0, progress: bool = True) -> list[Prediction]:
    """Predictions for every sample of ``dataset`` (built with ``train=False``), in split order."""
    if dataset.train:
        raise ValueError("predict() needs an evaluation dataset (train=False): no augmentation")
    sampler = EpochBatchSampler(len(dataset), batch_size, seed=0, shuffle=False)
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=sampler, collate_fn=collate, num_workers=num_workers)
    model.eval()
    out = []
    for batch in tqdm(loader, desc="det3d inference", disable=None if progress else True, dynamic_ncols=True, leave=False):
        boxes = model.predict(batch.to(device))
        out += [Prediction(t, b, m) for t, b, m in zip(batch.tokens, boxes, batch.lidar2global)]
    return out
