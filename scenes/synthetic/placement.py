"""Placement on the roads: the placed things (annotated objects and street furniture) and the ``Placer``
that samples road positions within reach of the ego and keeps the collision world."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.synthetic.catalogue import ObjectModel
from scenes.synthetic.layout import Layout, Road
from scenes.synthetic.trajectories import CollisionWorld, Trajectory, static_trajectory

RELEVANT = 70.0  # m beyond the ego's path within which objects are placed


@dataclass
class SceneObject:
    model: ObjectModel
    traj: Trajectory
    mode: str          # parked | stopped | moving | standing | walking | crossing | static
    group: int = -1    # tractor + trailer share a group (their boxes may touch)

    @property
    def dynamic(self) -> bool:
        return not self.traj.is_static() or bool(self.model.swings and self.mode in ("walking", "crossing"))


@dataclass
class StaticItem:
    model: ObjectModel
    xy: np.ndarray
    yaw: float
    z: float
    kind: str


class Placer:
    """Samples positions on the relevant stretches of the roads and keeps the collision world."""

    def __init__(self, rng, layout: Layout, times, ego_s: tuple[float, float]):
        self.rng, self.layout, self.times = rng, layout, times
        self.world = CollisionWorld(times)
        main = layout.roads[0]
        self.ranges = [(0, max(0.0, ego_s[0] - RELEVANT), min(main.length, ego_s[1] + RELEVANT))]
        for ia, sa, ib, sb in layout.crossings:
            rd = layout.roads[ib]
            self.ranges.append((ib, max(0.0, sb - RELEVANT), min(rd.length, sb + RELEVANT)))
        self.length = sum(b - a for _, a, b in self.ranges)

    def road_s(self, pad: float = 0.0) -> tuple[Road, int, float]:
        w = np.array([b - a for _, a, b in self.ranges])
        k = self.rng.choice(len(w), p=w / w.sum())
        ri, a, b = self.ranges[k]
        return self.layout.roads[ri], ri, float(self.rng.uniform(a + pad, max(a + pad, b - pad)))

    def near_crossing(self, ri: int, s: float, extra: float) -> bool:
        for ia, sa, ib, sb in self.layout.crossings:
            for r, sc, other in ((ia, sa, ib), (ib, sb, ia)):
                if r == ri and abs(s - sc) < self.layout.roads[other].half_width + extra:
                    return True
        return False

    def static(self, xy, yaw, z, model, margin=0.2, footprint: tuple[float, float] | None = None) -> Trajectory | None:
        """A standing object, if its footprint (length, width; default the model's box) is free."""
        tr = static_trajectory(self.times, xy, yaw, z)
        length, width = footprint if footprint is not None else (model.size[1], model.size[0])
        return tr if self.world.try_add(tr, length, width, margin) else None
