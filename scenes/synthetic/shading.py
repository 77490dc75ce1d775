"""Shading: albedo from materials, colour slots and procedural textures, then sun + sky lighting,
reflections on glass and paint, and haze. Vectorised over the hit pixels (no per-pixel Python).

Textures are functions of the hit point in its frame's local coordinates (so a cone's bands, a bus's
livery band or a container's ribs move with the object) or of world coordinates (ground, foliage).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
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


@numba.njit(cache=True)
def _light_kernel(dirs, t, normal, alb, spec, emit, sunvis, sun, sun_rgb, sky_rgb, zenith, horizon, haze, out):
    """Per ray: sky if it missed; else sun (Lambert, times ``sunvis``) + sky hemisphere ambient, a
    Fresnel-weighted sky reflection where the material is specular, emission, then haze."""
    for i in range(len(t)):
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        if not np.isfinite(t[i]):
            a = max(dz, 0.0) ** 0.6
            g = max(dx * sun[0] + dy * sun[1] + dz * sun[2], 0.0) ** 64 * 1.5
            for c in range(3):
                out[i, c] = horizon[c] * (1 - a) + zenith[c] * a + g * sun_rgb[c]
            continue
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        dn = nx * dx + ny * dy + nz * dz
        if dn > 0:  # face the viewer
            nx, ny, nz, dn = -nx, -ny, -nz, -dn
        lam = max(nx * sun[0] + ny * sun[1] + nz * sun[2], 0.0) * sunvis[i]
        amb = 0.55 + 0.45 * nz
        f = 0.0
        rx = ry = rz = 0.0
        if spec[i] > 0:
            rx, ry, rz = dx - 2 * dn * nx, dy - 2 * dn * ny, dz - 2 * dn * nz
            f = spec[i] * (0.15 + 0.85 * (1 - abs(dn)) ** 4)
        fog = np.exp(-t[i] / haze)
        ar = max(rz, 0.0) ** 0.6
        gr = max(rx * sun[0] + ry * sun[1] + rz * sun[2], 0.0) ** 64 * 1.5
        for c in range(3):
            v = alb[i, c] * (lam * sun_rgb[c] + amb * sky_rgb[c])
            if f > 0:
                env = horizon[c] * (1 - ar) + zenith[c] * ar + gr * sun_rgb[c] if rz > 0 else 0.25 * sky_rgb[c]
                v = v * (1 - f) + f * env
            v += emit[i] * alb[i, c]
            out[i, c] = v * fog + horizon[c] * (1 - fog)


def shade(world: RayWorld, hits: Hits, origin: np.ndarray, dirs: np.ndarray, light: Lighting,
          ground: GroundRaster, shadow=None) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance [N, 3] of rays from one ``origin`` [3] (sky where they miss) and the resolved
    material [N] (-1 for sky). ``shadow``: (ShadowMap, raster) darkening the sun on the ground."""
    n_rays = len(dirs)
    mat_all = np.full(n_rays, -1, np.int16)
    alb_all = np.zeros((n_rays, 3), np.float32)
    sunvis = np.ones(n_rays, np.float32)
    hi = np.flatnonzero(hits.hit)
    if len(hi):
        t = hits.t[hi]
        p = origin.astype(np.float32) + dirs[hi] * t[:, None]
        sub = Hits(t, hits.normal[hi], hits.material[hi], hits.owner[hi], hits.frame[hi])
        mat, alb = albedo(world, sub, p, ground)
        mat_all[hi], alb_all[hi] = mat, alb
        if shadow is not None:  # ground-level, upward-facing hits
            g = np.flatnonzero((p[:, 2] < 0.3) & (np.abs(sub.normal[:, 2]) > 0.7))
            sunvis[hi[g]] = shadow[0].lit(shadow[1], p[g, :2])
    safe = np.maximum(mat_all, 0)
    spec = np.where(mat_all >= 0, M.SPECULAR[safe], 0).astype(np.float32)
    emit = np.where(mat_all >= 0, M.EMISSIVE[safe], 0).astype(np.float32)
    out = np.empty((n_rays, 3), np.float32)
    f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    _light_kernel(f32(dirs), f32(hits.t), f32(hits.normal), alb_all, spec, emit, sunvis, f32(light.sun),
                  f32(light.sun_rgb), f32(light.sky_rgb), f32(light.zenith), f32(light.horizon),
                  np.float32(light.haze_m), out)
    return out, mat_all
