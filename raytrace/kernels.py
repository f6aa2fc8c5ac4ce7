"""Per-hit kernels of the render pipeline, compiled by Numba.

Each kernel is one loop over the hits of a tile that does what NumPy would do in a dozen
passes over (M, 3) temporaries: the per-hit work (normal interpolation, Hanika's lift, the
shadow-ray origins, Lambert and the highlights) then costs about as much as reading its inputs.
They release the GIL (``nogil``), so the tiles on render.py's thread pool run them in parallel,
and they are compiled once per machine and dtype (``cache=True``: in ``__pycache__``).

They implement the equations of shading.py and surface.py's docstrings; shading.py's NumPy
functions stay the reference (analytic.py renders with them, and the tests compare the two).
Conventions as there: vectors are (M, 3) row-major arrays, unit, in Embree's frame; ``e``
points toward the eye, ``l`` toward the light, normals face the viewer. Arithmetic is float64
in registers; the arrays between stages have the pipeline's dtype (RenderOptions.dtype).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(nogil=True, cache=True, error_model="numpy", boundscheck=False)

# Columns of surface.PackedGeometry.records: v0, v1, v2, unit face normal, offset scale.
_NG, _SCALE = 9, 12


@njit(**_JIT)
def surface(records, corner, prim_offset, smooth_object, face_material, geom, prim, u, v, d,
            rows, lift, rel, absolute, p, ng, ns, e, lifted, offset, material, n=-1):
    """The shading frame of the hits of rays ``rows`` (M,) (indices into the tile's N rays);
    returns how many got an interpolated normal.

    records (F, 13) float32 per triangle (surface.PackedGeometry.records); corner (F, 3, 3)
    unit corner normals (any shape when no object is smooth); prim_offset, smooth_object per
    object and face_material per packed triangle (PackedGeometry); geom, prim, u, v (N,)
    Embree's hit of each of the tile's rays and d (N, 3) their unit directions. Fills
    material (M,), p, ng, ns, e, lifted (M, 3) and offset (M,):
    ``p = (1-u-v) v0 + u v1 + v v2``; ``ng`` the face normal flipped toward ``e = -d``; ``ns``
    the corner normals interpolated with the same barycentrics, times the same sign, made unit
    (``ng`` on smooth objects where they cancel, and on flat ones); ``lifted`` Hanika's point
    when ``lift`` (else p); ``offset = rel · scale + absolute`` (config.SHADOW_OFFSET_*).
    One loop, no per-hit call taking arrays (each would cost reference counts). ``n`` >= 0:
    only the first n of ``rows`` (tile_kernel.py passes whole packet arrays: a slice per
    packet costs reference counts too).
    """
    count = rows.shape[0] if n < 0 else n
    interpolated = 0
    for i in range(count):
        # unsigned indices: Numba adds no negative-index wrap-around to the loads they index
        j = np.uint64(rows[i])
        g = np.uint64(geom[j])
        t = np.uint64(prim_offset[g] + prim[j])
        material[i] = face_material[t]
        b1 = np.float64(u[j])
        b2 = np.float64(v[j])
        b0 = 1.0 - b1 - b2
        qx = b0 * records[t, 0] + b1 * records[t, 3] + b2 * records[t, 6]
        qy = b0 * records[t, 1] + b1 * records[t, 4] + b2 * records[t, 7]
        qz = b0 * records[t, 2] + b1 * records[t, 5] + b2 * records[t, 8]
        p[i, 0], p[i, 1], p[i, 2] = qx, qy, qz
        ex, ey, ez = -d[j, 0], -d[j, 1], -d[j, 2]
        e[i, 0], e[i, 1], e[i, 2] = ex, ey, ez
        gx, gy, gz = records[t, _NG], records[t, _NG + 1], records[t, _NG + 2]
        sign = -1.0 if gx * ex + gy * ey + gz * ez < 0.0 else 1.0
        gx, gy, gz = sign * gx, sign * gy, sign * gz
        ng[i, 0], ng[i, 1], ng[i, 2] = gx, gy, gz
        offset[i] = rel * records[t, _SCALE] + absolute
        if not smooth_object[g]:
            ns[i, 0], ns[i, 1], ns[i, 2] = gx, gy, gz
            lifted[i, 0], lifted[i, 1], lifted[i, 2] = qx, qy, qz
            continue
        interpolated += 1
        nx = b0 * corner[t, 0, 0] + b1 * corner[t, 1, 0] + b2 * corner[t, 2, 0]
        ny = b0 * corner[t, 0, 1] + b1 * corner[t, 1, 1] + b2 * corner[t, 2, 1]
        nz = b0 * corner[t, 0, 2] + b1 * corner[t, 1, 2] + b2 * corner[t, 2, 2]
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if length > 1e-12:
            s = sign / length
            ns[i, 0], ns[i, 1], ns[i, 2] = nx * s, ny * s, nz * s
        else:
            ns[i, 0], ns[i, 1], ns[i, 2] = gx, gy, gz
        # Hanika's lift (surface.py): p' = p - Σ_k b_k min(0, (p - p_k)·n_k) n_k, with
        # the corner normals n_k turned to the viewer's side like ng (the sign cancels in the
        # product of the two factors that carry it)
        lx, ly, lz = qx, qy, qz
        if lift:
            for k in range(3):
                below = ((qx - records[t, 3 * k]) * corner[t, k, 0] + (qy - records[t, 3 * k + 1])
                         * corner[t, k, 1]
                         + (qz - records[t, 3 * k + 2]) * corner[t, k, 2]) * sign
                if below < 0.0:
                    w = (b0 if k == 0 else (b1 if k == 1 else b2)) * below * sign
                    lx -= w * corner[t, k, 0]
                    ly -= w * corner[t, k, 1]
                    lz -= w * corner[t, k, 2]
        lifted[i, 0], lifted[i, 1], lifted[i, 2] = lx, ly, lz
    return interpolated


@njit(**_JIT)
def facing(ns, ng, lifted, offset, l, mat, two_sided, want_rays,  # noqa: E741 (light vector)
           cos, flip, origins, dirs, rows, n=-1):
    """One light's cosines and shadow rays; returns how many shadow rays it wrote.

    l (1, 3) for every hit (a directional light) or (M, 3), unit, toward the light. Sets
    ``cos[i] = ns·l``, or ``-ns·l`` with ``flip[i]`` where the material is two-sided and the
    light is behind (its mirror image lights the back: the two-sided ``|n·l|``). With
    ``want_rays``, every hit with ``cos > 0`` gets a shadow ray: origin ``lifted + offset·ng``
    (pushed to the side the ray leaves by, which is ng's since ns·l > 0: surface.shadow_origins),
    direction ``±l``, written compactly to origins, dirs and rows (the hit's number).
    """
    per_hit = l.shape[0] > 1
    k = 0
    for i in range(ns.shape[0] if n < 0 else n):
        li = i if per_hit else 0
        c = ns[i, 0] * l[li, 0] + ns[i, 1] * l[li, 1] + ns[i, 2] * l[li, 2]
        f = False
        if c < 0.0 and two_sided[mat[i]]:
            c = -c
            f = True
        cos[i] = c
        flip[i] = f
        if want_rays and c > 0.0:
            sgn = -1.0 if f else 1.0
            for a in range(3):
                origins[k, a] = lifted[i, a] + offset[i] * ng[i, a]
                dirs[k, a] = sgn * l[li, a]
            rows[k] = i
            k += 1
    return k


@njit(**_JIT)
def _power(x, p):
    """``x**p`` for x > 0: a whole-number p up to 2^16 by binary exponentiation (several times
    faster than pow, and as accurate in float64), anything else by pow (shading.power)."""
    k = int(p)
    if k != p or k < 0 or k > 65536:
        return x ** np.float64(p)
    out = 1.0
    while k:
        if k & 1:
            out *= x
        k >>= 1
        x *= x
    return out


@njit(**_JIT)
def _highlight(nx, ny, nz, ex, ey, ez, lx, ly, lz, cos, phong, exponent):
    """The highlight s of a hit lit from l with cosine ``cos`` = n·l > 0 (``accumulate``); scalars
    only, so the call costs no array reference counting."""
    if phong:
        two_nl = 2.0 * cos
        x = ex * (two_nl * nx - lx) + ey * (two_nl * ny - ly) + ez * (two_nl * nz - lz)
    else:
        hx, hy, hz = ex + lx, ey + ly, ez + lz
        length = math.sqrt(hx * hx + hy * hy + hz * hz)
        x = (nx * hx + ny * hy + nz * hz) / length if length > 0.0 else 0.0
    return _power(x, exponent) if x > 0.0 else 0.0


@njit(**_JIT)
def accumulate(visible, cos, flip, l, c_l, ns, e, mat,  # noqa: E741 (light vector)
               has_specular, exponent, phong, irradiance, highlight, n=-1):
    """Add one light to the hits it reaches (``visible``); returns the highlights evaluated.

    ``irradiance += c_l cos`` (Lambert, cos = max(0, n·l) where visible) and, on materials with
    a highlight, ``highlight += c_l s``: Blinn-Phong ``s = max(0, n·h)^p``, ``h = (e+l)/|e+l|``
    (0 where e + l = 0), or Phong ``s = max(0, e·r)^p``, ``r = 2(n·l)n - l``; s = 0 where the
    cosine is not positive, for every p (shading.blinn_phong, shading.phong). l (1, 3) or (M, 3)
    as in ``facing`` (negated where ``flip``); c_l (1, 3) or (M, 3).
    """
    per_l = l.shape[0] > 1
    per_c = c_l.shape[0] > 1
    count = 0
    for i in range(ns.shape[0] if n < 0 else n):
        if not visible[i]:
            continue
        ci = i if per_c else 0
        for a in range(3):
            irradiance[i, a] += c_l[ci, a] * cos[i]
        m = mat[i]
        if has_specular[m]:
            li = i if per_l else 0
            sgn = -1.0 if flip[i] else 1.0
            s = _highlight(ns[i, 0], ns[i, 1], ns[i, 2], e[i, 0], e[i, 1], e[i, 2], sgn * l[li, 0],
                           sgn * l[li, 1], sgn * l[li, 2], cos[i], phong[m], exponent[m])
            for a in range(3):
                highlight[i, a] += c_l[ci, a] * s
            count += 1
    return count


@njit(inline='always', **_JIT)
def diffuse_color(diffuse, m):
    """c_r (r, g, b) of material ``m`` (scenes with mesh colours or textures rewrite their hits
    after combine with texture_kernels.combine_colored)."""
    return diffuse[m, 0], diffuse[m, 1], diffuse[m, 2]


@njit(**_JIT)
def combine(geom, prim, u, v, rows, mat, diffuse, specular, ambient, irradiance, highlight,
            with_highlight, background, color, n_rays=-1, n_hits=-1):
    """Every ray's colour into ``color`` (N, 3): ``background`` where it missed (``geom < 0``),
    and ``c_r (c_a + irradiance) + c_p highlight`` at hit i (ray ``rows[i]``), c_r
    (diffuse_color) and c_p those of its material (shading.combine); ``highlight`` is read only
    ``with_highlight``. geom, prim, u, v (N,): each ray's hit.
    ``n_rays``, ``n_hits`` >= 0: only the first so many rays and hits."""
    for j in range(geom.shape[0] if n_rays < 0 else n_rays):
        if geom[j] < 0:
            for a in range(3):
                color[j, a] = background[a]
    for i in range(rows.shape[0] if n_hits < 0 else n_hits):
        j = rows[i]
        m = mat[i]
        cr = diffuse_color(diffuse, m)
        for a in range(3):
            c = cr[a] * (ambient[a] + irradiance[i, a])
            if with_highlight:
                c += specular[m, a] * highlight[i, a]
            color[j, a] = c


@njit(**_JIT)
def albedo(geom, prim, u, v, rows, mat, diffuse, out):
    """``out[i]`` (M, 3) = c_r at hit i (ray ``rows[i]``): its material's, for the albedo AOV
    (a scene with per-hit colours takes texture_kernels.albedo_rows' instead)."""
    for i in range(rows.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = diffuse[mat[i], 0], diffuse[mat[i], 1], diffuse[mat[i], 2]


# --------------------------------------------------------------------------------------------
# Camera rays (camera.py's conventions)
# --------------------------------------------------------------------------------------------

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@njit(**_JIT)
def _uniform(key, seed, stream):
    """A uniform float in [0, 1) from a uint64 key: SplitMix64's finaliser (Steele et al. 2014)."""
    z = key * np.uint64(2) + np.uint64(stream) + np.uint64(seed) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(inline='always', **_JIT)
def sample_offset(pixel, s, samples, cols, rows, seed):
    """(x, y) in [0, 1)^2 of sample ``s`` of ``pixel``: the centre for one sample, else cell
    ``s`` of a cols x rows grid jittered by the hash of (seed, pixel, sample)."""
    if samples == 1:
        return 0.5, 0.5
    key = np.uint64(pixel) * np.uint64(samples) + np.uint64(s)
    row = np.int64((s + 0.5) / cols)        # s // cols, by a float division (much cheaper)
    return (s - row * cols + _uniform(key, seed, 0)) / cols, (row + _uniform(key, seed, 1)) / rows


@njit(**_JIT)
def sample_offsets(pixels, samples, cols, rows, seed, out):
    """Fill ``out`` (P * samples, 2) with each pixel's sample positions (sample_offset;
    camera.sample_offsets)."""
    for i in range(pixels.shape[0]):
        for s in range(samples):
            j = i * samples + s
            out[j, 0], out[j, 1] = sample_offset(pixels[i], s, samples, cols, rows, seed)


@njit(inline='always', **_JIT)
def direction(pixel, ox, oy, width, height, fx, fy, fz, ux, uy, uz, vx, vy, vz):
    """The unit direction (float64) through ``pixel`` at (ox, oy) inside it:
    ``normalize(f + sx u + sy v)``, sx from -1 (left edge) to 1, sy from 1 (top edge) to -1
    (camera.CameraFrame.directions). Scalars only (no reference counts per ray)."""
    # floor((pixel + 1/2) / width) is pixel // width exactly (for pixel < 2^40), and a float
    # division is several times cheaper than a 64-bit integer one
    row = np.int64((pixel + 0.5) / width)
    col = pixel - row * width
    sx = (col + ox) * (2.0 / width) - 1.0
    sy = 1.0 - (row + oy) * (2.0 / height)
    x = fx + sx * ux + sy * vx
    y = fy + sx * uy + sy * vy
    z = fz + sx * uz + sy * vz
    r = 1.0 / math.sqrt(x * x + y * y + z * z)
    return x * r, y * r, z * r


@njit(**_JIT)
def directions(pixels, offsets, samples, width, height, forward, u, v, out):
    """Fill ``out`` (P * samples, 3) with the unit directions through pixel ``pixels[i]`` at
    ``offsets[i * samples + s]`` (direction)."""
    fx, fy, fz = forward[0], forward[1], forward[2]
    ux, uy, uz = u[0], u[1], u[2]
    vx, vy, vz = v[0], v[1], v[2]
    for i in range(pixels.shape[0]):
        for s in range(samples):
            j = i * samples + s
            out[j, 0], out[j, 1], out[j, 2] = direction(pixels[i], offsets[j, 0], offsets[j, 1],
                                                        width, height, fx, fy, fz, ux, uy, uz, vx,
                                                        vy, vz)


@njit(**_JIT)
def box_filter(color, samples, out):
    """``out[p] = mean(color[p * samples : (p + 1) * samples])``: each pixel the average of its
    samples (the box filter), summed in float64."""
    for p in range(out.shape[0]):
        for a in range(color.shape[1]):
            s = 0.0
            for k in range(p * samples, (p + 1) * samples):
                s += color[k, a]
            out[p, a] = s / samples
