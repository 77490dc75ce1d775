"""Meshes from primitives for every class and distractor, in the object's local frame.

x along the length (forward), y to the left, z up, origin at the box centre; ``w, l, h`` are the box
size. Each builder adds its parts to a ``PartMesh`` with per-part materials; see catalogue.py for
how the parts make the confusable classes look different.
"""
from __future__ import annotations

import numpy as np

from scenes.synthetic.materials import MAT
from scenes.synthetic.mesh import AXIS_ROT, PartMesh, rot_xyz


def wheels(pm: PartMesh, xs, half_track, r, width, ground):
    for x in xs:
        for y in (-half_track, half_track):
            pm.cyl((x, y, ground + r), r, width, "y", MAT["tyre"], res=12)
            pm.cyl((x, y + np.sign(y) * 0.01, ground + r), 0.55 * r, width, "y", MAT["rim"], res=8)


def car(rng, pm, w, l, h):
    g = -h / 2
    r = 0.18 * h + 0.02
    wheels(pm, (0.32 * l, -0.30 * l), w / 2 - 0.14, r, 0.22, g)
    belt = g + 0.55 * h
    pm.box((0, 0, (g + 0.15 + belt) / 2), (l, 0.97 * w, belt - g - 0.15), MAT["paint"])
    cab_l = rng.uniform(0.42, 0.55) * l
    cab_x = rng.uniform(-0.12, 0.0) * l
    pm.box((cab_x, 0, (belt + h / 2 - 0.05) / 2), (cab_l, 0.86 * w, h / 2 - 0.05 - belt), MAT["glass"])
    pm.box((cab_x, 0, h / 2 - 0.03), (0.85 * cab_l, 0.82 * w, 0.06), MAT["paint"])
    for sx in (1, -1):
        pm.box((sx * (l / 2 - 0.02), 0, g + 0.3), (0.06, 0.98 * w, 0.2), MAT["black_plastic"])
        pm.box((sx * (l / 2 + 0.005), 0, g + 0.3), (0.02, 0.5, 0.12), MAT["plate"])
        for y in (-0.36 * w, 0.36 * w):
            pm.box((sx * (l / 2 + 0.005), y, belt - 0.12), (0.02, 0.28, 0.1),
                   MAT["headlight" if sx > 0 else "taillight"])


def truck(rng, pm, w, l, h, tractor=False):
    g = -h / 2
    r = 0.5
    cab_l = min(2.2, 0.3 * l) if not tractor else 0.4 * l
    wheels(pm, (l / 2 - cab_l / 2, -l / 2 + 1.3, -l / 2 + 2.3), w / 2 - 0.25, r, 0.3, g)
    pm.box((0, 0, g + 0.75), (l, 0.8 * w, 0.35), MAT["black_plastic"])  # chassis
    cab_h = 0.85 * h if not tractor else h
    cx = l / 2 - cab_l / 2
    pm.box((cx, 0, g + 0.9 + (cab_h - 0.9) * 0.3), (cab_l, w, (cab_h - 0.9) * 0.6), MAT["paint"])
    pm.box((cx - 0.15, 0, g + 0.9 + (cab_h - 0.9) * 0.78), (cab_l - 0.3, w * 0.96, (cab_h - 0.9) * 0.36), MAT["paint"])
    pm.box((l / 2 - 0.05, 0, g + 0.9 + (cab_h - 0.9) * 0.75), (0.1, 0.9 * w, (cab_h - 0.9) * 0.42), MAT["glass"])
    for y in (-0.38 * w, 0.38 * w):
        pm.box((l / 2 + 0.005, y, g + 1.0), (0.02, 0.25, 0.15), MAT["headlight"])
    pm.box((l / 2 + 0.005, 0, g + 0.6), (0.02, 0.5, 0.12), MAT["plate"])
    if tractor:
        pm.box((-l / 2 + 1.2, 0, g + 1.0), (1.2, 1.0, 0.12), MAT["metal"])  # fifth wheel
        return
    box_l = l - cab_l - 0.15
    if rng.random() < 0.75:  # box truck: ribbed cargo box
        pm.box((-l / 2 + box_l / 2, 0, (g + 1.0 + h / 2) / 2), (box_l, w, h / 2 - g - 1.0), MAT["cargo"])
    else:  # flatbed with a load
        pm.box((-l / 2 + box_l / 2, 0, g + 1.05), (box_l, w, 0.15), MAT["metal"])
        pm.box((-l / 2 + box_l * 0.45, 0, g + 1.1 + 0.35 * (h + g)), (box_l * 0.7, 0.85 * w, 0.7 * (h / 2 - g - 1.1)),
               MAT["cargo"])
    for y in (-0.4 * w, 0.4 * w):
        pm.box((-l / 2 - 0.005, y, g + 0.9), (0.02, 0.2, 0.15), MAT["taillight"])


def bus(rng, pm, w, l, h):
    g = -h / 2
    wheels(pm, (l / 2 - 2.5, -l / 2 + 3.0), w / 2 - 0.3, 0.5, 0.32, g)
    pm.box((0, 0, (g + 0.35 + h / 2) / 2), (l, w, h / 2 - g - 0.35), MAT["bus_body"])
    z0, z1 = g + 0.42 * h, g + 0.88 * h
    nwin = int((l - 2.5) // 1.45)
    xs = np.linspace(-l / 2 + 0.9, l / 2 - 1.9, nwin)
    for y in (-w / 2 - 0.01, w / 2 + 0.01):
        for x in xs:
            pm.box((x, y, (z0 + z1) / 2), (1.3, 0.03, z1 - z0), MAT["glass"])
    pm.box((l / 2 - 1.2, -w / 2 - 0.012, (g + 0.4 + z1) / 2), (1.0, 0.03, z1 - g - 0.4), MAT["glass"])  # door
    pm.box((l / 2 + 0.01, 0, (g + 0.3 * h + z1) / 2), (0.03, 0.94 * w, z1 - g - 0.3 * h), MAT["glass"])
    pm.box((l / 2 + 0.02, 0, h / 2 - 0.2), (0.03, 0.7 * w, 0.25), MAT["bus_sign"])
    pm.box((-l / 2 - 0.01, 0, (z0 + z1) / 2 + 0.3), (0.03, 0.7 * w, 0.6 * (z1 - z0)), MAT["glass"])
    for sx, m in ((1, "headlight"), (-1, "taillight")):
        for y in (-0.4 * w, 0.4 * w):
            pm.box((sx * (l / 2 + 0.01), y, g + 0.7), (0.02, 0.3, 0.15), MAT[m])


def trailer(rng, pm, w, l, h):
    g = -h / 2
    wheels(pm, (-l / 2 + 1.3, -l / 2 + 2.6, -l / 2 + 3.9), w / 2 - 0.3, 0.5, 0.3, g)
    floor = g + 1.15
    pm.box((0, 0, (floor + h / 2) / 2), (l, w, h / 2 - floor), MAT["trailer_body"])
    pm.box((-l / 2 + 2.6, 0, g + 1.05), (4.5, 0.9 * w, 0.25), MAT["black_plastic"])
    for y in (-0.35 * w, 0.35 * w):  # landing legs
        pm.box((l / 2 - 2.5, y, (g + floor) / 2), (0.15, 0.15, floor - g), MAT["metal"])
    if rng.random() < 0.6:  # company stripe
        for y in (-w / 2 - 0.01, w / 2 + 0.01):
            pm.box((0, y, floor + 0.35 * (h / 2 - floor)), (0.92 * l, 0.02, 0.3), MAT["paint2"])
    for y in (-w / 2 - 0.01, w / 2 + 0.01):  # side underrun guards
        pm.box((0.5, y, g + 0.8), (l - 7.0, 0.03, 0.12), MAT["metal"])
    pm.box((-l / 2 - 0.01, 0, (floor + h / 2) / 2), (0.02, 0.06, h / 2 - floor), MAT["metal"])
    for y in (-0.4 * w, 0.4 * w):
        pm.box((-l / 2 - 0.015, y, floor - 0.1), (0.02, 0.25, 0.12), MAT["taillight"])


def construction(rng, pm, w, l, h):
    g = -h / 2
    if rng.random() < 0.6:  # excavator: tracks, turning house, boom and bucket
        for y in (-w / 2 + 0.35, w / 2 - 0.35):
            pm.box((-0.1 * l, y, g + 0.45), (0.75 * l, 0.7, 0.9), MAT["track"])
        pm.box((-0.2 * l, 0, g + 1.4), (0.5 * l, 0.95 * w, 1.0), MAT["cv_yellow"])
        pm.box((-0.45 * l + 0.3, 0, g + 1.45), (0.6, 0.95 * w, 1.1), MAT["hazard"])
        pm.box((0.0, w / 4, g + 2.2), (1.2, 0.45 * w, 1.3), MAT["glass"])
        pm.box((0.0, w / 4, g + 2.88), (1.25, 0.47 * w, 0.08), MAT["cv_yellow"])
        boom_len = 0.55 * l
        pitch = -np.arctan2(h / 2 - 0.3 - (g + 1.8), boom_len * 0.8)
        pm.box((0.1 * l + boom_len * 0.4, -w / 6, (g + 1.8 + h / 2 - 0.3) / 2), (boom_len, 0.45, 0.5),
               MAT["cv_yellow"], rot_xyz(pitch=pitch))
        pm.box((l / 2 - 0.5, -w / 6, g + 1.3), (0.4, 0.4, 2.2), MAT["cv_yellow"])
        pm.box((l / 2 - 0.45, -w / 6, g + 0.3), (0.9, 1.1, 0.6), MAT["metal"])
    else:  # wheel loader: big wheels, rear engine, central cab, front bucket
        wheels(pm, (0.2 * l, -0.25 * l), w / 2 - 0.35, 0.75, 0.6, g)
        pm.box((-0.2 * l, 0, g + 1.5), (0.5 * l, 0.8 * w, 1.2), MAT["cv_yellow"])
        pm.box((-0.45 * l + 0.25, 0, g + 1.5), (0.5, 0.82 * w, 1.0), MAT["hazard"])
        pm.box((0.02 * l, 0, g + 2.45), (1.3, 0.7 * w, 1.3), MAT["glass"])
        pm.box((0.02 * l, 0, h / 2 - 0.04), (1.35, 0.72 * w, 0.08), MAT["cv_yellow"])
        pm.box((0.3 * l, 0, g + 1.2), (0.2 * l, 0.5 * w, 0.4), MAT["cv_yellow"])
        pm.box((l / 2 - 0.45, 0, g + 0.55), (0.9, w, 0.9), MAT["metal"])


def person(pm, h, g, walking, seated=False, helmet=False):
    """A human figure ``h`` tall standing on z = g (or seated with its hips at z = g)."""
    hip = g + (0.47 * h if not seated else 0.0)
    torso_h, head = 0.30 * h, 0.13 * h
    shoulder = hip + torso_h
    amp = 0.45 if walking else 0.0
    for k, y in enumerate((-0.1, 0.1)):
        if seated:
            pm.box((0.22, y, hip + 0.05), (0.45, 0.13, 0.13), MAT["cloth_bottom"])
            pm.box((0.42, y, hip - 0.2), (0.13, 0.13, 0.45), MAT["cloth_bottom"])
        else:
            v = pm.box((0, y, (g + 0.05 + hip) / 2), (0.14, 0.14, hip - g - 0.05), MAT["cloth_bottom"])
            v2 = pm.box((0.04, y, g + 0.03), (0.25, 0.1, 0.06), MAT["black_plastic"])
            pm.swing((v[0], v2[1]), (0, y, hip), "y", amp, np.pi * k)
    pm.box((0, 0, hip + torso_h / 2), (0.22, 0.4, torso_h), MAT["cloth_top"])
    for k, y in enumerate((-0.24, 0.24)):
        if seated:
            pm.box((0.22, y, shoulder - 0.1), (0.45, 0.09, 0.09), MAT["cloth_top"])
        else:
            v = pm.box((0, y, shoulder - 0.17 * h), (0.09, 0.09, 0.33 * h), MAT["cloth_top"])
            pm.swing(v, (0, y, shoulder), "y", 0.7 * amp, np.pi * (1 - k))
    pm.box((0, 0, shoulder + 0.03), (0.1, 0.1, 0.07), MAT["skin"])
    pm.add("sphere", (0, 0, shoulder + 0.05 + head / 2), (0.8 * head, 0.75 * head, head), MAT["skin"], res=6)
    if helmet:
        pm.add("sphere", (-0.01, 0, shoulder + 0.08 + head / 2), (1.15 * head, 1.05 * head, 1.1 * head),
               MAT["helmet"], res=6)
    else:
        pm.add("sphere", (-0.015, 0, shoulder + 0.1 + head / 2), (0.85 * head, 0.8 * head, 0.75 * head),
               MAT["hair"], res=6)


def motorcycle(rng, pm, w, l, h, rider):
    g = -h / 2
    r = 0.3
    for x in (l / 2 - r - 0.05, -l / 2 + r + 0.05):
        pm.cyl((x, 0, g + r), r, 0.13, "y", MAT["tyre"], res=12)
        pm.cyl((x, 0, g + r), 0.5 * r, 0.15, "y", MAT["chrome"], res=8)
    pm.box((0, 0, g + 0.45), (0.6, 0.3, 0.35), MAT["chrome"])                     # engine
    pm.box((0.1, 0, g + 0.72), (0.55, 0.32, 0.22), MAT["paint"])                   # tank
    pm.box((-0.35, 0, g + 0.72), (0.6, 0.26, 0.12), MAT["black_plastic"])          # seat
    pm.box((-l / 2 + 0.3, 0, g + 0.65), (0.5, 0.2, 0.15), MAT["paint"])            # tail
    pm.box((l / 2 - 0.42, 0, g + 0.62), (0.06, 0.08, 0.62), MAT["chrome"], rot_xyz(pitch=-0.4))
    pm.cyl((l / 2 - 0.5, 0, g + 0.95), 0.02, 0.7, "y", MAT["black_plastic"], res=6)
    pm.box((l / 2 - 0.35, 0, g + 0.85), (0.1, 0.16, 0.14), MAT["headlight"])
    if rider:
        person(pm, rng.uniform(1.6, 1.85), g + 0.78, False, seated=True, helmet=True)


def bicycle(rng, pm, w, l, h, rider):
    g = -h / 2
    r = 0.34
    xf, xr = l / 2 - r - 0.02, -l / 2 + r + 0.02
    ring = AXIS_ROT["y"]
    for x in (xf, xr):
        pm.add("torus", (x, 0, g + r), (2 * r, 2 * r, 2 * r), MAT["tyre"], ring, res=16, extra=0.035)
        pm.cyl((x, 0, g + r), 0.04, 0.1, "y", MAT["chrome"], res=6)
    bb = np.array([xr + 0.42, 0, g + r])          # bottom bracket
    seat = np.array([xr + 0.3, 0, g + r + 0.55])
    head = np.array([xf - 0.2, 0, g + r + 0.6])
    for a, b in ((bb, seat), (seat, head), (bb, head), (bb, (xr, 0, g + r)), (seat, (xr, 0, g + r)),
                 (head, (xf, 0, g + r))):
        tube(pm, np.asarray(a, float), np.asarray(b, float), 0.022, MAT["bike_frame"])
    pm.box(seat + [0, 0, 0.04], (0.24, 0.12, 0.05), MAT["black_plastic"])
    pm.cyl(head + [0.02, 0, 0.06], 0.015, 0.5, "y", MAT["black_plastic"], res=6)
    if rider:
        person(pm, rng.uniform(1.6, 1.85), seat[2] + 0.06, False, seated=True, helmet=rng.random() < 0.6)


def tube(pm, a, b, radius, material):
    d = b - a
    length = np.linalg.norm(d)
    z = d / length
    x = np.cross([0, 1, 0], z) if abs(z[1]) < 0.9 else np.cross([1, 0, 0], z)
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(z, x), z], axis=1)
    pm.add("cylinder", (a + b) / 2, (2 * radius, 2 * radius, length), material, rot, res=6)


def cone(rng, pm, w, l, h):
    g = -h / 2
    pm.box((0, 0, g + 0.02), (l, w, 0.04), MAT["black_plastic"])
    pm.add("cone", (0, 0, g + 0.04 + (h - 0.04) / 2), (0.8 * w, 0.8 * l, h - 0.04), MAT["cone"], res=12)


def barrier(rng, pm, w, l, h):
    g = -h / 2
    if rng.random() < 0.6:  # water-filled jersey barrier; its long side is the box width (y)
        pm.box((0, 0, g + 0.25 * h), (l, w, 0.5 * h), MAT["barrier"])
        pm.box((0, 0, g + 0.75 * h), (0.55 * l, w, 0.5 * h), MAT["barrier"])
    else:  # plank barrier on feet
        for y in (-w / 2 + 0.15, w / 2 - 0.15):
            pm.box((0, y, g + 0.03), (l, 0.2, 0.06), MAT["black_plastic"])
            pm.box((0, y, g + h / 2), (0.06, 0.06, h), MAT["metal"])
        for z in (g + 0.55 * h, g + 0.88 * h):
            pm.box((0.04, 0, z), (0.04, w, 0.2 * h), MAT["barrier"])


def distractor(rng, pm, kind, size):
    w, l, h = size
    if kind == "pole":
        pm.cyl((0, 0, 0), w / 2, h, "z", MAT["metal"])
        pm.cyl((0.6, 0, h / 2 - 0.1), 0.04, 1.2, "x", MAT["metal"], res=6)
        pm.box((1.15, 0, h / 2 - 0.16), (0.5, 0.22, 0.1), MAT["lamp"])
    elif kind == "sign":
        pm.cyl((0, 0, -0.3), 0.035, h - 0.6, "z", MAT["metal"], res=6)
        pm.box((0, 0, h / 2 - 0.35), (0.04, w, 0.7), MAT["sign"])
    elif kind == "bollard":
        pm.cyl((0, 0, 0), w / 2, h, "z", MAT["bollard"], res=10)
    elif kind == "bin":
        pm.box((0, 0, -0.04), (l, w, h - 0.08), MAT["bin"])
        pm.box((0, 0, h / 2 - 0.04), (1.05 * l, 1.05 * w, 0.08), MAT["black_plastic"])
    elif kind == "container":
        pm.box((0, 0, 0), (l, w, h), MAT["container"])
    elif kind == "low_wall":
        pm.box((0, 0, 0), (l, w, h), MAT["brick"] if rng.random() < 0.5 else MAT["concrete"])
    else:
        raise ValueError(kind)
