"""The object catalogue: a mesh from primitives for each detection class and each distractor.

Sizes follow the nuScenes per-class mean sizes (the anchor sizes of public nuScenes detection configs) with per-class spread. Shapes are chosen so the
confusable pairs stay confusable in a sparse point cloud (a bin is pedestrian-sized, a bollard cone-sized,
a container truck-sized, a low wall barrier-high) while the parts and materials that tell them apart in
the cameras differ: a bus's livery and window band vs a truck's cab and ribbed box vs a trailer's bare
box on rear axles vs a construction machine's yellow body and boom; a bicycle's thin tube frame and
ring wheels vs a motorcycle's solid body; a cone's orange and white bands vs a bollard's dark metal.
Local frame: x along the length (forward), y to the left, z up, origin at the box centre.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.classes import CLASS_TO_ID
from scenes.synthetic import materials as M
from scenes.synthetic import shapes as S
from scenes.synthetic.materials import pick
from scenes.synthetic.mesh import PartMesh, Swing

# mean [l, w, h] (nuScenes per-class means, as public detection configs use for anchors) and relative spread per class
MEAN_LWH = {"car": (4.61, 1.95, 1.72), "truck": (6.74, 2.46, 2.73), "bus": (11.19, 2.94, 3.47),
            "trailer": (12.01, 2.87, 3.82), "construction_vehicle": (6.38, 2.73, 3.13),
            "pedestrian": (0.73, 0.66, 1.76), "motorcycle": (2.10, 0.76, 1.44), "bicycle": (1.68, 0.60, 1.27),
            "traffic_cone": (0.40, 0.40, 1.06), "barrier": (0.49, 2.49, 0.98)}
SPREAD = {"car": 0.07, "truck": 0.15, "bus": 0.08, "trailer": 0.12, "construction_vehicle": 0.12,
          "pedestrian": 0.06, "motorcycle": 0.07, "bicycle": 0.05, "traffic_cone": 0.12, "barrier": 0.10}
CATEGORY = {"car": "vehicle.car", "truck": "vehicle.truck", "bus": "vehicle.bus.rigid", "trailer": "vehicle.trailer",
            "construction_vehicle": "vehicle.construction", "pedestrian": "human.pedestrian.adult",
            "motorcycle": "vehicle.motorcycle", "bicycle": "vehicle.bicycle",
            "traffic_cone": "movable_object.trafficcone", "barrier": "movable_object.barrier"}
DISTRACTORS = ("pole", "sign", "bollard", "bin", "container", "low_wall")


@dataclass
class ObjectModel:
    kind: str
    label: int                 # detection class id, -1 for a distractor
    category: str | None
    size: np.ndarray           # [w, l, h] of the annotation box
    vertices: np.ndarray       # [V, 3] local
    triangles: np.ndarray      # [T, 3]
    materials: np.ndarray      # [T]
    swings: list[Swing]
    colors: np.ndarray         # [4, 3] colour slots
    rider: bool = False


def sample_size(rng: np.random.Generator, cls: str) -> np.ndarray:
    l, w, h = MEAN_LWH[cls]
    f = np.clip(rng.normal(1.0, SPREAD[cls], 3) * [1, 0.5, 0.7] + [0, 0.5, 0.3], 0.7, 1.4)
    f[1] = 0.5 * f[1] + 0.5 * f[0]  # width and height follow length a little
    return np.array([w * f[1], l * f[0], h * f[2]])


DISTRACTOR_SIZE = {  # (w, l, h) ranges
    "pole": ((0.15, 0.3), None, (5.0, 8.5)), "sign": ((0.5, 0.8), None, (2.2, 3.0)),
    "bollard": ((0.15, 0.25), None, (0.8, 1.05)), "bin": ((0.5, 0.7), (0.5, 0.7), (0.9, 1.2)),
    "container": ((1.6, 2.5), (2.0, 6.1), (1.3, 2.6)), "low_wall": ((0.3, 0.5), (4.0, 14.0), (0.6, 1.1)),
}


def make_distractor(rng: np.random.Generator, kind: str) -> ObjectModel:
    wr, lr, hr = DISTRACTOR_SIZE[kind]
    w = rng.uniform(*wr)
    l = rng.uniform(*lr) if lr else w
    h = rng.uniform(*hr)
    if kind == "container" and l > 4:
        w, h = 2.44, 2.59
    size = np.array([w, l, h])
    pm = PartMesh()
    S.distractor(rng, pm, kind, size)
    palette = {"bin": M.BIN, "container": M.CONTAINER, "sign": M.SIGN}.get(kind, M.CONTAINER)
    colors = np.stack([pick(rng, palette), pick(rng, palette), np.zeros(3, np.float32), np.zeros(3, np.float32)])
    v, f, m = pm.arrays()
    return ObjectModel(kind, -1, None, size, v, f, m, pm.swings, colors)


def make_object(rng: np.random.Generator, cls: str, walking: bool = False, rider: bool = False,
                tractor: bool = False, size: np.ndarray | None = None) -> ObjectModel:
    """A detection-class object; ``walking`` animates a pedestrian, ``rider`` seats one on a cycle."""
    size = sample_size(rng, cls) if size is None else np.asarray(size, np.float64)
    if cls == "pedestrian" and rng.random() < 0.08:
        size = size * [0.8, 0.8, rng.uniform(0.6, 0.75)]  # children
    if cls in ("bicycle", "motorcycle"):
        size[2] = size[2] * (1.3 if rider else 0.82)
    if tractor:
        size[1] = min(size[1], 6.2)
    w, l, h = size
    pm = PartMesh()
    colors = np.zeros((4, 3), np.float32)
    if cls == "car":
        colors[0] = pick(rng, M.CAR_PAINT)
        S.car(rng, pm, w, l, h)
    elif cls == "truck":
        colors[0], colors[1] = pick(rng, M.TRUCK_CAB), pick(rng, M.TRUCK_BOX)
        S.truck(rng, pm, w, l, h, tractor)
    elif cls == "bus":
        colors[0], colors[1] = pick(rng, M.BUS_BODY), pick(rng, M.BUS_BAND)
        S.bus(rng, pm, w, l, h)
    elif cls == "trailer":
        colors[0], colors[1] = pick(rng, M.TRAILER), pick(rng, M.BUS_BAND)
        S.trailer(rng, pm, w, l, h)
    elif cls == "construction_vehicle":
        colors[0] = pick(rng, M.CV_BODY)
        S.construction(rng, pm, w, l, h)
    elif cls == "pedestrian":
        colors[0] = pick(rng, M.HIVIS if rng.random() < 0.08 else M.CLOTH)
        colors[1], colors[2], colors[3] = pick(rng, M.CLOTH), pick(rng, M.SKIN), pick(rng, M.HAIR)
        S.person(pm, h, -h / 2, walking)
    elif cls in ("motorcycle", "bicycle"):
        colors[0] = pick(rng, M.MOTO_BODY if cls == "motorcycle" else M.BIKE_FRAME)
        colors[1], colors[2], colors[3] = pick(rng, M.CLOTH), pick(rng, M.SKIN), pick(rng, M.CLOTH)
        (S.motorcycle if cls == "motorcycle" else S.bicycle)(rng, pm, w, l, h, rider)
    elif cls == "traffic_cone":
        S.cone(rng, pm, w, l, h)
    elif cls == "barrier":
        colors[0] = pick(rng, M.BARRIER)
        S.barrier(rng, pm, w, l, h)
    else:
        raise ValueError(f"unknown class {cls!r}")
    v, f, m = pm.arrays()
    v, size, shift = _tighten(v, size, keep_xy=cls == "pedestrian")
    for sw in pm.swings:
        sw.pivot = sw.pivot - shift
    return ObjectModel(cls, CLASS_TO_ID[cls], CATEGORY[cls], size, v, f, m, pm.swings, colors, rider)


def _tighten(v: np.ndarray, size: np.ndarray, keep_xy: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Re-centre the mesh on its extents so the annotation box fits it tightly (a pedestrian keeps its
    sampled footprint, which covers the swing of its limbs)."""
    lo, hi = v.min(0), v.max(0)
    centre = (lo + hi) / 2
    ext = hi - lo
    new = np.array([ext[1], ext[0], ext[2]])
    if keep_xy:
        centre[:2] = 0
        new[:2] = np.maximum(size[:2], [2 * np.abs(v[:, 1]).max(), 2 * np.abs(v[:, 0]).max()])
    return v - centre, new, centre
