"""A picture of predicted instance masks beside the ground truth, for a few validation images."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from scenes.classes import DETECTION_CLASSES
from scenes.fileio import atomic_path

__all__ = ["overlay", "write_comparison"]


def _colour(k: int) -> np.ndarray:
    """A distinct, deterministic colour per instance (golden-angle hues)."""
    hsv = np.uint8([[[int(k * 137.508) % 180, 200, 255]]])
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)


def overlay(image: np.ndarray, masks: Sequence[np.ndarray], labels: Sequence[str], alpha: float = 0.5) -> np.ndarray:
    """RGB image with each H x W bool mask tinted in its own colour, outlined and labelled."""
    out = image.astype(np.float32).copy()
    for k, m in enumerate(masks):
        if not m.any():
            continue
        out[m] = (1 - alpha) * out[m] + alpha * _colour(k)
    out = out.clip(0, 255).astype(np.uint8)
    for k, (m, text) in enumerate(zip(masks, labels)):
        if not m.any():
            continue
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in _colour(k)), 1)
        ys, xs = np.nonzero(m)
        cv2.putText(out, text, (int(xs.min()), max(10, int(ys.min()) - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _title(panel: np.ndarray, text: str) -> np.ndarray:
    cv2.putText(panel, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1, cv2.LINE_AA)
    return panel


def write_comparison(path: str | Path, shown: Sequence[tuple], width: int = 640) -> Path:
    """One row per image: ground-truth masks (left), predicted masks with scores (right). Returns the path.

    ``shown``: (image H x W x 3 RGB, ground-truth ``scenes.masks.InstanceMask`` list, ``Instances`` with
    binary masks) per row.
    """
    rows = []
    for image, gts, pred in shown:
        gt_panel = overlay(image, [m.decode() for m in gts], [DETECTION_CLASSES[m.label] for m in gts])
        labels = [f"{DETECTION_CLASSES[int(c)]} {float(s):.2f}" for c, s in zip(pred.classes, pred.scores)]
        pr_panel = overlay(image, [np.asarray(m, bool) for m in pred.masks], labels)
        h = round(image.shape[0] * width / image.shape[1])
        rows.append(np.concatenate([
            _title(cv2.resize(gt_panel, (width, h), interpolation=cv2.INTER_AREA), "ground truth"),
            _title(cv2.resize(pr_panel, (width, h), interpolation=cv2.INTER_AREA), "predicted (score > 0.3)"),
        ], axis=1))
    picture = np.concatenate(rows, axis=0)
    path = Path(path)
    with atomic_path(path) as tmp:
        ok, buf = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
        if not ok:
            raise OSError(f"cannot encode {path}")
        tmp.write_bytes(buf.tobytes())
    return path
