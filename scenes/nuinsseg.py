"""nuInsSeg, the LWSIS authors' instance masks for nuScenes, read in its own layout and converted to
``instance_masks.json`` (``scenes.masks``), the file that mask AP and the oracle painting read.

Layout (the nuInsSeg devkit, ``nuinsseg-devkit/`` of the public Serenos/nuInsSeg repository): the table
``DATAROOT/VERSION/nuinsseg.json`` is a JSON list of records, one per (sample_annotation, keyframe camera
image). Of each record this module uses:

- ``token`` (the sample_annotation token) and ``sample_data_token`` (the camera image): the join with the
  nuScenes tables. The devkit keys its records by this pair; a pair seen twice is an error here.
- ``filename``: must equal the camera sample_data's ``filename`` (otherwise the tables are not the ones
  nuInsSeg was made from).
- ``category_name``: the nuScenes category, mapped to the ten detection classes with the devkit's rule
  (``scenes.classes``); records of other categories are skipped and counted per category.
- ``instance_mask``, in any form the devkit's code reads:
  - one COCO RLE dict ``{"size": [h, w], "counts": str}`` (``nuinsseg_converter.py``), where the counts
    ``EMPTY_RLE_COUNTS`` mark an object without a mask (the converter's sentinel: occluded, or not matched
    by the annotators);
  - a list of polygons, each flat ``[x1, y1, x2, y2, ...]`` in image pixels, empty ones dropped
    (``nuinsseg.py``; rasterised by pycocotools, as the devkit does);
  - a list of COCO RLE dicts (``nuinsseg.py``).
  The parts of a list are united, as COCO unites an object's polygons (the devkit's renderer draws only
  the first part). A mask without pixels is skipped and counted as empty.

Ignored: ``bbox_corners`` (the projected 3D box, not the mask's extent: the output's boxes are the masks'
bounds), ``num_lidar_pts``, and the copies of sample_annotation fields (``instance_token``, ``attribute_tokens``,
``visibility_token``, ``prev``, ``next``, ``num_radar_pts``): those come from our tables.

Records whose tokens do not join (an unknown sample_annotation or camera token, or an annotation of
another sample than the image's) are skipped and reported by name, or, with ``strict``, raise
``UnknownTokenError``. The nuInsSeg README lists annotation ids that do not match nuScenes as a known
issue of the release, hence the default.

The output holds every keyframe camera image of every sample that nuInsSeg annotates (any record joined),
with its masks, so that an image without visible objects has an entry with no masks; samples without any
record are left out (the oracle then names them, rather than painting them as background).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils

from scenes.classes import CLASS_TO_ID, category_to_detection_name
from scenes.errors import DataError, UnknownTokenError
from scenes.fileio import read_json
from scenes.index import DatasetIndex, load_index
from scenes.masks import MaskWriter, masks_path
from scenes.tables import NuScenesTables

NUINSSEG_FILE = "nuinsseg.json"
# nuinsseg_converter.py skips records with these counts: the RLE of an all-zero 900 x 1600 mask.
EMPTY_RLE_COUNTS = "PXn[1"
USED_FIELDS = ("token", "sample_data_token", "filename", "category_name", "instance_mask")
MAX_CHUNKS = 12  # 5 bits a character: 60 bits, more than any run length of an image


def nuinsseg_path(dataroot: str | Path, version: str) -> Path:
    return Path(dataroot) / version / NUINSSEG_FILE


# ---------------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class NuInsSegRecord:
    """The used fields of one record; ``position`` is its index in the table's list."""

    position: int
    token: str
    sample_data_token: str
    filename: str
    category_name: str
    instance_mask: Any

    @property
    def where(self) -> str:
        return f"[{self.position}]"

    def describe(self) -> str:
        return f"record {self.position} (token {self.token!r}, sample_data_token {self.sample_data_token!r})"


def parse_record(rec: Any, position: int, source: Path) -> NuInsSegRecord:
    """Check that a record carries the used fields, with string tokens and names."""
    if not isinstance(rec, dict):
        raise DataError(source, f"[{position}]", f"a record must be a JSON object, got {type(rec).__name__}")
    missing = [k for k in USED_FIELDS if k not in rec]
    if missing:
        raise DataError(source, f"[{position}].{missing[0]}", f"missing field (record token {rec.get('token')!r})")
    for key in USED_FIELDS[:4]:
        if not isinstance(rec[key], str):
            raise DataError(source, f"[{position}].{key}", f"expected a string, got {rec[key]!r}")
    return NuInsSegRecord(position, rec["token"], rec["sample_data_token"], rec["filename"], rec["category_name"],
                          rec["instance_mask"])


def load_records(source: str | Path) -> list[NuInsSegRecord]:
    source = Path(source)
    data = read_json(source, "nuInsSeg table")
    if not isinstance(data, list):
        raise DataError(source, "nuInsSeg table", f"expected a JSON list of records, got {type(data).__name__}")
    if not data:
        raise DataError(source, "nuInsSeg table", "holds no records")
    return [parse_record(r, i, source) for i, r in enumerate(data)]


# ---------------------------------------------------------------------------------------------- masks
def rle_run_lengths(counts: str) -> np.ndarray:
    """The run lengths of a compressed COCO RLE string (pycocotools' ``rleFrString``, vectorised).

    Each run is a little-endian group of 5-bit chunks in characters '0'..'o' (bit 0x20: more chunks follow,
    0x10 in the last chunk: negative); runs from the fourth on are stored as the difference to the run
    two before. Raises ValueError on a malformed string. Decoding it here lets a bad string fail with a
    message instead of reaching pycocotools, whose ``area`` trusts any counts.
    """
    if not counts.isascii():
        raise ValueError("holds characters outside '0'..'o'")
    v = np.frombuffer(counts.encode("ascii"), np.uint8).astype(np.int64) - 48
    if not len(v):
        return np.zeros(0, np.int64)
    if (v < 0).any() or (v > 63).any():
        raise ValueError("holds characters outside '0'..'o'")
    more = (v & 0x20) != 0
    if more[-1]:
        raise ValueError("ends inside a run length")
    ends = np.flatnonzero(~more)
    starts = np.concatenate([[0], ends[:-1] + 1])
    chunk = np.arange(len(v)) - np.repeat(starts, ends - starts + 1)
    if chunk.max() >= MAX_CHUNKS:
        raise ValueError("holds a run length too long for any image")
    x = np.add.reduceat((v & 0x1F) << (5 * chunk), starts)
    negative = (v[ends] & 0x10) != 0
    x[negative] -= np.left_shift(1, 5 * (chunk[ends][negative] + 1))
    runs = x.copy()
    runs[1::2] = np.cumsum(x[1::2])     # odd runs: deltas from the second run on
    runs[2::2] = np.cumsum(x[2::2])     # even runs: deltas from the third run on (the first stands alone)
    return runs


def _rle_part(part: dict, height: int, width: int, source: Path, where: str) -> dict:
    """A record's RLE dict, checked against the image size, as pycocotools wants it (bytes counts)."""
    if "size" not in part or "counts" not in part:
        raise DataError(source, where, "an RLE mask needs 'size' and 'counts'")
    size, counts = part["size"], part["counts"]
    if not isinstance(counts, str):
        raise DataError(source, f"{where}.counts", "expected a compressed RLE string (as the devkit writes)")
    if not isinstance(size, list) or size != [height, width]:
        raise DataError(source, f"{where}.size", f"RLE size {size!r} is not the image's [height, width] "
                                                 f"{[height, width]}")
    try:
        runs = rle_run_lengths(counts)
    except ValueError as e:
        raise DataError(source, f"{where}.counts", f"not a COCO RLE string: it {e}") from None
    if (runs < 0).any() or runs.sum() != height * width:
        raise DataError(source, f"{where}.counts", f"runs cover {int(runs.sum())} pixels (negative runs: "
                                                   f"{int((runs < 0).sum())}), the size {size} has {height * width}")
    return {"size": [height, width], "counts": counts.encode("ascii")}


def _polygon_part(poly: Any, height: int, width: int, source: Path, where: str) -> dict:
    try:
        xy = np.asarray(poly, np.float64)
    except (TypeError, ValueError):
        raise DataError(source, where, "a polygon must be a flat list of numbers") from None
    if xy.ndim != 1 or len(xy) < 6 or len(xy) % 2 or not np.isfinite(xy).all():
        raise DataError(source, where, f"a polygon must be a flat [x1, y1, x2, y2, ...] list of >= 3 finite "
                                       f"points, got {len(xy) if xy.ndim == 1 else xy.shape} values")
    # one polygon at a time: pycocotools reads a list whose first item has 4 numbers as boxes
    return mask_utils.frPyObjects([xy.tolist()], height, width)[0]


def record_rle(mask: Any, height: int, width: int, source: Path, where: str) -> dict | None:
    """A record's ``instance_mask`` (any devkit form, module docstring) as one compressed RLE of the
    image, or None when it has no pixels."""
    if isinstance(mask, dict):
        if mask.get("counts") == EMPTY_RLE_COUNTS:
            return None
        parts = [_rle_part(mask, height, width, source, where)]
    elif isinstance(mask, list):
        kept = [(i, p) for i, p in enumerate(mask) if not (isinstance(p, list) and not p)]
        if all(isinstance(p, dict) for _, p in kept):
            parts = [_rle_part(p, height, width, source, f"{where}[{i}]") for i, p in kept]
        elif all(isinstance(p, list) for _, p in kept):
            parts = [_polygon_part(p, height, width, source, f"{where}[{i}]") for i, p in kept]
        else:
            raise DataError(source, where, "a list mask must hold only polygons or only RLE dicts")
        if not parts:
            return None
    else:
        raise DataError(source, where, f"expected an RLE dict or a list of polygons or RLE dicts, "
                                       f"got {type(mask).__name__}")
    rle = parts[0] if len(parts) == 1 else mask_utils.merge(parts, intersect=False)
    return rle if mask_utils.area(rle) > 0 else None


# ---------------------------------------------------------------------------------------------- join
@dataclass(frozen=True)
class Unjoined:
    """A record skipped because its tokens do not join the tables."""

    position: int
    token: str
    sample_data_token: str
    reason: str


@dataclass
class NuInsSegSummary:
    """What a conversion read, wrote and skipped."""

    source: str
    records: int = 0
    masks: int = 0
    images: int = 0
    samples_covered: int = 0
    samples_total: int = 0
    empty: int = 0
    non_detection: dict[str, int] = field(default_factory=dict)
    unjoined: list[Unjoined] = field(default_factory=list)

    def to_dict(self, max_unjoined: int | None = None) -> dict:
        shown = self.unjoined if max_unjoined is None else self.unjoined[:max_unjoined]
        return {"source": self.source, "records": self.records, "masks": self.masks, "images": self.images,
                "samples_covered": self.samples_covered, "samples_total": self.samples_total,
                "empty": self.empty, "non_detection": dict(sorted(self.non_detection.items())),
                "unjoined_count": len(self.unjoined), "unjoined": [vars(u) for u in shown]}


class _Catalog:
    """Token lookups over a dataset index: keyframe camera images and annotations, each with its sample."""

    def __init__(self, index: DatasetIndex):
        self.index = index
        self.cam_of = {t: i for i, t in enumerate(index.cam_tokens)}
        self.ann_of = {t: i for i, t in enumerate(index.ann_tokens)}
        self.cam_sample = np.full(len(index.cam_tokens), -1, np.int64)
        rows, _ = np.nonzero(index.sample_cams >= 0)
        self.cam_sample[index.sample_cams[index.sample_cams >= 0]] = rows
        # annotations are stored grouped by sample, in sample order (scenes.index)
        self.ann_sample = np.repeat(np.arange(len(index.sample_tokens)), index.ann_count)

    def join(self, rec: NuInsSegRecord) -> tuple[int, int] | str:
        """(camera index, annotation index), or why the record does not join."""
        cam, ann = self.cam_of.get(rec.sample_data_token), self.ann_of.get(rec.token)
        if cam is None:
            return f"sample_data_token is not a keyframe camera image of {self.index.version}"
        if ann is None:
            return f"token is not a sample_annotation of {self.index.version}"
        if self.cam_sample[cam] != self.ann_sample[ann]:
            return "the annotation and the image belong to different samples"
        return cam, ann


@dataclass(frozen=True)
class _Mask:
    rle: dict
    label: int
    ann: int


def _joined_masks(records: list[NuInsSegRecord], catalog: _Catalog, source: Path, strict: bool,
                  summary: NuInsSegSummary) -> tuple[dict[int, list[_Mask]], set[int]]:
    """Masks per camera image, and the samples that nuInsSeg covers; counts what it skips."""
    idx = catalog.index
    by_cam: dict[int, list[_Mask]] = {}
    covered: set[int] = set()
    seen: dict[tuple[str, str], int] = {}
    for rec in records:
        joined = catalog.join(rec)
        if isinstance(joined, str):
            if strict:
                raise UnknownTokenError(source, rec.where, f"{rec.describe()}: {joined}")
            summary.unjoined.append(Unjoined(rec.position, rec.token, rec.sample_data_token, joined))
            continue
        cam, ann = joined
        first = seen.setdefault((rec.token, rec.sample_data_token), rec.position)
        if first != rec.position:
            raise DataError(source, rec.where, f"{rec.describe()} repeats the pair of record {first}")
        if rec.filename != idx.cam_files[cam]:
            raise DataError(source, f"{rec.where}.filename", f"{rec.describe()}: {rec.filename!r} is not the "
                                                             f"image's file {idx.cam_files[cam]!r}")
        covered.add(int(catalog.cam_sample[cam]))
        name = category_to_detection_name(rec.category_name)
        if name is None:
            summary.non_detection[rec.category_name] = summary.non_detection.get(rec.category_name, 0) + 1
            continue
        width, height = (int(v) for v in idx.cam_size[cam])
        rle = record_rle(rec.instance_mask, height, width, source, f"{rec.where}.instance_mask")
        if rle is None:
            summary.empty += 1
            continue
        by_cam.setdefault(cam, []).append(_Mask(rle, CLASS_TO_ID[name], ann))
    return by_cam, covered


def convert(source: str | Path, index: DatasetIndex, strict: bool = False) -> tuple[MaskWriter, NuInsSegSummary]:
    """Read a nuInsSeg table and join it to ``index``: the masks to write, and what was skipped."""
    source = Path(source)
    records = load_records(source)
    catalog = _Catalog(index)
    summary = NuInsSegSummary(str(source), records=len(records), samples_total=len(index.sample_tokens))
    by_cam, covered = _joined_masks(records, catalog, source, strict, summary)
    if not covered:
        raise DataError(source, "token", f"none of the {len(records)} records joins {index.version} (e.g. "
                                         f"{summary.unjoined[0].reason}): a table of another version?")
    writer = MaskWriter()
    for s in sorted(covered):
        for cam in index.sample_cams[s][index.sample_cams[s] >= 0]:
            width, height = index.cam_size[cam]
            image_id = writer.add_image(index.cam_tokens[cam], index.cam_files[cam], width, height)
            for m in by_cam.get(int(cam), []):
                writer.add_rle(image_id, m.rle, m.label, index.ann_tokens[m.ann], index.ann_instance[m.ann])
    summary.masks, summary.images, summary.samples_covered = len(writer.annotations), len(writer.images), len(covered)
    return writer, summary


def convert_dataset(dataroot: str | Path, version: str, source: str | Path | None = None,
                    out: str | Path | None = None, strict: bool = False, cache_dir: str | Path | None = None,
                    use_cache: bool = True) -> tuple[Path, NuInsSegSummary]:
    """Convert ``source`` (default ``DATAROOT/VERSION/nuinsseg.json``) into ``out`` (default
    ``DATAROOT/VERSION/instance_masks.json``), atomically. Returns the output path and the summary."""
    index = load_index(NuScenesTables(dataroot, version), cache_dir, use_cache)
    writer, summary = convert(source or nuinsseg_path(dataroot, version), index, strict)
    out = Path(out) if out is not None else masks_path(dataroot, version)
    writer.write(out)
    return out, summary
