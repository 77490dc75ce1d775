"""Ground-truth mask supervision of the Table-1 reference variants: the ONE training path that reads GT masks.

Only the reference variants (``seg2d.config.REFERENCE_VARIANTS``, ``Seg2DConfig.uses_gt_masks``) come
here; the six weak variants of Table 4 never do (``tests/seg2d/test_seg2d_no_masks.py`` traps every open
of the masks file and checks both). :class:`SupervisedImages` wraps the prepared weak images
(:class:`seg2d.dataset.PreparedImages`) and attaches to each a :class:`GTSupervision`:

- ``condinst_full`` (mask supervision "mask"): the GT mask of each weak box at the model input; the loss
  samples it on the stride-4 grid (cell k at model pixel 4k + 2) after any flip;
- ``pointsup`` / ``lwsis_pointsup`` ("points"): ``gt.points_per_box`` points drawn uniformly in each
  model-input box, from a stream that is a function of (``gt.point_seed``, camera token), labelled 1 / 0
  from the GT mask, as PointSup simulates its annotators.

The join: each weak box carries its ``sample_annotation`` token (``TrainImage.box_tokens``), matched against
the ``sample_annotation_token`` of the masks of the same camera image (:class:`scenes.masks.MaskIndex`).
A box without a GT mask (its object is not visible in this camera: the masks are occlusion-resolved, and
the weak box filter keeps a few such boxes) gets an all-zero mask and all-background points, which is
what its ground truth says.

Pixel convention (:mod:`seg2d.layers`): pixel centres sit at integers, so model pixel x lies on
full-resolution pixel (x + 0.5) / scale - 0.5. The model-input mask is the area fraction of each model pixel
that the full-resolution mask covers, by ``cv2.INTER_AREA`` (the resize the image itself gets in
:func:`seg2d.data.prepare_sample`), thresholded at >= 0.5. A point's label is the full-resolution mask at
the pixel that contains the point, floor((x + 0.5) / scale): the annotator judges the full image.

Cache: ``CACHE/seg2d-gt-<key>/`` beside the prepared images, one ``.npz`` per sample (atomic writes, so an
interrupted preparation resumes) holding the masks as COCO RLE strings at the model input, the points and
labels, and ``index.json`` written last. The key covers the prepared images' key, the masks file's content
digest and the point rule.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from tqdm import tqdm

from scenes.config import config_hash
from scenes.errors import DataError
from scenes.fileio import atomic_path, atomic_write_json, read_json
from scenes.masks import InstanceMask, MaskIndex, decode_mask, encode_mask, masks_path
from trainbase.distributed import DistInfo, barrier

from .config import GTConfig, Seg2DConfig
from .data import TrainImage
from .dataset import PreparedImages, cache_root

__all__ = [
    "GTSupervision",
    "SupervisedImages",
    "decode_masks",
    "draw_box_points",
    "encode_masks",
    "full_res_pixels",
    "image_supervision",
    "model_input_mask",
    "point_rng",
]

SUPERVISION_FORMAT = 1


@dataclass
class GTSupervision:
    """Ground-truth supervision of one image's K weak boxes, in model-input pixels (None: not attached)."""

    masks: np.ndarray | None = None  # [K, H, W] bool
    point_coords: np.ndarray | None = None  # [K, P, 2] float32
    point_labels: np.ndarray | None = None  # [K, P] float32, 1 on the object, 0 off it

    def flipped(self, width: int) -> "GTSupervision":
        """Mirror left-right like :meth:`seg2d.data.TrainImage.flipped`: pixel x -> W - 1 - x, labels stay."""
        masks = None if self.masks is None else np.ascontiguousarray(self.masks[:, :, ::-1])
        coords = None
        if self.point_coords is not None:
            coords = self.point_coords.copy()
            coords[..., 0] = (width - 1) - coords[..., 0]
        return GTSupervision(masks, coords, self.point_labels)

    def tensors(self) -> dict[str, torch.Tensor]:
        """The :class:`seg2d.targets.ImageTargets` fields (gt_masks, gt_point_coords, gt_point_labels) present."""
        out: dict[str, torch.Tensor] = {}
        if self.masks is not None:
            out["gt_masks"] = torch.from_numpy(np.ascontiguousarray(self.masks, dtype=bool))
        if self.point_coords is not None and self.point_labels is not None:
            out["gt_point_coords"] = torch.from_numpy(np.ascontiguousarray(self.point_coords, dtype=np.float32))
            out["gt_point_labels"] = torch.from_numpy(np.ascontiguousarray(self.point_labels, dtype=np.float32))
        return out


def point_rng(seed: int, camera_token: str) -> np.random.Generator:
    """The GT point stream of one image: a function of (seed, camera token), separate from PLA's image_rng."""
    digest = int.from_bytes(hashlib.sha1(f"pointsup/{camera_token}".encode()).digest()[:8], "little")
    return np.random.default_rng([int(seed), digest])


def model_input_mask(full: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """[H0, W0] bool -> [h, w] bool: pixels at least half covered, by the image's own INTER_AREA resize."""
    h, w = hw
    if full.shape == (h, w):
        return full.astype(bool)
    return cv2.resize(full.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) >= 0.5


def full_res_pixels(coords: np.ndarray, hw: tuple[int, int], full_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the full-resolution pixels containing model-input points ``coords`` [..., 2].

    Model x lies at full-resolution x0 = (x + 0.5) W0 / w - 0.5, inside pixel floor(x0 + 0.5).
    """
    (h, w), (h0, w0) = hw, full_hw
    xy = np.asarray(coords, dtype=np.float64)
    cols = np.clip(np.floor((xy[..., 0] + 0.5) * (w0 / w)), 0, w0 - 1).astype(np.int64)
    rows = np.clip(np.floor((xy[..., 1] + 0.5) * (h0 / h)), 0, h0 - 1).astype(np.int64)
    return rows, cols


def draw_box_points(boxes: np.ndarray, num: int, rng: np.random.Generator) -> np.ndarray:
    """[K, num, 2] float32 points uniformly distributed in each [K, 4] xyxy box."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    u = rng.random((len(b), num, 2))
    return (b[:, None, :2] + u * (b[:, None, 2:] - b[:, None, :2])).astype(np.float32)


def image_supervision(
    gt: Sequence[InstanceMask],
    box_tokens: np.ndarray,
    boxes: np.ndarray,
    hw: tuple[int, int],
    num_points: int,
    rng: np.random.Generator,
) -> tuple[GTSupervision, np.ndarray]:
    """The GT mask and GT points of each weak box of one image, and which boxes have a GT mask [K] bool.

    ``gt`` are the image's masks (``MaskIndex.for_image``); box k is matched on ``box_tokens[k]``. A box
    without a mask gets an all-zero mask and points labelled 0 (background). The points are drawn for
    every box first, so the stream does not depend on which boxes have masks.
    """
    h, w = hw
    k = len(box_tokens)
    by_token = {m.ann_token: m for m in gt}
    coords = draw_box_points(boxes, num_points, rng)
    masks = np.zeros((k, h, w), bool)
    labels = np.zeros((k, num_points), np.float32)
    has = np.array([str(t) in by_token for t in box_tokens], bool)
    for i in np.flatnonzero(has):  # one decode per box; the points of a box are looked up at once
        full = by_token[str(box_tokens[i])].decode()
        masks[i] = model_input_mask(full, hw)
        rows, cols = full_res_pixels(coords[i], hw, full.shape)
        labels[i] = full[rows, cols]
    return GTSupervision(masks, coords, labels), has


def encode_masks(masks: np.ndarray) -> np.ndarray:
    """[K, H, W] bool -> [K] unicode COCO RLE ``counts`` (compact; the size is the image's)."""
    return np.array([encode_mask(m)["counts"] for m in masks], dtype=str).reshape(len(masks))


def decode_masks(counts: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`encode_masks`: [K] RLE counts of (H, W) masks -> [K, H, W] bool."""
    h, w = hw
    out = np.zeros((len(counts), h, w), bool)
    for i, c in enumerate(counts):
        out[i] = decode_mask({"size": [h, w], "counts": str(c)})
    return out


def _file_digest(path: Path) -> str:
    """sha1 of the masks file: a changed ground truth can never reuse stale supervision."""
    if not path.is_file():
        raise DataError(path, "file", "missing: the reference variants (uses_gt_masks) train on the GT masks")
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def supervision_key(images_key: str, masks_digest: str, gt: GTConfig) -> str:
    """Digest of everything the cached supervision depends on (the loss weights are not among them)."""
    return config_hash({"format": SUPERVISION_FORMAT, "images": images_key, "masks": masks_digest,
                        "points_per_box": gt.points_per_box, "point_seed": gt.point_seed})


class SupervisedImages(Sequence[TrainImage]):
    """The prepared weak images of a split with their :class:`GTSupervision` attached (``TrainImage.gt``).

    Only what the variant's ``mask_supervision`` uses is attached: the masks ("mask") or the points
    ("points"). Refuses the weak variants, which must never read ground-truth masks.
    """

    def __init__(
        self,
        images: PreparedImages,
        cache_dir: str | Path | None = None,
        progress: bool = True,
        dist_info: DistInfo = DistInfo(),
    ) -> None:
        cfg: Seg2DConfig = images.cfg
        if not cfg.uses_gt_masks:
            raise ValueError(f"variant {cfg.variant!r} is weakly supervised: it must not read ground-truth masks")
        self.images, self.kind = images, cfg.mask_supervision
        self.masks_file = masks_path(images.source.dataroot, images.source.version)
        self.key = supervision_key(images.key, _file_digest(self.masks_file), cfg.gt)
        self.folder = cache_root(cache_dir) / f"seg2d-gt-{self.key}"
        index_path = self.folder / "index.json"
        if not (index_path.is_file() and read_json(index_path, "seg2d GT supervision index").get("key") == self.key):
            self._prepare(cfg.gt, progress and dist_info.is_main, dist_info)
            if dist_info.is_main:
                atomic_write_json(index_path, {"key": self.key, "masks": str(self.masks_file)}, indent=None)
            barrier()

    def _file(self, sample_token: str) -> Path:
        return self.folder / f"{sample_token}.npz"

    def _prepare(self, gt: GTConfig, progress: bool, info: DistInfo) -> None:
        todo = [tok for i, tok in enumerate(self.images.sample_tokens)
                if i % info.world_size == info.rank and not self._file(tok).is_file()]
        index = MaskIndex(self.masks_file)  # opens the file on first use only
        for tok in tqdm(todo, desc="seg2d: GT supervision", disable=not progress, dynamic_ncols=True):
            arrays: dict[str, np.ndarray] = {}
            for it in self.images.sample_images(tok):
                if (it.box_tokens == "").any():
                    raise DataError(self.images.folder / f"{tok}.npz", f"{it.camera}.box_tokens",
                                    "a box without its sample_annotation token cannot be joined with its GT mask")
                sup, has = image_supervision(index.for_image(it.camera_token), it.box_tokens, it.boxes,
                                             it.image.shape[:2], gt.points_per_box, point_rng(gt.point_seed, it.camera_token))
                arrays.update({f"{it.camera}.mask_counts": encode_masks(sup.masks),
                               f"{it.camera}.point_coords": sup.point_coords,
                               f"{it.camera}.point_labels": sup.point_labels, f"{it.camera}.has_mask": has})
            with atomic_path(self._file(tok)) as tmp, open(tmp, "wb") as f:
                np.savez(f, **arrays)

    def supervision(self, item: TrainImage) -> GTSupervision:
        """The cached supervision of one prepared image (what the variant uses of it)."""
        path = self._file(item.sample_token)
        with np.load(path) as z:
            cam = item.camera
            counts = z[f"{cam}.mask_counts"]
            if len(counts) != len(item.labels):
                raise DataError(path, f"{cam}.mask_counts", f"{len(counts)} masks for {len(item.labels)} boxes")
            if self.kind == "mask":
                return GTSupervision(masks=decode_masks(counts, item.image.shape[:2]))
            return GTSupervision(point_coords=z[f"{cam}.point_coords"], point_labels=z[f"{cam}.point_labels"])

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> TrainImage:  # type: ignore[override]
        item = self.images[i]
        return replace(item, gt=self.supervision(item))

    @property
    def num_boxes(self) -> int:
        return self.images.num_boxes
