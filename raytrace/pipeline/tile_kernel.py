"""One compiled call per tile: camera rays -> Embree 4 packets -> surface -> per-light shadow
packets -> shading -> box filter, with no Python between the stages.

The tile's rays go through the pipeline a packet (config.EMBREE_PACKET rays) at a time: rays
``r = i * samples + s`` in order, so a packet holds one pixel's samples (16 spp and up) or
neighbouring pixels (render.py hands the pixels over in 4 x 4 blocks). Per packet, the stages
are the per-stage pipeline's kernels (kernels.py) run on packet-sized arrays, so the arithmetic
is the same: camera rays (kernels.sample_offset, kernels.direction), rtcIntersectW (coherent),
kernels.surface, then per light the incidence (``light_at``, lights.light_incidence's
equations), kernels.facing, one rtcOccludedW packet of the shadow rays it asked for,
kernels.accumulate, and last kernels.combine (where c_r is looked up: kernels.diffuse_color).
The film sums each pixel's samples in float64 (kernels.box_filter's order).

Used for float32 renders of the textbook model (no AOVs or alpha, no Gooch materials) on the
Embree 4 path (render.fused_reason); those stay on render.py's per-stage path.
Stage times: on every TIMED_EVERY-th packet the cycle counter is read between stages, and the
tile's CPU time is split in the ratios of these counts (``STAGES``).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from .. import embree4 as e4
from ..kernels import accumulate, combine, direction, facing, sample_offset, surface
from ..texture_kernels import albedo_rows, combine_colored
from .tile_counters import (  # noqa: F401  (tile.X)
    HIGHLIGHTS,
    HITS,
    INTERPOLATED,
    LIGHT_EVALUATIONS,
    N_COUNTERS,
    NON_FINITE,
    PRIMARY,
    SHADOW,
    STAGES,
)

_JIT = dict(nogil=True, cache=True, error_model="numpy", boundscheck=False)

TIMED_EVERY = 8         # packets per reading of the cycle counter (stage times)
DIRECTIONAL, POINT, SPOT = 0, 1, 2


@intrinsic
def cycles(typingctx):
    """The CPU's cycle counter (llvm.readcyclecounter): for splitting a tile's time by stage."""
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


def _prefetch(rw):
    def prefetch(typingctx, address):
        if not isinstance(address, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            i32 = ir.IntType(32)
            ptr = builder.inttoptr(args[0], ir.IntType(8).as_pointer())
            fnty = ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32])
            fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
            builder.call(fn, [ptr, i32(rw), i32(3), i32(1)])
            return context.get_dummy_value()

        return types.void(address), codegen

    return prefetch


prefetch = intrinsic(_prefetch(0))
prefetch.__doc__ = """Start loading the cache line at ``address`` (an integer) for reading
(llvm.prefetch, kept in all cache levels); no effect on results."""
prefetch_write = intrinsic(_prefetch(1))
prefetch_write.__doc__ = """As ``prefetch``, for a line about to be written."""


@njit(inline='always', **_JIT)
def _lap(timed, stage_cycles, stage, t0):
    """Add the cycles since ``t0`` to ``stage_cycles[stage]`` and return the counter, on a
    timed packet; else ``t0`` unchanged."""
    if not timed:
        return t0
    t = cycles()
    stage_cycles[stage] += t - t0
    return t


@njit(inline='always', **_JIT)
def light_at(kind, vx, vy, vz, ax, ay, az, cr, cg, cb, cos_outer, cos_inner, px, py, pz):
    """(l, c_l) of one light at point (px, py, pz) (lights.light_incidence, in Embree's frame):
    directional: ``v`` is l; point/spot: ``v`` the position, l = normalize(v - p),
    c_l = c / distance², a spot's times smoothstep(cos outer, cos inner, -l·a), a its unit
    axis. Scalars only: array views of shared arrays in a per-hit loop cost reference counts
    that the threads contend for."""
    if kind == DIRECTIONAL:
        return vx, vy, vz, cr, cg, cb
    tx, ty, tz = vx - px, vy - py, vz - pz
    dist = math.sqrt(tx * tx + ty * ty + tz * tz)
    safe = dist if dist > 0 else 1.0
    lx, ly, lz = tx / safe, ty / safe, tz / safe
    falloff = 1.0 / (safe * safe) if dist > 0 else 0.0
    if kind == SPOT:
        c = -(lx * ax + ly * ay + lz * az)
        if cos_inner <= cos_outer:
            falloff *= 1.0 if c >= cos_outer else 0.0
        else:
            x = min(max((c - cos_outer) / (cos_inner - cos_outer), 0.0), 1.0)
            falloff *= x * x * (3.0 - 2.0 * x)
    return lx, ly, lz, cr * falloff, cg * falloff, cb * falloff


@njit(inline="always", **_JIT)
def _film(out, row, r, g, b, samples):
    """``out[row] = (r, g, b) / samples`` as float32, non-finite values as 0; returns how many
    were not finite."""
    bad = 0
    for a, x in enumerate((r, g, b)):
        if samples > 1:
            x = x / samples
        if not math.isfinite(x):
            x = 0.0
            bad += 1
        out[row, a] = x
    return bad


@njit(**_JIT)
def render_tile(intersect_fn, occluded_fn, scene, width,
                pixels, dest, samples, cols, rows, seed,
                img_width, img_height, forward, cam_u, cam_v, eye,
                records, corner, prim_offset, smooth_object, face_material, lift, rel, absolute,
                diffuse, specular, exponent, phong, two_sided, has_specular,
                ambient, background, with_specular, lit,
                light_kind, light_vec, light_axis, light_color, light_cos, light_shadow,
                light_pos32, shrink, per_hit, spread,
                has_colors, corner_colors, has_uvs, corner_uvs, uv_jacobian, material_texture,
                tex_first, tex_levels, level_offset, level_width, level_height, texels, mip,
                out, counters, stage_cycles):
    """Render the pixels ``pixels`` (P,) (flattened indices) at ``samples`` each into
    ``out[dest[i]]`` (rows of (n, 3) float32): box-filtered colour, non-finite values as 0.

    Embree: the query functions' addresses, the scene handle and the packet width (embree4).
    Camera: sample grid cols x rows and seed (camera.sample_offsets), image size, the
    CameraFrame's forward/u/v (3,) float64 and the eye in Embree's frame (3,) float32.
    Geometry and materials: as kernels.surface and kernels.combine read them. Lights (L of them):
    kind (DIRECTIONAL/POINT/SPOT), vec (l or the position in the frame, float64), unit spot
    axis, c_l's colour x intensity, (cos outer, cos inner), shadows cast (the render plan),
    the position as float32 (shadow-ray length, times ``shrink``). With ``per_hit``, c_r comes
    from texture_kernels.albedo_rows (mesh colours, textures: ``has_colors`` ... ``mip`` are
    textures.ColorTable.kernel_args(), one argument each, as a tuple argument costs the
    dispatcher more per call; ``spread`` the rays' cone angle). ``counters`` (N_COUNTERS,)
    int64 and ``stage_cycles`` (len(STAGES),) int64 are added to.
    """
    w = width
    valid, packet, args = e4.packet_buffer(w)
    fpacket = packet.view(np.float32)
    args[0] = e4.RAY_QUERY_FLAG_COHERENT
    args[1] = e4.FEATURE_FLAG_ALL
    e4.init_packet(packet, fpacket, w, eye[0], eye[1], eye[2])
    svalid, spacket, sargs = e4.packet_buffer(w)
    fspacket = spacket.view(np.float32)
    e4.init_packet(spacket, fspacket, w, 0.0, 0.0, 0.0)
    sargs[0] = e4.RAY_QUERY_FLAG_COHERENT
    sargs[1] = e4.FEATURE_FLAG_ALL

    d = np.empty((w, 3), np.float32)
    lane_pixel, lane_sample = np.empty(w, np.int64), np.empty(w, np.int64)
    ray_x, ray_y, ray_z = np.empty(w, np.float32), np.empty(w, np.float32), np.empty(w, np.float32)
    geom, prim = np.empty(w, np.int32), np.empty(w, np.int32)
    u, v = np.empty(w, np.float32), np.empty(w, np.float32)
    hit_rows = np.empty(w, np.int64)
    p, ng, ns = (np.empty((w, 3), np.float32), np.empty((w, 3), np.float32),
                 np.empty((w, 3), np.float32))
    e, lifted = np.empty((w, 3), np.float32), np.empty((w, 3), np.float32)
    offset, material = np.empty(w, np.float32), np.empty(w, np.int32)
    cos, flip, visible = np.empty(w, np.float32), np.empty(w, np.bool_), np.empty(w, np.bool_)
    origins, dirs = np.empty((w, 3), np.float32), np.empty((w, 3), np.float32)
    ray_rows = np.empty(w, np.intp)
    shadow_tfar = np.empty(w, np.float32)
    l = np.empty((w, 3), np.float32)  # noqa: E741 (light vector)
    c_l = np.empty((w, 3), np.float32)
    l1, c1 = np.empty((1, 3), np.float32), np.empty((1, 3), np.float32)
    irradiance, highlight = np.empty((w, 3), np.float32), np.empty((w, 3), np.float32)
    color = np.empty((w, 3), np.float32)
    c_r = np.empty((w if per_hit else 1, 3), np.float32)

    n_pixels = pixels.shape[0]
    sum_r, sum_g, sum_b = 0.0, 0.0, 0.0
    bad = 0
    n_rays = n_pixels * samples
    n_lights = light_kind.shape[0]
    # the camera's vectors as scalars: a per-ray call taking arrays costs reference counts
    cfx, cfy, cfz = forward[0], forward[1], forward[2]
    cux, cuy, cuz = cam_u[0], cam_u[1], cam_u[2]
    cvx, cvy, cvz = cam_v[0], cam_v[1], cam_v[2]
    records_at, records_row = records.ctypes.data, records.strides[0]
    corner_at, corner_row = corner.ctypes.data, corner.strides[0]
    material_at = face_material.ctypes.data
    out_at, out_row = out.ctypes.data, out.strides[0]
    t0 = 0
    pix, sample = 0, 0                  # the pixel and sample of the packet's first ray
    for start in range(0, n_rays, w):
        m = min(w, n_rays - start)
        # the cycle counter is read on one packet in TIMED_EVERY: a read costs tens of cycles,
        # and the stage times are the tile's CPU time split in these ratios, which a sample gives
        timed = start % (TIMED_EVERY * w) == 0
        if timed:
            t0 = cycles()
        first_pix, first_sample = pix, sample
        for lane in range(m):
            lane_pixel[lane], lane_sample[lane] = pixels[pix], sample
            if sample == 0:     # the film's row of this pixel, written once the packet is shaded
                prefetch_write(out_at + dest[pix] * out_row)
            sample += 1
            if sample == samples:
                sample = 0
                pix += 1
        # the rays themselves in a loop of independent lanes, which LLVM vectorises (its
        # divisions and square roots, one lane after another, were most of this stage)
        for lane in range(m):
            ox, oy = sample_offset(lane_pixel[lane], lane_sample[lane], samples, cols, rows, seed)
            dx, dy, dz = direction(lane_pixel[lane], ox, oy, img_width, img_height, cfx, cfy, cfz,
                                   cux, cuy, cuz, cvx, cvy, cvz)
            ray_x[lane], ray_y[lane], ray_z[lane] = dx, dy, dz
        for lane in range(m):
            d[lane, 0], d[lane, 1], d[lane, 2] = ray_x[lane], ray_y[lane], ray_z[lane]
        e4.fill_packet(fpacket, w, m, ray_x, ray_y, ray_z)
        t1 = _lap(timed, stage_cycles, 0, t0)
        e4.intersect_packet(intersect_fn, scene, valid, packet, args, w, m)
        nh = 0
        last_t = -1
        for lane in range(m):
            g = packet[e4.GEOM_ID * w + lane]
            geom[lane] = g
            if g != e4.INVALID_ID:
                q = packet[e4.PRIM_ID * w + lane]
                prim[lane] = q
                # the hit triangle's rows, which kernels.surface reads next: fetched for all
                # the packet's hits at once rather than one miss after another
                t = prim_offset[g] + q
                if t != last_t:     # a pixel's samples mostly hit one triangle
                    last_t = t
                    prefetch(records_at + t * records_row)
                    prefetch(records_at + t * records_row + records_row - 1)
                    if smooth_object[g]:
                        prefetch(corner_at + t * corner_row)
                        prefetch(corner_at + t * corner_row + corner_row - 1)
                    prefetch(material_at + t * 4)
                u[lane] = fpacket[e4.U * w + lane]
                v[lane] = fpacket[e4.V * w + lane]
                hit_rows[nh] = lane
                nh += 1
            else:
                prim[lane] = -1
                u[lane] = 0.0
                v[lane] = 0.0
        counters[PRIMARY] += m
        counters[HITS] += nh
        t0 = _lap(timed, stage_cycles, 1, t1)
        if nh > 0:
            # whole packet arrays and counts, never slices: a slice per packet costs reference
            # counts (atomic operations) that were a third of this kernel's time
            counters[INTERPOLATED] += surface(records, corner, prim_offset, smooth_object,
                                              face_material, geom, prim, u, v, d, hit_rows, lift,
                                              rel, absolute, p, ng, ns, e, lifted, offset,
                                              material, nh)
            if per_hit:
                albedo_rows(diffuse, prim_offset, geom, prim, u, v, d, hit_rows[:nh], material, p,
                            ng, np.float64(eye[0]), np.float64(eye[1]), np.float64(eye[2]), spread,
                            has_colors, corner_colors, has_uvs, corner_uvs, uv_jacobian,
                            material_texture, tex_first, tex_levels, level_offset, level_width,
                            level_height, texels, mip, c_r)
            t0 = _lap(timed, stage_cycles, 2, t0)
            for i in range(nh):
                for a in range(3):
                    irradiance[i, a] = 0.0
                    highlight[i, a] = 0.0
            if lit:
                for k in range(n_lights):
                    kind = light_kind[k]
                    vx, vy, vz = light_vec[k, 0], light_vec[k, 1], light_vec[k, 2]
                    ax, ay, az = light_axis[k, 0], light_axis[k, 1], light_axis[k, 2]
                    kr, kg, kb = light_color[k, 0], light_color[k, 1], light_color[k, 2]
                    co, ci = light_cos[k, 0], light_cos[k, 1]
                    directional = kind == DIRECTIONAL
                    if directional:
                        # one (l, c_l) row for every hit, as render.directional_rows gives the
                        # per-stage path: the kernels broadcast it
                        l1[0, 0], l1[0, 1], l1[0, 2] = vx, vy, vz
                        c1[0, 0], c1[0, 1], c1[0, 2] = kr, kg, kb
                        n_shadow = facing(ns, ng, lifted, offset, l1, material, two_sided,
                                          light_shadow[k], cos, flip, origins, dirs, ray_rows, nh)
                    else:
                        for i in range(nh):
                            lx, ly, lz, cr, cg, cb = light_at(
                                kind, vx, vy, vz, ax, ay, az, kr, kg, kb, co, ci,
                                np.float64(p[i, 0]), np.float64(p[i, 1]), np.float64(p[i, 2]))
                            l[i, 0], l[i, 1], l[i, 2] = lx, ly, lz
                            c_l[i, 0], c_l[i, 1], c_l[i, 2] = cr, cg, cb
                        n_shadow = facing(ns, ng, lifted, offset, l, material, two_sided,
                                          light_shadow[k], cos, flip, origins, dirs, ray_rows, nh)
                    for i in range(nh):
                        visible[i] = cos[i] > 0
                    counters[LIGHT_EVALUATIONS] += nh
                    if n_shadow > 0:
                        t0 = _lap(timed, stage_cycles, 3, t0)
                        for q in range(n_shadow):
                            tfar = np.float32(np.inf)
                            if kind != DIRECTIONAL:
                                qx = light_pos32[k, 0] - origins[q, 0]
                                qy = light_pos32[k, 1] - origins[q, 1]
                                qz = light_pos32[k, 2] - origins[q, 2]
                                tfar = np.float32(math.sqrt(qx * qx + qy * qy + qz * qz)) * shrink
                            shadow_tfar[q] = tfar
                        e4.fill_shadow_packet(fspacket, w, n_shadow, origins, dirs, shadow_tfar)
                        e4.occluded_packet(occluded_fn, scene, svalid, spacket, sargs, w, n_shadow)
                        for q in range(n_shadow):
                            if fspacket[e4.TFAR * w + q] == -np.inf:
                                visible[ray_rows[q]] = False
                        counters[SHADOW] += n_shadow
                        t0 = _lap(timed, stage_cycles, 4, t0)
                    if directional:
                        counters[HIGHLIGHTS] += accumulate(visible, cos, flip, l1, c1, ns, e,
                                                           material, has_specular, exponent,
                                                           phong, irradiance, highlight, nh)
                    else:
                        counters[HIGHLIGHTS] += accumulate(visible, cos, flip, l, c_l, ns, e,
                                                           material, has_specular, exponent,
                                                           phong, irradiance, highlight, nh)
        combine(geom, prim, u, v, hit_rows, material, diffuse, specular, ambient, irradiance,
                highlight, with_specular, background, color, m, nh)
        # the hits again with their own c_r: a branch around combine cost plain scenes 3-5%
        if per_hit:
            combine_colored(geom, hit_rows, material, c_r, specular, ambient, irradiance, highlight,
                            with_specular, color, nh)
        t1 = _lap(timed, stage_cycles, 3, t0)
        # the film: a pixel's samples are consecutive rays, summed in float64 in order
        # (kernels.box_filter), the pixel written when its last sample is in
        i, k = first_pix, first_sample
        for lane in range(m):
            sum_r += color[lane, 0]
            sum_g += color[lane, 1]
            sum_b += color[lane, 2]
            k += 1
            if k == samples:
                bad += _film(out, dest[i], sum_r, sum_g, sum_b, samples)
                sum_r, sum_g, sum_b = 0.0, 0.0, 0.0
                k = 0
                i += 1
        _lap(timed, stage_cycles, 5, t1)
    counters[NON_FINITE] += bad
