"""COCO mask AP (and box AP) with pycocotools: ground truth and predictions as RLE or boxes, overall and per class.

Ground truth uses the masks file's conventions (``scenes.masks``): category id = detection class id + 1.
AP values are reported in percent, like the papers' tables.
"""
from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from scenes.classes import DETECTION_CLASSES

__all__ = ["CocoAccumulator", "METRICS", "encode_masks"]

METRICS = ("AP", "AP50", "AP75", "APs", "APm", "APl")


def encode_masks(masks: np.ndarray, channels_last: bool = False) -> list[dict]:
    """[N, H, W] (or [H, W, N] with ``channels_last``) bool -> N COCO RLEs (``counts`` as str, JSON-safe)."""
    hwn = masks if channels_last else np.moveaxis(masks, 0, -1)
    if hwn.shape[-1] == 0:
        return []
    rles = mask_utils.encode(np.asfortranarray(hwn, dtype=np.uint8))
    for r in rles:
        r["counts"] = r["counts"].decode("ascii")
    return rles


def _bytes_rle(rle: dict) -> dict:
    counts = rle["counts"]
    return {"size": list(rle["size"]), "counts": counts.encode("ascii") if isinstance(counts, str) else counts}


def _mean_precision(p: np.ndarray) -> float | None:
    """COCO's AP of a precision slice, in percent: the mean over the entries that are defined (-1: no GT)."""
    p = p[p > -1]
    return round(100.0 * float(p.mean()), 3) if p.size else None


@dataclass
class CocoAccumulator:
    """Collects images, ground-truth and predicted masks (iou_type "segm") or boxes ("bbox"), then runs COCOeval."""

    iou_type: str = "segm"
    images: list[dict] = field(default_factory=list)
    gts: list[dict] = field(default_factory=list)
    dets: list[dict] = field(default_factory=list)

    def add_image(self, width: int, height: int, **info) -> int:
        image_id = len(self.images) + 1
        self.images.append({"id": image_id, "width": int(width), "height": int(height), **info})
        return image_id

    def add_gt(self, image_id: int, rle: dict, label: int) -> None:
        r = _bytes_rle(rle)
        area = float(mask_utils.area(r))
        if area <= 0:
            return
        self.gts.append({"id": len(self.gts) + 1, "image_id": image_id, "category_id": int(label) + 1,
                         "segmentation": r, "area": area, "bbox": [float(v) for v in mask_utils.toBbox(r)],
                         "iscrowd": 0})

    def add_gt_boxes(self, image_id: int, boxes_xyxy, labels) -> None:
        """Ground-truth boxes (iou_type "bbox"), x1 y1 x2 y2 pixels; empty boxes are skipped."""
        for (x1, y1, x2, y2), label in zip(boxes_xyxy, labels):
            w, h = float(x2 - x1), float(y2 - y1)
            if w > 0 and h > 0:
                self.gts.append({"id": len(self.gts) + 1, "image_id": image_id, "category_id": int(label) + 1,
                                 "bbox": [float(x1), float(y1), w, h], "area": w * h, "iscrowd": 0})

    def add_box_predictions(self, image_id: int, boxes_xyxy, labels, scores) -> None:
        for (x1, y1, x2, y2), label, score in zip(boxes_xyxy, labels, scores):
            self.dets.append({"image_id": image_id, "category_id": int(label) + 1, "score": float(score),
                              "bbox": [float(x1), float(y1), float(x2 - x1), float(y2 - y1)]})

    def add_predictions(self, image_id: int, rles: list[dict], labels, scores) -> None:
        for rle, label, score in zip(rles, labels, scores):
            self.dets.append({"image_id": image_id, "category_id": int(label) + 1, "segmentation": _bytes_rle(rle),
                              "score": float(score)})

    def evaluate(self) -> dict:
        """{"AP", "AP50", ..., "per_class" / "per_class_AP50" / "per_class_AP75": {name: AP or None}, "num_images",
        "num_gt", "num_dets"}.

        A class without ground truth has AP None and does not enter the mean (COCO's rule). With no
        prediction at all every AP is 0.
        """
        cats = [{"id": i + 1, "name": n} for i, n in enumerate(DETECTION_CLASSES)]
        gt = COCO()
        gt.dataset = {"images": self.images, "annotations": self.gts, "categories": cats}
        with contextlib.redirect_stdout(io.StringIO()):
            gt.createIndex()
        present = sorted({a["category_id"] for a in self.gts})
        out: dict = {"num_images": len(self.images), "num_gt": len(self.gts), "num_dets": len(self.dets)}
        if not self.dets or not self.gts:
            out.update({m: 0.0 for m in METRICS})
            zeros = {n: (0.0 if i + 1 in present else None) for i, n in enumerate(DETECTION_CLASSES)}
            out.update({"per_class": zeros, "per_class_AP50": dict(zeros), "per_class_AP75": dict(zeros)})
            return out
        with contextlib.redirect_stdout(io.StringIO()):
            dt = gt.loadRes(self.dets)
            ev = COCOeval(gt, dt, iouType=self.iou_type)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        # stats: -1 where an area range has no ground truth; keep that visible as None.
        out.update({m: (None if v < 0 else round(100.0 * float(v), 3)) for m, v in zip(METRICS, ev.stats[:6])})
        precision = ev.eval["precision"]  # [T, R, K, A, M]: IoU thresholds, recalls, classes, areas, max dets
        # per class over all IoU thresholds (COCO's AP), and at 0.50 and 0.75 alone (a mask that finds its
        # object but misses its shape keeps AP50; one that covers the wrong pixels loses both)
        iou = ev.params.iouThrs
        for key, t in (("per_class", np.ones(len(iou), bool)), ("per_class_AP50", np.isclose(iou, 0.5)),
                       ("per_class_AP75", np.isclose(iou, 0.75))):
            out[key] = {DETECTION_CLASSES[cat_id - 1]: _mean_precision(precision[t, :, k, 0, -1])
                        for k, cat_id in enumerate(ev.params.catIds)}
        return out
