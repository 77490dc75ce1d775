"""Weakly labelled training images from ``scenes`` samples: boxes from 3D boxes, PLA/GCR labels from LiDAR.

Per camera image of a keyframe (nothing here reads ground-truth masks; ``scenes.masks`` is never imported):

1. the image is resized by the model's ``input.scale`` (:func:`resize_image`), the intrinsics with it;
2. each 3D box projects to a 2D box (``scenes.box2d.boxes_to_image``, edges clipped at ``data.near_clip``);
3. the keyframe LiDAR projects into the camera through the full ego-pose chain
   (``scenes.geometry.project_points``); ``scenes.geometry.points_in_boxes`` says which points lie in
   which 3D box; :func:`seg2d.pla.pla_labels` refines them by depth, labels and samples them (PLA) and
   picks the GCR nodes with their 3D positions;
4. boxes smaller than ``data.min_box_size`` pixels or holding fewer than ``data.min_box_points`` refined
   points seen by this camera are dropped (occluded or far objects: see :class:`seg2d.train_config.DataConfig`).

Every variant gets the same images and boxes; the PLA/GCR arrays are always built (they decide the box
filter) and only the variants that use them read them. Each box keeps its ``sample_annotation`` token
(``TrainImage.box_tokens``): the reference variants join their ground-truth masks on it, in
:mod:`seg2d.supervision` and nowhere here (``TrainImage.gt`` carries what that module built).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np
import torch

from scenes.box2d import boxes_to_image
from scenes.geometry import intrinsic_to_4x4, points_in_boxes, project_points
from scenes.structures import Sample

from .config import Seg2DConfig
from .pla import pla_labels
from .targets import ImageTargets, batch_images

if TYPE_CHECKING:  # the type only: importing seg2d.supervision here would make the weak path depend on it
    from .supervision import GTSupervision

__all__ = ["DataSource", "TrainImage", "collate", "image_rng", "prepare_sample", "resize_image", "scaled_intrinsic",
           "scaled_size"]


@dataclass(frozen=True)
class DataSource:
    """Which data: a nuScenes-schema root, its version and a split (None: every scene)."""

    dataroot: str
    version: str
    split: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "dataroot", str(self.dataroot))


@dataclass
class TrainImage:
    """One camera image at the model's input scale with its weak labels (K instances)."""

    image: np.ndarray  # [H, W, 3] uint8 RGB
    boxes: np.ndarray  # [K, 4] float32 x1, y1, x2, y2 pixels
    labels: np.ndarray  # [K] int64 class ids
    point_coords: np.ndarray  # [K, S, 2] float32 PLA points
    point_labels: np.ndarray  # [K, S] float32 1 / 0 / -1
    gcr_coords: np.ndarray  # [K, G, 2] float32 GCR nodes
    gcr_xyz: np.ndarray  # [K, G, 3] float32 their LiDAR-frame positions
    gcr_valid: np.ndarray  # [K, G] bool
    box_tokens: np.ndarray | None = None  # [K] unicode sample_annotation tokens; None: "" each
    sample_token: str = ""
    camera: str = ""
    camera_token: str = ""
    gt: "GTSupervision | None" = None  # ground-truth supervision, reference variants only (seg2d.supervision)

    ARRAYS = ("image", "boxes", "labels", "point_coords", "point_labels", "gcr_coords", "gcr_xyz", "gcr_valid",
              "box_tokens")

    def __post_init__(self) -> None:
        if self.box_tokens is None:
            self.box_tokens = np.full(len(self.labels), "", dtype="<U1")

    def flipped(self) -> "TrainImage":
        """Mirror left-right. Pixel centres sit at integers, so x maps to W - 1 - x; 3D positions stay."""
        w = self.image.shape[1]
        boxes = self.boxes.copy()
        boxes[:, [0, 2]] = (w - 1) - self.boxes[:, [2, 0]]
        pc, gc = self.point_coords.copy(), self.gcr_coords.copy()
        pc[..., 0] = (w - 1) - pc[..., 0]
        gc[..., 0] = (w - 1) - gc[..., 0]
        gt = self.gt.flipped(w) if self.gt is not None else None
        return replace(self, image=np.ascontiguousarray(self.image[:, ::-1]), boxes=boxes, point_coords=pc,
                       gcr_coords=gc, gt=gt)

    def targets(self) -> ImageTargets:
        """The model-side targets (torch tensors on the CPU; ``.to(device)`` moves them)."""
        def t(a: np.ndarray, dtype) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a, dtype=dtype))

        return ImageTargets(boxes=t(self.boxes, np.float32).reshape(-1, 4), labels=t(self.labels, np.int64),
                            point_coords=t(self.point_coords, np.float32), point_labels=t(self.point_labels, np.float32),
                            gcr_coords=t(self.gcr_coords, np.float32), gcr_xyz=t(self.gcr_xyz, np.float32),
                            gcr_valid=t(self.gcr_valid, bool), **(self.gt.tensors() if self.gt is not None else {}))

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in self.ARRAYS}

    @classmethod
    def from_arrays(cls, arrays, sample_token: str = "", camera: str = "", camera_token: str = "") -> "TrainImage":
        return cls(**{name: np.asarray(arrays[name]) for name in cls.ARRAYS}, sample_token=sample_token,
                   camera=camera, camera_token=camera_token)


def scaled_intrinsic(intrinsic: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Intrinsics of the image resized by (sx, sy): with pixel centres at integers, u' = (u + 0.5) s - 0.5."""
    a = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return a @ np.asarray(intrinsic, dtype=np.float64)


def image_rng(seed: int, camera_token: str) -> np.random.Generator:
    """The PLA sampling stream of one image: a function of (seed, camera token), not of visiting order."""
    digest = int.from_bytes(hashlib.sha1(camera_token.encode()).digest()[:8], "little")
    return np.random.default_rng([int(seed), digest])


def scaled_size(hw: tuple[int, int], scale: float) -> tuple[int, int]:
    """(h, w) of an image of size ``hw`` resized by ``scale`` (rounded, at least 1 pixel)."""
    return max(1, round(hw[0] * scale)), max(1, round(hw[1] * scale))


def resize_image(image: np.ndarray, scale: float) -> np.ndarray:
    """H x W x 3 uint8 resized by ``scale`` with pixel-area averaging: the one resize of training and
    inference alike (so the model sees at inference the image statistics it trained on)."""
    h, w = scaled_size(image.shape[:2], scale)
    if (h, w) == image.shape[:2]:
        return image
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


def prepare_sample(sample: Sample, cfg: Seg2DConfig) -> list[TrainImage]:
    """The weakly labelled images of every camera of one sample (see the module docstring).

    ``sample.points`` should hold the keyframe sweep (read with ``nsweeps=1``); points of earlier sweeps
    (time lag > 0) are ignored, as LWSIS labels with the keyframe only.
    """
    data, pla_cfg = cfg.data, cfg.pla
    pts = sample.points[sample.points[:, 4] == 0, :3].astype(np.float64)  # [N, 3]
    boxes3d = sample.boxes
    in_box = points_in_boxes(pts, boxes3d.centers, boxes3d.sizes, boxes3d.yaws)  # [N, M]
    out = []
    for name in data.cameras:
        cam = sample.cameras[name]
        image = cam.image
        h0, w0 = image.shape[:2]
        image = resize_image(image, cfg.input.scale)
        h, w = image.shape[:2]
        k = scaled_intrinsic(cam.intrinsic, w / w0, h / h0)
        lidar2cam = sample.lidar2cam(name)
        # The devkit rule clips to the canvas [0, W] x [0, H] of pixel-corner coordinates; in our pixel-centre
        # convention the image spans [-0.5, W - 0.5]. Projecting with the principal point shifted by half a
        # pixel and shifting back makes the canvas exactly the image: LiDAR points in edge pixels stay
        # inside their truncated boxes, and flipped boxes mirror exactly.
        k_corner = k + np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
        boxes2d, visible = boxes_to_image(boxes3d.centers, boxes3d.sizes, boxes3d.yaws, lidar2cam, k_corner, w, h,
                                          data.near_clip)
        boxes2d = boxes2d - 0.5
        side = np.minimum(boxes2d[:, 2] - boxes2d[:, 0], boxes2d[:, 3] - boxes2d[:, 1])
        cand = np.flatnonzero(visible & (np.nan_to_num(side, nan=-1.0) >= data.min_box_size))
        uv, depth, valid = project_points(pts, intrinsic_to_4x4(k) @ lidar2cam, w, h, pla_cfg.min_depth)
        idx = np.flatnonzero(valid)
        rng = image_rng(data.label_seed, cam.token)
        pla = pla_labels(uv[idx], depth[idx], pts[idx], in_box[idx][:, cand], boxes2d[cand], (h, w), pla_cfg, rng,
                         cfg.gcr.max_inside, cfg.gcr.max_outside)
        seen = in_box[idx[pla.refined]][:, cand].sum(axis=0)  # refined points per candidate
        keep = seen >= data.min_box_points
        out.append(TrainImage(
            image=np.ascontiguousarray(image), boxes=boxes2d[cand][keep].astype(np.float32),
            labels=boxes3d.labels[cand][keep].astype(np.int64),
            box_tokens=np.asarray(boxes3d.tokens[cand][keep], dtype=str).reshape(-1),
            point_coords=pla.point_coords[keep], point_labels=pla.point_labels[keep],
            gcr_coords=pla.gcr_coords[keep], gcr_xyz=pla.gcr_xyz[keep], gcr_valid=pla.gcr_valid[keep],
            sample_token=sample.token, camera=name, camera_token=cam.token))
    return out


def collate(items: Sequence[TrainImage], flips: Sequence[bool] | None = None):
    """(padded [B, 3, H, W] float batch, sizes, [ImageTargets]) of items, mirrored where ``flips`` says."""
    flips = flips if flips is not None else [False] * len(items)
    items = [it.flipped() if f else it for it, f in zip(items, flips)]
    images, sizes = batch_images([it.image for it in items])
    return images, sizes, [it.targets() for it in items]
