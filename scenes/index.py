"""A compact index of a nuScenes version: everything a reader needs, built once from the tables and cached.

Building it reads the JSON tables (for v1.0-trainval: ~2.6M sample_data records, a minute and a few GB);
the cache is an ``.npz`` of flat numpy arrays (tens of MB), keyed by the table files' sizes and mtimes, so
later readers start in seconds. No point file or image is opened here.

The cache is never unpickled: it holds numeric arrays, and each list of strings as one UTF-8 byte array
(NUL-separated), read with ``allow_pickle=False``; its stored key must equal the tables' fingerprint. A
file that fails any of this (a planted pickle, an older format, another dataset) is rebuilt over.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.errors import DataError
from scenes.fileio import atomic_path
from scenes.geometry import transform_matrix
from scenes.schema import CAMERAS, LIDAR
from scenes.tables import NuScenesTables

INDEX_FORMAT = 4
MAX_VELOCITY_TIME_DIFF = 1.5  # seconds, the devkit's box_velocity default


@dataclass
class DatasetIndex:
    """Flat arrays over samples, LiDAR sample_data (keyframes and sweeps), keyframe images, annotations."""

    dataroot: str
    version: str
    scene_names: list[str]
    scene_tokens: list[str]
    sample_tokens: list[str]
    sample_timestamps: np.ndarray        # [S] int64 us
    sample_scene: np.ndarray             # [S] scene index
    sample_lidar: np.ndarray             # [S] index into lidar_*
    sample_cams: np.ndarray              # [S, 6] index into cam_* (-1: camera missing), CAMERAS order
    ann_start: np.ndarray                # [S]
    ann_count: np.ndarray                # [S]
    lidar_tokens: list[str]
    lidar_files: list[str]
    lidar_timestamps: np.ndarray         # [L] int64 us
    lidar_prev: np.ndarray               # [L] index of the previous sweep, -1 at the scene start
    lidar_sensor2ego: np.ndarray         # [L, 4, 4]
    lidar_ego2global: np.ndarray         # [L, 4, 4]
    cam_tokens: list[str]
    cam_files: list[str]
    cam_timestamps: np.ndarray           # [C] int64 us
    cam_size: np.ndarray                 # [C, 2] width, height
    cam_intrinsic: np.ndarray            # [C, 3, 3]
    cam_sensor2ego: np.ndarray           # [C, 4, 4]
    cam_ego2global: np.ndarray           # [C, 4, 4]
    ann_tokens: list[str]
    ann_instance: list[str]
    ann_category: list[str]
    ann_attribute: list[str]             # "" when none
    ann_visibility: list[str]
    ann_translation: np.ndarray          # [A, 3] global
    ann_size: np.ndarray                 # [A, 3] wlh
    ann_rotation: np.ndarray             # [A, 4] wxyz global
    ann_velocity: np.ndarray             # [A, 3] global m/s, nan when not estimable (devkit rule)
    ann_num_lidar: np.ndarray            # [A]
    ann_num_radar: np.ndarray            # [A]
    sample_lookup: dict[str, int] = field(default_factory=dict)

    def __post_init__(self):
        if not self.sample_lookup:
            self.sample_lookup = {t: i for i, t in enumerate(self.sample_tokens)}


def _pose_matrix(rec) -> np.ndarray:
    return transform_matrix(rec["translation"], rec["rotation"])


def build_index(tables: NuScenesTables) -> DatasetIndex:
    """Read the tables and build the index (see the module docstring)."""
    tables.check_references()
    sensors = {r["token"]: r for r in tables.table("sensor")}
    calib = {}
    for r in tables.table("calibrated_sensor"):
        if r["sensor_token"] not in sensors:
            raise DataError(tables.path("calibrated_sensor"), f"calibrated_sensor[{r['token']}].sensor_token",
                            f"unknown sensor token {r['sensor_token']!r}")
        calib[r["token"]] = r
    scenes = tables.table("scene")
    scene_ix = {r["token"]: i for i, r in enumerate(scenes)}
    samples = tables.table("sample")
    sample_ix = {r["token"]: i for i, r in enumerate(samples)}

    lidar_recs, cam_recs = [], {}
    sample_lidar = np.full(len(samples), -1, np.int64)
    sample_cams = np.full((len(samples), len(CAMERAS)), -1, np.int64)
    sd_path = tables.path("sample_data")
    for r in tables.table("sample_data"):
        cs = calib.get(r["calibrated_sensor_token"])
        if cs is None:
            raise DataError(sd_path, f"sample_data[{r['token']}].calibrated_sensor_token", "unknown calibrated_sensor token")
        channel = sensors[cs["sensor_token"]]["channel"]
        if channel == LIDAR:
            lidar_recs.append(r)
        elif channel in CAMERAS and r["is_key_frame"]:
            cam_recs[r["token"]] = (r, CAMERAS.index(channel))
    lidar_ix = {r["token"]: i for i, r in enumerate(lidar_recs)}
    for i, r in enumerate(lidar_recs):
        if r["is_key_frame"]:
            s = sample_ix.get(r["sample_token"])
            if s is None:
                raise DataError(sd_path, f"sample_data[{r['token']}].sample_token", "unknown sample token")
            sample_lidar[s] = i
    cam_list = list(cam_recs.values())
    for j, (r, c) in enumerate(cam_list):
        s = sample_ix.get(r["sample_token"])
        if s is None:
            raise DataError(sd_path, f"sample_data[{r['token']}].sample_token", "unknown sample token")
        sample_cams[s, c] = j
    missing = np.flatnonzero(sample_lidar < 0)
    if len(missing):
        raise DataError(sd_path, LIDAR, f"sample {samples[missing[0]]['token']!r} has no {LIDAR} keyframe")

    def prev_of(r):
        p = r["prev"]
        if p == "":
            return -1
        if p not in lidar_ix:
            raise DataError(sd_path, f"sample_data[{r['token']}].prev", f"unknown sample_data token {p!r}")
        return lidar_ix[p]

    def intrinsic(r):
        k = calib[r["calibrated_sensor_token"]]["camera_intrinsic"]
        if not k:
            raise DataError(tables.path("calibrated_sensor"), f"calibrated_sensor[{r['calibrated_sensor_token']}].camera_intrinsic",
                            "a camera needs a 3x3 intrinsic")
        return np.asarray(k, np.float64)

    anns = _annotations(tables, samples, sample_ix)
    # Group annotations by sample, keeping table order within a sample (the devkit's `anns` order).
    order = np.argsort(anns["sample_ids"], kind="stable")
    return _assemble(tables, scenes, samples, scene_ix, sample_lidar, sample_cams, lidar_recs, cam_list,
                     calib, prev_of, intrinsic, anns, order)


def _assemble(tables, scenes, samples, scene_ix, sample_lidar, sample_cams, lidar_recs, cam_list, calib,
              prev_of, intrinsic, anns, order) -> DatasetIndex:
    sample_of_ann = anns["sample_ids"][order]
    counts = np.bincount(sample_of_ann, minlength=len(samples)).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    take = lambda key: [anns[key][i] for i in order]  # noqa: E731
    pose = lambda r: _pose_matrix(tables.get("ego_pose", r["ego_pose_token"]))  # noqa: E731
    sensor2ego = lambda r: _pose_matrix(calib[r["calibrated_sensor_token"]])  # noqa: E731
    stack = lambda seq, shape: np.array(seq, np.float64).reshape((-1,) + shape)  # noqa: E731
    return DatasetIndex(
        dataroot=str(tables.dataroot), version=tables.version,
        scene_names=[r["name"] for r in scenes], scene_tokens=[r["token"] for r in scenes],
        sample_tokens=[r["token"] for r in samples],
        sample_timestamps=np.array([r["timestamp"] for r in samples], np.int64),
        sample_scene=np.array([_scene_of(r, scene_ix, tables) for r in samples], np.int64),
        sample_lidar=sample_lidar, sample_cams=sample_cams, ann_start=starts, ann_count=counts,
        lidar_tokens=[r["token"] for r in lidar_recs], lidar_files=[r["filename"] for r in lidar_recs],
        lidar_timestamps=np.array([r["timestamp"] for r in lidar_recs], np.int64),
        lidar_prev=np.array([prev_of(r) for r in lidar_recs], np.int64),
        lidar_sensor2ego=stack([sensor2ego(r) for r in lidar_recs], (4, 4)),
        lidar_ego2global=stack([pose(r) for r in lidar_recs], (4, 4)),
        cam_tokens=[r["token"] for r, _ in cam_list], cam_files=[r["filename"] for r, _ in cam_list],
        cam_timestamps=np.array([r["timestamp"] for r, _ in cam_list], np.int64),
        cam_size=np.array([[r["width"], r["height"]] for r, _ in cam_list], np.int64).reshape(-1, 2),
        cam_intrinsic=stack([intrinsic(r) for r, _ in cam_list], (3, 3)),
        cam_sensor2ego=stack([sensor2ego(r) for r, _ in cam_list], (4, 4)),
        cam_ego2global=stack([pose(r) for r, _ in cam_list], (4, 4)),
        ann_tokens=take("tokens"), ann_instance=take("instance"), ann_category=take("category"),
        ann_attribute=take("attribute"), ann_visibility=take("visibility"),
        ann_translation=stack(take("translation"), (3,)), ann_size=stack(take("size"), (3,)),
        ann_rotation=stack(take("rotation"), (4,)), ann_velocity=stack(take("velocity"), (3,)),
        ann_num_lidar=np.array(take("num_lidar"), np.int64), ann_num_radar=np.array(take("num_radar"), np.int64),
    )


def _scene_of(sample, scene_ix, tables) -> int:
    s = scene_ix.get(sample["scene_token"])
    if s is None:
        raise DataError(tables.path("sample"), f"sample[{sample['token']}].scene_token", "unknown scene token")
    return s


def _annotations(tables: NuScenesTables, samples, sample_ix) -> dict:
    """Annotation columns in table order, with the devkit's velocity estimate and category names."""
    path = tables.path("sample_annotation")
    recs = tables.table("sample_annotation")
    ann_ix = tables.index("sample_annotation")
    categories = {r["token"]: r["name"] for r in tables.table("category")}
    attributes = {r["token"]: r["name"] for r in tables.table("attribute")}
    visibility = {r["token"]: r["level"] for r in tables.table("visibility")} if tables.path("visibility").is_file() else {}
    ts = np.array([r["timestamp"] for r in samples], np.int64)
    out = {k: [] for k in ("tokens", "instance", "category", "attribute", "visibility", "translation", "size",
                           "rotation", "velocity", "num_lidar", "num_radar")}
    sample_ids = []
    for r in recs:
        tok = r["token"]
        s = sample_ix.get(r["sample_token"])
        if s is None:
            raise DataError(path, f"sample_annotation[{tok}].sample_token", f"unknown sample token {r['sample_token']!r}")
        inst = tables.get("instance", r["instance_token"])
        if inst["category_token"] not in categories:
            raise DataError(tables.path("instance"), f"instance[{inst['token']}].category_token", "unknown category token")
        attrs = r["attribute_tokens"]
        if len(attrs) > 1:
            raise DataError(path, f"sample_annotation[{tok}].attribute_tokens", "more than one attribute (the devkit refuses these)")
        for a in attrs:
            if a not in attributes:
                raise DataError(path, f"sample_annotation[{tok}].attribute_tokens", f"unknown attribute token {a!r}")
        sample_ids.append(s)
        out["tokens"].append(tok)
        out["instance"].append(r["instance_token"])
        out["category"].append(categories[inst["category_token"]])
        out["attribute"].append(attributes[attrs[0]] if attrs else "")
        out["visibility"].append(visibility.get(r["visibility_token"], ""))
        out["translation"].append(r["translation"])
        out["size"].append(r["size"])
        out["rotation"].append(r["rotation"])
        out["velocity"].append(_velocity(r, recs, ann_ix, sample_ix, ts, path))
        out["num_lidar"].append(r["num_lidar_pts"])
        out["num_radar"].append(r["num_radar_pts"])
    out["sample_ids"] = np.array(sample_ids, np.int64)
    return out


def _velocity(cur, recs, ann_ix, sample_ix, ts, path) -> list[float]:
    """The devkit's ``box_velocity``: centred difference over prev/next, nan beyond 1.5 s (3 s centred)."""
    has_prev, has_next = cur["prev"] != "", cur["next"] != ""
    if not has_prev and not has_next:
        return [np.nan] * 3

    def neighbour(tok, fld):
        if tok not in ann_ix:
            raise DataError(path, f"sample_annotation[{cur['token']}].{fld}", f"unknown sample_annotation token {tok!r}")
        return recs[ann_ix[tok]]

    first = neighbour(cur["prev"], "prev") if has_prev else cur
    last = neighbour(cur["next"], "next") if has_next else cur
    pos_diff = np.array(last["translation"]) - np.array(first["translation"])
    time_diff = 1e-6 * ts[sample_ix[last["sample_token"]]] - 1e-6 * ts[sample_ix[first["sample_token"]]]
    max_diff = MAX_VELOCITY_TIME_DIFF * (2 if has_prev and has_next else 1)
    if time_diff > max_diff:
        return [np.nan] * 3
    return list(pos_diff / time_diff)


def _cache_key(tables: NuScenesTables) -> str:
    return json.dumps([INDEX_FORMAT, str(tables.dataroot.resolve()), tables.version, tables.fingerprint()])


def cache_file(tables: NuScenesTables, cache_dir: str | Path | None) -> Path:
    root = Path(cache_dir or os.environ.get("LIDARPAINT_CACHE") or Path.home() / ".cache" / "lidarpaint")
    key = _cache_key(tables)
    return root / f"index-{tables.version}-{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"


def _cached_fields() -> tuple[list[str], list[str]]:
    """(string-list fields, array fields) of DatasetIndex; dataroot and version live in the key."""
    names = [f.name for f in dataclasses.fields(DatasetIndex) if f.name not in ("dataroot", "version", "sample_lookup")]
    strings = [n for n in names if DatasetIndex.__dataclass_fields__[n].type == "list[str]"]
    return strings, [n for n in names if n not in strings]


def _encode_text(text: str) -> np.ndarray:
    return np.frombuffer(text.encode("utf-8"), np.uint8)


def save_cache(index: DatasetIndex, key: str, path: Path) -> None:
    """Write the index as a pickle-free ``.npz`` (module docstring), atomically."""
    strings, arrays = _cached_fields()
    payload = {"key": _encode_text(key)}
    for name in strings:
        items = getattr(index, name)
        if any("\0" in t for t in items):
            raise ValueError(f"{name} holds a NUL character; the index is not cached")
        payload[f"str_{name}"] = _encode_text("\0".join(items))
        payload[f"len_{name}"] = np.array(len(items), np.int64)
    payload.update({f"arr_{name}": np.asarray(getattr(index, name)) for name in arrays})
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **payload)


def read_cache(path: Path, key: str, tables: NuScenesTables) -> DatasetIndex | None:
    """The cached index, or None when the file is not a cache of these tables (it is then rebuilt)."""
    strings, arrays = _cached_fields()
    try:
        with np.load(path, allow_pickle=False) as z:
            if z["key"].tobytes().decode("utf-8") != key:
                return None
            values = {name: z[f"arr_{name}"] for name in arrays}
            for name in strings:
                n = int(z[f"len_{name}"])
                text = z[f"str_{name}"].tobytes().decode("utf-8")
                values[name] = text.split("\0") if n else []
                if len(values[name]) != n:
                    return None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError):
        return None  # not an npz of ours (or object arrays, which allow_pickle=False refuses): rebuild
    return DatasetIndex(dataroot=str(tables.dataroot), version=tables.version, **values)


def load_index(tables: NuScenesTables, cache_dir: str | Path | None = None, use_cache: bool = True) -> DatasetIndex:
    """The dataset index, from the cache when its key matches the tables, else built and cached."""
    path, key = cache_file(tables, cache_dir), _cache_key(tables)
    if use_cache and path.is_file():
        index = read_cache(path, key, tables)
        if index is not None:
            return index
    index = build_index(tables)
    if use_cache:
        try:
            save_cache(index, key, path)
        except (OSError, ValueError):
            pass  # a read-only cache dir (or an uncacheable name) costs speed, not correctness
    return index
