"""The material table and colour palettes: what every surface looks like to the cameras and the LiDAR.

A material has a base albedo (or takes one of its frame's four colour slots), a procedural texture, a
LiDAR reflectivity (at 905 nm), and flags: retro-reflective (road signs, cone bands, plates: bright
LiDAR intensity whatever the incidence), glass (lets LiDAR beams through, mirrors the sky in the
cameras) and emissive. Tables are numpy arrays indexed by material id so shading is a gather.
"""
from __future__ import annotations

import numpy as np

# texture kinds
T_NONE, T_NOISE, T_TILES, T_WINDOWS, T_BRICK, T_BANDS, T_STRIPES, T_RIBS, T_HAZARD, T_FOLIAGE, T_LIVERY, T_BARK = range(12)

# colour source: 0 = base albedo, 1..4 = the frame's colour slot 0..3
_M = [
    # name            base rgb              src tex        refl  retro glass spec  emit
    ("ground",        (0.2, 0.2, 0.2),      0, T_NONE,     0.08, 0, 0, 0.0, 0.0),  # resolved by the ground raster
    ("asphalt",       (0.20, 0.20, 0.21),   0, T_NOISE,    0.12, 0, 0, 0.0, 0.0),
    ("lane_paint",    (0.85, 0.85, 0.82),   0, T_NOISE,    0.45, 0, 0, 0.0, 0.0),
    ("lane_yellow",   (0.80, 0.62, 0.15),   0, T_NOISE,    0.40, 0, 0, 0.0, 0.0),
    ("sidewalk",      (0.58, 0.56, 0.53),   0, T_TILES,    0.20, 0, 0, 0.0, 0.0),
    ("curb",          (0.66, 0.66, 0.64),   0, T_NOISE,    0.20, 0, 0, 0.0, 0.0),
    ("grass",         (0.22, 0.38, 0.14),   0, T_FOLIAGE,  0.30, 0, 0, 0.0, 0.0),
    ("facade",        (0.6, 0.6, 0.6),      1, T_WINDOWS,  0.18, 0, 0, 0.0, 0.0),
    ("roof",          (0.35, 0.33, 0.32),   0, T_NOISE,    0.15, 0, 0, 0.0, 0.0),
    ("brick",         (0.52, 0.28, 0.20),   0, T_BRICK,    0.20, 0, 0, 0.0, 0.0),
    ("concrete",      (0.62, 0.62, 0.60),   0, T_NOISE,    0.22, 0, 0, 0.0, 0.0),
    ("paint",         (0.5, 0.5, 0.5),      1, T_NONE,     0.25, 0, 0, 0.35, 0.0),  # vehicle body, colour slot 0
    ("paint2",        (0.5, 0.5, 0.5),      2, T_NONE,     0.28, 0, 0, 0.25, 0.0),  # second body colour, slot 1
    ("glass",         (0.06, 0.07, 0.09),   0, T_NONE,     0.05, 0, 1, 0.85, 0.0),
    ("tyre",          (0.04, 0.04, 0.04),   0, T_NONE,     0.04, 0, 0, 0.0, 0.0),
    ("rim",           (0.55, 0.55, 0.57),   0, T_NONE,     0.30, 0, 0, 0.3, 0.0),
    ("black_plastic", (0.07, 0.07, 0.07),   0, T_NONE,     0.07, 0, 0, 0.05, 0.0),
    ("headlight",     (0.90, 0.90, 0.85),   0, T_NONE,     0.60, 1, 0, 0.5, 0.4),
    ("taillight",     (0.65, 0.04, 0.04),   0, T_NONE,     0.50, 1, 0, 0.3, 0.2),
    ("plate",         (0.92, 0.92, 0.90),   0, T_NONE,     0.80, 1, 0, 0.0, 0.0),
    ("chrome",        (0.70, 0.70, 0.72),   0, T_NONE,     0.40, 0, 0, 0.6, 0.0),
    ("cargo",         (0.8, 0.8, 0.8),      2, T_RIBS,     0.32, 0, 0, 0.1, 0.0),  # truck box, slot 1
    ("bus_body",      (0.6, 0.1, 0.1),      1, T_LIVERY,   0.30, 0, 0, 0.3, 0.0),  # slot 0 + slot 1 band
    ("bus_sign",      (1.00, 0.62, 0.10),   0, T_NONE,     0.30, 0, 0, 0.0, 0.8),
    ("trailer_body",  (0.85, 0.85, 0.85),   1, T_RIBS,     0.35, 0, 0, 0.15, 0.0),
    ("cv_yellow",     (0.93, 0.66, 0.04),   1, T_NONE,     0.35, 0, 0, 0.2, 0.0),
    ("hazard",        (0.93, 0.66, 0.04),   0, T_HAZARD,   0.35, 0, 0, 0.1, 0.0),
    ("track",         (0.13, 0.13, 0.12),   0, T_RIBS,     0.10, 0, 0, 0.0, 0.0),
    ("cloth_top",     (0.5, 0.5, 0.5),      1, T_NOISE,    0.30, 0, 0, 0.0, 0.0),
    ("cloth_bottom",  (0.5, 0.5, 0.5),      2, T_NOISE,    0.25, 0, 0, 0.0, 0.0),
    ("skin",          (0.8, 0.6, 0.5),      3, T_NONE,     0.35, 0, 0, 0.05, 0.0),
    ("hair",          (0.1, 0.08, 0.05),    4, T_NOISE,    0.12, 0, 0, 0.05, 0.0),
    ("bike_frame",    (0.5, 0.5, 0.5),      1, T_NONE,     0.30, 0, 0, 0.4, 0.0),
    ("helmet",        (0.5, 0.5, 0.5),      4, T_NONE,     0.30, 0, 0, 0.4, 0.0),
    ("cone",          (0.96, 0.34, 0.04),   0, T_BANDS,    0.45, 0, 0, 0.1, 0.0),  # white retro bands
    ("barrier",       (0.85, 0.10, 0.08),   1, T_STRIPES,  0.35, 0, 0, 0.1, 0.0),  # slot 0 / white stripes
    ("metal",         (0.42, 0.43, 0.45),   0, T_NOISE,    0.28, 0, 0, 0.3, 0.0),
    ("bollard",       (0.22, 0.22, 0.23),   0, T_BANDS,    0.15, 0, 0, 0.2, 0.0),  # dark, one narrow retro band
    ("bin",           (0.2, 0.35, 0.2),     1, T_NOISE,    0.15, 0, 0, 0.1, 0.0),
    ("container",     (0.5, 0.2, 0.1),      1, T_RIBS,     0.25, 0, 0, 0.05, 0.0),
    ("sign",          (0.1, 0.3, 0.7),      1, T_NONE,     0.90, 1, 0, 0.0, 0.0),
    ("bark",          (0.28, 0.19, 0.11),   0, T_BARK,     0.25, 0, 0, 0.0, 0.0),
    ("foliage",       (0.13, 0.30, 0.08),   0, T_FOLIAGE,  0.40, 0, 0, 0.0, 0.0),
    ("ego_body",      (0.5, 0.5, 0.5),      0, T_NONE,     0.20, 0, 0, 0.0, 0.0),
    ("lamp",          (0.95, 0.93, 0.80),   0, T_NONE,     0.40, 0, 0, 0.2, 0.5),
]

MATERIALS: tuple[str, ...] = tuple(m[0] for m in _M)
MAT = {name: i for i, name in enumerate(MATERIALS)}
BASE_RGB = np.array([m[1] for m in _M], np.float32)            # [M, 3] linear albedo
COLOR_SRC = np.array([m[2] for m in _M], np.int8)             # [M]
TEXTURE = np.array([m[3] for m in _M], np.int8)               # [M]
REFLECTIVITY = np.array([m[4] for m in _M], np.float32)       # [M] LiDAR reflectivity in [0, 1]
RETRO = np.array([m[5] for m in _M], bool)                    # [M]
GLASS = np.array([m[6] for m in _M], bool)                    # [M]
SPECULAR = np.array([m[7] for m in _M], np.float32)           # [M]
EMISSIVE = np.array([m[8] for m in _M], np.float32)           # [M]

# ----------------------------------------------------------------------------------------- palettes
# Linear-ish RGB albedos with sampling weights. Cars: the real world's greyscale-heavy mix.
CAR_PAINT = ([(0.85, 0.85, 0.84), (0.05, 0.05, 0.06), (0.45, 0.46, 0.48), (0.62, 0.63, 0.65),
              (0.08, 0.15, 0.45), (0.55, 0.06, 0.05), (0.25, 0.25, 0.27), (0.12, 0.30, 0.15),
              (0.60, 0.50, 0.35)], [24, 19, 15, 12, 9, 8, 7, 3, 3])
TRUCK_CAB = ([(0.85, 0.85, 0.85), (0.55, 0.06, 0.05), (0.08, 0.18, 0.50), (0.10, 0.35, 0.15),
              (0.3, 0.3, 0.32)], [40, 20, 20, 10, 10])
TRUCK_BOX = ([(0.90, 0.90, 0.88), (0.70, 0.72, 0.74), (0.78, 0.70, 0.55), (0.15, 0.30, 0.60)],
             [50, 25, 15, 10])
# Buses wear liveries: a saturated body colour and a contrasting band, unlike any other class.
BUS_BODY = ([(0.70, 0.08, 0.06), (0.05, 0.40, 0.15), (0.06, 0.20, 0.62), (0.92, 0.62, 0.05),
             (0.88, 0.88, 0.86)], [25, 25, 20, 15, 15])
BUS_BAND = ([(0.92, 0.92, 0.90), (0.95, 0.75, 0.05), (0.06, 0.06, 0.08), (0.05, 0.45, 0.70)], [35, 25, 20, 20])
TRAILER = ([(0.88, 0.88, 0.88), (0.72, 0.74, 0.76), (0.55, 0.57, 0.60)], [50, 30, 20])
CV_BODY = ([(0.93, 0.66, 0.04), (0.95, 0.45, 0.05), (0.93, 0.80, 0.10)], [60, 25, 15])
CLOTH = ([(0.05, 0.05, 0.06), (0.15, 0.17, 0.30), (0.45, 0.45, 0.46), (0.80, 0.80, 0.78),
          (0.45, 0.10, 0.08), (0.10, 0.30, 0.15), (0.35, 0.25, 0.15), (0.20, 0.35, 0.60),
          (0.70, 0.55, 0.20)], [20, 18, 12, 10, 8, 7, 8, 10, 7])
HIVIS = ([(0.85, 0.95, 0.10), (0.98, 0.45, 0.05)], [60, 40])
SKIN = ([(0.85, 0.65, 0.52), (0.70, 0.50, 0.36), (0.45, 0.30, 0.20), (0.28, 0.18, 0.12)], [30, 30, 25, 15])
HAIR = ([(0.05, 0.04, 0.03), (0.25, 0.15, 0.08), (0.60, 0.50, 0.30), (0.45, 0.45, 0.45)], [50, 25, 15, 10])
BIKE_FRAME = ([(0.75, 0.08, 0.06), (0.06, 0.25, 0.65), (0.05, 0.05, 0.05), (0.85, 0.85, 0.85),
               (0.10, 0.50, 0.20), (0.95, 0.70, 0.05)], [20, 20, 20, 15, 12, 13])
MOTO_BODY = ([(0.05, 0.05, 0.05), (0.60, 0.05, 0.04), (0.08, 0.15, 0.45), (0.80, 0.80, 0.80),
              (0.90, 0.50, 0.05)], [35, 20, 20, 15, 10])
BARRIER = ([(0.85, 0.10, 0.08), (0.96, 0.40, 0.04)], [65, 35])
BIN = ([(0.12, 0.30, 0.15), (0.30, 0.30, 0.32), (0.06, 0.06, 0.07), (0.10, 0.20, 0.45)], [35, 30, 20, 15])
CONTAINER = ([(0.50, 0.18, 0.10), (0.10, 0.22, 0.45), (0.12, 0.35, 0.18), (0.40, 0.40, 0.42),
              (0.15, 0.15, 0.16)], [30, 25, 20, 15, 10])
SIGN = ([(0.05, 0.20, 0.65), (0.80, 0.06, 0.05), (0.90, 0.90, 0.88), (0.05, 0.45, 0.20)], [35, 30, 20, 15])
FACADE = ([(0.75, 0.72, 0.66), (0.55, 0.50, 0.45), (0.70, 0.62, 0.50), (0.45, 0.47, 0.50),
           (0.82, 0.80, 0.76), (0.60, 0.40, 0.30)], [20, 20, 15, 15, 15, 15])


def pick(rng: np.random.Generator, palette, jitter: float = 0.06) -> np.ndarray:
    """One colour from a palette, with a small multiplicative per-object variation."""
    colors, weights = palette
    w = np.asarray(weights, np.float64)
    c = np.asarray(colors[rng.choice(len(colors), p=w / w.sum())], np.float64)
    return np.clip(c * rng.uniform(1 - jitter, 1 + jitter, 3), 0.0, 1.0).astype(np.float32)
