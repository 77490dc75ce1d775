"""The official nuScenes detection results JSON: read, validate, write.

Format: {"meta": {use_camera, use_lidar, use_radar, use_map, use_external: bool},
         "results": {sample_token: [box, ...]}}, each box with sample_token, translation (3, global),
size (3, w l h), rotation (4, quaternion w x y z, global), velocity (2), detection_name,
detection_score and attribute_name ("" for none). Every sample of the split must be present, with
at most ``max_boxes_per_sample`` boxes. A violation raises ``ResultsFormatError`` naming the file
and the field (e.g. ``results['tok'][3].detection_score``).

The happy path converts each field for all boxes at once; only on failure do we scan for the
first offending box, so validation costs little beside ``json.load``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from det3d.eval.boxes import DetectionBoxes
from det3d.eval.constants import ATTRIBUTE_ID, ATTRIBUTE_NAMES, DETECTION_ID, DETECTION_NAMES, NO_ATTRIBUTE
from scenes.fileio import atomic_write_json

META_KEYS: tuple[str, ...] = ("use_camera", "use_lidar", "use_radar", "use_map", "use_external")
BOX_KEYS: tuple[str, ...] = ("sample_token", "translation", "size", "rotation", "velocity",
                             "detection_name", "detection_score", "attribute_name")
_VECTOR_LEN = {"translation": 3, "size": 3, "rotation": 4, "velocity": 2}


class ResultsFormatError(ValueError):
    """The results JSON violates the format; the message names the file and the field."""


def _fail(source: str, where: str, problem: str) -> ResultsFormatError:
    return ResultsFormatError(f"{source}: {where}: {problem}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _bad_vector(value: Any, n: int, field: str) -> str | None:
    """Why one box's vector field is invalid, or None."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        return f"must be a list of {n} numbers, got {value!r}"
    if not all(_is_number(v) for v in value):
        return f"must contain only numbers, got {value!r}"
    arr = np.asarray(value, dtype=np.float64)
    if field == "velocity":
        # nan is how the devkit marks an unknown velocity; infinities are never valid.
        return f"must be finite or nan, got {value!r}" if np.any(np.isinf(arr)) else None
    if not np.all(np.isfinite(arr)):
        return f"must be finite, got {value!r}"
    if field == "size" and np.any(arr <= 0):
        return f"must be > 0, got {value!r}"
    if field == "rotation" and not np.any(arr != 0):
        return "must be a non-zero quaternion [w, x, y, z]"
    return None


def parse_results(data: Any, source: str = "<results>", sample_tokens: Sequence[str] | None = None,
                  max_boxes_per_sample: int = 500) -> tuple[DetectionBoxes, dict[str, Any]]:
    """Validate a loaded results dict and convert it to predictions plus its meta block.

    sample_tokens: the evaluation split; when given, the results must cover exactly these samples
    and the boxes use this sample index space. Rows keep the file's order (the devkit's tie order).
    """
    if not isinstance(data, dict):
        raise _fail(source, "top level", f"expected a JSON object, got {type(data).__name__}")
    for key in ("meta", "results"):
        if key not in data:
            raise _fail(source, key, "missing (expected {'meta': {...}, 'results': {sample_token: [...]}})")
    meta, results = data["meta"], data["results"]
    if not isinstance(meta, dict):
        raise _fail(source, "meta", f"expected an object, got {type(meta).__name__}")
    for key in META_KEYS:
        if not isinstance(meta.get(key), bool):
            raise _fail(source, f"meta.{key}", f"must be true or false, got {meta.get(key)!r}")
    if not isinstance(results, dict):
        raise _fail(source, "results", f"expected an object sample_token -> list of boxes, got {type(results).__name__}")

    tokens = tuple(results) if sample_tokens is None else tuple(sample_tokens)
    if sample_tokens is not None:
        wanted = set(tokens)
        missing = [t for t in tokens if t not in results]
        if missing:
            raise _fail(source, "results", f"sample {missing[0]!r} of the evaluation split is missing "
                        f"({len(missing)} of {len(tokens)} samples missing; every sample must be present)")
        extra = [t for t in results if t not in wanted]
        if extra:
            raise _fail(source, "results", f"sample {extra[0]!r} is not in the evaluation split "
                        f"({len(extra)} such samples)")

    boxes: list[Any] = []
    where: list[tuple[str, int]] = []  # (sample token, index in its list) of each row
    for tok, lst in results.items():
        if not isinstance(lst, list):
            raise _fail(source, f"results[{tok!r}]", f"expected a list of boxes, got {type(lst).__name__}")
        if len(lst) > max_boxes_per_sample:
            raise _fail(source, f"results[{tok!r}]",
                        f"{len(lst)} boxes; at most {max_boxes_per_sample} boxes per sample are allowed")
        boxes.extend(lst)
        where.extend((tok, i) for i in range(len(lst)))

    def path(row: int, field: str = "") -> str:
        tok, i = where[row]
        return f"results[{tok!r}][{i}]" + (f".{field}" if field else "")

    for row, (box, (tok, _)) in enumerate(zip(boxes, where)):
        if not isinstance(box, dict):
            raise _fail(source, path(row), f"expected a box object, got {type(box).__name__}")
        for key in BOX_KEYS:
            if key not in box:
                raise _fail(source, path(row, key), "missing")
        if box["sample_token"] != tok:
            raise _fail(source, path(row, "sample_token"), f"{box['sample_token']!r} differs from its key {tok!r}")

    arrays: dict[str, np.ndarray] = {}
    for field, n in _VECTOR_LEN.items():
        values = [b[field] for b in boxes]
        try:
            arr = np.array(values) if values else np.zeros((0, n))
        except ValueError:  # ragged lists
            arr = None
        ok = (arr is not None and arr.dtype.kind in "iuf" and arr.shape == (len(values), n))
        if ok:
            arr = arr.astype(np.float64)
            finite = np.isfinite(arr) | (np.isnan(arr) if field == "velocity" else False)
            ok = bool(np.all(finite)) and not (field == "size" and np.any(arr <= 0)) \
                and not (field == "rotation" and np.any(np.all(arr == 0, axis=1)))
        if not ok:
            for row, v in enumerate(values):
                problem = _bad_vector(v, n, field)
                if problem:
                    raise _fail(source, path(row, field), problem)
        arrays[field] = arr

    scores = [b["detection_score"] for b in boxes]
    for row, s in enumerate(scores):
        if not _is_number(s) or not np.isfinite(s):
            raise _fail(source, path(row, "detection_score"), f"must be a finite number, got {s!r}")
    labels, attrs = [], []
    for row, b in enumerate(boxes):
        name, attr = b["detection_name"], b["attribute_name"]
        if not isinstance(name, str) or name not in DETECTION_ID:
            raise _fail(source, path(row, "detection_name"), f"unknown class {name!r} (valid: {list(DETECTION_NAMES)})")
        if not isinstance(attr, str) or (attr and attr not in ATTRIBUTE_ID):
            raise _fail(source, path(row, "attribute_name"),
                        f"unknown attribute {attr!r} (valid: '' or {list(ATTRIBUTE_NAMES)})")
        labels.append(DETECTION_ID[name])
        attrs.append(ATTRIBUTE_ID[attr] if attr else NO_ATTRIBUTE)

    pos = {t: i for i, t in enumerate(tokens)}
    preds = DetectionBoxes(
        tokens, sample_idx=np.array([pos[t] for t, _ in where], dtype=np.int64),
        translation=arrays["translation"], size=arrays["size"], rotation=arrays["rotation"],
        velocity=arrays["velocity"], label=np.array(labels, dtype=np.int64),
        score=np.array(scores, dtype=np.float64), attribute=np.array(attrs, dtype=np.int64),
        num_pts=np.full(len(boxes), -1, dtype=np.int64))
    return preds, dict(meta)


def read_results(path: str | Path, sample_tokens: Sequence[str] | None = None,
                 max_boxes_per_sample: int = 500) -> tuple[DetectionBoxes, dict[str, Any]]:
    """Read and validate a results file; see ``parse_results``."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except json.JSONDecodeError as e:
        raise ResultsFormatError(f"{path}: not valid JSON ({e})") from None
    return parse_results(data, str(path), sample_tokens, max_boxes_per_sample)


def make_meta(use_camera: bool = False, use_lidar: bool = True, use_radar: bool = False,
              use_map: bool = False, use_external: bool = False) -> dict[str, bool]:
    """The meta block declaring which inputs the method used."""
    return {"use_camera": use_camera, "use_lidar": use_lidar, "use_radar": use_radar,
            "use_map": use_map, "use_external": use_external}


def results_to_dict(preds: DetectionBoxes, meta: Mapping[str, Any]) -> dict[str, Any]:
    """The results JSON content: every sample of ``preds.sample_tokens``, boxes in row order."""
    results: dict[str, list[dict[str, Any]]] = {t: [] for t in preds.sample_tokens}
    names, attrs = preds.detection_names, preds.attribute_names
    tr, sz, rot, vel, sc = (preds.translation.tolist(), preds.size.tolist(), preds.rotation.tolist(),
                            preds.velocity.tolist(), preds.score.tolist())
    for i, s in enumerate(preds.sample_idx.tolist()):
        tok = preds.sample_tokens[s]
        results[tok].append({
            "sample_token": tok, "translation": tr[i], "size": sz[i], "rotation": rot[i],
            "velocity": vel[i], "detection_name": names[i], "detection_score": sc[i],
            "attribute_name": attrs[i],
        })
    return {"meta": dict(meta), "results": results}


def write_results(path: str | Path, preds: DetectionBoxes, meta: Mapping[str, Any]) -> None:
    """Write a results file atomically (temp file + rename). Unknown velocities are written as NaN."""
    content = results_to_dict(preds, meta)
    parse_results(content, str(path))  # never write a file our reader (or the devkit) would reject
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, content, indent=None)
