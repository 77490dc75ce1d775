"""Where score maps come from: the ``ScoreSource`` protocol (torch-free) and its painting-side implementations.

- ``OracleSource``: ground-truth instance masks (``scenes.masks``), one-hot class per mask pixel and
  background 1 elsewhere. For the "oracle painting" row of the experiment only.
- ``DirectorySource``: a user-supplied directory of score maps in the format below; ``write_score_map`` /
  ``ScoreMapWriter`` produce it (from any segmenter, e.g. seg2d's inference, or from tests).
- A seg2d checkpoint satisfies this protocol through ``seg2d.paint_source`` (painting never imports seg2d or torch).

Score-map directory format (``DIR``):
- ``DIR/score_maps.json``: ``{"format": "lidarpaint-score-maps", "format_version": 1, "channels":
  [background, car, ..., barrier], "description": {...}}``; the description (who produced the maps, from
  what) goes into the painted store's manifest and configuration hash.
- ``DIR/<camera sample_data token>.npy``: float16 (11, h, w), background first, summing to 1 per pixel,
  covering the whole image at any resolution (``painting.views`` gives the pixel mapping).
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from scenes.classes import depth_allowance
from scenes.layout import NUM_SCORE_CHANNELS, SCORE_CHANNELS
from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes, atomic_write_json, file_sha256, read_json
from scenes.masks import MaskIndex, masks_path
from scenes.structures import Sample
from scenes.tables import version_dir

SCORE_DIR_FORMAT = "lidarpaint-score-maps"
SCORE_DIR_VERSION = 1
SCORE_DIR_META = "score_maps.json"


@runtime_checkable
class ScoreSource(Protocol):
    """Anything that gives per-camera class score maps for a sample.

    ``score_maps(sample)`` -> {camera name: (11, h, w) float16/float32 array}, one per camera of the sample.
    ``describe()`` -> a JSON-able dict identifying the source and its inputs (recorded in the manifest and
    hashed into the configuration: change it whenever the maps would change).
    Optional: ``score_maps_and_depth_windows(sample)`` -> (the maps, {camera: (2, h, w) depth window} or None),
    which the dataset job calls instead of ``score_maps`` where a source has it (``painting.views.CameraView``).
    """

    def score_maps(self, sample: Sample) -> Mapping[str, np.ndarray]: ...

    def describe(self) -> dict[str, Any]: ...


def block_average_one_hot(labels: np.ndarray, stride: int) -> np.ndarray:
    """(H, W) class ids (-1 background) -> (11, ceil(H/s), ceil(W/s)) float16 fractions of each class per
    s x s block (the last row/column blocks may be partial). Sums to 1 per map pixel."""
    h, w = labels.shape
    ch = (labels.astype(np.int64) + 1)                      # channel index, background 0
    if stride == 1:
        out = np.zeros((NUM_SCORE_CHANNELS, h, w), np.float16)
        np.put_along_axis(out, ch[None], np.float16(1), axis=0)
        return out
    mh, mw = -(-h // stride), -(-w // stride)
    rows = np.arange(h) // stride
    cols = np.arange(w) // stride
    flat = (ch * mh + rows[:, None]) * mw + cols[None, :]   # (channel, map row, map col) bins
    counts = np.bincount(flat.ravel(), minlength=NUM_SCORE_CHANNELS * mh * mw).reshape(NUM_SCORE_CHANNELS, mh, mw)
    total = counts.sum(axis=0, keepdims=True)
    return (counts / total).astype(np.float16)


def boxes_to_score_maps(boxes_xyxy: np.ndarray, labels: np.ndarray, depths: np.ndarray, width: int, height: int,
                        stride: int = 1) -> np.ndarray:
    """Box-shaped score maps: one-hot class inside each 2D box, the nearest box on top, background elsewhere.

    A pixel (r, c) belongs to box [x1, y1, x2, y2] when its centre lies inside: x1 <= c <= x2, y1 <= r <= y2.
    """
    lab = np.full((height, width), -1, np.int16)
    cols, rows = np.arange(width), np.arange(height)
    for j in np.argsort(-np.asarray(depths, np.float64), kind="stable"):   # far first: the nearest wins
        x1, y1, x2, y2 = boxes_xyxy[j]
        cs = cols[(cols >= x1) & (cols <= x2)]
        rs = rows[(rows >= y1) & (rows <= y2)]
        if len(cs) and len(rs):
            lab[rs[0]:rs[-1] + 1, cs[0]:cs[-1] + 1] = labels[j]
    return block_average_one_hot(lab, stride)


class OracleSource:
    """Score maps from ground-truth instance masks (``DATAROOT/VERSION/instance_masks.json``).

    Each mask pixel is one-hot for its class, every other pixel background 1; ``stride`` > 1 gives the
    fraction of each class per stride x stride block (as a stride-s segmenter output would be sized).
    ``depth_gate_margin`` (stride 1 only): also give each camera the depth windows of
    :func:`mask_depth_windows`, the GT masks under the segmenter's depth gate (``seg2d.depth_gate``).
    """

    def __init__(self, dataroot: str | Path, version: str, stride: int = 1, depth_gate_margin: float | None = None):
        if stride < 1:
            raise DataError(None, "stride", f"must be >= 1, got {stride}")
        if depth_gate_margin is not None and not (depth_gate_margin >= 0 and stride == 1):
            raise DataError(None, "depth_gate_margin", f"needs metres >= 0 and stride 1, got {depth_gate_margin} "
                                                       f"at stride {stride}")
        self.depth_gate_margin = depth_gate_margin
        version_dir(dataroot, version)
        self.path = masks_path(dataroot, version)
        if not self.path.is_file():
            raise DataError(self.path, "instance masks", "the oracle needs the ground-truth masks file")
        self.stride = int(stride)
        self._masks = MaskIndex(self.path)
        self._sha: str | None = None

    def describe(self) -> dict[str, Any]:
        if self._sha is None:
            self._sha = file_sha256(self.path)
        out = {"kind": "oracle", "masks_sha256": self._sha, "stride": self.stride}
        if self.depth_gate_margin is not None:  # only then, so stores painted before the option keep their hash
            out["depth_gate_margin"] = self.depth_gate_margin
        return out

    def _label_maps(self, sample: Sample, name: str) -> tuple[np.ndarray, np.ndarray]:
        cam = sample.cameras[name]
        if cam.token not in self._masks:
            raise DataError(self.path, "images.sample_data_token",
                            f"no masks for {name} ({cam.token}) of sample {sample.token}")
        cls, inst = self._masks.label_map(cam.token)
        if cls.shape != (cam.height, cam.width):
            raise DataError(self.path, f"images[{cam.token}].width/height",
                            f"mask is {cls.shape[::-1]}, the image is {(cam.width, cam.height)}")
        return cls, inst

    def score_maps(self, sample: Sample) -> dict[str, np.ndarray]:
        return {name: block_average_one_hot(self._label_maps(sample, name)[0], self.stride) for name in sample.cameras}

    def score_maps_and_depth_windows(self, sample: Sample) -> tuple[dict[str, np.ndarray],
                                                                    dict[str, np.ndarray] | None]:
        """``score_maps`` and, with a depth gate, each camera's :func:`mask_depth_windows` (else None)."""
        if self.depth_gate_margin is None:
            return self.score_maps(sample), None
        maps, windows = {}, {}
        for name in sample.cameras:
            cls, inst = self._label_maps(sample, name)
            labels = np.array([m.label for m in self._masks.for_image(sample.cameras[name].token)], np.int64)
            maps[name] = block_average_one_hot(cls, 1)
            windows[name] = mask_depth_windows(inst, labels, *sample.keyframe_points_in_view(name),
                                               self.depth_gate_margin)
        return maps, windows


def mask_depth_windows(inst: np.ndarray, labels: np.ndarray, uv: np.ndarray, depth: np.ndarray, margin: float,
                       min_points: int = 3) -> np.ndarray:
    """(2, H, W) float32 [near, far] depth windows from an instance-index map (H, W; -1 none) whose instance k
    has class ``labels[k]``, and the keyframe points in view (uv [P, 2], depth [P]): the rule of
    ``seg2d.depth_gate`` on hard masks. Instance k's window is the (lower) median depth of the points landing in
    its pixels, +- ``scenes.classes.depth_allowance(margin)`` of its class, where at least ``min_points`` land
    there; every other pixel is open, (0, inf)."""
    h, w = inst.shape
    col = np.clip(np.floor(uv[:, 0] + 0.5).astype(np.int64), 0, w - 1)
    row = np.clip(np.floor(uv[:, 1] + 0.5).astype(np.int64), 0, h - 1)
    ids = inst[row, col].astype(np.int64)
    hit = ids >= 0
    ids, d = ids[hit], np.asarray(depth, np.float64)[hit]
    k = len(labels)
    lo = np.zeros(k + 1, np.float32)          # slot k: pixels of no instance (inst -1 indexes it)
    hi = np.full(k + 1, np.inf, np.float32)
    counts = np.bincount(ids, minlength=k)[:k]
    order = np.lexsort((d, ids))              # by instance, then depth
    starts = np.cumsum(counts) - counts
    ok = counts >= min_points
    med = d[order][(starts + (counts - 1) // 2)[ok]]
    allow = depth_allowance(margin)[labels[ok]]
    lo[:k][ok] = np.maximum(med - allow, 0.0)
    hi[:k][ok] = med + allow
    return np.ascontiguousarray(np.stack([lo[inst], hi[inst]]), dtype=np.float32)


def _encode_npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def check_score_map(array: np.ndarray, where: str | Path, field: str = "scores") -> np.ndarray:
    if array.ndim != 3 or array.shape[0] != NUM_SCORE_CHANNELS or array.shape[1] < 1 or array.shape[2] < 1:
        raise DataError(where, field, f"expected ({NUM_SCORE_CHANNELS}, h, w), got {array.shape}")
    if array.dtype not in (np.float16, np.float32):
        raise DataError(where, field, f"expected float16 or float32, got {array.dtype}")
    return array


class ScoreMapWriter:
    """Writes a score-map directory (module docstring), each file atomically."""

    def __init__(self, root: str | Path, description: Mapping[str, Any]):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        atomic_write_json(self.root / SCORE_DIR_META, {
            "format": SCORE_DIR_FORMAT, "format_version": SCORE_DIR_VERSION, "channels": list(SCORE_CHANNELS),
            "description": dict(description)}, indent=1)

    def write(self, sample_data_token: str, scores: np.ndarray) -> Path:
        path = self.root / f"{sample_data_token}.npy"
        arr = check_score_map(np.asarray(scores), path).astype(np.float16)
        atomic_write_bytes(path, _encode_npy(np.ascontiguousarray(arr)))
        return path

    def write_sample(self, sample: Sample, maps: Mapping[str, np.ndarray]) -> None:
        for name, cam in sample.cameras.items():
            if name not in maps:
                raise DataError(self.root, f"maps[{name}]", f"missing for sample {sample.token}")
            self.write(cam.token, maps[name])


class DirectorySource:
    """Score maps read from a score-map directory (module docstring)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        meta_path = self.root / SCORE_DIR_META
        meta = read_json(meta_path, "score map directory")
        if meta.get("format") != SCORE_DIR_FORMAT:
            raise DataError(meta_path, "format", f"expected {SCORE_DIR_FORMAT!r}, got {meta.get('format')!r}")
        if meta.get("format_version") != SCORE_DIR_VERSION:
            raise DataError(meta_path, "format_version", f"unsupported version {meta.get('format_version')!r}")
        if list(meta.get("channels", [])) != list(SCORE_CHANNELS):
            raise DataError(meta_path, "channels", f"expected {list(SCORE_CHANNELS)}")
        self.meta = meta
        self._meta_sha = file_sha256(meta_path)

    def describe(self) -> dict[str, Any]:
        return {"kind": "directory", "root": str(self.root.resolve()), "meta_sha256": self._meta_sha,
                "description": self.meta.get("description", {})}

    def load(self, sample_data_token: str) -> np.ndarray:
        path = self.root / f"{sample_data_token}.npy"
        if not path.is_file():
            raise DataError(path, "score map", "file not found")
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise DataError(path, "score map", f"cannot read: {e}") from e
        return check_score_map(arr, path)

    def score_maps(self, sample: Sample) -> dict[str, np.ndarray]:
        return {name: self.load(cam.token) for name, cam in sample.cameras.items()}

