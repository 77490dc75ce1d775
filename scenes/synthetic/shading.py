"""Shading: albedo from materials, colour slots and procedural textures, then sun + sky lighting,
reflections on glass and paint, and haze. Vectorised over the hit pixels (no per-pixel Python).

Textures are functions of the hit point in its frame's local coordinates (so a cone's bands, a bus's
livery band or a container's ribs move with the object) or of world coordinates (ground, foliage).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.synthetic import materials as M
from scenes.synthetic.layout import GroundRaster
from scenes.synthetic.mesh import Hits, RayWorld


@dataclass(frozen=True)
class Lighting:
    sun: np.ndarray          # [3] unit vector towards the sun
    sun_rgb: np.ndarray      # [3]
    sky_rgb: np.ndarray      # [3] ambient from the sky hemisphere
    zenith: np.ndarray       # [3] sky colour straight up
    horizon: np.ndarray      # [3] sky colour at the horizon (and the haze)
    haze_m: float            # distance at which haze reaches 63 %

    @staticmethod
    def sample(rng: np.random.Generator) -> "Lighting":
        el, az = np.deg2rad(rng.uniform(20, 70)), rng.uniform(-np.pi, np.pi)
        sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        overcast = rng.random() < 0.3
        k = rng.uniform(0.9, 1.1)
        if overcast:
            return Lighting(sun, np.array([0.35, 0.35, 0.35]) * k, np.array([0.62, 0.64, 0.68]) * k,
                            np.array([0.62, 0.64, 0.68]), np.array([0.78, 0.79, 0.80]), float(rng.uniform(250, 600)))
        return Lighting(sun, np.array([1.0, 0.95, 0.85]) * k, np.array([0.36, 0.42, 0.52]) * k,
                        np.array([0.25, 0.42, 0.75]), np.array([0.72, 0.80, 0.90]), float(rng.uniform(600, 1500)))

    def sky(self, d: np.ndarray) -> np.ndarray:
        """Sky radiance for unit directions [N, 3]."""
        a = np.clip(d[:, 2], 0, 1)[:, None] ** 0.6
        c = self.horizon * (1 - a) + self.zenith * a
        glow = np.clip(np.einsum("ij,j->i", d, self.sun), 0, 1) ** 64 * 1.5
        return c + glow[:, None] * self.sun_rgb


def _u32(v) -> np.ndarray:
    v = np.asarray(v)
    if v.dtype.kind == "f":  # floor first: casting a negative float to unsigned is undefined
        v = np.floor(v)
    return v.astype(np.int64).astype(np.uint32)


def _hash(ix, iy, iz, seed) -> np.ndarray:
    """Integer lattice (floats are floored) -> [0, 1); a 32-bit avalanche hash, the same on every platform."""
    h = (_u32(ix) * np.uint32(0x8DA6B343)) ^ (_u32(iy) * np.uint32(0xD8163841))
    h ^= (_u32(iz) * np.uint32(0xCB1AB31F)) ^ (_u32(seed) * np.uint32(0x27D4EB2F))
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    return (h >> np.uint32(8)).astype(np.float32) / np.float32(1 << 24)


def value_noise(x, y, seed) -> np.ndarray:
    """Smooth 2D value noise in [0, 1) with unit cell size."""
    fx, fy = np.floor(x), np.floor(y)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    u, v = x - fx, y - fy
    u, v = u * u * (3 - 2 * u), v * v * (3 - 2 * v)
    a, b = _hash(ix, iy, 0, seed), _hash(ix + 1, iy, 0, seed)
    c, d = _hash(ix, iy + 1, 0, seed), _hash(ix + 1, iy + 1, 0, seed)
    return ((a * (1 - u) + b * u) * (1 - v) + (c * (1 - u) + d * u) * v).astype(np.float32)


def local_coords(world: RayWorld, frame: np.ndarray, p: np.ndarray):
    """Hit points in their frame: (x along length, y across, z up) and the frame's (w, l, h)."""
    fr = world.frames[frame]
    dx, dy, dz = p[:, 0] - fr[:, 0], p[:, 1] - fr[:, 1], p[:, 2] - fr[:, 2]
    c, s = fr[:, 3], fr[:, 4]
    return c * dx + s * dy, -s * dx + c * dy, dz, fr[:, 5], fr[:, 6], fr[:, 7]


def band_mask(material: np.ndarray, lz: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Where the retro-reflective white bands of cones and bollards are (shared with the LiDAR)."""
    zr = (lz + h / 2) / np.maximum(h, 1e-6)
    cone = material == M.MAT["cone"]
    bollard = material == M.MAT["bollard"]
    return (cone & (((zr > 0.50) & (zr < 0.62)) | ((zr > 0.72) & (zr < 0.82)))) | (bollard & (zr > 0.80) & (zr < 0.87))


def albedo(world: RayWorld, hits: Hits, p: np.ndarray, ground: GroundRaster) -> tuple[np.ndarray, np.ndarray]:
    """Per hit: material (ground resolved through the raster) and textured albedo [N, 3] float32."""
    mat = hits.material.copy()
    g = mat == M.MAT["ground"]
    if g.any():
        mat[g] = ground.lookup(p[g, :2])
    src = M.COLOR_SRC[mat]
    col = M.BASE_RGB[mat]
    slot = np.flatnonzero(src > 0)
    col[slot] = world.frame_colors[hits.frame[slot], src[slot] - 1]
    tex = M.TEXTURE[mat]
    k = np.ones(len(p), np.float32)
    frame = hits.frame

    def loc(i):
        lx, ly, lz, _, _, h = local_coords(world, frame[i], p[i])
        return lx, ly, lz, h, world.frame_seed[frame[i]]

    i = np.flatnonzero((tex == M.T_NOISE) & g)  # ground: world coordinates
    if len(i):
        x, y = p[i, 0] * 1.5, p[i, 1] * 1.5
        k[i] = 0.82 + 0.28 * value_noise(x, y, 11) + 0.1 * _hash(x * 27, y * 27, 1, 0)
    i = np.flatnonzero((tex == M.T_NOISE) & ~g)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        u, v = (lx + ly) * 1.5, lz * 1.5
        k[i] = 0.82 + 0.28 * value_noise(u, v, seed) + 0.1 * _hash(u * 27, v * 27, 1, seed)
    i = np.flatnonzero(tex == M.T_TILES)
    if len(i):
        x, y = p[i, 0] / 0.6, p[i, 1] / 0.6
        line = (x % 1.0 < 0.05) | (y % 1.0 < 0.05)
        k[i] = np.where(line, 0.7, 0.9 + 0.2 * _hash(x, y, 2, 0))
    i = np.flatnonzero(tex == M.T_WINDOWS)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        u, v = lx + ly, lz + h / 2
        fu, fv = (u / 2.6) % 1.0, (v / 3.2) % 1.0
        roof = np.abs(hits.normal[i, 2]) > 0.5
        upper = (v > 3.2) & (fu > 0.22) & (fu < 0.78) & (fv > 0.3) & (fv < 0.8)
        fs = (u / 5.0) % 1.0
        shop = (v > 0.4) & (v < 2.8) & (fs > 0.08) & (fs < 0.92) & (_hash(u / 5, 0, 3, seed) < 0.6)
        win = (upper | shop) & ~roof
        shade_ = 0.08 + 0.12 * _hash(u / 2.6, v / 3.2, 4, seed)
        c = col[i]
        c[win] = shade_[win, None] * np.array([1.0, 1.1, 1.3], np.float32)
        c[roof] = M.BASE_RGB[M.MAT["roof"]]
        col[i] = c
    i = np.flatnonzero(tex == M.T_BRICK)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        row = np.floor(lz / 0.075)
        uu = (lx + ly) / 0.22 + 0.5 * (row % 2)
        mortar = ((lz / 0.075) % 1.0 < 0.12) | (uu % 1.0 < 0.06)
        k[i] = np.where(mortar, 1.5, 0.8 + 0.35 * _hash(uu, row, 5, seed))
    i = np.flatnonzero(tex == M.T_BANDS)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        b = band_mask(mat[i], lz, h)
        col[i[b]] = 0.88
    i = np.flatnonzero(tex == M.T_STRIPES)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        col[i[np.floor((ly + lz) / 0.4) % 2 == 0]] = 0.9
    i = np.flatnonzero(tex == M.T_RIBS)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        k[i] = 0.86 + 0.14 * np.sin((lx + ly) * np.float32(2 * np.pi / 0.3))
    i = np.flatnonzero(tex == M.T_HAZARD)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        col[i[np.floor((lx + ly + lz) / 0.25) % 2 == 0]] = 0.05
    i = np.flatnonzero(tex == M.T_FOLIAGE)
    if len(i):
        x, y = p[i, 0] + np.where(g[i], 0, p[i, 2]), p[i, 1]
        k[i] = 0.55 + 0.8 * value_noise(x * 2.5, y * 2.5, 13) + 0.25 * _hash(x * 30, y * 30, 6, 0)
    i = np.flatnonzero(tex == M.T_LIVERY)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        zr = (lz + h / 2) / h
        band = (zr > 0.17) & (zr < 0.33)
        col[i[band]] = world.frame_colors[frame[i[band]], 1]
        k[i[zr < 0.12]] = 0.5
    i = np.flatnonzero(tex == M.T_BARK)
    if len(i):
        lx, ly, lz, h, seed = loc(i)
        k[i] = 0.7 + 0.5 * value_noise(np.arctan2(ly, lx) * 6, lz * 0.8, seed)
    return mat, np.clip(col * k[:, None], 0, 1)


def shade(world: RayWorld, hits: Hits, origin: np.ndarray, dirs: np.ndarray, light: Lighting,
          ground: GroundRaster, shadow=None) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance [N, 3] of rays from one ``origin`` [3] (sky where they miss) and the resolved
    material [N] (-1 for sky). ``shadow``: (ShadowMap, raster) darkening the sun on the ground."""
    out = np.empty((len(dirs), 3), np.float32)
    mat_all = np.full(len(dirs), -1, np.int16)
    hi = np.flatnonzero(hits.hit)
    mi = np.flatnonzero(~hits.hit)
    if len(mi):
        out[mi] = light.sky(dirs[mi])
    if not len(hi):
        return out, mat_all
    d = dirs[hi].astype(np.float32)
    t = hits.t[hi]
    p = origin.astype(np.float32) + d * t[:, None]
    sub = Hits(t, hits.normal[hi], hits.material[hi], hits.owner[hi], hits.frame[hi])
    n = sub.normal
    facing = np.einsum("ij,ij->i", n, d)
    n = n * np.where(facing > 0, -1.0, 1.0).astype(np.float32)[:, None]      # face the viewer
    mat, alb = albedo(world, sub, p, ground)
    lam = np.clip(np.einsum("ij,j->i", n, light.sun.astype(np.float32)), 0, None)
    if shadow is not None:
        gi = np.flatnonzero((p[:, 2] < 0.3) & (n[:, 2] > 0.7))
        lam[gi] *= shadow[0].lit(shadow[1], p[gi, :2])
    amb = 0.55 + 0.45 * n[:, 2]
    c = alb * (lam[:, None] * light.sun_rgb.astype(np.float32) + amb[:, None] * light.sky_rgb.astype(np.float32))
    spec = M.SPECULAR[mat]
    j = np.flatnonzero(spec > 0)
    if len(j):
        dd, nn = d[j], n[j]
        dn = np.einsum("ij,ij->i", dd, nn)
        r = dd - 2 * dn[:, None] * nn
        env = np.where(r[:, 2:3] > 0, light.sky(r), 0.25 * light.sky_rgb).astype(np.float32)
        f = (spec[j] * (0.15 + 0.85 * (1 - np.abs(dn)) ** 4))[:, None]
        c[j] = c[j] * (1 - f) + f * env
    e = np.flatnonzero(M.EMISSIVE[mat] > 0)
    if len(e):
        c[e] += M.EMISSIVE[mat[e]][:, None] * alb[e]
    fog = np.exp(-t / np.float32(light.haze_m))[:, None]
    out[hi] = c * fog + light.horizon.astype(np.float32) * (1 - fog)
    mat_all[hi] = mat
    return out, mat_all
