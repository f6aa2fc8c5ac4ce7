"""Shading: the textbook model (Shirley & Marschner, "Surface Shading") as pure array functions.

All vectors are unit, world space, (N, 3); ``n`` is the shading normal facing the viewer, ``l``
points toward the light, ``e`` toward the eye. The colour of a point lit by lights k is

    c = c_r (c_a + Σ_k c_lk V_k max(0, n·l_k)) + Σ_k c_lk c_p V_k [n·l_k > 0] s_k

with ``s`` from ``blinn_phong`` or ``phong`` and V_k the shadow visibility (0 or 1).
"""

from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (N, 3) arrays (either may be a broadcast (3,) row)."""
    return np.einsum("ij,ij->i", *np.broadcast_arrays(a, b))


def lambert(n_dot_l: np.ndarray) -> np.ndarray:
    """Lambert's cosine factor ``max(0, n·l)``."""
    return np.maximum(n_dot_l, 0.0)


def blinn_phong(n: np.ndarray, e: np.ndarray, l: np.ndarray,  # noqa: E741 (light vector)
                p) -> np.ndarray:
    """Blinn-Phong highlight ``max(0, n·h)^p`` with ``h = (e+l)/|e+l|``; 0 where e + l = 0.

    0 wherever ``n·h <= 0``, for every p: with p = 0, ``0**0 = 1`` would put a full highlight
    where the cosine is negative, where any p > 0 gives 0 (tools/stress.py, "exponent" cases)."""
    h = e + l
    length = np.sqrt(dot(h, h))
    ok = length > 0
    cos_h = np.where(ok, dot(n, h) / np.where(ok, length, 1), 0)
    return np.where(cos_h > 0, power(np.maximum(cos_h, 0), p), 0)


def phong(n: np.ndarray, e: np.ndarray, l: np.ndarray,  # noqa: E741 (light vector)
          p) -> np.ndarray:
    """Phong highlight ``max(0, e·r)^p`` with the mirror direction ``r = -l + 2(l·n)n``; 0
    wherever ``e·r <= 0``, for every p (as in ``blinn_phong``: continuous as p -> 0)."""
    r = 2 * dot(l, n)[:, None] * n - l
    cos_r = dot(e, r)
    return np.where(cos_r > 0, power(np.maximum(cos_r, 0), p), 0)


def power(x: np.ndarray, p) -> np.ndarray:
    """``x**p`` for x >= 0, in x's dtype. A whole-number exponent (one for all, the usual
    case) goes by binary exponentiation in float64, several times faster than np.power on
    float32 and at least as accurate; anything else goes to np.power."""
    if np.ndim(p) != 0 or p != int(p) or not 0 <= p <= 1 << 16:
        return np.power(x, p)
    k = int(p)
    base = np.asarray(x, np.float64)
    out = np.ones_like(base)
    while k:
        if k & 1:
            out *= base
        k >>= 1
        if k:
            base = base * base
    return out.astype(np.result_type(x, np.float32), copy=False)


def combine(diffuse_color, ambient, irradiance, specular_color, highlight):
    """Final colour ``c_r (c_a + irradiance) + c_p highlight``.

    ``irradiance`` is Σ c_l V max(0, n·l) and ``highlight`` Σ c_l V [n·l > 0] s, both (N, 3).
    """
    return diffuse_color * (ambient + irradiance) + specular_color * highlight


def gooch(n_dot_l, diffuse_color, cool, warm, alpha, beta):
    """Gooch cool-to-warm tone ``t k_warm + (1 - t) k_cool`` with ``t = (1 + n·l) / 2``.

    ``k_cool = cool + alpha c_r`` and ``k_warm = warm + beta c_r`` (Gooch et al. 1998; Shirley &
    Marschner, "Surface Shading", artistic shading). ``n_dot_l`` (N,); colours (N, 3) or (3,);
    ``alpha``, ``beta`` scalars or (N, 1). Surfaces facing the light are warm, those facing away
    cool; there is no ambient term and no shadowing.
    """
    t = (1 + n_dot_l)[:, None] / 2
    k_cool = cool + alpha * diffuse_color
    k_warm = warm + beta * diffuse_color
    return t * k_warm + (1 - t) * k_cool


def silhouette(n_dot_e, threshold) -> np.ndarray:
    """True where a hit is on a silhouette line: the shading normal within ``acos(threshold)``
    of perpendicular to the view (``n·e < threshold``, n facing the viewer)."""
    return n_dot_e < threshold
