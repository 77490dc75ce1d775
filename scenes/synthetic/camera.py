"""The camera renderer: one ray per pixel through the real rig's intrinsics, first hits shaded, then the
sensor: exposure, gamma, vignetting, lens blur, read + shot noise and JPEG.

Rays go through pixel centres at integer (u, v), the OpenCV convention ``scenes.geometry.project_points``
uses, so a 3D point projected with the rig's calibration lands on the pixel whose ray hit it. Besides
the image, a render yields per pixel the owner (annotated object index or -1) of the visible surface
and its camera-frame depth: the occlusion-resolved instance masks and the camera's own depth map.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from scenes.rig import CameraCalib
from scenes.synthetic.config import CameraConfig
from scenes.synthetic.layout import GroundRaster
from scenes.synthetic.mesh import RayWorld
from scenes.synthetic.shading import Lighting, shade


# 255 * v ** (1 / 2.2) tabulated over u = sqrt(v), where it is smooth enough to interpolate linearly
_GAMMA_LUT = (255.0 * np.linspace(0.0, 1.0, 1025) ** (2 / 2.2)).astype(np.float32)


@numba.njit(cache=True)
def _tone(radiance, vignette, gain, lut):
    """Linear radiance [H, W, 3] -> gamma-encoded 0-255 float32, after gain and vignetting."""
    h, w, _ = radiance.shape
    n = len(lut) - 1
    out = np.empty((h, w, 3), np.float32)
    for i in range(h):
        for j in range(w):
            for c in range(3):
                v = min(max(radiance[i, j, c] * gain[c] * vignette[i, j], 0.0), 1.0)
                u = np.sqrt(v) * n
                k = min(int(u), n - 1)
                f = u - k
                out[i, j, c] = lut[k] * (1 - f) + lut[k + 1] * f
    return out


@numba.njit(cache=True)
def _noise(x, z, read2, shot2):
    """Add read + shot noise (``z`` standard normal) and quantise to uint8."""
    h, w, _ = x.shape
    out = np.empty((h, w, 3), np.uint8)
    for i in range(h):
        for j in range(w):
            for c in range(3):
                v = x[i, j, c]
                v = v + np.sqrt(read2 + shot2 * max(v, 0.0)) * z[i, j, c]
                out[i, j, c] = np.uint8(min(max(np.round(v), 0.0), 255.0))
    return out


@dataclass
class Render:
    image: np.ndarray   # [H, W, 3] uint8 RGB
    owner: np.ndarray   # [H, W] int32, -1 where no annotated object is visible
    depth: np.ndarray   # [H, W] float32 camera-frame z of the visible surface (inf = sky)


class Camera:
    def __init__(self, calib: CameraCalib, cfg: CameraConfig):
        self.calib, self.cfg = calib, cfg
        self.width, self.height = calib.width, calib.height
        k = calib.intrinsic
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        d = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
        norm = np.linalg.norm(d, axis=1)
        self.dirs_cam = (d / norm[:, None]).astype(np.float32)  # [H*W, 3] unit rays in the camera frame
        self.cos = (1.0 / norm).astype(np.float32)  # camera z per unit of ray length
        yy, xx = np.mgrid[0:self.height, 0:self.width]
        r2 = ((xx - self.width / 2) ** 2 + (yy - self.height / 2) ** 2) / ((self.width / 2) ** 2 + (self.height / 2) ** 2)
        self.vignette = (1.0 - 0.22 * r2).astype(np.float32)[..., None]

    def render(self, world: RayWorld, cam2world: np.ndarray, light: Lighting, ground: GroundRaster,
               rng: np.random.Generator, shadow=None) -> Render:
        dirs = np.einsum("ij,kj->ik", self.dirs_cam, cam2world[:3, :3].astype(np.float32))  # BLAS is slow at K=3
        origin = cam2world[:3, 3]
        hits = world.cast(np.broadcast_to(origin, dirs.shape), dirs)
        radiance, _ = shade(world, hits, origin, dirs, light, ground, shadow)
        h, w = self.height, self.width
        owner = hits.owner.reshape(h, w).astype(np.int32)
        owner[~hits.hit.reshape(h, w)] = -1
        depth = (hits.t * self.cos).reshape(h, w).astype(np.float32)
        return Render(self.expose(radiance.reshape(h, w, 3), rng), owner, depth)

    def expose(self, radiance: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Linear radiance -> 8-bit RGB: exposure and white balance, vignetting, gamma, lens blur, then
        read + shot noise."""
        cfg = self.cfg
        gain = ((1.0 + cfg.exposure_jitter * rng.uniform(-1, 1)) * (1.0 + 0.03 * rng.uniform(-1, 1, 3))).astype(np.float32)
        x = _tone(np.ascontiguousarray(radiance, np.float32), self.vignette[..., 0], gain, _GAMMA_LUT)
        if cfg.blur_sigma > 0:
            x = cv2.GaussianBlur(x, (0, 0), cfg.blur_sigma)
        z = rng.standard_normal(x.shape, dtype=np.float32)
        return _noise(x, z, np.float32(cfg.noise_sigma ** 2), np.float32(cfg.shot_noise ** 2))

    def encode_jpeg(self, image: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, self.cfg.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()
