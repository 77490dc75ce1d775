"""Trajectories: poses of the ego and of every object over a scene's time span, and collision checks.

A trajectory is sampled on a fine time grid (25 ms) and interpolated at any sensor timestamp, so the
LiDAR sweeps (20 Hz) and the six cameras (each at its own offset) see every object where it is at that
instant. Paths follow a road at a lateral offset (vehicles, sidewalk walkers, cyclists) or a polyline
(pedestrians crossing); speed profiles are constant, stopping or starting.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.geometry import wrap_angle
from scenes.synthetic.layout import GroundRaster, Road

GRID_DT = 0.025


@dataclass
class Trajectory:
    times: np.ndarray   # [T] s, uniform grid
    xy: np.ndarray      # [T, 2]
    yaw: np.ndarray     # [T]
    z: np.ndarray       # [T] height of the box centre
    dist: np.ndarray    # [T] distance travelled (drives the walking gait)

    def _interp(self, t):
        if np.ndim(t) == 0:  # the common case; np.clip on scalars is slow
            f = (float(t) - self.times[0]) / GRID_DT
            i = min(max(int(np.floor(f)), 0), len(self.times) - 2)
            return i, min(max(f - i, 0.0), 1.0)
        f = (np.asarray(t, np.float64) - self.times[0]) / GRID_DT
        i = np.clip(np.floor(f).astype(np.int64), 0, len(self.times) - 2)
        a = np.clip(f - i, 0.0, 1.0)
        return i, a

    def pose(self, t: float) -> tuple[np.ndarray, float]:
        """Box centre [3] and yaw at time ``t`` (seconds from the scene start)."""
        i, a = self._interp(t)
        xy = self.xy[i] * (1 - a) + self.xy[i + 1] * a
        yaw = self.yaw[i] + a * wrap_angle(self.yaw[i + 1] - self.yaw[i])
        z = self.z[i] * (1 - a) + self.z[i + 1] * a
        return np.array([xy[0], xy[1], z]), float(yaw)

    def distance(self, t: float) -> float:
        i, a = self._interp(t)
        return float(self.dist[i] * (1 - a) + self.dist[i + 1] * a)

    def velocity(self, t: float) -> np.ndarray:
        """[vx, vy] m/s (central difference on the grid)."""
        i, _ = self._interp(t)
        j0, j1 = max(i - 1, 0), min(i + 2, len(self.times) - 1)
        return (self.xy[j1] - self.xy[j0]) / (self.times[j1] - self.times[j0])

    def speed(self, t: float) -> float:
        return float(np.linalg.norm(self.velocity(t)))

    def is_static(self) -> bool:
        return bool(self.dist[-1] < 1e-6)


def time_grid(t0: float, t1: float) -> np.ndarray:
    n = int(np.ceil((t1 - t0) / GRID_DT)) + 2
    return t0 + GRID_DT * np.arange(n)


def speed_profile(rng: np.random.Generator, times: np.ndarray, v_min: float, v_max: float,
                  stop_prob: float) -> np.ndarray:
    """Distance travelled [T] for a cruise, a stop (brake, wait) or a start (wait, accelerate) profile."""
    v = np.full(len(times), rng.uniform(v_min, v_max))
    if rng.random() < stop_prob:
        span = times[-1] - times[0]
        t_ev = times[0] + rng.uniform(0.2, 0.7) * span
        acc = rng.uniform(1.5, 3.0)
        v0 = max(v[0], 3.0)
        if rng.random() < 0.5:  # brake to a stop at t_ev
            v = np.clip(v0 - acc * np.maximum(times - t_ev, 0) * 1.0, 0, None)
        else:  # wait, then drive off
            v = np.clip(acc * np.maximum(times - t_ev, 0), 0, v0)
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(times))])


def road_trajectory(road: Road, ground: GroundRaster, times: np.ndarray, s0: float, dist: np.ndarray,
                    d: float | np.ndarray, forward: bool, h: float) -> Trajectory:
    """Follow ``road`` at lateral offset ``d`` starting at arc length ``s0``, travelling ``dist`` [T]."""
    s = s0 + (dist if forward else -dist)
    xy = road.point(s, np.broadcast_to(np.asarray(d, np.float64), s.shape))
    yaw = road.heading(s) + (0.0 if forward else np.pi)
    z = ground.ground_z(xy) + h / 2
    return Trajectory(times, xy, wrap_angle(yaw), z, dist.copy())


def polyline_trajectory(pts: np.ndarray, ground: GroundRaster, times: np.ndarray, dist: np.ndarray,
                        h: float, rest_yaw: float | None = None) -> Trajectory:
    """Walk along a polyline; clamps at its end (standing there, facing the last leg)."""
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    dd = np.clip(dist, 0, cum[-1])
    k = np.clip(np.searchsorted(cum, dd, side="right") - 1, 0, len(seg) - 1)
    a = ((dd - cum[k]) / np.maximum(seg_len[k], 1e-9))[:, None]
    xy = pts[k] + a * seg[k]
    yaw = np.arctan2(seg[k, 1], seg[k, 0])
    z = ground.ground_z(xy) + h / 2
    return Trajectory(times, xy, yaw, z, dd)


def static_trajectory(times: np.ndarray, xy, yaw: float, z: float) -> Trajectory:
    n = len(times)
    return Trajectory(times, np.tile(np.asarray(xy, np.float64), (n, 1)), np.full(n, yaw), np.full(n, z), np.zeros(n))


def discs(length: float, width: float, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Disc centres along the length axis ([m] offsets) and radius covering an l x w footprint."""
    n = max(1, int(np.ceil(length / max(width, 0.3))))
    xs = np.linspace(-(length - width) / 2, (length - width) / 2, n) if n > 1 else np.zeros(1)
    r = np.hypot(width / 2, (length / n) / 2) + margin
    return xs, np.full(n, r)


class CollisionWorld:
    """BEV discs of everything placed so far, on a coarse time grid; rejects overlapping newcomers.

    Each disc also keeps the box its centre sweeps over the scene, so a newcomer is compared only with
    the few discs whose swept boxes come near its own.
    """

    def __init__(self, times: np.ndarray):
        self.sample = np.linspace(0, len(times) - 1, min(len(times), 81)).astype(np.int64)
        self.centres = np.zeros((len(self.sample), 0, 2))
        self.radii = np.zeros(0)
        self.groups = np.zeros(0, np.int64)
        self.bounds = np.zeros((0, 4))  # swept [xmin, ymin, xmax, ymax] per disc, radius included

    def _discs(self, traj: Trajectory, length: float, width: float, margin: float):
        xs, r = discs(length, width, margin)
        xy, yaw = traj.xy[self.sample], traj.yaw[self.sample]
        c = xy[:, None, :] + xs[None, :, None] * np.stack([np.cos(yaw), np.sin(yaw)], 1)[:, None, :]
        b = np.concatenate([c.min(0) - r[:, None], c.max(0) + r[:, None]], axis=1)  # [m, 4]
        return c, r, b

    def free(self, traj: Trajectory, length: float, width: float, margin: float = 0.25, group: int = -1) -> bool:
        if not len(self.radii):
            return True
        c, r, b = self._discs(traj, length, width, margin)
        lo, hi = b[:, :2].min(0), b[:, 2:].max(0)
        near = ((self.bounds[:, 0] <= hi[0]) & (self.bounds[:, 2] >= lo[0]) & (self.bounds[:, 1] <= hi[1])
                & (self.bounds[:, 3] >= lo[1]))
        if group >= 0:
            near &= self.groups != group
        if not near.any():
            return True
        diff = c[:, :, None, :] - self.centres[:, None, near, :]                     # [T, m, K, 2]
        d2 = (diff ** 2).sum(-1).min(0)                                               # [m, K]
        return bool((d2 >= (r[:, None] + self.radii[None, near]) ** 2).all())

    def add(self, traj: Trajectory, length: float, width: float, margin: float = 0.25, group: int = -1) -> None:
        c, r, b = self._discs(traj, length, width, margin)
        self.centres = np.concatenate([self.centres, c], axis=1)
        self.radii = np.concatenate([self.radii, r])
        self.groups = np.concatenate([self.groups, np.full(len(r), group, np.int64)])
        self.bounds = np.concatenate([self.bounds, b])

    def try_add(self, traj: Trajectory, length: float, width: float, margin: float = 0.25, group: int = -1) -> bool:
        if self.free(traj, length, width, margin, group):
            self.add(traj, length, width, margin, group)
            return True
        return False
