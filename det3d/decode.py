"""Head outputs -> boxes: per task, cells above the score threshold, box decoding, NMS; then merged.

The inverse of :mod:`det3d.targets`: centre = (cell + offset) * voxel * stride + range_min, z as
regressed, size = exp(log size), yaw = atan2(sin, cos), velocity as regressed.
"""
from __future__ import annotations

import numpy as np
import torch

from det3d.config import DetectorConfig
from det3d.nms import nms_circle, nms_rotated
from det3d.structures import TaskPrediction
from scenes.structures import Boxes3D


def decode_cells(reg: np.ndarray, cells: np.ndarray, width: int, cfg: DetectorConfig):
    """reg [K, 10] at flat cells [K] -> centers [K, 3], sizes [K, 3] wlh, yaws [K], velocities [K, 2]."""
    pr, vs, s = cfg.voxel.point_range, cfg.voxel.voxel_size, cfg.out_stride
    ys, xs = np.divmod(cells, width)
    x = (xs + reg[:, 0]) * vs[0] * s + pr[0]
    y = (ys + reg[:, 1]) * vs[1] * s + pr[1]
    centers = np.stack([x, y, reg[:, 2]], axis=1)
    sizes = np.exp(np.clip(reg[:, 3:6], -10.0, 5.0))
    yaws = np.arctan2(reg[:, 6], reg[:, 7])
    return centers, sizes, yaws, reg[:, 8:10]


def decode_task(prob: torch.Tensor, reg: torch.Tensor, labels: tuple[int, ...], task: int,
                cfg: DetectorConfig) -> Boxes3D:
    """One sample, one task. prob [C_t, H, W] probabilities; reg [10, H, W]."""
    dc = cfg.decode
    c, h, w = prob.shape
    score, cls = prob.reshape(c, -1).max(dim=0)                       # [H*W]
    cand = torch.nonzero(score > dc.score_threshold).flatten()
    if len(cand) > dc.pre_max:
        cand = cand[torch.topk(score[cand], dc.pre_max).indices]
    cells = cand.cpu().numpy()
    sc = score[cand].detach().cpu().numpy().astype(np.float64)
    lab = np.asarray(labels)[cls[cand].cpu().numpy()]
    r = reg.reshape(reg.shape[0], -1)[:, cand].T.detach().cpu().numpy().astype(np.float64)  # [K, 10]
    centers, sizes, yaws, vel = decode_cells(r, cells, w, cfg)
    lo, hi = np.asarray(dc.center_range[:3]), np.asarray(dc.center_range[3:])
    ok = np.all((centers >= lo) & (centers <= hi), axis=1)
    centers, sizes, yaws, vel, sc, lab = centers[ok], sizes[ok], yaws[ok], vel[ok], sc[ok], lab[ok]
    if dc.nms == "rotate":
        keep = nms_rotated(centers, sizes, yaws, sc, dc.nms_iou_threshold, dc.pre_max, dc.post_max)
    elif dc.nms == "circle":
        keep = nms_circle(centers, sc, dc.circle_radius2[task], dc.pre_max, dc.post_max)
    else:
        keep = np.argsort(-sc, kind="stable")[:dc.post_max]
    return Boxes3D.create(centers[keep], sizes[keep], yaws[keep], lab[keep], velocities=vel[keep], scores=sc[keep])


def decode_predictions(preds: list[TaskPrediction], cfg: DetectorConfig, probabilities: bool = False) -> list[Boxes3D]:
    """Batch of head outputs -> one Boxes3D per sample (LiDAR frame), best first, capped per sample.

    ``probabilities=True`` means the heatmaps already hold probabilities (e.g. targets), not logits.
    """
    batch = preds[0].heatmap.shape[0]
    out = []
    for b in range(batch):
        parts = []
        for t, (p, labels) in enumerate(zip(preds, cfg.head.task_labels)):
            prob = p.heatmap[b] if probabilities else torch.sigmoid(p.heatmap[b])
            parts.append(decode_task(prob, p.regression[b], labels, t, cfg))
        boxes = Boxes3D.concat(parts)
        order = np.argsort(-boxes.scores, kind="stable")[:cfg.decode.max_per_sample]
        out.append(boxes[order])
    return out
