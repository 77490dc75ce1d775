"""Mask AP of a trained segmenter on a split's ground-truth masks (``DATAROOT/VERSION/instance_masks.json``).

Every camera image of the split is run through the model at the scale it was trained at
(``input.scale``); predicted masks (probability > 0.5, at the full image resolution) are compared
with the ground-truth masks by pycocotools (:mod:`seg2d.coco_eval`). Only evaluation reads the masks file.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from scenes import NuScenesReader
from scenes.config import to_dict
from scenes.fileio import atomic_write_json
from scenes.masks import MaskIndex, masks_path

from .checkpoint import read_segmenter, segmenter_from
from .coco_eval import CocoAccumulator, encode_masks
from .data import DataSource
from .inference import Instances, SegmenterScoreSource

__all__ = ["MASK_THRESHOLD", "evaluate", "split_images"]

MASK_THRESHOLD = 0.5
VIS_SCORE = 0.3  # instances drawn in the figure


def split_images(source: DataSource, cameras, every: int = 1) -> list[tuple[str, object]]:
    """(sample token, CameraFrame) of every camera image of the split, every ``every``-th keyframe."""
    reader = NuScenesReader(source.dataroot, source.version, source.split, nsweeps=1, cameras=cameras)
    out = []
    for i, token in enumerate(reader.sample_tokens):
        if i % every:
            continue
        s = reader.load(reader.index.sample_lookup[token], with_points=False)
        out.extend((token, s.cameras[c]) for c in cameras)
    return out


def evaluate(
    ckpt: str | Path,
    data: DataSource,
    out: str | Path | None = None,
    *,
    device: str = "cpu",
    batch_size: int = 2,
    every: int = 1,
    vis_images: int = 4,
    progress: bool = True,
) -> dict:
    """COCO mask AP (AP, AP50, AP75, APs, APm, APl, per class) of checkpoint ``ckpt`` on ``data``.

    Writes ``out/metrics.json`` (with the run's variant, seed and config) and ``out/masks_vs_gt.png``
    when ``out`` is given. ``every`` > 1 evaluates every n-th keyframe only (quick looks; reports say so).
    """
    t0 = time.perf_counter()
    saved = read_segmenter(ckpt, device)
    model, cfg = segmenter_from(saved, device)
    source = SegmenterScoreSource(model, input_scale=cfg.input.scale, batch_size=batch_size)
    gt_index = MaskIndex(masks_path(data.dataroot, data.version))
    frames = split_images(data, cfg.data.cameras, every)
    acc = CocoAccumulator()
    shown: list[tuple[np.ndarray, list, Instances]] = []
    for i in tqdm(range(0, len(frames), batch_size), desc="seg2d eval", disable=not progress, dynamic_ncols=True):
        chunk = frames[i : i + batch_size]
        images = [cam.image for _, cam in chunk]
        with torch.no_grad():
            preds = source.binary_instances(images, MASK_THRESHOLD)
        for (token, cam), image, pred in zip(chunk, images, preds):
            image_id = acc.add_image(cam.width, cam.height, sample_data_token=cam.token, sample_token=token)
            gts = gt_index.for_image(cam.token)
            for m in gts:
                acc.add_gt(image_id, m.rle, m.label)
            acc.add_predictions(image_id, encode_masks(pred.masks, channels_last=True), pred.classes.tolist(),
                                pred.scores.tolist())
            if len(shown) < vis_images and len(gts) >= 3:
                keep = (pred.scores > VIS_SCORE).cpu()
                masks = torch.from_numpy(np.moveaxis(pred.masks[:, :, keep.numpy()], -1, 0).copy())
                shown.append((image, gts, Instances(pred.boxes.cpu()[keep], pred.scores.cpu()[keep],
                                                    pred.classes.cpu()[keep], masks)))
    metrics = acc.evaluate()
    metrics.update({
        "variant": cfg.variant, "seed": cfg.train.seed, "checkpoint": str(ckpt), "git_commit": saved.git_commit,
        "git_dirty": saved.git_dirty, "init_from": saved.extra.get("init_from"),  # a fine-tune's starting weights
        "data": to_dict(data), "every": every, "mask_threshold": MASK_THRESHOLD, "input_scale": cfg.input.scale,
        "eval_wall_s": round(time.perf_counter() - t0, 1),
    })
    if out is not None:
        out = Path(out)
        atomic_write_json(out / "metrics.json", metrics, indent=1)
        if shown:
            from .visualize import write_comparison

            metrics["figure"] = str(write_comparison(out / "masks_vs_gt.png", shown))
    return metrics
