"""One scene's world before any sensor sees it: timeline, roads, the ego's drive, traffic, lighting, and
the meshes (static once per scene, dynamic per timestamp) the sensors raycast.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.geometry import transform_matrix
from scenes.rig import Rig, nuscenes_rig
from scenes.synthetic.config import WorldConfig
from scenes.synthetic.layout import Layout, make_layout, sidewalk_mesh
from scenes.synthetic.materials import MAT
from scenes.synthetic.mesh import MeshAccumulator, SceneMesh, _unit, posed_vertices, rot_xyz
from scenes.synthetic.shading import Lighting
from scenes.synthetic.shadows import ShadowMap
from scenes.synthetic.placement import SceneObject, StaticItem
from scenes.synthetic.traffic import populate
from scenes.synthetic.trajectories import Trajectory, road_trajectory, speed_profile, time_grid

KEYFRAME_US = 500_000
STRIDE_M = 1.4  # walking gait: one full leg cycle per 1.4 m


def scene_rng(seed: int, index: int, stream: str) -> np.random.Generator:
    """Independent, reproducible streams per (seed, scene, purpose), whatever the worker layout."""
    key = [int(seed), int(index)] + [ord(c) for c in stream]
    return np.random.default_rng(np.random.SeedSequence(key))


@dataclass
class Timeline:
    t0_us: int
    key_us: list[int]                 # keyframe (LiDAR) timestamps
    sweeps_us: list[list[int]]        # per keyframe, its sweeps oldest first, the keyframe last
    cam_offsets_us: dict[str, int]

    def seconds(self, t_us: int) -> float:
        return (t_us - self.t0_us) * 1e-6


def make_timeline(cfg: WorldConfig, index: int, rig: Rig) -> Timeline:
    t0 = 1_600_000_000_000_000 + index * 1_000_000_000
    step = KEYFRAME_US // cfg.scene.sweeps_per_keyframe
    keys = [t0 + k * KEYFRAME_US for k in range(cfg.scene.keyframes)]
    sweeps = []
    for k, tk in enumerate(keys):
        n = cfg.scene.sweeps_per_keyframe if (k > 0 or cfg.scene.sweeps_before_first) else 1
        sweeps.append([tk - j * step for j in range(n - 1, -1, -1)])
    return Timeline(t0, keys, sweeps, {c: cal.time_offset_us for c, cal in rig.cameras.items()})


@dataclass
class SceneWorld:
    name: str
    index: int
    timeline: Timeline
    times: np.ndarray
    layout: Layout
    ego: Trajectory
    ego_wobble: np.ndarray            # phases of the ego's pitch / roll oscillation
    objects: list[SceneObject]
    statics: list[StaticItem]
    light: Lighting

    def ego2global(self, t_us: int) -> np.ndarray:
        t = self.timeline.seconds(t_us)
        pos, yaw = self.ego.pose(t)
        pitch = 0.004 * np.sin(2 * np.pi * t / 1.7 + self.ego_wobble[0])
        roll = 0.003 * np.sin(2 * np.pi * t / 2.3 + self.ego_wobble[1])
        return transform_matrix([pos[0], pos[1], 0.0], rot_xyz(roll, pitch, yaw))


def scene_name(cfg: WorldConfig, index: int) -> str:
    return f"{cfg.name}-scene-{index:04d}"


def build_world(cfg: WorldConfig, seed: int, index: int, rig: Rig | None = None) -> SceneWorld:
    """Sample everything about scene ``index`` that does not depend on the sensors."""
    rig = rig or nuscenes_rig(cfg.camera.width, cfg.camera.height)
    tl = make_timeline(cfg, index, rig)
    t_first = min(tl.seconds(tl.sweeps_us[0][0]), min(tl.cam_offsets_us.values()) * 1e-6) - 0.05
    times = time_grid(t_first, tl.seconds(tl.key_us[-1]) + 0.05)
    rng = scene_rng(seed, index, "world")
    sc = cfg.scene
    ego_dist = speed_profile(rng, times, sc.ego_speed_min, sc.ego_speed_max, sc.ego_stop_prob)
    s0 = 150.0
    intersection = bool(rng.random() < sc.intersection_prob)
    layout = make_layout(rng, s0 + ego_dist[-1] + 160.0, (s0, s0 + ego_dist[-1]), intersection)
    main = layout.roads[0]
    k_ego = int(rng.integers(main.lanes))
    ego = road_trajectory(main, layout.ground, times, s0, ego_dist, main.lane_offset(k_ego, True), True, 0.0)
    ego.z[:] = 0.0
    zone = bool(rng.random() < cfg.traffic.construction_zone_prob)
    objects, statics = populate(scene_rng(seed, index, "traffic"), cfg.traffic, layout, times, ego,
                                (s0, s0 + ego_dist[-1]), (0, True, k_ego), ego_dist, zone)
    light = Lighting.sample(scene_rng(seed, index, "light"))
    return SceneWorld(scene_name(cfg, index), index, tl, times, layout, ego, rng.uniform(0, 2 * np.pi, 2),
                      objects, statics, light)


def _box_mesh(acc: MeshAccumulator, center, yaw, size_wlh, material: int, color, seed: int) -> None:
    v, f = _unit("box", 4)
    w, l, h = size_wlh
    frame = acc.add_frame(center, yaw, size_wlh, [color], seed)
    acc.add(v * [l, w, h], f, np.full(len(f), material, np.int16), center, yaw, -1, frame)


def static_mesh(world: SceneWorld) -> SceneMesh:
    """Ground, sidewalks, buildings, trees, distractors and every annotated object that never moves."""
    acc = MeshAccumulator()
    f0 = acc.add_frame((0.0, 0.0, 0.0), 0.0, (1.0, 1.0, 1.0))
    g = world.layout.ground
    x0, y0 = g.x0 - 200, g.y0 - 200
    x1, y1 = g.x0 + g.mat.shape[1] * g.res + 200, g.y0 + g.mat.shape[0] * g.res + 200
    quad = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], np.float64)
    acc.add(quad, np.array([[0, 1, 2], [0, 2, 3]]), np.full(2, MAT["ground"], np.int16), (0, 0, 0), 0.0, -1, f0)
    sidewalk_mesh(world.layout.roads, g, acc, f0)
    for b in world.layout.buildings:
        _box_mesh(acc, (b.center[0], b.center[1], b.size[2] / 2), b.yaw, b.size, MAT["facade"], b.color, b.seed)
    for k, it in enumerate(world.statics):
        fr = acc.add_frame((it.xy[0], it.xy[1], it.z), it.yaw, it.model.size, it.model.colors, 7919 * k + 1)
        acc.add(it.model.vertices, it.model.triangles, it.model.materials, (it.xy[0], it.xy[1], it.z), it.yaw, -1, fr)
    t_ref = world.times[0]
    for i, o in enumerate(world.objects):
        if not o.dynamic:
            _place(acc, i, o, t_ref)
    return acc.build()


def _place(acc: MeshAccumulator, i: int, o: SceneObject, t: float) -> None:
    pos, yaw = o.traj.pose(t)
    gait = 2 * np.pi * o.traj.distance(t) / STRIDE_M if o.model.swings else None
    v = posed_vertices(o.model.vertices, o.model.swings, gait)
    fr = acc.add_frame(pos, yaw, o.model.size, o.model.colors, 104729 * i + 7)
    acc.add(v, o.model.triangles, o.model.materials, pos, yaw, i, fr)


def static_shadows(world: SceneWorld) -> ShadowMap:
    """The shadow raster of everything that never moves (drawn once per scene)."""
    g = world.layout.ground
    sm = ShadowMap(g.x0, g.y0, g.mat.shape[1] * g.res, g.mat.shape[0] * g.res, world.light.sun)
    for b in world.layout.buildings:
        sm.draw(sm.static, "building", (b.center[0], b.center[1], b.size[2] / 2), b.yaw, b.size)
    for it in world.statics:
        sm.draw(sm.static, it.kind, (it.xy[0], it.xy[1], it.z), it.yaw, it.model.size)
    for o in world.objects:
        if not o.dynamic:
            pos, yaw = o.traj.pose(world.times[0])
            sm.draw(sm.static, o.model.kind, pos, yaw, o.model.size)
    return sm


def shadows_at(world: SceneWorld, sm: ShadowMap, t: float) -> tuple[ShadowMap, np.ndarray]:
    """The static shadows plus those of the moving objects at time ``t``."""
    img = sm.static.copy()
    for o in world.objects:
        if o.dynamic:
            pos, yaw = o.traj.pose(t)
            sm.draw(img, o.model.kind, pos, yaw, o.model.size)
    return sm, img


def dynamic_mesh(world: SceneWorld, t: float) -> SceneMesh:
    """The moving objects (and walking pedestrians) posed at time ``t`` (seconds from the scene start)."""
    acc = MeshAccumulator()
    for i, o in enumerate(world.objects):
        if o.dynamic:
            _place(acc, i, o, t)
    return acc.build()
