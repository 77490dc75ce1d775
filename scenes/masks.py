"""2D instance masks (ground truth) in COCO format with RLE, nuInsSeg-like.

File: ``DATAROOT/VERSION/instance_masks.json``. Each image carries its camera ``sample_data_token``, each
annotation the ``sample_annotation_token`` and ``instance_token`` it belongs to; category ids are the
detection class ids + 1 (COCO reserves 0). These masks serve evaluation and the oracle painting only:
nothing on a training path may open this file.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from scenes.classes import DETECTION_CLASSES
from scenes.errors import DataError, UnknownTokenError
from scenes.fileio import atomic_write_json, read_json

MASKS_FILE = "instance_masks.json"


def masks_path(dataroot: str | Path, version: str) -> Path:
    return Path(dataroot) / version / MASKS_FILE


def encode_mask(mask: np.ndarray) -> dict:
    """H x W bool -> COCO RLE with ``counts`` as str (JSON-safe)."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    rle["counts"] = rle["counts"].decode("ascii")
    return rle


def decode_mask(rle: dict) -> np.ndarray:
    r = dict(rle)
    if isinstance(r["counts"], str):
        r["counts"] = r["counts"].encode("ascii")
    return mask_utils.decode(r).astype(bool)


@dataclass(frozen=True)
class InstanceMask:
    ann_token: str
    instance_token: str
    label: int
    rle: dict
    bbox_xywh: tuple[float, float, float, float]

    def decode(self) -> np.ndarray:
        return decode_mask(self.rle)


class MaskWriter:
    """Collects masks image by image and writes one COCO JSON atomically."""

    def __init__(self):
        self.images: list[dict] = []
        self.annotations: list[dict] = []

    def add_image(self, sample_data_token: str, file_name: str, width: int, height: int) -> int:
        image_id = len(self.images) + 1
        self.images.append({"id": image_id, "file_name": file_name, "width": int(width), "height": int(height),
                            "sample_data_token": sample_data_token})
        return image_id

    def add_mask(self, image_id: int, mask: np.ndarray, label: int, ann_token: str, instance_token: str) -> None:
        if not mask.any():
            return
        self.add_rle(image_id, encode_mask(mask), label, ann_token, instance_token)

    def add_rle(self, image_id: int, rle: dict, label: int, ann_token: str, instance_token: str) -> None:
        """Add a mask that is already a compressed COCO RLE (``counts`` str or bytes), without decoding it."""
        coco = decode_rle_bytes(rle)
        self.annotations.append({
            "id": len(self.annotations) + 1, "image_id": image_id, "category_id": int(label) + 1,
            "segmentation": {"size": [int(v) for v in rle["size"]], "counts": coco["counts"].decode("ascii")},
            "area": float(mask_utils.area(coco)), "bbox": [float(v) for v in mask_utils.toBbox(coco)], "iscrowd": 0,
            "sample_annotation_token": ann_token, "instance_token": instance_token})

    def extend(self, other: "MaskWriter") -> None:
        """Append another writer's images and masks (e.g. from a worker process), renumbering ids."""
        offset = len(self.images)
        for im in other.images:
            self.images.append({**im, "id": im["id"] + offset})
        for a in other.annotations:
            self.annotations.append({**a, "id": len(self.annotations) + 1, "image_id": a["image_id"] + offset})

    def write(self, path: str | Path) -> None:
        cats = [{"id": i + 1, "name": n} for i, n in enumerate(DETECTION_CLASSES)]
        atomic_write_json(path, {"images": self.images, "annotations": self.annotations, "categories": cats},
                          indent=None)


def decode_rle_bytes(rle: dict) -> dict:
    return {"size": rle["size"], "counts": rle["counts"].encode("ascii") if isinstance(rle["counts"], str) else rle["counts"]}


class MaskIndex:
    """Read access to a masks file, by camera sample_data token. Opens the file on first use only."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._by_image: dict[str, tuple[dict, list[InstanceMask]]] | None = None

    def _load(self) -> dict[str, tuple[dict, list[InstanceMask]]]:
        if self._by_image is None:
            data = read_json(self.path, "instance masks")
            for key in ("images", "annotations"):
                if key not in data:
                    raise DataError(self.path, key, "missing COCO section")
            by_id = {}
            for im in data["images"]:
                if "sample_data_token" not in im:
                    raise DataError(self.path, f"images[{im.get('id')}].sample_data_token", "missing field")
                by_id[im["id"]] = (im, [])
            for a in data["annotations"]:
                if a.get("image_id") not in by_id:
                    raise DataError(self.path, f"annotations[{a.get('id')}].image_id", "unknown image id")
                by_id[a["image_id"]][1].append(InstanceMask(
                    a["sample_annotation_token"], a.get("instance_token", ""), int(a["category_id"]) - 1,
                    a["segmentation"], tuple(a["bbox"])))
            self._by_image = {im["sample_data_token"]: (im, masks) for im, masks in by_id.values()}
        return self._by_image

    def __contains__(self, sample_data_token: str) -> bool:
        return sample_data_token in self._load()

    def for_image(self, sample_data_token: str) -> list[InstanceMask]:
        try:
            return self._load()[sample_data_token][1]
        except KeyError:
            raise UnknownTokenError(self.path, "images.sample_data_token",
                                    f"no masks for camera sample_data {sample_data_token!r}") from None

    def label_map(self, sample_data_token: str) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel class id map (-1 background) and instance index map (-1 none) for one image.

        Where masks overlap the later annotation wins; the synthetic world writes visible (occlusion-
        resolved) masks, so its masks do not overlap.
        """
        im, masks = self._load()[sample_data_token]
        cls = np.full((im["height"], im["width"]), -1, np.int16)
        inst = np.full((im["height"], im["width"]), -1, np.int32)
        for k, m in enumerate(masks):
            b = m.decode()
            cls[b] = m.label
            inst[b] = k
        return cls, inst
