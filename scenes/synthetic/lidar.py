"""The spinning LiDAR: a 32-ring sensor like the real rig's Velodyne HDL-32E.

Rings at equally spaced elevations from -30.67 to +10.67 degrees, ~1084 azimuth steps per turn (a new
random phase each sweep, as a free-running sensor has), one sweep per 50 ms taken at one instant
(no rolling shutter) with every object where it is at that sweep's time. Per return: Gaussian range
noise, random dropout, a detection threshold on received energy (reflectivity x cos(incidence) / r^2),
intensity from the material's reflectivity and the incidence angle (retro-reflectors are bright at any
angle), and glass that lets a share of the beams through to whatever lies behind it. The ego's own roof
shadows the lowest rings; like the real sensor's files, every ray is written, and rays without a
return become points within 1 m of the sensor (which the devkit's and our reader's 1 m filter drop).
"""
from __future__ import annotations

import numpy as np

from scenes.synthetic.config import LidarConfig
from scenes.synthetic.materials import GLASS, MAT, REFLECTIVITY, RETRO
from scenes.synthetic.mesh import RayWorld
from scenes.synthetic.shading import band_mask, local_coords

# The ego roof in the LiDAR frame (x right, y forward): a plane 0.45 m below the sensor. Like the real
# sensor, which is too close to it for a valid return, blocked beams come back as no-return points.
ROOF_DROP, ROOF_HALF_X, ROOF_HALF_Y = 0.45, 0.72, 1.2
NO_RETURN_RANGE = 0.4
BANDED = (MAT["cone"], MAT["bollard"])


class Lidar:
    def __init__(self, cfg: LidarConfig):
        self.cfg = cfg
        self.elevation = np.deg2rad(np.linspace(cfg.elevation_min_deg, cfg.elevation_max_deg, cfg.rings))
        self.ring = np.tile(np.arange(cfg.rings), cfg.azimuth_steps)               # [A*R] azimuth-major
        self._ce, self._se = np.cos(self.elevation)[self.ring], np.sin(self.elevation)[self.ring]

    @property
    def rays_per_sweep(self) -> int:
        return self.cfg.rings * self.cfg.azimuth_steps

    def directions(self, phase: float) -> np.ndarray:
        """[A*R, 3] unit beam directions in the LiDAR frame for an azimuth phase (radians)."""
        az = phase + 2 * np.pi * np.repeat(np.arange(self.cfg.azimuth_steps), self.cfg.rings) / self.cfg.azimuth_steps
        return np.stack([self._ce * np.cos(az), self._ce * np.sin(az), self._se], axis=1)

    def scan(self, world: RayWorld, lidar2world: np.ndarray, rng: np.random.Generator
             ) -> tuple[np.ndarray, np.ndarray]:
        """One sweep. Returns float32 [N, 5] (x, y, z, intensity 0-255, ring) in the LiDAR frame and the
        owner [N] of each point (annotated object index, -1 background, -2 ego roof or no return)."""
        cfg = self.cfg
        d_l = self.directions(rng.uniform(0, 2 * np.pi))                          # [N, 3]
        n = len(d_l)
        rot, origin = lidar2world[:3, :3], lidar2world[:3, 3]
        d_w = np.einsum("ij,kj->ik", d_l, rot)  # = d_l @ rot.T (BLAS is slow at K=3)
        hits = world.cast(np.broadcast_to(origin, (n, 3)), d_w)
        t = hits.t.astype(np.float64)
        travelled = np.zeros(n)
        for _ in range(3):  # glass: some beams pass, to hit what lies behind
            through = hits.hit & GLASS[hits.material] & (rng.random(n) < cfg.glass_pass_prob)
            if not through.any():
                break
            idx = np.flatnonzero(through)
            start = origin + d_w[idx] * (t[idx] + 0.02)[:, None]
            h2 = world.cast(start, d_w[idx])
            travelled[idx] += t[idx] + 0.02
            t[idx] = h2.t
            for f in ("t", "normal", "material", "owner", "frame"):
                getattr(hits, f)[idx] = getattr(h2, f)
        rng_m = travelled + t                                                      # range along the beam
        cos_inc = np.abs(np.einsum("ij,ij->i", hits.normal, d_w))
        refl = REFLECTIVITY[hits.material]
        retro = RETRO[hits.material].copy()
        banded = np.flatnonzero(np.isin(hits.material, BANDED) & np.isfinite(rng_m))
        if len(banded):  # the white bands of cones and bollards are retro-reflective sheeting
            p = origin + d_w[banded] * rng_m[banded, None]
            _, _, lz, _, _, h = local_coords(world, hits.frame[banded], p)
            retro[banded] = band_mask(hits.material[banded], lz, h)
        energy = np.where(retro, 1.0, refl * np.maximum(cos_inc, 0.02)) / np.maximum(rng_m / 10.0, 0.1) ** 2
        ok = (np.isfinite(rng_m) & (rng_m <= cfg.max_range_m) & (rng.random(n) >= cfg.dropout)
              & (energy >= cfg.min_return_energy * rng.uniform(0.5, 1.5, n)))
        rng_m = np.where(ok, rng_m + rng.normal(0, cfg.range_noise_m, n), NO_RETURN_RANGE)
        inten = np.where(retro, rng.uniform(0.4, 1.0, n), 0.75 * refl * (0.1 + 0.9 * cos_inc))
        inten = np.clip(255 * inten * (1 + cfg.intensity_noise * rng.standard_normal(n)), 0, 255)
        owner = np.where(ok, hits.owner, -2)
        if cfg.ego_body:  # beams the roof blocks
            t_roof = np.where(d_l[:, 2] < 0, -ROOF_DROP / np.minimum(d_l[:, 2], -1e-9), np.inf)
            on = (np.abs(d_l[:, 0] * t_roof) < ROOF_HALF_X) & (np.abs(d_l[:, 1] * t_roof) < ROOF_HALF_Y)
            ok &= ~on
            rng_m = np.where(on, NO_RETURN_RANGE, rng_m)
            owner = np.where(on, -2, owner)
        inten = np.where(ok, np.round(inten), 0.0)
        pts = np.empty((n, 5), np.float32)
        pts[:, :3] = d_l * rng_m[:, None]
        pts[:, 3] = inten
        pts[:, 4] = self.ring
        keep = np.ones(n, bool) if cfg.no_return_points else ok
        return pts[keep], owner[keep]
