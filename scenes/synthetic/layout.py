"""World layout: roads (centrelines, lanes, bike lanes, parking strips, raised sidewalks), the ground
material raster (asphalt, markings, crosswalks, sidewalk, grass) and the buildings that line the roads.

Right-hand traffic: on a road, travel in +s uses the lanes on its right (negative lateral offset d, the
normal points left). Cross-section from the centre outwards: driving lanes, a bike lane, a parking strip,
a curb (0.15 m) and a sidewalk.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from scenes.synthetic.materials import MAT

CURB_HEIGHT = 0.15
RASTER_RES = 0.1  # m per ground-raster cell


@dataclass
class Road:
    pts: np.ndarray        # [N, 2] centreline samples every `step` m
    lanes: int             # per direction
    lane_w: float
    bike_w: float
    park_w: float
    sidewalk_w: float
    step: float = 0.5

    def __post_init__(self):
        d = np.gradient(self.pts, axis=0)
        self.tangent = d / np.linalg.norm(d, axis=1, keepdims=True)
        self.normal = np.stack([-self.tangent[:, 1], self.tangent[:, 0]], axis=1)
        self.length = (len(self.pts) - 1) * self.step

    @property
    def half_width(self) -> float:
        return self.lanes * self.lane_w + self.bike_w + self.park_w

    def lane_offset(self, k: int, forward: bool) -> float:
        d = (k + 0.5) * self.lane_w
        return -d if forward else d

    def bike_offset(self, right: bool) -> float:
        d = self.lanes * self.lane_w + 0.5 * self.bike_w
        return -d if right else d

    def park_offset(self, right: bool) -> float:
        d = self.lanes * self.lane_w + self.bike_w + 0.5 * self.park_w
        return -d if right else d

    def sidewalk_offset(self, right: bool, frac: float) -> float:
        d = self.half_width + frac * self.sidewalk_w
        return -d if right else d

    def frame(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centre point, tangent and normal at arc length(s) ``s`` (linear interpolation, clamped)."""
        s = np.clip(np.asarray(s, np.float64), 0, self.length)
        f = s / self.step
        i = np.minimum(f.astype(np.int64), len(self.pts) - 2)
        a = (f - i)[..., None]
        p = self.pts[i] * (1 - a) + self.pts[i + 1] * a
        t = self.tangent[i] * (1 - a) + self.tangent[i + 1] * a
        t = t / np.linalg.norm(t, axis=-1, keepdims=True)
        return p, t, np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def point(self, s, d) -> np.ndarray:
        p, _, n = self.frame(s)
        return p + np.asarray(d, np.float64)[..., None] * n

    def heading(self, s) -> np.ndarray:
        _, t, _ = self.frame(s)
        return np.arctan2(t[..., 1], t[..., 0])


def make_centreline(rng: np.random.Generator, length: float, start: np.ndarray, heading: float,
                    step: float = 0.5, curvy: bool = True) -> np.ndarray:
    """A smooth centreline: straight runs and gentle arcs (radius >= 80 m, total turn <= 60 degrees)."""
    n = int(np.ceil(length / step)) + 1
    kappa = np.zeros(n)
    if curvy:
        s = 0
        while s < n:
            run = int(rng.uniform(60, 160) / step)
            if rng.random() < 0.45:
                kappa[s:s + run] = rng.choice([-1, 1]) / rng.uniform(80, 300)
            s += run
    h = heading + np.cumsum(kappa) * step
    h = heading + np.clip(h - heading, -np.pi / 3, np.pi / 3)
    d = np.stack([np.cos(h), np.sin(h)], axis=1) * step
    pts = np.concatenate([[start], start + np.cumsum(d[:-1], axis=0)])
    return pts


@dataclass
class GroundRaster:
    """Material id per 0.1 m cell; cells outside the raster are grass."""
    mat: np.ndarray   # [H, W] uint8
    x0: float
    y0: float
    res: float = RASTER_RES

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = np.floor((xy[..., 0] - self.x0) / self.res).astype(np.int64)
        r = np.floor((xy[..., 1] - self.y0) / self.res).astype(np.int64)
        inside = (c >= 0) & (c < self.mat.shape[1]) & (r >= 0) & (r < self.mat.shape[0])
        return r, c, inside

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        r, c, inside = self.cells(xy)
        out = np.full(r.shape, MAT["grass"], np.int16)
        out[inside] = self.mat[r[inside], c[inside]]
        return out

    def ground_z(self, xy: np.ndarray) -> np.ndarray:
        """Surface height: the raised sidewalk or the road/grass level."""
        return np.where(self.lookup(xy) == MAT["sidewalk"], CURB_HEIGHT, 0.0)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        return np.round(((np.asarray(xy) - [self.x0, self.y0]) / self.res) * 16).astype(np.int32)  # 4 frac bits


def _poly(r: GroundRaster, img, pts, value, thickness_m) -> None:
    cv2.polylines(img, [r.to_px(pts)], False, int(value), max(1, int(round(thickness_m / r.res))),
                  lineType=cv2.LINE_8, shift=4)


def _quad(r: GroundRaster, img, corners, value) -> None:
    cv2.fillPoly(img, [r.to_px(corners)], int(value), lineType=cv2.LINE_8, shift=4)


def rasterize_ground(roads: list[Road], crossings: list[tuple[int, float, int, float]],
                     margin: float = 45.0) -> GroundRaster:
    """Draw sidewalks, then asphalt, then markings; intersections are cleared of lane markings and get
    zebra crosswalks on every approach."""
    allp = np.concatenate([rd.pts for rd in roads])
    reach = max(rd.half_width + rd.sidewalk_w for rd in roads) + margin
    x0, y0 = allp.min(0) - reach
    x1, y1 = allp.max(0) + reach
    w, h = int(np.ceil((x1 - x0) / RASTER_RES)), int(np.ceil((y1 - y0) / RASTER_RES))
    g = GroundRaster(np.full((h, w), MAT["grass"], np.uint8), float(x0), float(y0))
    img = g.mat
    for rd in roads:
        _poly(g, img, rd.pts, MAT["sidewalk"], 2 * (rd.half_width + rd.sidewalk_w))
    for rd in roads:
        _poly(g, img, rd.pts, MAT["asphalt"], 2 * rd.half_width)
    for rd in roads:
        s = np.arange(0, rd.length, rd.step)
        for sign in (-1, 1):  # double yellow centre line and solid edge lines
            _poly(g, img, rd.point(s, sign * 0.12 * np.ones_like(s)), MAT["lane_yellow"], 0.12)
            _poly(g, img, rd.point(s, sign * rd.lanes * rd.lane_w * np.ones_like(s)), MAT["lane_paint"], 0.15)
            _poly(g, img, rd.point(s, sign * (rd.lanes * rd.lane_w + rd.bike_w) * np.ones_like(s)),
                  MAT["lane_paint"], 0.12)
            for k in range(1, rd.lanes):  # dashed lane dividers: 3 m dash, 6 m gap
                for s0 in np.arange(0, rd.length - 3, 9.0):
                    ss = np.linspace(s0, s0 + 3, 4)
                    _poly(g, img, rd.point(ss, sign * k * rd.lane_w * np.ones_like(ss)), MAT["lane_paint"], 0.15)
    for ia, sa, ib, sb in crossings:
        a, b = roads[ia], roads[ib]
        pa, ta, _ = a.frame(sa)
        _, tb, _ = b.frame(sb)
        sin = abs(ta[0] * tb[1] - ta[1] * tb[0])
        ea, eb = ta * (b.half_width / sin), tb * (a.half_width / sin)
        _quad(g, img, np.array([pa + ea + eb, pa + ea - eb, pa - ea - eb, pa - ea + eb]), MAT["asphalt"])
        for rd, s_c, other in ((a, sa, b), (b, sb, a)):
            for side in (-1, 1):
                s_mid = s_c + side * (other.half_width / sin + 2.0)
                for d in np.arange(-rd.half_width + 0.6, rd.half_width - 0.3, 1.0):
                    p, t, n = rd.frame(s_mid)
                    c = p + n * d
                    _quad(g, img, np.array([c - 1.5 * t - 0.25 * n, c + 1.5 * t - 0.25 * n,
                                            c + 1.5 * t + 0.25 * n, c - 1.5 * t + 0.25 * n]), MAT["lane_paint"])
    return g


def sidewalk_mesh(roads: list[Road], ground: GroundRaster, acc, frame: int, seg: float = 2.0) -> None:
    """Raised sidewalks as strips (top, curb face, outer face, end caps), cut where another road crosses."""
    for rd in roads:
        s = np.arange(0, rd.length + 1e-6, seg)
        for right in (True, False):
            d_in, d_out = abs(rd.sidewalk_offset(right, 0.0)), abs(rd.sidewalk_offset(right, 1.0))
            sg = -1 if right else 1
            mid = rd.point(s, sg * 0.5 * (d_in + d_out) * np.ones_like(s))
            ok = ground.lookup(mid) == MAT["sidewalk"]
            inner, outer = rd.point(s, sg * d_in * np.ones_like(s)), rd.point(s, sg * d_out * np.ones_like(s))
            runs = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
            for a, b in zip(runs[::2], runs[1::2]):
                if b - a < 2:
                    continue
                _strip(acc, inner[a:b], outer[a:b], frame)


def _strip(acc, inner: np.ndarray, outer: np.ndarray, frame: int) -> None:
    n = len(inner)
    z0, z1 = np.zeros(n), np.full(n, CURB_HEIGHT)
    # vertices: inner-top, outer-top, inner-bottom, outer-bottom for each sample
    v = np.concatenate([np.c_[inner, z1], np.c_[outer, z1], np.c_[inner, z0], np.c_[outer, z0]])
    it, ot, ib, ob = 0, n, 2 * n, 3 * n
    i = np.arange(n - 1)
    quads = [(it + i, it + i + 1, ot + i + 1, ot + i, MAT["sidewalk"]),
             (ib + i, ib + i + 1, it + i + 1, it + i, MAT["curb"]),
             (ot + i, ot + i + 1, ob + i + 1, ob + i, MAT["curb"])]
    tris, mats = [], []
    for a, b, c, d, m in quads:
        tris += [np.stack([a, b, c], 1), np.stack([a, c, d], 1)]
        mats += [np.full(2 * len(a), m, np.int16)]
    for k in (0, n - 1):  # end caps
        tris.append(np.array([[ib + k, ob + k, ot + k], [ib + k, ot + k, it + k]]))
        mats.append(np.full(2, MAT["curb"], np.int16))
    acc.add(v, np.concatenate(tris), np.concatenate(mats), (0.0, 0.0, 0.0), 0.0, -1, frame)


@dataclass
class Building:
    center: np.ndarray  # [2]
    yaw: float          # facade direction (length axis along the road)
    size: np.ndarray    # w (depth), l (along road), h
    color: np.ndarray
    seed: int


@dataclass
class Layout:
    roads: list[Road]
    crossings: list[tuple[int, float, int, float]]
    ground: GroundRaster
    buildings: list[Building] = field(default_factory=list)


def place_buildings(rng: np.random.Generator, roads: list[Road], ground: GroundRaster) -> list[Building]:
    """Blocks along both sides of every road, behind the sidewalk, never on a road or another block."""
    from scenes.synthetic.materials import FACADE, pick
    occupied = np.zeros((ground.mat.shape[0] // 5 + 1, ground.mat.shape[1] // 5 + 1), np.uint8)  # 0.5 m cells
    out: list[Building] = []
    for rd in roads:
        for right in (True, False):
            s = rng.uniform(0, 10)
            while s < rd.length:
                length = rng.uniform(8, 30)
                depth, height = rng.uniform(10, 20), rng.choice([rng.uniform(5, 12), rng.uniform(12, 32)])
                setback = rng.uniform(0.3, 6.0)
                sm = s + length / 2
                if sm < rd.length:
                    d = abs(rd.sidewalk_offset(right, 1.0)) + setback + depth / 2
                    c = rd.point(sm, -d if right else d)
                    yaw = float(rd.heading(sm))
                    corners = _footprint(c, yaw, length, depth)
                    probe = np.concatenate([corners, [c], (corners + c) / 2])
                    px = np.floor((corners - [ground.x0, ground.y0]) / (5 * RASTER_RES)).astype(np.int32)
                    free = (ground.lookup(probe) == MAT["grass"]).all()
                    mask = np.zeros_like(occupied)
                    cv2.fillPoly(mask, [px], 1)
                    if free and not (mask & occupied).any():
                        occupied |= mask
                        out.append(Building(c, yaw, np.array([depth, length, height]), pick(rng, FACADE),
                                            int(rng.integers(1 << 30))))
                s += length + (rng.uniform(0, 6) if rng.random() < 0.8 else rng.uniform(10, 25))
    return out


def _footprint(c, yaw, length, width) -> np.ndarray:
    t = np.array([np.cos(yaw), np.sin(yaw)])
    n = np.array([-t[1], t[0]])
    return np.array([c + t * length / 2 + n * width / 2, c - t * length / 2 + n * width / 2,
                     c - t * length / 2 - n * width / 2, c + t * length / 2 - n * width / 2])


def make_layout(rng: np.random.Generator, main_length: float, ego_s_range: tuple[float, float],
                intersection: bool) -> Layout:
    """The main road (the ego's), optionally a crossing road near the ego's path, ground and buildings."""
    lanes = int(rng.choice([1, 2], p=[0.55, 0.45]))
    main = Road(make_centreline(rng, main_length, np.zeros(2), float(rng.uniform(-np.pi, np.pi))),
                lanes, float(rng.uniform(3.2, 3.6)), 1.5, 2.4, float(rng.uniform(2.5, 4.0)))
    roads, crossings = [main], []
    if intersection:
        s_x = float(rng.uniform(ego_s_range[0] + 5, ego_s_range[1] + 40))
        p, t, _ = main.frame(s_x)
        ang = float(np.arctan2(t[1], t[0]) + np.pi / 2 + rng.uniform(-0.25, 0.25))
        half = 130.0
        start = p - half * np.array([np.cos(ang), np.sin(ang)])
        cross = Road(make_centreline(rng, 2 * half, start, ang, curvy=False), int(rng.choice([1, 2])),
                     float(rng.uniform(3.1, 3.5)), 1.5, 2.4, float(rng.uniform(2.5, 4.0)))
        roads.append(cross)
        crossings.append((0, s_x, 1, half))
    ground = rasterize_ground(roads, crossings)
    return Layout(roads, crossings, ground, place_buildings(rng, roads, ground))
