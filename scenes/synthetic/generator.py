"""The per-scene generator: run the LiDAR and the six cameras over a scene's timeline and write its
files and table records through ``NuScenesWriter`` (and its masks through ``MaskWriter``).

For each keyframe: the sweeps since the previous keyframe (each at its own time, objects moved), then
each camera at its own timestamp (the rig's offsets) with the ego and objects posed at that instant,
then the annotations (poses at the keyframe's LiDAR time) and the visible masks. The scene's records
come back as a JSON-able "part", which the dataset job merges with the other scenes' parts.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.classes import DETECTION_CLASSES
from scenes.geometry import intrinsic_to_4x4, invert_rigid, matrix_to_quaternion, quaternion_to_matrix
from scenes.masks import MaskWriter
from scenes.rig import Rig, nuscenes_rig
from scenes.schema import CAMERAS, LIDAR
from scenes.synthetic import groundtruth as gt
from scenes.synthetic.camera import Camera
from scenes.synthetic.config import WorldConfig
from scenes.synthetic.lidar import Lidar
from scenes.synthetic.mesh import RayWorld
from scenes.synthetic.world import (SceneWorld, build_world, dynamic_mesh, scene_rng, shadows_at, static_mesh,
                                    static_shadows)
from scenes.writer import NuScenesWriter

SURFACE_SAMPLES = 48


def namespace(cfg: WorldConfig, seed: int) -> str:
    return f"synthetic-{cfg.name}-{seed}"


def register_sensors(w: NuScenesWriter, rig: Rig) -> tuple[str, dict[str, str]]:
    lidar_cs = w.add_calibrated_sensor(w.add_sensor(LIDAR, "lidar"), rig.lidar_translation, rig.lidar_rotation)
    cams = {}
    for name in CAMERAS:
        c = rig.cameras[name]
        cams[name] = w.add_calibrated_sensor(w.add_sensor(name, "camera"), c.translation, c.rotation, c.intrinsic)
    return lidar_cs, cams


def _pose_record(w: NuScenesWriter, t_us: int, ego2global: np.ndarray, key: str) -> tuple[str, np.ndarray]:
    """Write an ego pose and return its token and the 4x4 exactly as a reader will rebuild it from JSON."""
    q = matrix_to_quaternion(ego2global[:3, :3])
    tok = w.add_ego_pose(t_us, ego2global[:3, 3], q, key=key)
    rec = w.record("ego_pose", tok)
    m = np.eye(4)
    m[:3, :3] = quaternion_to_matrix(np.array(rec["rotation"]))
    m[:3, 3] = rec["translation"]
    return tok, m


@dataclass
class KeyframeDebug:
    """In-memory extras for tests and the preview: the keyframe sweep, its point owners, the renders."""
    sample_token: str
    points: np.ndarray
    owner: np.ndarray
    renders: dict = field(default_factory=dict)      # camera -> Render
    cam_tokens: dict = field(default_factory=dict)   # camera -> sample_data token
    ann_owner: dict = field(default_factory=dict)    # sample_annotation token -> object index


def generate_scene(cfg: WorldConfig, seed: int, index: int, dataroot: str | Path, version: str,
                   debug: bool = False) -> dict:
    """Generate scene ``index``; writes its point clouds and images under ``dataroot`` and returns its part:
    ``{"name", "tables", "masks": {"images", "annotations"}, "stats"}`` (plus ``"debug"`` when asked)."""
    t_start, cpu_start = time.perf_counter(), time.process_time()
    rig = nuscenes_rig(cfg.camera.width, cfg.camera.height)
    world = build_world(cfg, seed, index, rig)
    w = NuScenesWriter(dataroot, version, namespace(cfg, seed))
    lidar_cs, cam_cs = register_sensors(w, rig)
    log = w.add_log(f"{world.name}-log", "synthetic-ego", "2026-01-01", "synthetic-city")
    w.add_map(f"maps/{world.name}.png", [log], mask=_drivable_mask(world))
    scene_tok = w.add_scene(world.name, log, f"synthetic {cfg.name} scene, seed {seed}")
    lidar, cams = Lidar(cfg.lidar), {c: Camera(rig.cameras[c], cfg.camera) for c in CAMERAS}
    static = static_mesh(world)
    shadow_map = static_shadows(world)
    masks = MaskWriter()
    rng_l, rng_c = scene_rng(seed, index, "lidar"), scene_rng(seed, index, "camera")
    rng_v = scene_rng(seed, index, "visibility")
    local_samples = [gt.sample_points(o.model.vertices, o.model.triangles,
                                      *gt.surface_samples(o.model.vertices, o.model.triangles, SURFACE_SAMPLES, rng_v))
                     for o in world.objects]
    instances: dict[int, str] = {}
    stats = {"class_annotations": [0] * len(DETECTION_CLASSES), "keyframe_points": [], "keyframe_returns": []}
    debug_out = []
    tl = world.timeline
    for k, t_key in enumerate(tl.key_us):
        sample = w.add_sample(scene_tok, t_key)
        key_pts = key_owner = None
        key_pose = None
        for t_sw in tl.sweeps_us[k]:
            t = tl.seconds(t_sw)
            rays = RayWorld(static, dynamic_mesh(world, t))
            pose_tok, e2g = _pose_record(w, t_sw, world.ego2global(t_sw), f"{world.name}-{LIDAR}")
            pts, owner = lidar.scan(rays, e2g @ rig.lidar2ego, rng_l)
            is_key = t_sw == t_key
            fname = f"{'samples' if is_key else 'sweeps'}/{LIDAR}/{world.name}__{LIDAR}__{t_sw}.pcd.bin"
            w.write_points(fname, pts)
            w.add_sample_data(sample, pose_tok, lidar_cs, t_sw, fname, is_key_frame=is_key)
            if is_key:
                key_pts, key_owner, key_pose = pts, owner, e2g
        lidar2global = key_pose @ rig.lidar2ego
        global2lidar = invert_rigid(lidar2global)
        ego_xy = key_pose[:2, 3]
        in_range = {i for i, o in enumerate(world.objects)
                    if np.linalg.norm(o.traj.pose(tl.seconds(t_key))[0][:2] - ego_xy) <= cfg.scene.annotation_range_m}
        renders, cam_tokens, vis = {}, {}, np.zeros((len(world.objects), 2), np.int64)
        for name in CAMERAS:
            t_cam = t_key + tl.cam_offsets_us[name]
            t = tl.seconds(t_cam)
            rays = RayWorld(static, dynamic_mesh(world, t))
            pose_tok, e2g = _pose_record(w, t_cam, world.ego2global(t_cam), f"{world.name}-{name}")
            cam2world = e2g @ rig.cameras[name].sensor2ego
            r = cams[name].render(rays, cam2world, world.light, world.layout.ground, rng_c,
                                  shadows_at(world, shadow_map, t))
            fname = f"samples/{name}/{world.name}__{name}__{t_cam}.jpg"
            w.write_file(fname, cams[name].encode_jpeg(r.image))
            cam_tokens[name] = w.add_sample_data(sample, pose_tok, cam_cs[name], t_cam, fname, True,
                                                 cfg.camera.width, cfg.camera.height)
            renders[name] = r
            owners = sorted(in_range)
            world2img = intrinsic_to_4x4(rig.cameras[name].intrinsic) @ invert_rigid(cam2world)
            pts_w = [gt.object_world_points(world.objects[i], t, local_samples[i], None) for i in owners]
            vis[owners] += gt.visible_counts(rays, owners, pts_w, cam2world[:3, 3], world2img,
                                             cfg.camera.width, cfg.camera.height)
        ann_tokens = _annotate(w, world, sample, t_key, sorted(in_range), global2lidar, key_pts, vis, instances, stats)
        for name in CAMERAS:
            image_id = masks.add_image(cam_tokens[name], w.record("sample_data", cam_tokens[name])["filename"],
                                       cfg.camera.width, cfg.camera.height)
            for i, m in gt.instance_masks(renders[name].owner, ann_tokens):
                masks.add_mask(image_id, m, world.objects[i].model.label, ann_tokens[i], instances[i])
        stats["keyframe_points"].append(int(len(key_pts)))
        far = (np.abs(key_pts[:, 0]) >= 1.0) | (np.abs(key_pts[:, 1]) >= 1.0)
        stats["keyframe_returns"].append(int(far.sum()))
        if debug:
            debug_out.append(KeyframeDebug(sample, key_pts, key_owner, renders, cam_tokens,
                                           {tok: i for i, tok in ann_tokens.items()}))
    stats["seconds"] = time.perf_counter() - t_start
    stats["cpu_seconds"] = time.process_time() - cpu_start
    part = {"name": world.name, "tables": w.tables, "masks": {"images": masks.images, "annotations": masks.annotations},
            "stats": stats}
    if debug:
        part["debug"] = debug_out
        part["world"] = world
    return part


def _annotate(w: NuScenesWriter, world: SceneWorld, sample: str, t_key: int, owners: list[int],
              global2lidar: np.ndarray, key_pts: np.ndarray, vis: np.ndarray, instances: dict, stats: dict) -> dict:
    """Write the keyframe's sample_annotations; returns {object index: annotation token}."""
    t = world.timeline.seconds(t_key)
    poses = [world.objects[i].traj.pose(t) for i in owners]
    centers_g = np.array([p for p, _ in poses]).reshape(-1, 3)
    yaws_g = np.array([y for _, y in poses])
    sizes = np.array([world.objects[i].model.size for i in owners]).reshape(-1, 3)
    quats = np.array([[np.cos(y / 2), 0.0, 0.0, np.sin(y / 2)] for y in yaws_g]).reshape(-1, 4)
    # the boxes in the keyframe LiDAR frame, rebuilt from the values as they will be read back
    rot_l = global2lidar[:3, :3] @ quaternion_to_matrix(quats)
    centers_l = centers_g @ global2lidar[:3, :3].T + global2lidar[:3, 3]
    counts = gt.count_points(key_pts, centers_l, sizes, np.arctan2(rot_l[:, 1, 0], rot_l[:, 0, 0]))
    out = {}
    for j, i in enumerate(owners):
        o = world.objects[i]
        m = o.model
        if i not in instances:
            instances[i] = w.add_instance(m.category, f"{world.name}-obj-{i}")
        seen = vis[i, 1]
        frac = vis[i, 0] / seen if seen else 0.0
        out[i] = w.add_sample_annotation(sample, instances[i], centers_g[j], m.size, quats[j], int(counts[j]),
                                         visibility=gt.visibility_token(frac),
                                         attributes=gt.attributes(m.kind, o.mode, o.traj.speed(t), m.rider))
        stats["class_annotations"][m.label] += 1
    return out


def _drivable_mask(world: SceneWorld):
    """A 1 px/m drivable-area image for the scene's map record."""
    import cv2
    from scenes.synthetic.materials import MAT
    g = world.layout.ground.mat
    road = np.isin(g, [MAT["asphalt"], MAT["lane_paint"], MAT["lane_yellow"]]).astype(np.uint8) * 255
    return cv2.resize(road, (max(1, g.shape[1] // 10), max(1, g.shape[0] // 10)), interpolation=cv2.INTER_AREA)
