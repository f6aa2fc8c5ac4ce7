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
from .scene import Camera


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
        right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        half_h = math.tan(math.radians(camera.fov) / 2.0)
        half_w = half_h * width / height
        return cls(eye, right * half_w, up * half_h, forward, width, height)

    def directions(self, pixel: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """Unit world-space directions (N, 3) float64 of rays through raster points.

        ``pixel``: (N,) flattened pixel indices; ``offset``: (N, 2) position inside the pixel,
        each in [0, 1) (0.5, 0.5 is the centre).
        The result is component-major (Fortran order), the layout NumPy is fastest on for
        3-vectors (see surface.py).
        """
        row, col = np.divmod(pixel, self.width)
        sx = (col + offset[:, 0]) * (2.0 / self.width) - 1.0       # -1 left edge, +1 right edge
        sy = 1.0 - (row + offset[:, 1]) * (2.0 / self.height)      # +1 top edge, -1 bottom edge
        d = np.empty((3, len(sx)))
        for j in range(3):
            d[j] = self.forward[j] + sx * self.u[j] + sy * self.v[j]
        d *= 1.0 / np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        return d.T

    def project(self, points: np.ndarray) -> np.ndarray:
        """Raster coordinates (N, 2) (x right, y down, in pixels) of world points in front."""
        rel = np.asarray(points, dtype=np.float64) - self.origin
        z = rel @ self.forward
        sx = (rel @ self.u) / (z * (self.u @ self.u))
        sy = (rel @ self.v) / (z * (self.v @ self.v))
        return np.stack([(sx + 1.0) * 0.5 * self.width, (1.0 - sy) * 0.5 * self.height], axis=1)


def stratification(samples: int) -> tuple[int, int]:
    """Grid (columns, rows) of the strata for ``samples`` per pixel: the most nearly square
    factorisation, e.g. 16 -> 4x4, 8 -> 4x2, 7 -> 7x1."""
    rows = max(d for d in range(1, int(math.isqrt(samples)) + 1) if samples % d == 0)
    return samples // rows, rows


def sample_offsets(pixel: np.ndarray, samples: int, seed: int = config.SAMPLE_SEED) -> np.ndarray:
    """Positions (P, samples, 2) in [0, 1)^2 of each pixel's samples.

    One sample: the pixel centre. More: stratified and jittered, one sample per cell of a
    ``stratification(samples)`` grid, the jitter a hash of (seed, pixel, sample), so every pixel
    gets the same samples in every run, whatever the tiling or the thread count.
    """
    pixel = np.asarray(pixel, dtype=np.uint64)
    if samples == 1:
        return np.full((len(pixel), 1, 2), 0.5)
    cols, rows = stratification(samples)
    s = np.arange(samples, dtype=np.uint64)
    key = pixel[:, None] * np.uint64(samples) + s[None, :]
    jx = uniform_hash(key, seed, 0)
    jy = uniform_hash(key, seed, 1)
    cx = (s % np.uint64(cols)).astype(np.float64)
    cy = (s // np.uint64(cols)).astype(np.float64)
    return np.stack([(cx + jx) / cols, (cy + jy) / rows], axis=-1)


def uniform_hash(key: np.ndarray, seed: int, stream: int) -> np.ndarray:
    """Uniform floats in [0, 1) from uint64 keys: SplitMix64's finaliser (Steele et al. 2014)."""
    with np.errstate(over="ignore"):
        z = key * np.uint64(2) + np.uint64(stream) + np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
