"""Street furniture: the distractors (poles, signs, bollards, bins, containers, low walls) and trees
that stand on sidewalks and verges. None of them is annotated."""
from __future__ import annotations

import numpy as np

from scenes.synthetic.catalogue import DISTRACTORS, ObjectModel, make_distractor
from scenes.synthetic.config import TrafficConfig
from scenes.synthetic.placement import Placer, StaticItem


def place_furniture(pl: Placer, cfg: TrafficConfig, statics) -> None:
    rng = pl.rng
    kinds, weights = DISTRACTORS, np.array([25, 15, 20, 15, 10, 15], float)
    for _ in range(rng.poisson(cfg.distractors_per_100m * pl.length / 100)):
        kind = str(rng.choice(kinds, p=weights / weights.sum()))
        m = make_distractor(rng, kind)
        rd, ri, s = pl.road_s()
        right = bool(rng.random() < 0.5)
        if kind == "low_wall":
            d, yaw = abs(rd.sidewalk_offset(right, 1.0)) + 0.4, float(rd.heading(s))
        elif kind == "container":
            d, yaw = abs(rd.park_offset(right)), float(rd.heading(s))
        elif kind in ("pole", "sign", "bollard"):
            d, yaw = abs(rd.sidewalk_offset(right, 0.08)), float(rd.heading(s)) + (0 if right else np.pi)
        else:
            d, yaw = abs(rd.sidewalk_offset(right, rng.uniform(0.2, 0.9))), float(rng.uniform(-np.pi, np.pi))
        if pl.near_crossing(ri, s, 4.0 if kind in ("pole", "sign", "bollard") else 8.0):
            continue
        xy = rd.point(s, -d if right else d)
        z = float(pl.layout.ground.ground_z(xy[None])[0]) + m.size[2] / 2
        if kind == "pole":
            yaw = float(rd.heading(s)) + (np.pi / 2 if right else -np.pi / 2)  # the lamp arm reaches over the road
        if pl.static(xy, yaw, z, m, 0.1) is not None:
            statics.append(StaticItem(m, xy, yaw, z, kind))
    for _ in range(rng.poisson(cfg.trees_per_100m * pl.length / 100)):
        rd, ri, s = pl.road_s()
        right = bool(rng.random() < 0.5)
        d = abs(rd.sidewalk_offset(right, 0.85)) if rng.random() < 0.6 else abs(rd.sidewalk_offset(right, 1.0)) + rng.uniform(1, 4)
        xy = rd.point(s, -d if right else d)
        m = make_tree(rng)
        if pl.near_crossing(ri, s, 6.0):
            continue
        z = float(pl.layout.ground.ground_z(xy[None])[0]) + m.size[2] / 2
        if pl.static(xy, 0.0, z, m, 0.1, footprint=(0.8, 0.8)) is not None:
            statics.append(StaticItem(m, xy, 0.0, z, "tree"))


def make_tree(rng) -> ObjectModel:
    from scenes.synthetic.materials import MAT
    from scenes.synthetic.mesh import PartMesh
    pm = PartMesh()
    trunk_h, r = rng.uniform(2.0, 3.5), rng.uniform(0.1, 0.22)
    crown = rng.uniform(1.5, 3.0)
    h = trunk_h + 1.6 * crown
    pm.cyl((0, 0, -h / 2 + trunk_h / 2 + 0.3), r, trunk_h + 0.6, "z", MAT["bark"], res=8)
    for k in range(int(rng.integers(1, 4))):
        off = rng.normal(0, 0.35 * crown, 3) * [1, 1, 0.4]
        rad = crown * rng.uniform(0.6, 1.0)
        pm.add("sphere", (off[0], off[1], -h / 2 + trunk_h + 0.8 * crown + off[2]), (2 * rad, 2 * rad, 1.7 * rad),
               MAT["foliage"], res=6)
    v, f, m = pm.arrays()
    return ObjectModel("tree", -1, None, np.array([2 * crown, 2 * crown, h]), v, f, m, [], np.zeros((4, 3), np.float32))
