"""The per-hit diffuse colour c_r, compiled: mesh colours and textures (Numba, like kernels.py).

At a hit of triangle t (packed index) with Embree's barycentrics (u, v), weights
``w = (1-u-v, u, v)`` over the corners, and material m:

- the triangle has colours (``corner_colors[t, 0, 0] >= 0``): ``c_r = Σ_k w_k corner_colors[t, k]``
  (vertex colours interpolated like the normals; face colours are three equal corners);
- else m has a texture: ``c_r = diffuse[m] · T``, T the mean of N trilinear lookups
  (textures.trilinear, repeat wrapping) spread along the pixel's footprint on the surface,
  around ``uv = Σ_k w_k corner_uvs[t, k]``. The footprint is the sample's ray cone (Akenine-Möller
  et al., "Texture Level of Detail Strategies for Real-Time Ray Tracing", Ray Tracing Gems
  ch. 20) cut by the triangle's plane: width ``w = d β`` (d the hit's distance from the eye,
  β the cone's spread angle, textures.pixel_spread) across the ray and ``w / |cos θ|`` along
  it (θ between the ray and the geometric normal), mapped to texels by the triangle's
  world-to-UV Jacobian (textures.uv_jacobian) times the texture's size W x H: axes of
  lengths ``L >= l`` texels. N = ceil(L / l) probes, at most config.TEXTURE_MAX_ANISOTROPY (one
  when L <= 1: magnified), evenly along the longer axis, each at level ``log2(max(L / N, l))``
  (anisotropic filtering as GPUs do it), so a receding texture neither aliases nor blurs
  across the ray;
- else ``c_r = diffuse[m]``.

textures.reference_albedo is the NumPy reference (tests/test_textures.py holds these to it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import TEXTURE_MAX_ANISOTROPY as MAX_ANISOTROPY

_JIT = dict(nogil=True, cache=True, error_model="numpy", boundscheck=False)


@njit(inline="always", **_JIT)
def _bilinear(texels, offset, w, h, s, t):
    x = s * w - 0.5
    y = (1.0 - t) * h - 0.5
    fx0, fy0 = math.floor(x), math.floor(y)
    fx, fy = x - fx0, y - fy0
    x0, y0 = int(fx0) % w, int(fy0) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    a, b = offset + y0 * w, offset + y1 * w
    r = ((1 - fy) * ((1 - fx) * texels[a + x0, 0] + fx * texels[a + x1, 0])
         + fy * ((1 - fx) * texels[b + x0, 0] + fx * texels[b + x1, 0]))
    g = ((1 - fy) * ((1 - fx) * texels[a + x0, 1] + fx * texels[a + x1, 1])
         + fy * ((1 - fx) * texels[b + x0, 1] + fx * texels[b + x1, 1]))
    bl = ((1 - fy) * ((1 - fx) * texels[a + x0, 2] + fx * texels[a + x1, 2])
          + fy * ((1 - fx) * texels[b + x0, 2] + fx * texels[b + x1, 2]))
    return r, g, bl


@njit(inline="always", **_JIT)
def _trilinear(texels, level_offset, level_width, level_height, f, n, lod, s, q):
    k0 = int(math.floor(lod))
    frac = lod - k0
    k1 = min(k0 + 1, n - 1)
    r0, g0, b0 = _bilinear(texels, level_offset[f + k0], level_width[f + k0], level_height[f + k0], s, q)
    if frac > 0:
        r1, g1, b1 = _bilinear(texels, level_offset[f + k1], level_width[f + k1], level_height[f + k1], s, q)
        r0, g0, b0 = r0 + frac * (r1 - r0), g0 + frac * (g1 - g0), b0 + frac * (b1 - b0)
    return r0, g0, b0


@njit(inline="always", **_JIT)
def albedo_at(diffuse, m, t, bu, bv, distance, dx, dy, dz, nx, ny, nz, spread, data):
    """c_r (r, g, b) at a hit (module docstring): ray direction d and geometric normal n unit;
    ``data`` is textures.ColorTable.kernel_args()."""
    (has_colors, colors, has_uvs, uvs, jac, material_texture, first, levels, level_offset,
     level_width, level_height, texels, mip) = data
    w0 = 1.0 - bu - bv
    if has_colors and colors[t, 0, 0] >= 0:
        return (w0 * colors[t, 0, 0] + bu * colors[t, 1, 0] + bv * colors[t, 2, 0],
                w0 * colors[t, 0, 1] + bu * colors[t, 1, 1] + bv * colors[t, 2, 1],
                w0 * colors[t, 0, 2] + bu * colors[t, 1, 2] + bv * colors[t, 2, 2])
    dr, dg, db = np.float64(diffuse[m, 0]), np.float64(diffuse[m, 1]), np.float64(diffuse[m, 2])
    k = material_texture[m]
    if k < 0 or not has_uvs:
        return dr, dg, db
    s = w0 * uvs[t, 0, 0] + bu * uvs[t, 1, 0] + bv * uvs[t, 2, 0]
    q = w0 * uvs[t, 0, 1] + bu * uvs[t, 1, 1] + bv * uvs[t, 2, 1]
    if not (math.isfinite(s) and math.isfinite(q)):
        s, q = 0.0, 0.0
    f = first[k]
    n = levels[k]
    lod, probes, ss, sq = 0.0, 1, 0.0, 0.0
    if mip:
        width, height = level_width[f], level_height[f]
        c = dx * nx + dy * ny + dz * nz
        ax, ay, az = dx - c * nx, dy - c * ny, dz - c * nz
        la = math.sqrt(ax * ax + ay * ay + az * az)
        if la > 1e-9:
            ax, ay, az = ax / la, ay / la, az / la
        else:   # head-on: the footprint is a circle, any direction in the plane will do
            hx, hy, hz = (1.0, 0.0, 0.0) if abs(nx) < 0.9 else (0.0, 1.0, 0.0)
            ax, ay, az = ny * hz - nz * hy, nz * hx - nx * hz, nx * hy - ny * hx
            la = math.sqrt(ax * ax + ay * ay + az * az)
            ax, ay, az = ax / la, ay / la, az / la
        bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
        wa = distance * spread / max(abs(c), 1e-6)
        wb = distance * spread
        mu = (jac[t, 0, 0] * ax + jac[t, 0, 1] * ay + jac[t, 0, 2] * az) * wa
        mv = (jac[t, 1, 0] * ax + jac[t, 1, 1] * ay + jac[t, 1, 2] * az) * wa
        nu = (jac[t, 0, 0] * bx + jac[t, 0, 1] * by + jac[t, 0, 2] * bz) * wb
        nv = (jac[t, 1, 0] * bx + jac[t, 1, 1] * by + jac[t, 1, 2] * bz) * wb
        lm = math.sqrt((mu * width) ** 2 + (mv * height) ** 2)
        ln = math.sqrt((nu * width) ** 2 + (nv * height) ** 2)
        if ln > lm:
            mu, mv, nu, nv, lm, ln = nu, nv, mu, mv, ln, lm
        if lm > 1.0:
            probes = int(min(math.ceil(lm / max(ln, 1e-12) - 1e-3), MAX_ANISOTROPY))
            probes = max(probes, 1)
        lod = math.log2(max(lm / probes, ln)) if max(lm, ln) > 0 else 0.0
        if not math.isfinite(lod):
            lod = 0.0
        lod = min(max(lod, 0.0), n - 1.0)
        ss, sq = mu / probes, mv / probes
    r, g, b = 0.0, 0.0, 0.0
    for p in range(probes):
        o = p + 0.5 - 0.5 * probes
        ps, pq = s + o * ss, q + o * sq
        ps, pq = ps - math.floor(ps), pq - math.floor(pq)      # repeat: the texel grid of [0, 1)
        pr, pg, pb = _trilinear(texels, level_offset, level_width, level_height, f, n, lod, ps, pq)
        r, g, b = r + pr, g + pg, b + pb
    return dr * r / probes, dg * g / probes, db * b / probes


@njit(**_JIT)
def hit_albedo(diffuse, tri, material, bu, bv, distance, d, ng, spread, data, out):
    """``out[i]`` (N, 3) = c_r at hit i (albedo_at) of packed triangle ``tri[i]``, ray direction
    d[i] and geometric normal ng[i] (N, 3)."""
    for i in range(tri.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = albedo_at(diffuse, material[i], tri[i], bu[i], bv[i], distance[i],
                                                    d[i, 0], d[i, 1], d[i, 2], ng[i, 0], ng[i, 1], ng[i, 2],
                                                    spread, data)


@njit(**_JIT)   # not inlined: a scene without colours must not pay for its code in the tile loop
def albedo_rows(diffuse, prim_offset, geom, prim, u, v, d, rows, material, p, ng, ex, ey, ez,
                spread, data, out):
    """``out[i]`` (M, 3) = c_r at hit i, of ray ``rows[i]`` (geom, prim, u, v, unit direction d
    per ray), at p[i] with geometric normal ng[i] (surface.py's frame), seen from the eye
    (ex, ey, ez) in the same frame: the per-hit inputs of albedo_at."""
    for i in range(rows.shape[0]):
        j = rows[i]
        t = prim_offset[geom[j]] + prim[j]
        px, py, pz = p[i, 0] - ex, p[i, 1] - ey, p[i, 2] - ez
        distance = math.sqrt(px * px + py * py + pz * pz)
        out[i, 0], out[i, 1], out[i, 2] = albedo_at(diffuse, material[i], t, np.float64(u[j]), np.float64(v[j]),
                                                    distance, np.float64(d[j, 0]), np.float64(d[j, 1]),
                                                    np.float64(d[j, 2]), np.float64(ng[i, 0]),
                                                    np.float64(ng[i, 1]), np.float64(ng[i, 2]), spread, data)


@njit(**_JIT)
def combine_colored(geom, rows, mat, c_r, specular, ambient, irradiance, highlight, with_highlight,
                    color, n_hits=-1):
    """The hits' colours again with c_r per hit, after kernels.combine: ``color[rows[i]] =
    c_r[i] (c_a + irradiance[i]) + c_p highlight[i]`` for the first ``n_hits`` hits (all when
    negative). Its own pass, so a scene without per-hit colours runs kernels.combine alone."""
    for i in range(rows.shape[0] if n_hits < 0 else n_hits):
        j = rows[i]
        m = mat[i]
        for a in range(3):
            c = c_r[i, a] * (ambient[a] + irradiance[i, a])
            if with_highlight:
                c += specular[m, a] * highlight[i, a]
            color[j, a] = c
