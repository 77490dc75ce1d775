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
        glow = np.clip(d @ self.sun, 0, 1) ** 64 * 1.5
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
    d = p - fr[:, :3]
    c, s = fr[:, 3], fr[:, 4]
    return c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2], fr[:, 5], fr[:, 6], fr[:, 7]


def band_mask(material: np.ndarray, lz: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Where the retro-reflective white bands of cones and bollards are (shared with the LiDAR)."""
    zr = (lz + h / 2) / np.maximum(h, 1e-6)
    cone = material == M.MAT["cone"]
    bollard = material == M.MAT["bollard"]
    return (cone & (((zr > 0.50) & (zr < 0.62)) | ((zr > 0.72) & (zr < 0.82)))) | (bollard & (zr > 0.80) & (zr < 0.87))


def albedo(world: RayWorld, hits: Hits, p: np.ndarray, ground: GroundRaster) -> tuple[np.ndarray, np.ndarray]:
    """Per hit: material (ground resolved through the raster) and textured albedo [N, 3]."""
    mat = hits.material.copy()
    g = mat == M.MAT["ground"]
    if g.any():
        mat[g] = ground.lookup(p[g, :2])
    src = M.COLOR_SRC[mat]
    col = M.BASE_RGB[mat].copy()
    slot = src > 0
    col[slot] = world.frame_colors[hits.frame[slot], src[slot] - 1]
    tex = M.TEXTURE[mat]
    lx, ly, lz, w, l, h = local_coords(world, hits.frame, p)
    seed = world.frame_seed[hits.frame]
    x, y = p[:, 0], p[:, 1]
    k = np.ones(len(p), np.float32)
    sel = tex == M.T_NOISE
    if sel.any():
        gx = np.where(g[sel], x[sel], lx[sel] + ly[sel])
        gy = np.where(g[sel], y[sel], lz[sel])
        k[sel] = 0.82 + 0.28 * value_noise(gx * 1.5, gy * 1.5, seed[sel]) + 0.1 * _hash(gx * 40, gy * 40, 1, seed[sel])
    sel = tex == M.T_TILES
    if sel.any():
        fx, fy = (x[sel] / 0.6) % 1.0, (y[sel] / 0.6) % 1.0
        line = (fx < 0.05) | (fy < 0.05)
        k[sel] = np.where(line, 0.7, 0.9 + 0.2 * _hash(np.floor(x[sel] / 0.6), np.floor(y[sel] / 0.6), 2, 0))
    sel = tex == M.T_WINDOWS
    if sel.any():
        u, v = lx[sel] + ly[sel], lz[sel] + h[sel] / 2
        roof = np.abs(hits.normal[sel, 2]) > 0.5
        upper = (v > 3.2) & ((u / 2.6) % 1.0 > 0.22) & ((u / 2.6) % 1.0 < 0.78) & ((v / 3.2) % 1.0 > 0.3) & ((v / 3.2) % 1.0 < 0.8)
        shop = (v > 0.4) & (v < 2.8) & ((u / 5.0) % 1.0 > 0.08) & ((u / 5.0) % 1.0 < 0.92) & (_hash(np.floor(u / 5), 0, 3, seed[sel]) < 0.6)
        win = (upper | shop) & ~roof
        shade = 0.08 + 0.12 * _hash(np.floor(u / 2.6), np.floor(v / 3.2), 4, seed[sel])
        c = col[sel]
        c[win] = np.stack([shade[win], shade[win] * 1.1, shade[win] * 1.3], 1)
        c[roof] = M.BASE_RGB[M.MAT["roof"]]
        col[sel] = c
    sel = tex == M.T_BRICK
    if sel.any():
        u, v = lx[sel] + ly[sel], lz[sel]
        row = np.floor(v / 0.075)
        uu = u / 0.22 + 0.5 * (row % 2)
        mortar = ((v / 0.075) % 1.0 < 0.12) | (uu % 1.0 < 0.06)
        k[sel] = np.where(mortar, 1.5, 0.8 + 0.35 * _hash(np.floor(uu), row, 5, seed[sel]))
    sel = tex == M.T_BANDS
    if sel.any():
        b = band_mask(mat[sel], lz[sel], h[sel])
        c = col[sel]
        c[b] = 0.88
        col[sel] = c
    sel = tex == M.T_STRIPES
    if sel.any():
        white = np.floor((ly[sel] + lz[sel]) / 0.4) % 2 == 0
        c = col[sel]
        c[white] = 0.9
        col[sel] = c
    sel = tex == M.T_RIBS
    if sel.any():
        k[sel] = 0.86 + 0.14 * np.sin((lx[sel] + ly[sel]) * (2 * np.pi / 0.3))
    sel = tex == M.T_HAZARD
    if sel.any():
        black = np.floor((lx[sel] + ly[sel] + lz[sel]) / 0.25) % 2 == 0
        c = col[sel]
        c[black] = 0.05
        col[sel] = c
    sel = tex == M.T_FOLIAGE
    if sel.any():
        wx = np.where(g[sel], x[sel], x[sel] + lz[sel])
        n1 = value_noise(wx * 2.5, y[sel] * 2.5, seed[sel])
        k[sel] = 0.55 + 0.8 * n1 + 0.25 * _hash(wx * 30, y[sel] * 30, 6, 0)
    sel = tex == M.T_LIVERY
    if sel.any():
        zr = (lz[sel] + h[sel] / 2) / h[sel]
        band = (zr > 0.17) & (zr < 0.33)
        c = col[sel]
        c[band] = world.frame_colors[hits.frame[sel][band], 1]
        c[zr < 0.12] *= 0.5
        col[sel] = c
    sel = tex == M.T_BARK
    if sel.any():
        k[sel] = 0.7 + 0.5 * value_noise(np.arctan2(ly[sel], lx[sel]) * 6, lz[sel] * 0.8, seed[sel])
    return mat, np.clip(col * k[:, None], 0, 1)


def shade(world: RayWorld, hits: Hits, origin: np.ndarray, dirs: np.ndarray, light: Lighting,
          ground: GroundRaster) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance [N, 3] of rays (sky where they miss) and the resolved material [N]."""
    out = np.empty((len(dirs), 3), np.float32)
    hit = hits.hit
    mat_all = np.full(len(dirs), -1, np.int16)
    miss = ~hit
    if miss.any():
        out[miss] = light.sky(dirs[miss])
    if not hit.any():
        return out, mat_all
    d = dirs[hit]
    t = hits.t[hit].astype(np.float64)
    p = origin[hit] + d * t[:, None] if origin.ndim == 2 else origin + d * t[:, None]
    sub = Hits(hits.t[hit], hits.normal[hit], hits.material[hit], hits.owner[hit], hits.frame[hit])
    n = sub.normal.astype(np.float64)
    n *= np.where(np.einsum("ij,ij->i", n, d) > 0, -1.0, 1.0)[:, None]        # face the viewer
    mat, alb = albedo(world, sub, p, ground)
    lam = np.clip(n @ light.sun, 0, None)[:, None]
    amb = (0.55 + 0.45 * n[:, 2])[:, None]
    c = alb * (lam * light.sun_rgb + amb * light.sky_rgb)
    spec = M.SPECULAR[mat]
    refl_sel = spec > 0
    if refl_sel.any():
        dd, nn = d[refl_sel], n[refl_sel]
        cos = np.abs(np.einsum("ij,ij->i", dd, nn))
        r = dd - 2 * (np.einsum("ij,ij->i", dd, nn))[:, None] * nn
        env = np.where(r[:, 2:3] > 0, light.sky(r), 0.5 * light.sky_rgb * np.array([0.5, 0.5, 0.5]))
        f = (spec[refl_sel] * (0.15 + 0.85 * (1 - cos) ** 4))[:, None]
        c[refl_sel] = c[refl_sel] * (1 - f) + f * env
    c += (M.EMISSIVE[mat][:, None] * alb)
    fog = np.exp(-t / light.haze_m)[:, None]
    out[hit] = c * fog + light.horizon * (1 - fog)
    mat_all[hit] = mat
    return out, mat_all
