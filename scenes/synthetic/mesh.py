"""Triangle meshes from primitives, and the raycasting scenes that hold them.

Every object is a handful of primitives (boxes, cylinders, cones, spheres, tori) in its own frame, each
triangle tagged with a material id. A ``SceneMesh`` is many such meshes placed in the world, with per
triangle the owner (annotated object index, or -1) and the index of a *frame* (pose + size + colours)
that texturing uses to find the hit point's local coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import open3d as o3d


@lru_cache(maxsize=None)
def _unit(shape: str, res: int, extra: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit primitives centred at the origin: box [-.5,.5]^3, cylinder/cone r=.5 h=1 along z, sphere r=.5."""
    G = o3d.geometry.TriangleMesh
    if shape == "box":
        m = G.create_box(1.0, 1.0, 1.0)
        v = np.asarray(m.vertices) - 0.5
    elif shape == "cylinder":
        m = G.create_cylinder(radius=0.5, height=1.0, resolution=res, split=1)
        v = np.asarray(m.vertices)
    elif shape == "cone":
        m = G.create_cone(radius=0.5, height=1.0, resolution=res, split=1)
        v = np.asarray(m.vertices) - [0, 0, 0.5]
    elif shape == "sphere":
        m = G.create_sphere(radius=0.5, resolution=res)
        v = np.asarray(m.vertices)
    elif shape == "torus":  # ring radius 0.5 in the xy plane, tube radius `extra`
        m = G.create_torus(torus_radius=0.5, tube_radius=extra, radial_resolution=res, tubular_resolution=6)
        v = np.asarray(m.vertices)
    else:
        raise ValueError(f"unknown primitive {shape!r}")
    return v.astype(np.float64), np.asarray(m.triangles).astype(np.int64)


def rot_xyz(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


# Axis rotations that turn the unit primitives' z axis onto x or y (wheels, poles, tubes).
AXIS_ROT = {"z": np.eye(3), "x": rot_xyz(pitch=np.pi / 2), "y": rot_xyz(roll=np.pi / 2)}


@dataclass
class Swing:
    """Vertices [v0, v1) that swing about ``pivot`` around ``axis`` (walking legs and arms)."""
    v0: int
    v1: int
    pivot: np.ndarray
    axis: str
    amplitude: float
    phase: float


@dataclass
class PartMesh:
    """A mesh in an object's local frame (x along the length, y across, z up, origin at the box centre)."""
    vertices: list = field(default_factory=list)
    triangles: list = field(default_factory=list)
    materials: list = field(default_factory=list)
    swings: list = field(default_factory=list)
    _nv: int = 0

    def add(self, shape: str, center, size, material: int, rot: np.ndarray | None = None, res: int = 10,
            extra: float = 0.0) -> tuple[int, int]:
        """Add a primitive scaled by ``size`` (extent along its own x, y, z), rotated, then moved to ``center``.

        Returns the vertex range it occupies (for ``swing``).
        """
        v, f = _unit(shape, res, extra)
        v = v * np.asarray(size, np.float64)
        if rot is not None:
            v = v @ np.asarray(rot).T
        v = v + np.asarray(center, np.float64)
        start = self._nv
        self.vertices.append(v)
        self.triangles.append(f + start)
        self.materials.append(np.full(len(f), material, np.int16))
        self._nv += len(v)
        return start, self._nv

    def box(self, center, size, material, rot=None):
        return self.add("box", center, size, material, rot)

    def cyl(self, center, radius, length, axis, material, res=10):
        return self.add("cylinder", center, (2 * radius, 2 * radius, length), material, AXIS_ROT[axis], res)

    def swing(self, vrange: tuple[int, int], pivot, axis: str, amplitude: float, phase: float) -> None:
        self.swings.append(Swing(vrange[0], vrange[1], np.asarray(pivot, np.float64), axis, amplitude, phase))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.concatenate(self.vertices), np.concatenate(self.triangles),
                np.concatenate(self.materials))


def posed_vertices(v: np.ndarray, swings: list[Swing], gait_phase: float) -> np.ndarray:
    """Local vertices with the swinging parts rotated for ``gait_phase`` (radians); no copy when none swing."""
    if not swings or gait_phase is None:
        return v
    v = v.copy()
    for s in swings:
        ang = s.amplitude * np.sin(gait_phase + s.phase)
        r = {"y": rot_xyz(pitch=ang), "x": rot_xyz(roll=ang)}[s.axis]
        v[s.v0:s.v1] = (v[s.v0:s.v1] - s.pivot) @ r.T + s.pivot
    return v


@dataclass
class SceneMesh:
    """World-frame triangles with per-triangle material, owner and frame, ready for raycasting.

    ``frames``: float64 [K, 8] (tx, ty, tz, cos yaw, sin yaw, w, l, h) world -> local per frame;
    ``frame_colors``: float32 [K, 4, 3] the four colour slots materials draw from; ``frame_seed``: int64 [K].
    """
    vertices: np.ndarray
    triangles: np.ndarray
    tri_material: np.ndarray
    tri_owner: np.ndarray
    tri_frame: np.ndarray
    frames: np.ndarray
    frame_colors: np.ndarray
    frame_seed: np.ndarray
    _scene: o3d.t.geometry.RaycastingScene | None = None
    _tensors: tuple | None = None

    @property
    def tensors(self) -> tuple:
        """(vertices float32, triangles uint32) as open3d tensors, converted once."""
        if self._tensors is None:
            self._tensors = (o3d.core.Tensor(np.ascontiguousarray(self.vertices, np.float32)),
                             o3d.core.Tensor(np.ascontiguousarray(self.triangles, np.uint32)))
        return self._tensors

    @property
    def scene(self) -> o3d.t.geometry.RaycastingScene:
        if self._scene is None:
            self._scene = o3d.t.geometry.RaycastingScene()
            if len(self.triangles):
                self._scene.add_triangles(*self.tensors)
        return self._scene

    def cast(self, origins: np.ndarray, dirs: np.ndarray, nthreads: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits: t [N] (inf = miss), triangle index [N] (-1 = miss), face normal [N, 3]."""
        n = len(dirs)
        if not len(self.triangles) or n == 0:
            return np.full(n, np.inf, np.float32), np.full(n, -1, np.int64), np.zeros((n, 3), np.float32)
        rays = np.empty((n, 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = dirs
        out = self.scene.cast_rays(o3d.core.Tensor(rays), nthreads=nthreads)
        t = out["t_hit"].numpy()
        prim = out["primitive_ids"].numpy().astype(np.int64)
        prim[~np.isfinite(t)] = -1
        return t, prim, out["primitive_normals"].numpy()


class MeshAccumulator:
    """Collects placed meshes into one ``SceneMesh``."""

    def __init__(self):
        self.v, self.f, self.mat, self.owner, self.fr = [], [], [], [], []
        self.frames, self.colors, self.seeds = [], [], []
        self.nv = 0

    def add_frame(self, pos, yaw: float, size, colors=None, seed: int = 0) -> int:
        c = np.zeros((4, 3), np.float32)
        if colors is not None:
            c[:len(colors)] = np.asarray(colors, np.float32)
        self.frames.append([pos[0], pos[1], pos[2], np.cos(yaw), np.sin(yaw), size[0], size[1], size[2]])
        self.colors.append(c)
        self.seeds.append(seed)
        return len(self.frames) - 1

    def add(self, v_local: np.ndarray, f: np.ndarray, mat: np.ndarray, pos, yaw: float, owner: int,
            frame: int) -> None:
        c, s = np.cos(yaw), np.sin(yaw)
        vw = np.empty_like(v_local)
        vw[:, 0] = c * v_local[:, 0] - s * v_local[:, 1] + pos[0]
        vw[:, 1] = s * v_local[:, 0] + c * v_local[:, 1] + pos[1]
        vw[:, 2] = v_local[:, 2] + pos[2]
        self.v.append(vw)
        self.f.append(f + self.nv)
        self.mat.append(mat)
        self.owner.append(np.full(len(f), owner, np.int32))
        self.fr.append(np.full(len(f), frame, np.int32))
        self.nv += len(vw)

    def build(self) -> SceneMesh:
        if not self.f:
            e = np.zeros(0, np.int32)
            return SceneMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), e.astype(np.int16), e, e,
                             np.zeros((0, 8)), np.zeros((0, 4, 3), np.float32), np.zeros(0, np.int64))
        return SceneMesh(np.concatenate(self.v), np.concatenate(self.f), np.concatenate(self.mat),
                         np.concatenate(self.owner), np.concatenate(self.fr),
                         np.asarray(self.frames, np.float64).reshape(-1, 8),
                         np.asarray(self.colors, np.float32).reshape(-1, 4, 3), np.asarray(self.seeds, np.int64))


@dataclass
class Hits:
    """First hits of a batch of rays against a ``RayWorld``: per ray t (inf = miss), face normal, and the
    hit triangle's material, owner (annotated object index or -1) and frame (index into ``RayWorld.frames``)."""
    t: np.ndarray
    normal: np.ndarray
    material: np.ndarray
    owner: np.ndarray
    frame: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t)


class RayWorld:
    """The static mesh (assembled once per scene) and the dynamic one (objects posed at one timestamp).

    ``merged=True`` (the default) builds one raycasting scene holding both, once per timestamp;
    ``merged=False`` casts against a static scene built once and a small dynamic one. On the benchmark
    preset the two cost the same CPU per keyframe within noise (merged 1.00-1.15x faster over four
    runs of scripts/bench_synthetic.py): rebuilding ~50k triangles takes a few milliseconds, about
    what the second BVH traversal per ray costs.
    """

    def __init__(self, static: SceneMesh, dynamic: SceneMesh, nthreads: int = 1, merged: bool = True):
        self.static, self.dynamic, self.nthreads, self.merged = static, dynamic, nthreads, merged
        self.frames = np.concatenate([static.frames, dynamic.frames]).astype(np.float32)
        self.frame_colors = np.concatenate([static.frame_colors, dynamic.frame_colors])
        self.frame_seed = np.concatenate([static.frame_seed, dynamic.frame_seed])
        self._n_static = len(static.triangles)
        # per-triangle tables of both meshes, dynamic after static; the last row answers misses
        self.tri_material = np.concatenate([static.tri_material, dynamic.tri_material, [0]]).astype(np.int16)
        self.tri_owner = np.concatenate([static.tri_owner, dynamic.tri_owner, [-1]]).astype(np.int32)
        self.tri_frame = np.concatenate([static.tri_frame, dynamic.tri_frame + len(static.frames), [0]]).astype(np.int32)
        self._scene = None
        if merged and len(dynamic.triangles):
            self._scene = o3d.t.geometry.RaycastingScene()
            self._geom_static = self._scene.add_triangles(*static.tensors) if len(static.triangles) else -1
            self._scene.add_triangles(*dynamic.tensors)

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        n = len(dirs)
        rays = np.empty((n, 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = dirs
        tensor = o3d.core.Tensor(rays)
        if self._scene is not None:
            out = self._scene.cast_rays(tensor, nthreads=self.nthreads)
            t = out["t_hit"].numpy()
            prim = out["primitive_ids"].numpy().astype(np.int64)
            dyn = out["geometry_ids"].numpy() != self._geom_static
            prim = np.where(dyn, prim + self._n_static, prim)
            normal = out["primitive_normals"].numpy()
        else:
            t, prim, normal = self._one(self.static, tensor, n)
            if len(self.dynamic.triangles):
                t1, p1, n1 = self._one(self.dynamic, tensor, n)
                dyn = t1 < t
                t = np.where(dyn, t1, t)
                prim = np.where(dyn, p1 + self._n_static, prim)
                normal = np.where(dyn[:, None], n1, normal)
        prim = np.where(np.isfinite(t), prim, len(self.tri_material) - 1)
        return Hits(t, normal, self.tri_material[prim], self.tri_owner[prim], self.tri_frame[prim])

    def _one(self, mesh: SceneMesh, tensor, n: int):
        if not len(mesh.triangles):
            return np.full(n, np.inf, np.float32), np.zeros(n, np.int64), np.zeros((n, 3), np.float32)
        out = mesh.scene.cast_rays(tensor, nthreads=self.nthreads)
        return out["t_hit"].numpy(), out["primitive_ids"].numpy().astype(np.int64), out["primitive_normals"].numpy()
