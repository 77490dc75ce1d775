"""A small, fully linked dataset in the nuScenes schema, for tests and for trying a pipeline quickly.

Random but reproducible: a moving, slightly pitching ego with the real rig; keyframes at 2 Hz with LiDAR
sweeps at 20 Hz between them; six keyframe camera images with the real rig's timestamp offsets;
instances of detection and non-detection categories (a bicycle rack, an animal) with attributes, some
seen once (no velocity) and some with a gap longer than the devkit's velocity window.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scenes.classes import CATEGORY_TO_DETECTION
from scenes.geometry import matrix_to_quaternion, rotz, yaw_to_quaternion
from scenes.rig import nuscenes_rig
from scenes.schema import CAMERAS, LIDAR
from scenes.writer import NuScenesWriter

FIXTURE_CATEGORIES = sorted(CATEGORY_TO_DETECTION) + ["animal", "static_object.bicycle_rack"]


def _attribute_for(category: str, rng) -> list[str]:
    if category.startswith("vehicle.bicycle") or category.startswith("vehicle.motorcycle"):
        return [rng.choice(["cycle.with_rider", "cycle.without_rider"])]
    if category.startswith("vehicle"):
        return [rng.choice(["vehicle.moving", "vehicle.parked", "vehicle.stopped"])]
    if category.startswith("human"):
        return [rng.choice(["pedestrian.moving", "pedestrian.standing"])]
    return []


def write_fixture_dataset(root: str | Path, version: str = "v1.0-fixture", seed: int = 0, scenes: int = 2,
                          samples_per_scene: int = 3, sweeps_between: int = 9, points_per_sweep: int = 2000,
                          image_size: tuple[int, int] = (160, 90), objects: int = 12,
                          scene_names: list[str] | None = None) -> Path:
    """Write the fixture under ``root``; returns ``root``. Splits ``fixture_train``/``fixture_val``.

    ``scene_names`` (one per scene) lets a fixture stand in for real data under the official splits, e.g.
    a scene of ``mini_train`` and one of ``mini_val``. With ``objects=1`` only each scene's first keyframe
    has a box (the one object is seen once); with ``objects=0`` no keyframe has one.
    """
    if scene_names is not None and len(scene_names) != scenes:
        raise ValueError(f"scene_names needs {scenes} names, got {len(scene_names)}")
    rng = np.random.default_rng(seed)
    root = Path(root)
    w = NuScenesWriter(root, version)
    rig = nuscenes_rig(*image_size)
    lidar_sensor = w.add_sensor(LIDAR, "lidar")
    lidar_cs = w.add_calibrated_sensor(lidar_sensor, rig.lidar_translation, rig.lidar_rotation)
    cam_cs = {}
    for name in CAMERAS:
        c = rig.cameras[name]
        cam_cs[name] = w.add_calibrated_sensor(w.add_sensor(name, "camera"), c.translation, c.rotation, c.intrinsic)
    log = w.add_log("fixture-log", "fixture-car", "2026-01-01", "singapore-onenorth")
    w.add_map("maps/fixture.png", [log])
    names = []
    for s in range(scenes):
        name = scene_names[s] if scene_names is not None else f"fixture-{s:04d}"
        names.append(name)
        _write_scene(w, rng, name, log, lidar_cs, cam_cs, rig, samples_per_scene, sweeps_between,
                     points_per_sweep, image_size, objects, t0=1_600_000_000_000_000 + s * 100_000_000)
    half = max(1, scenes // 2)
    w.write(splits={"fixture_train": names[:half], "fixture_val": names[half:]})
    return root


def _ego_pose(t_s: float, origin: np.ndarray):
    yaw = 0.3 + 0.05 * t_s
    pos = origin + np.array([8.0 * t_s * np.cos(yaw), 8.0 * t_s * np.sin(yaw), 0.02 * np.sin(t_s)])
    pitch = 0.01 * np.sin(3 * t_s)
    r = rotz(yaw) @ np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    return pos, matrix_to_quaternion(r)


def _write_scene(w, rng, name, log, lidar_cs, cam_cs, rig, n_samples, sweeps_between, n_points, image_size,
                 n_objects, t0):
    scene = w.add_scene(name, log, "fixture scene")
    origin = rng.uniform(-500, 500, 3) * [1, 1, 0] + [0, 0, 0.0]
    step_us = 50_000
    categories = [FIXTURE_CATEGORIES[i % len(FIXTURE_CATEGORIES)] for i in rng.permutation(n_objects)]
    objs = [dict(cat=c, inst=w.add_instance(c, f"{name}-{i}"), p=origin + rng.uniform(-40, 40, 3) * [1, 1, 0.05],
                 v=rng.normal(0, 2, 3) * [1, 1, 0], yaw=rng.uniform(-np.pi, np.pi), attr=_attribute_for(c, rng),
                 size=rng.uniform(0.4, 5.0, 3), seen=rng.random(n_samples) > 0.2) for i, c in enumerate(categories)]
    if objs:
        objs[0]["seen"][:] = [k == 0 for k in range(n_samples)]  # seen once: nan velocity
    if n_samples >= 3 and len(objs) >= 2:
        objs[1]["seen"][:] = [k in (0, n_samples - 1) for k in range(n_samples)]
    sd_t = t0
    for k in range(n_samples):
        ts = t0 + k * (sweeps_between + 1) * step_us
        sample = w.add_sample(scene, ts)
        first = k == 0
        sweep_times = [ts] if first else [ts - j * step_us for j in range(sweeps_between, 0, -1)] + [ts]
        for t in sweep_times:
            pos, q = _ego_pose((t - t0) * 1e-6, origin)
            pose = w.add_ego_pose(t, pos, q, key=f"lidar-{name}")
            pts = _random_points(rng, n_points)
            fname = f"{'samples' if t == ts else 'sweeps'}/{LIDAR}/{name}__{LIDAR}__{t}.pcd.bin"
            w.write_points(fname, pts)
            w.add_sample_data(sample, pose, lidar_cs, t, fname, is_key_frame=t == ts)
            sd_t = t
        for cam in CAMERAS:
            t = ts + rig.cameras[cam].time_offset_us
            pos, q = _ego_pose((t - t0) * 1e-6, origin)
            pose = w.add_ego_pose(t, pos, q, key=f"{cam}-{name}")
            fname = f"samples/{cam}/{name}__{cam}__{t}.jpg"
            img = rng.integers(0, 255, (image_size[1], image_size[0], 3), dtype=np.uint8)
            w.write_file(fname, cv2.imencode(".jpg", img)[1].tobytes())
            w.add_sample_data(sample, pose, cam_cs[cam], t, fname, is_key_frame=True, width=image_size[0],
                              height=image_size[1])
        for o in objs:
            if not o["seen"][k]:
                continue
            tt = (ts - t0) * 1e-6
            w.add_sample_annotation(sample, o["inst"], o["p"] + o["v"] * tt, o["size"],
                                    yaw_to_quaternion(o["yaw"] + 0.1 * tt), num_lidar_pts=int(rng.integers(0, 50)),
                                    num_radar_pts=int(rng.integers(0, 3)), visibility=str(rng.integers(1, 5)),
                                    attributes=o["attr"])
    return sd_t


def _random_points(rng, n):
    pts = np.empty((n, 5), np.float32)
    pts[:, :3] = rng.uniform(-30, 30, (n, 3)) * [1, 1, 0.1]
    pts[: n // 20, :2] = rng.uniform(-0.9, 0.9, (n // 20, 2))  # inside the devkit's 1 m square
    pts[:, 3] = rng.integers(0, 255, n)
    pts[:, 4] = rng.integers(0, 32, n)
    return pts
