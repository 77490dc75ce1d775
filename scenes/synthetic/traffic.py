"""Traffic: which objects a scene holds, where, and how they move.

Class counts are drawn from the configured (tempered nuScenes) shares; each class is then placed the way
it appears on real streets: cars, trucks, buses and motorcycles drive in lanes (lane speeds shared, so a
lane never rear-ends itself; a lane may be a stopped queue), or park in the parking strips; trailers park
or are towed by a tractor truck; construction machines stand in a work zone fenced by barriers and cones;
cyclists ride the bike lanes, parked bicycles stand on the sidewalk; pedestrians walk or stand on
sidewalks or cross the road. Distractors and trees stand on sidewalks and verges. Every placement is
checked against everything placed before it over the whole time span (``CollisionWorld``).
"""
from __future__ import annotations

import numpy as np

from scenes.classes import DETECTION_CLASSES
from scenes.synthetic.catalogue import make_distractor, make_object
from scenes.synthetic.config import TrafficConfig
from scenes.synthetic.furniture import place_furniture
from scenes.synthetic.layout import Layout
from scenes.synthetic.placement import Placer, SceneObject, StaticItem
from scenes.synthetic.trajectories import Trajectory, polyline_trajectory, road_trajectory


def populate(rng: np.random.Generator, cfg: TrafficConfig, layout: Layout, times: np.ndarray,
             ego: Trajectory, ego_s: tuple[float, float], ego_lane: tuple[int, bool, int],
             ego_dist: np.ndarray, construction_zone: bool) -> tuple[list[SceneObject], list[StaticItem]]:
    pl = Placer(rng, layout, times, ego_s)
    pl.world.add(ego, 4.8, 2.0, 0.5)
    n = rng.poisson(cfg.objects_per_100m * pl.length / 100.0)
    counts = dict(zip(DETECTION_CLASSES, rng.multinomial(n, cfg.class_probabilities())))
    objects: list[SceneObject] = []
    statics: list[StaticItem] = []
    if construction_zone:
        _work_zone(pl, counts, objects, statics)
    place_furniture(pl, cfg, statics)
    lane_speed: dict = {ego_lane: None}
    for cls in ("bus", "trailer", "truck", "construction_vehicle", "car", "motorcycle"):
        while counts[cls] > 0:
            counts[cls] -= 1
            if _vehicle(pl, cls, cfg, objects, lane_speed, ego_dist) == "towed":
                counts["truck"] -= 1  # the tractor is one of the scene's trucks
    for _ in range(counts["bicycle"]):
        _bicycle(pl, objects)
    for _ in range(counts["pedestrian"]):
        _pedestrian(pl, cfg, objects)
    for cls in ("barrier", "traffic_cone"):
        left = counts[cls]
        while left > 0:
            left -= _roadside_group(pl, cls, min(left, int(rng.integers(2, 7))), objects)
    return objects, statics


def _work_zone(pl: Placer, counts, objects, statics) -> None:
    rng = pl.rng
    for _ in range(10):
        rd, ri, s0 = pl.road_s(pad=25)
        if not pl.near_crossing(ri, s0, 30):
            break
    else:
        return
    right = bool(rng.random() < 0.6)
    sg = -1 if right else 1
    length = rng.uniform(20, 40)
    edge = rd.lanes * rd.lane_w + 0.35
    ss = np.arange(s0, s0 + length, 2.6)
    nb = min(counts["barrier"], len(ss))
    for s in ss[:nb]:
        m = make_object(rng, "barrier")
        tr = pl.static(rd.point(s, sg * (edge + m.size[1] / 2)), float(rd.heading(s)) + np.pi / 2, m.size[2] / 2, m, 0.05)
        if tr is not None:
            objects.append(SceneObject(m, tr, "static"))
            counts["barrier"] -= 1
    nc = min(counts["traffic_cone"], 6)
    for k in range(nc):  # taper of cones ahead of the zone
        s = s0 - 2.5 * (k + 1)
        m = make_object(rng, "traffic_cone")
        tr = pl.static(rd.point(s, sg * (edge + 0.2 + 0.5 * k)), 0.0, m.size[2] / 2, m, 0.05)
        if tr is not None:
            objects.append(SceneObject(m, tr, "static"))
            counts["traffic_cone"] -= 1
    d_mid = sg * (rd.lanes * rd.lane_w + (rd.bike_w + rd.park_w + 0.35) / 2 + 0.2)
    for k in range(min(counts["construction_vehicle"], 2)):
        m = make_object(rng, "construction_vehicle")
        s = s0 + (0.3 + 0.45 * k) * length
        tr = pl.static(rd.point(s, d_mid), float(rd.heading(s)) + (np.pi if rng.random() < 0.5 else 0), m.size[2] / 2, m)
        if tr is not None:
            objects.append(SceneObject(m, tr, "parked"))
            counts["construction_vehicle"] -= 1
    if rng.random() < 0.6:
        m = make_distractor(rng, "container")
        s = s0 + 0.85 * length
        xy = rd.point(s, d_mid)
        if pl.static(xy, float(rd.heading(s)), m.size[2] / 2, m) is not None:
            statics.append(StaticItem(m, xy, float(rd.heading(s)), m.size[2] / 2, "container"))


def _vehicle(pl: Placer, cls: str, cfg: TrafficConfig, objects, lane_speed, ego_dist) -> str | None:
    """Place one vehicle; returns "towed" when a trailer came with its tractor truck."""
    rng, times = pl.rng, pl.times
    moving = rng.random() < (cfg.moving_vehicle_fraction if cls != "construction_vehicle" else 0.15)
    for _ in range(8):
        rd, ri, s = pl.road_s()
        if not moving:  # parked at the kerb (a bus at its stop is "stopped")
            if pl.near_crossing(ri, s, 8.0):
                continue
            m = make_object(rng, cls)
            right = bool(rng.random() < 0.5)
            d = rd.park_offset(right) + (0.15 if right else -0.15) * (m.size[0] > 2.3)
            yaw = float(rd.heading(s)) + (0.0 if right else np.pi)
            tr = pl.static(rd.point(s, d), yaw, m.size[2] / 2, m, 0.2)
            if tr is not None:
                objects.append(SceneObject(m, tr, "stopped" if cls == "bus" else "parked"))
                return None
            continue
        forward = bool(rng.random() < 0.5)
        k = int(rng.integers(rd.lanes)) if cls != "bus" else rd.lanes - 1
        lane = (ri, forward, k)
        if lane not in lane_speed:
            lane_speed[lane] = 0.0 if rng.random() < 0.12 else float(rng.uniform(4.0, 13.0))
        v = lane_speed[lane]
        dist = ego_dist if v is None else v * (times - times[0])
        span = dist[-1]
        s0 = s - (span * rng.uniform(0, 1) if forward else -span * rng.uniform(0, 1))
        rider = cls == "motorcycle"
        tow = cls == "trailer"
        m = make_object(rng, "truck" if tow else cls, rider=rider, tractor=tow)
        d = rd.lane_offset(k, forward)
        tr = road_trajectory(rd, pl.layout.ground, times, s0, dist, d, forward, m.size[2])
        group = len(objects) if tow else -1
        if not pl.world.free(tr, m.size[1], m.size[0], 0.6, group):
            continue
        if tow:  # the trailer follows its tractor, kingpin over the fifth wheel
            t_m = make_object(rng, "trailer")
            gap = m.size[1] / 2 + t_m.size[1] / 2 - 1.2
            t_tr = road_trajectory(rd, pl.layout.ground, times, s0 - gap if forward else s0 + gap, dist, d, forward,
                                   t_m.size[2])
            if not pl.world.free(t_tr, t_m.size[1], t_m.size[0], 0.6, group):
                continue
            pl.world.add(t_tr, t_m.size[1], t_m.size[0], 0.6, group)
        pl.world.add(tr, m.size[1], m.size[0], 0.6, group)
        mode = "moving" if dist[-1] > 0.5 else "stopped"
        objects.append(SceneObject(m, tr, mode, group))
        if tow:
            objects.append(SceneObject(t_m, t_tr, mode, group))
            return "towed"
        return None
    return None


def _bicycle(pl: Placer, objects) -> None:
    rng, times = pl.rng, pl.times
    riding = rng.random() < 0.35
    for _ in range(8):
        rd, ri, s = pl.road_s()
        right = bool(rng.random() < 0.5)
        m = make_object(rng, "bicycle", rider=riding)
        if riding:
            dist = rng.uniform(2.5, 6.0) * (times - times[0])
            s0 = s - dist[-1] * rng.uniform(0, 1) * (1 if right else -1)
            tr = road_trajectory(rd, pl.layout.ground, times, s0, dist, rd.bike_offset(right), right, m.size[2])
            if pl.world.try_add(tr, m.size[1], m.size[0], 0.3):
                objects.append(SceneObject(m, tr, "moving"))
                return
        else:
            if pl.near_crossing(ri, s, 5.0):
                continue
            xy = rd.point(s, rd.sidewalk_offset(right, rng.uniform(0.1, 0.3)))
            yaw = float(rd.heading(s)) + rng.choice([0, np.pi / 2, np.pi, -np.pi / 2]) + rng.normal(0, 0.1)
            z = float(pl.layout.ground.ground_z(xy[None])[0]) + m.size[2] / 2
            tr = pl.static(xy, yaw, z, m, 0.1)
            if tr is not None:
                objects.append(SceneObject(m, tr, "parked"))
                return


def _pedestrian(pl: Placer, cfg: TrafficConfig, objects) -> None:
    rng, times, ground = pl.rng, pl.times, pl.layout.ground
    u = rng.random()
    mode = "crossing" if u < cfg.crossing_pedestrian_fraction else ("walking" if u < 0.8 else "standing")
    for _ in range(12):
        rd, ri, s = pl.road_s()
        right = bool(rng.random() < 0.5)
        m = make_object(rng, "pedestrian", walking=mode != "standing")
        speed = rng.uniform(0.9, 1.7)
        if mode == "standing":
            xy = rd.point(s, rd.sidewalk_offset(right, rng.uniform(0.15, 0.85)))
            tr = pl.static(xy, float(rng.uniform(-np.pi, np.pi)), float(ground.ground_z(xy[None])[0]) + m.size[2] / 2, m, 0.1)
        else:
            if mode == "walking":
                fw = bool(rng.random() < 0.5)
                dist = speed * (times - times[0])
                s0 = s - dist[-1] * rng.uniform(0, 1) * (1 if fw else -1)
                tr = road_trajectory(rd, ground, times, s0, dist, rd.sidewalk_offset(right, rng.uniform(0.2, 0.8)), fw,
                                     m.size[2])
                tr.z = ground.ground_z(tr.xy) + m.size[2] / 2
            else:
                t_start = rng.uniform(times[0] - 5, times[-1] - 3)
                dist = np.clip(speed * (times - t_start), 0, None)
                a = rd.point(s, rd.sidewalk_offset(right, rng.uniform(0.2, 0.6)))
                b = rd.point(s + rng.normal(0, 1.5), rd.sidewalk_offset(not right, rng.uniform(0.2, 0.6)))
                tr = polyline_trajectory(np.stack([a, b]), ground, times, dist, m.size[2])
            tr = tr if pl.world.try_add(tr, m.size[1], m.size[0], 0.15) else None
        if tr is not None:
            objects.append(SceneObject(m, tr, mode))
            return


def _roadside_group(pl: Placer, cls: str, n: int, objects) -> int:
    """A row of barriers or a group of cones along a kerb; returns how many it used (>= 1, to progress)."""
    rng = pl.rng
    rd, ri, s = pl.road_s(pad=10)
    right = bool(rng.random() < 0.5)
    on_sidewalk = rng.random() < 0.5
    placed = 0
    step = 2.6 if cls == "barrier" else rng.uniform(1.2, 3.0)
    for k in range(n):
        sk = s + k * step
        if pl.near_crossing(ri, sk, 4.0):
            continue
        m = make_object(rng, cls)
        d = abs(rd.sidewalk_offset(right, 0.15)) if on_sidewalk else rd.lanes * rd.lane_w + rd.bike_w + 0.4
        xy = rd.point(sk, -d if right else d)
        yaw = float(rd.heading(sk)) + (np.pi / 2 if cls == "barrier" else rng.uniform(-np.pi, np.pi))
        z = float(pl.layout.ground.ground_z(xy[None])[0]) + m.size[2] / 2
        tr = pl.static(xy, yaw, z, m, 0.05)
        if tr is not None:
            objects.append(SceneObject(m, tr, "static"))
            placed += 1
    return max(placed, 1)
