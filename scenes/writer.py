"""``NuScenesWriter``: build a dataset in the official nuScenes schema (for the synthetic world and fixtures).

Records are linked as the devkit expects (sample/sample_data/sample_annotation prev-next chains, scene
and instance first/last pointers and counts), tokens are deterministic 32-hex digests of their keys so
that the same inputs give byte-identical tables, and every file is written atomically.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from scenes.classes import NUSCENES_ATTRIBUTES, NUSCENES_CATEGORIES
from scenes.errors import DataError
from scenes.fileio import atomic_write_bytes, atomic_write_json, resolve_under, save_points
from scenes.schema import TABLES, check_record

VISIBILITY_LEVELS = (("1", "v0-40", "visibility of whole object is between 0 and 40%"),
                     ("2", "v40-60", "visibility of whole object is between 40 and 60%"),
                     ("3", "v60-80", "visibility of whole object is between 60 and 80%"),
                     ("4", "v80-100", "visibility of whole object is between 80 and 100%"))


def make_token(*parts: Any) -> str:
    """A deterministic nuScenes-style token (32 hex digits) from its key parts."""
    return hashlib.md5("\x1f".join(map(str, parts)).encode()).hexdigest()


def _floats(v: Iterable[float]) -> list[float]:
    return [float(x) for x in v]


class NuScenesWriter:
    """Accumulates records in memory; ``write()`` puts every table under ``dataroot/version``."""

    def __init__(self, dataroot: str | Path, version: str, namespace: str = ""):
        self.dataroot = Path(dataroot)
        self.version = version
        self.ns = namespace or version
        self.tables: dict[str, list[dict]] = {t: [] for t in TABLES}
        self._by_token: dict[str, dict[str, dict]] = {t: {} for t in TABLES}
        self._last_sd: dict[tuple[str, str], str] = {}
        self._last_ann: dict[str, str] = {}
        self._last_sample: dict[str, str] = {}
        self.category_tokens = {c: self._add("category", make_token(self.ns, "category", c),
                                             name=c, description=c) for c in NUSCENES_CATEGORIES}
        self.attribute_tokens = {a: self._add("attribute", make_token(self.ns, "attribute", a),
                                              name=a, description=a) for a in NUSCENES_ATTRIBUTES}
        self.visibility_tokens = {tok: self._add("visibility", tok, level=lvl, description=d)
                                  for tok, lvl, d in VISIBILITY_LEVELS}

    def _add(self, table: str, token: str, **fields) -> str:
        if token in self._by_token[table]:
            raise DataError(None, f"{table}.token", f"duplicate token {token!r}")
        rec = {"token": token, **fields}
        self.tables[table].append(rec)
        self._by_token[table][token] = rec
        return token

    def record(self, table: str, token: str) -> dict:
        return self._by_token[table][token]

    # ------------------------------------------------------------------------------ static tables
    def add_sensor(self, channel: str, modality: str) -> str:
        return self._add("sensor", make_token(self.ns, "sensor", channel), channel=channel, modality=modality)

    def add_calibrated_sensor(self, sensor_token: str, translation, rotation, intrinsic=None, key: str = "") -> str:
        k = [] if intrinsic is None else [_floats(r) for r in np.asarray(intrinsic, np.float64)]
        return self._add("calibrated_sensor", make_token(self.ns, "calib", sensor_token, key),
                         sensor_token=sensor_token, translation=_floats(translation), rotation=_floats(rotation),
                         camera_intrinsic=k)

    def add_log(self, logfile: str, vehicle: str, date_captured: str, location: str) -> str:
        return self._add("log", make_token(self.ns, "log", logfile), logfile=logfile, vehicle=vehicle,
                         date_captured=date_captured, location=location)

    def add_map(self, filename: str, log_tokens: Sequence[str], category: str = "semantic_prior",
                mask: np.ndarray | None = None) -> str:
        """A map record; the devkit opens its mask image at load time, so the PNG is written too.

        ``mask`` is a uint8 drivable-area image (0 / 255); a small empty one when not given.
        """
        import cv2
        img = np.zeros((16, 16), np.uint8) if mask is None else np.asarray(mask, np.uint8)
        self.write_file(filename, cv2.imencode(".png", img)[1].tobytes())
        return self._add("map", make_token(self.ns, "map", filename), log_tokens=list(log_tokens),
                         category=category, filename=filename)

    # ------------------------------------------------------------------------------ scenes and samples
    def add_scene(self, name: str, log_token: str, description: str = "") -> str:
        return self._add("scene", make_token(self.ns, "scene", name), log_token=log_token, nbr_samples=0,
                         first_sample_token="", last_sample_token="", name=name, description=description)

    def add_sample(self, scene_token: str, timestamp: int) -> str:
        """A keyframe appended to its scene (samples must come in time order within a scene)."""
        scene = self.record("scene", scene_token)
        tok = self._add("sample", make_token(self.ns, "sample", scene_token, timestamp), timestamp=int(timestamp),
                        prev=self._last_sample.get(scene_token, ""), next="", scene_token=scene_token)
        if scene_token in self._last_sample:
            prev = self.record("sample", self._last_sample[scene_token])
            if prev["timestamp"] >= timestamp:
                raise DataError(None, "sample.timestamp", f"samples of scene {scene['name']} must be added in time order")
            prev["next"] = tok
        else:
            scene["first_sample_token"] = tok
        scene["last_sample_token"] = tok
        scene["nbr_samples"] += 1
        self._last_sample[scene_token] = tok
        return tok

    def add_ego_pose(self, timestamp: int, translation, rotation, key: str = "") -> str:
        return self._add("ego_pose", make_token(self.ns, "ego_pose", timestamp, key), timestamp=int(timestamp),
                         rotation=_floats(rotation), translation=_floats(translation))

    def add_sample_data(self, sample_token: str, ego_pose_token: str, calibrated_sensor_token: str, timestamp: int,
                        filename: str, is_key_frame: bool, width: int = 0, height: int = 0) -> str:
        """A sensor reading, chained per (scene, sensor) in the order they are added."""
        sensor = self.record("calibrated_sensor", calibrated_sensor_token)["sensor_token"]
        scene = self.record("sample", sample_token)["scene_token"]
        chain = (scene, sensor)
        prev = self._last_sd.get(chain, "")
        tok = self._add("sample_data", make_token(self.ns, "sd", sensor, timestamp, filename),
                        sample_token=sample_token, ego_pose_token=ego_pose_token,
                        calibrated_sensor_token=calibrated_sensor_token, timestamp=int(timestamp),
                        fileformat=Path(filename).suffix.lstrip(".") if not filename.endswith(".pcd.bin") else "pcd",
                        is_key_frame=bool(is_key_frame), height=int(height), width=int(width), filename=filename,
                        prev=prev, next="")
        if prev:
            self.record("sample_data", prev)["next"] = tok
        self._last_sd[chain] = tok
        return tok

    def add_instance(self, category: str, key: str) -> str:
        if category not in self.category_tokens:
            raise DataError(None, "instance.category", f"unknown nuScenes category {category!r}")
        return self._add("instance", make_token(self.ns, "instance", key), category_token=self.category_tokens[category],
                         nbr_annotations=0, first_annotation_token="", last_annotation_token="")

    def add_sample_annotation(self, sample_token: str, instance_token: str, translation, size_wlh, rotation,
                              num_lidar_pts: int, num_radar_pts: int = 0, visibility: str = "4",
                              attributes: Sequence[str] = ()) -> str:
        """A 3D box (global frame), chained per instance in the order added."""
        inst = self.record("instance", instance_token)
        prev = self._last_ann.get(instance_token, "")
        tok = self._add("sample_annotation", make_token(self.ns, "ann", instance_token, sample_token),
                        sample_token=sample_token, instance_token=instance_token, visibility_token=visibility,
                        attribute_tokens=[self.attribute_tokens[a] for a in attributes],
                        translation=_floats(translation), size=_floats(size_wlh), rotation=_floats(rotation),
                        prev=prev, next="", num_lidar_pts=int(num_lidar_pts), num_radar_pts=int(num_radar_pts))
        if prev:
            self.record("sample_annotation", prev)["next"] = tok
        else:
            inst["first_annotation_token"] = tok
        inst["last_annotation_token"] = tok
        inst["nbr_annotations"] += 1
        self._last_ann[instance_token] = tok
        return tok

    def merge(self, tables: dict[str, list[dict]], source: str | Path | None = None) -> None:
        """Add the records of another writer with the same namespace (e.g. one scene made by a worker
        process). Records whose token is already present must be identical (the shared category,
        sensor and calibration tables); a differing one is a conflict. Chains are not re-linked: each
        part must hold whole scenes."""
        for name, records in tables.items():
            if name not in self.tables:
                raise DataError(source, name, "unknown table")
            for r in records:
                have = self._by_token[name].get(r.get("token"))
                if have is None:
                    check_record(name, r, str(source or "<merge>"))
                    self.tables[name].append(r)
                    self._by_token[name][r["token"]] = r
                elif have != r:
                    raise DataError(source, f"{name}[{r['token']}]", "conflicts with a record already merged")

    # ------------------------------------------------------------------------------ files
    def write_points(self, filename: str, points: np.ndarray) -> None:
        save_points(resolve_under(self.dataroot, filename, "filename"), points)

    def write_file(self, filename: str, data: bytes) -> None:
        atomic_write_bytes(resolve_under(self.dataroot, filename, "filename"), data)

    def write(self, splits: dict[str, list[str]] | None = None) -> Path:
        """Validate every record and write all tables (and ``splits.json`` if given). Returns the table dir."""
        root = self.dataroot / self.version
        if not self.tables["map"]:
            raise DataError(root, "map", "the devkit needs at least one map record (add_map)")
        for name, records in self.tables.items():
            for r in records:
                check_record(name, r, f"<writer>/{name}.json")
        for name, records in self.tables.items():
            atomic_write_json(root / f"{name}.json", records)
        if splits is not None:
            atomic_write_json(root / "splits.json", {k: list(v) for k, v in splits.items()})
        return root
