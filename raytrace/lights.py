"""Lights: for surface points, the unit vector toward the light, its distance and c_l.

Pure functions over arrays. ``l`` always points from the surface toward the light.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .scene.model import Light


def light_incidence(light: Light, p: np.ndarray, mirrored: bool = False):
    """For points ``p`` (N, 3) world space: (l (N,3) unit, distance (N,), c_l (N,3) or (3,)).

    directional: ``l = -normalize(direction)``, distance inf, c_l = color * intensity.
    point: ``l = normalize(position - p)``, c_l = color * intensity / distance**2.
    spot: as point, times smoothstep(cos outer, cos inner, cos angle to the spot axis).
    ``mirrored`` gives the opposite light of a two-sided pair (-l, same c_l and distance).
    """
    color = np.asarray(light.color, dtype=np.float64) * light.intensity
    if light.type == "directional":
        d = np.asarray(light.direction, dtype=np.float64)
        l = np.broadcast_to(-d / np.linalg.norm(d), p.shape)  # noqa: E741 (light vector)
        dist = np.full(len(p), np.inf)
        c = np.broadcast_to(color, p.shape)
    else:
        to_light = np.asarray(light.position, dtype=np.float64) - p
        dist = np.linalg.norm(to_light, axis=1)
        safe = np.where(dist > 0, dist, 1.0)
        l = to_light / safe[:, None]  # noqa: E741 (light vector)
        falloff = np.where(dist > 0, 1.0 / (safe * safe), 0.0)
        if light.type == "spot":
            axis = np.asarray(light.direction, dtype=np.float64)
            axis = axis / np.linalg.norm(axis)
            falloff = falloff * spot_falloff(-(l @ axis), light.inner_angle, light.outer_angle)
        c = color[None, :] * falloff[:, None]
    if mirrored:
        l = -l  # noqa: E741 (light vector)
    return l, dist, c


def spot_falloff(cos_angle: np.ndarray, inner_deg: float, outer_deg: float) -> np.ndarray:
    """1 inside the inner cone, 0 outside the outer, smoothstep in cos(angle) between."""
    cos_outer = math.cos(math.radians(outer_deg))
    cos_inner = math.cos(math.radians(inner_deg))
    if cos_inner <= cos_outer:
        return (cos_angle >= cos_outer).astype(np.float64)
    x = np.clip((cos_angle - cos_outer) / (cos_inner - cos_outer), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)



@functools.lru_cache(maxsize=64)
def directional_rows(direction, color, intensity, dtype):
    """(l, c_l) (1, 3) rows of a directional light, shared by every tile (never written: kept
    writeable only because Numba compiles read-only arrays as another type)."""
    d = np.asarray(direction, np.float64)
    l = (-d / np.linalg.norm(d))[None, :].astype(dtype)  # noqa: E741 (light vector)
    c = (np.asarray(color, np.float64) * intensity)[None, :].astype(dtype)
    return l, c


def incidence(light: Light, p, dtype):
    """(l, c_l) at points p (M, 3): for a directional light (1, 3) rows for all, otherwise
    (M, 3) (lights.light_incidence); row-major, of ``dtype``."""
    if light.type == "directional":
        return directional_rows(tuple(light.direction), tuple(light.color), light.intensity,
                                np.dtype(dtype))
    l, _, c = light_incidence(light, p)  # noqa: E741 (light vector)
    return np.ascontiguousarray(l, dtype), np.ascontiguousarray(c, dtype)
