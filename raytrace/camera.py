"""Camera and sampling: a pinhole camera, and where in each pixel its samples fall.

Image conventions: pixel (x, y) has x to the right and y downwards, and covers
[x, x+1) x [y, y+1) in raster space; its index in a flattened image is ``y * width + x``.
Camera space: the camera looks along -w, with u to the right and v up (Shirley & Marschner's
viewing chapter). ``fov`` is the vertical field of view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import config
from .scene.model import Camera


@dataclass(frozen=True)
class CameraFrame:
    """A camera resolved for one image size. Vectors are world-space float64 (3,)."""

    origin: np.ndarray
    u: np.ndarray          # right, scaled by the half-width of the image plane at distance 1
    v: np.ndarray          # up, scaled by the half-height (tan(fov/2))
    forward: np.ndarray    # unit view direction, -w
    width: int
    height: int

    @classmethod
    def from_camera(cls, camera: Camera, width: int, height: int) -> "CameraFrame":
        eye = np.asarray(camera.position, dtype=np.float64)
        forward = np.asarray(camera.look_at, dtype=np.float64) - eye
        forward /= np.linalg.norm(forward)
        right = _cross(forward, np.asarray(camera.up, dtype=np.float64))
        right /= np.linalg.norm(right)
        up = _cross(right, forward)
        half_h = math.tan(math.radians(camera.fov) / 2.0)
        half_w = half_h * width / height
        return cls(eye, right * half_w, up * half_h, forward, width, height)

    def directions(self, pixel: np.ndarray, offset: np.ndarray, dtype=np.float64,
                   samples: int = 1) -> np.ndarray:
        """Unit world-space directions (N, 3), row-major, of rays through raster points.

        ``pixel``: flattened pixel indices, one per ray or (with ``samples``) one per
        ``samples`` consecutive rays; ``offset``: (N, 2) position inside the pixel, each in
        [0, 1) (0.5, 0.5 is the centre). Computed in float64 (kernels.directions).
        """
        from . import kernels

        out = np.empty((len(offset), 3), dtype)
        kernels.directions(np.asarray(pixel, np.int64), np.ascontiguousarray(offset, np.float64),
                           samples, self.width, self.height, self.forward, self.u, self.v, out)
        return out

    def project(self, points: np.ndarray) -> np.ndarray:
        """Raster coordinates (N, 2) (x right, y down, in pixels) of world points in front."""
        rel = np.asarray(points, dtype=np.float64) - self.origin
        z = rel @ self.forward
        sx = (rel @ self.u) / (z * (self.u @ self.u))
        sy = (rel @ self.v) / (z * (self.v @ self.v))
        return np.stack([(sx + 1.0) * 0.5 * self.width, (1.0 - sy) * 0.5 * self.height], axis=1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two (3,) float64 vectors: np.cross's products and differences, bit for bit,
    without its axis handling (about 60 µs a call, twice per frame)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def stratification(samples: int) -> tuple[int, int]:
    """Grid (columns, rows) of the strata for ``samples`` per pixel: the most nearly square
    factorisation, e.g. 16 -> 4x4, 8 -> 4x2, 7 -> 7x1."""
    rows = max(d for d in range(1, int(math.isqrt(samples)) + 1) if samples % d == 0)
    return samples // rows, rows


def sample_offsets(pixel: np.ndarray, samples: int, seed: int = config.SAMPLE_SEED) -> np.ndarray:
    """Positions (P, samples, 2) in [0, 1)^2 of each pixel's samples.

    One sample: the pixel centre. More: stratified and jittered, one sample per cell of a
    ``stratification(samples)`` grid, the jitter a hash of (seed, pixel, sample) (SplitMix64's
    finaliser, Steele et al. 2014; kernels.sample_offsets), so every pixel gets the same samples
    in every run, whatever the tiling or the thread count.
    """
    from . import kernels

    cols, rows = stratification(samples)
    out = np.empty((len(pixel) * samples, 2))
    kernels.sample_offsets(np.asarray(pixel, np.int64), samples, cols, rows, seed, out)
    return out.reshape(len(pixel), samples, 2)
