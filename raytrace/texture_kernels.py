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
def _corners(s, t, w, h):
    """The texels (x0, x1, y0, y1) around (s, t) in [0, 1)^2 of a w x h level, and the weights
    (fx, fy) of x1 and y1: bilinear with repeat wrapping (textures.bilinear)."""
    x = s * w - 0.5
    y = (1.0 - t) * h - 0.5
    fx0, fy0 = math.floor(x), math.floor(y)
    # x, y in [-0.5, size - 0.5): the corners wrap by one step at most (no integer division:
    # four of them cost 50 ns a lookup)
    x0, y0 = int(fx0), int(fy0)
    if x0 < 0:
        x0 += w
    if y0 < 0:
        y0 += h
    x1, y1 = x0 + 1, y0 + 1
    if x1 >= w:
        x1 -= w
    if y1 >= h:
        y1 -= h
    return x0, x1, y0, y1, x - fx0, y - fy0


@njit(inline="always", **_JIT)
def _footprint(dx, dy, dz, nx, ny, nz, j00, j01, j02, j10, j11, j12, distance, spread, width,
               height):
    """(lod, probes, step in u, step in v) of a lookup (module docstring); scalars only (an
    array argument costs reference counts per hit)."""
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
    mu = (j00 * ax + j01 * ay + j02 * az) * wa
    mv = (j10 * ax + j11 * ay + j12 * az) * wa
    nu = (j00 * bx + j01 * by + j02 * bz) * wb
    nv = (j10 * bx + j11 * by + j12 * bz) * wb
    lm = math.sqrt((mu * width) ** 2 + (mv * height) ** 2)
    ln = math.sqrt((nu * width) ** 2 + (nv * height) ** 2)
    if ln > lm:
        mu, mv, nu, nv, lm, ln = nu, nv, mu, mv, ln, lm
    probes = 1
    if lm > 1.0:
        probes = max(int(min(math.ceil(lm / max(ln, 1e-12) - 1e-3), MAX_ANISOTROPY)), 1)
    lod = math.log2(max(lm / probes, ln)) if max(lm, ln) > 0 else 0.0
    if not math.isfinite(lod):
        lod = 0.0
    return lod, probes, mu / probes, mv / probes


@njit(**_JIT)
def albedo_rows(diffuse, prim_offset, geom, prim, u, v, d, rows, material, p, ng, ex, ey, ez,
                spread, has_colors, colors, has_uvs, uvs, jac, material_texture, first, levels,
                level_offset, level_width, level_height, texels, mip, out):
    """``out[i]`` (M, 3) = c_r at hit i (module docstring), of ray ``rows[i]`` (geom, prim, u,
    v, unit direction d per ray), at p[i] with geometric normal ng[i] (surface.py's frame),
    seen from the eye (ex, ey, ez) in the same frame. ``has_colors`` ... ``mip``:
    textures.ColorTable.kernel_args(), one argument each (passed as a tuple, they cost 3 µs a
    call: more than the lookups of a packet).
    One loop with only scalar helpers: an inlined helper taking the arrays cost 100 ns a hit in
    reference counts. Called once per packet of the tile (inlining it measured the same)."""
    for i in range(rows.shape[0]):
        j = rows[i]
        t = prim_offset[geom[j]] + prim[j]
        m = material[i]
        bu, bv = np.float64(u[j]), np.float64(v[j])
        w0 = 1.0 - bu - bv
        if has_colors and colors[t, 0, 0] >= 0:
            for a in range(3):
                out[i, a] = w0 * colors[t, 0, a] + bu * colors[t, 1, a] + bv * colors[t, 2, a]
            continue
        k = material_texture[m]
        if k < 0 or not has_uvs:
            for a in range(3):
                out[i, a] = diffuse[m, a]
            continue
        s = w0 * uvs[t, 0, 0] + bu * uvs[t, 1, 0] + bv * uvs[t, 2, 0]
        q = w0 * uvs[t, 0, 1] + bu * uvs[t, 1, 1] + bv * uvs[t, 2, 1]
        if not (math.isfinite(s) and math.isfinite(q)):
            s, q = 0.0, 0.0
        f = first[k]
        n = levels[k]
        lod, probes, ss, sq = 0.0, 1, 0.0, 0.0
        if mip:
            px, py, pz = p[i, 0] - ex, p[i, 1] - ey, p[i, 2] - ez
            lod, probes, ss, sq = _footprint(
                np.float64(d[j, 0]), np.float64(d[j, 1]), np.float64(d[j, 2]),
                np.float64(ng[i, 0]), np.float64(ng[i, 1]), np.float64(ng[i, 2]),
                np.float64(jac[t, 0, 0]), np.float64(jac[t, 0, 1]), np.float64(jac[t, 0, 2]),
                np.float64(jac[t, 1, 0]), np.float64(jac[t, 1, 1]), np.float64(jac[t, 1, 2]),
                math.sqrt(px * px + py * py + pz * pz), spread, level_width[f], level_height[f])
            lod = min(max(lod, 0.0), n - 1.0)
        k0 = int(math.floor(lod))
        frac = lod - k0
        k1 = min(k0 + 1, n - 1)
        r, g, b = 0.0, 0.0, 0.0
        for pr in range(probes):
            o = pr + 0.5 - 0.5 * probes
            ps, pq = s + o * ss, q + o * sq
            ps, pq = ps - math.floor(ps), pq - math.floor(pq)  # repeat: the texel grid of [0, 1)
            for level, weight in ((k0, 1.0 - frac), (k1, frac)):
                if weight == 0.0:
                    continue
                off, w, h = level_offset[f + level], level_width[f + level], level_height[f + level]
                x0, x1, y0, y1, fx, fy = _corners(ps, pq, w, h)
                a0, a1 = off + y0 * w, off + y1 * w
                w00, w01 = weight * (1 - fy) * (1 - fx), weight * (1 - fy) * fx
                w10, w11 = weight * fy * (1 - fx), weight * fy * fx
                r += (w00 * texels[a0 + x0, 0] + w01 * texels[a0 + x1, 0] + w10 * texels[a1 + x0, 0]
                      + w11 * texels[a1 + x1, 0])
                g += (w00 * texels[a0 + x0, 1] + w01 * texels[a0 + x1, 1] + w10 * texels[a1 + x0, 1]
                      + w11 * texels[a1 + x1, 1])
                b += (w00 * texels[a0 + x0, 2] + w01 * texels[a0 + x1, 2] + w10 * texels[a1 + x0, 2]
                      + w11 * texels[a1 + x1, 2])
        out[i, 0] = diffuse[m, 0] * r / probes
        out[i, 1] = diffuse[m, 1] * g / probes
        out[i, 2] = diffuse[m, 2] * b / probes


def hit_albedo(diffuse, tri, material, bu, bv, distance, d, ng, spread, data, out):
    """``out[i]`` (N, 3) = c_r at hit i of packed triangle ``tri[i]`` at ``distance[i]`` along
    the unit ray d[i] from the eye, geometric normal ng[i] (N, 3): albedo_rows on hits given
    directly (for tests and the NumPy reference's comparison)."""
    n = len(tri)
    rows = np.arange(n, dtype=np.int64)
    p = (np.asarray(d, np.float64) * np.asarray(distance, np.float64)[:, None])
    albedo_rows(diffuse, np.zeros(1, np.int64), np.zeros(n, np.int32), np.asarray(tri, np.int32),
                np.asarray(bu, np.float64), np.asarray(bv, np.float64), np.asarray(d, np.float64),
                rows, np.asarray(material, np.int32), p, np.asarray(ng, np.float64), 0.0, 0.0, 0.0,
                spread, *data, out)


@njit(inline="always", **_JIT)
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
