"""One compiled call per tile: camera rays -> Embree 4 packets -> surface -> per-light shadow
packets -> shading -> box filter, with no Python between the stages.

The tile's rays go through the pipeline a packet (config.EMBREE_PACKET rays) at a time: rays
``r = i * samples + s`` in order, so a packet holds one pixel's samples (16 spp and up) or
neighbouring pixels (render.py hands the pixels over in 4 x 4 blocks). Per packet, the stages
do the per-stage pipeline's arithmetic (kernels.py), operation for operation in the same types,
as loops over the packet's lanes that LLVM vectorises (``W``, ``_surface_lanes``): camera rays
(kernels.sample_offset, kernels.direction), rtcIntersectW (coherent), kernels.surface's frame,
then per light the incidence (``light_at``, lights.light_incidence's equations), facing's
cosines and shadow rays, one rtcOccludedW packet of them (each in its own lane), accumulate's
sums, and last combine's colours (c_r looked up with kernels.diffuse_color).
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

from .. import config
from .. import embree4 as e4
from ..kernels import _highlight, diffuse_color, direction, sample_offset
from ..texture_kernels import albedo_rows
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


# The lanes of a packet: render_tile keeps every per-lane quantity in one float32 scratch array
# ``S`` (one row of W lanes per quantity and coordinate, at S[ROW * W + lane]) and the integer
# ones in one int32 array ``I``. With W and the rows compile-time constants, LLVM sees that the
# rows of one array never overlap and vectorises the lane loops without run-time alias checks
# (with an array per quantity it needed more checks than it makes, and kept them scalar).
W = config.EMBREE_PACKET
(_RAY_X, _RAY_Y, _RAY_Z, _BU, _BV,
 _R0, _R1, _R2, _R3, _R4, _R5, _R6, _R7, _R8, _R9, _R10, _R11, _R12,
 _K00, _K01, _K02, _K10, _K11, _K12, _K20, _K21, _K22,
 _DIF_R, _DIF_G, _DIF_B, _SPC_R, _SPC_G, _SPC_B,
 _P_X, _P_Y, _P_Z, _NG_X, _NG_Y, _NG_Z, _NS_X, _NS_Y, _NS_Z, _LF_X, _LF_Y, _LF_Z, _OFFSET,
 _L_X, _L_Y, _L_Z, _C_X, _C_Y, _C_Z, _COS, _O_X, _O_Y, _O_Z, _D_X, _D_Y, _D_Z, _T,
 _IRR_R, _IRR_G, _IRR_B, _HL_R, _HL_G, _HL_B, _COL_R, _COL_G, _COL_B,
 _SG_X, _SG_Y, _SG_Z, _S_ROWS) = range(73)
(_HIT, _SMOOTH, _MAT, _SIDED, _FLIP, _WANT, _VISIBLE, _SPHERE, _SID, _I_ROWS) = range(10)
# the exact spheres' tests, in float64 (embree4.sphere_near's): their own scratch array ``D``,
# which the sphere loops alone read and write, so that they vectorise as S's loops do
(_D_DX, _D_DY, _D_DZ, _D_OX, _D_OY, _D_OZ, _D_IA, _D_BEST, _D_GX, _D_GY, _D_GZ, _D_K,
 _D_ROWS) = range(13)


@njit(**_JIT)
def render_tile(intersect_fn, occluded_fn, scene, width,
                pixels, dest, samples, cols, rows, seed,
                img_width, img_height, forward, cam_u, cam_v, eye,
                records, corner, prim_offset, smooth_object, sphere_geom, sphere_data,
                face_material, lift, rel, absolute,
                diffuse, specular, exponent, phong, two_sided, has_specular,
                ambient, background, with_specular, lit,
                light_kind, light_vec, light_axis, light_color, light_cos, light_shadow,
                light_pos32, shrink, per_hit, spread,
                has_colors, corner_colors, has_uvs, corner_uvs, uv_jacobian, material_texture,
                tex_first, tex_levels, level_offset, level_width, level_height, texels, mip,
                out, counters, stage_cycles):
    """Render the pixels ``pixels`` (P,) (flattened indices) at ``samples`` each into
    ``out[dest[i]]`` (rows of (n, 3) float32): box-filtered colour, non-finite values as 0.

    Embree: the query functions' addresses, the scene handle and the packet width (embree4;
    it must be W). Camera: sample grid cols x rows and seed (camera.sample_offsets), image
    size, the CameraFrame's forward/u/v (3,) float64 and the eye in Embree's frame (3,) float32.
    Geometry and materials: as kernels.surface and kernels.combine read them, and the exact
    spheres' geomIDs ``sphere_geom`` (S,) int32 and rows ``sphere_data`` (S, 4) float32 (the
    accelerator's: intersected here in closed form, _nearest_sphere_lanes and
    _sphere_shadow_lanes, in embree4.nearest_sphere's and sphere_blocks' operations; S = 0: the
    triangles' path, with no sphere loop). Lights:
    kind (DIRECTIONAL/POINT/SPOT), vec (l or the position in the frame, float64), unit spot
    axis, c_l's colour x intensity, (cos outer, cos inner), shadows cast (the render plan),
    the position as float32 (shadow-ray length, times ``shrink``). With ``per_hit``, c_r comes
    from texture_kernels.albedo_rows (mesh colours, textures: ``has_colors`` ... ``mip`` are
    textures.ColorTable.kernel_args(), one argument each, as a tuple argument costs the
    dispatcher more per call; ``spread`` the rays' cone angle). ``counters`` (N_COUNTERS,)
    int64 and ``stage_cycles`` (len(STAGES),) int64 are added to.

    Per packet the stages are loops over its W lanes (lane = ray; rows of ``S`` and ``I``)
    that LLVM vectorises: misses are computed too (on the values their lanes last held) and
    masked, branches are selects, and a light's shadow rays stay in their lanes (the shadow
    packet's valid mask), not compacted. The arithmetic is kernels.surface's, facing's,
    accumulate's and combine's, operation for operation and in the same types, so the image
    is the per-stage pipeline's. The loads of the hit triangles' rows are the one scalar loop
    (LLVM here does not vectorise gathers).
    """
    if width != W:
        raise ValueError("render_tile: packets must have W lanes")
    valid, packet, args = e4.packet_buffer(W)
    fpacket = packet.view(np.float32)
    args[0] = e4.RAY_QUERY_FLAG_COHERENT
    args[1] = e4.FEATURE_FLAG_ALL
    e4.init_packet(packet, fpacket, W, eye[0], eye[1], eye[2])
    svalid, spacket, sargs = e4.packet_buffer(W)
    fspacket = spacket.view(np.float32)
    e4.init_packet(spacket, fspacket, W, 0.0, 0.0, 0.0)
    sargs[0] = e4.RAY_QUERY_FLAG_COHERENT
    sargs[1] = e4.FEATURE_FLAG_ALL

    S = np.zeros(_S_ROWS * W, np.float32)   # zeros: a lane never hit holds finite values
    I = np.zeros(_I_ROWS * W, np.int32)     # noqa: E741
    D = np.zeros(_D_ROWS * W if sphere_data.shape[0] > 0 else 1, np.float64)
    lane_pixel, lane_sample = np.zeros(W, np.int64), np.zeros(W, np.int64)
    # what texture_kernels.albedo_rows reads (per-hit colours only)
    n_ph = W if per_hit else 1
    geom, prim = np.zeros(n_ph, np.int32), np.zeros(n_ph, np.int32)
    u, v = np.zeros(n_ph, np.float32), np.zeros(n_ph, np.float32)
    d = np.zeros((n_ph, 3), np.float32)
    mat_h, p_h, ng_h = (np.zeros(n_ph, np.int32), np.zeros((n_ph, 3), np.float32),
                        np.zeros((n_ph, 3), np.float32))
    c_r = np.zeros((n_ph, 3), np.float32)
    hit_rows = np.zeros(W, np.int64)

    has_spheres = sphere_data.shape[0] > 0
    ex64, ey64, ez64 = np.float64(eye[0]), np.float64(eye[1]), np.float64(eye[2])
    n_pixels = pixels.shape[0]
    sum_r, sum_g, sum_b = 0.0, 0.0, 0.0
    bad = 0
    n_rays = n_pixels * samples
    n_lights = light_kind.shape[0]
    # the camera's vectors as scalars: a per-ray call taking arrays costs reference counts
    cfx, cfy, cfz = forward[0], forward[1], forward[2]
    cux, cuy, cuz = cam_u[0], cam_u[1], cam_u[2]
    cvx, cvy, cvz = cam_v[0], cam_v[1], cam_v[2]
    amb_r, amb_g, amb_b = ambient[0], ambient[1], ambient[2]
    bg_r, bg_g, bg_b = background[0], background[1], background[2]
    out_at, out_row = out.ctypes.data, out.strides[0]
    t0 = 0
    pix, sample = 0, 0                  # the pixel and sample of the packet's first ray
    for start in range(0, n_rays, W):
        m = min(W, n_rays - start)
        # the cycle counter is read on one packet in TIMED_EVERY: a read costs tens of cycles,
        # and the stage times are the tile's CPU time split in these ratios, which a sample gives
        timed = start % (TIMED_EVERY * W) == 0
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
        # the rays themselves (lanes past m: rays of no pixel, not cast)
        for lane in range(W):
            ox, oy = sample_offset(lane_pixel[lane], lane_sample[lane], samples, cols, rows, seed)
            dx, dy, dz = direction(lane_pixel[lane], ox, oy, img_width, img_height, cfx, cfy, cfz,
                                   cux, cuy, cuz, cvx, cvy, cvz)
            S[_RAY_X * W + lane], S[_RAY_Y * W + lane], S[_RAY_Z * W + lane] = dx, dy, dz
        for lane in range(W):
            fpacket[e4.DIR_X * W + lane] = S[_RAY_X * W + lane]
            fpacket[e4.DIR_Y * W + lane] = S[_RAY_Y * W + lane]
            fpacket[e4.DIR_Z * W + lane] = S[_RAY_Z * W + lane]
            fpacket[e4.TFAR * W + lane] = np.inf
        if per_hit:
            for lane in range(W):
                d[lane, 0], d[lane, 1] = S[_RAY_X * W + lane], S[_RAY_Y * W + lane]
                d[lane, 2] = S[_RAY_Z * W + lane]
        t1 = _lap(timed, stage_cycles, 0, t0)
        if has_spheres:
            # the nearest exact sphere of each ray (Embree then looks for triangles before it)
            _nearest_sphere_lanes(S, I, D, ex64, ey64, ez64, sphere_data)
            for lane in range(W):
                fpacket[e4.TFAR * W + lane] = D[_D_BEST * W + lane]
        e4.intersect_packet(intersect_fn, scene, valid, packet, args, W, m)
        # the hits, and their triangles' rows loaded lane by lane into S (a lane that missed
        # keeps the values it had)
        nh = 0
        interpolated = 0
        for lane in range(W):
            g = packet[e4.GEOM_ID * W + lane]
            on_sphere = False
            if has_spheres:
                sk = I[_SID * W + lane]
                on_sphere = (g == e4.INVALID_ID) & (sk >= 0)
                if on_sphere:
                    g = sphere_geom[np.uint64(sk)]
                I[_SPHERE * W + lane] = on_sphere
            if g == e4.INVALID_ID:
                I[_HIT * W + lane] = 0
                I[_SMOOTH * W + lane] = 0
                continue
            I[_HIT * W + lane] = 1
            hit_rows[nh] = lane
            nh += 1
            if on_sphere:       # sphere hits: primitive 0, no barycentrics
                q = 0
                b1, b2 = np.float32(0.0), np.float32(0.0)
            else:
                q = packet[e4.PRIM_ID * W + lane]
                b1, b2 = fpacket[e4.U * W + lane], fpacket[e4.V * W + lane]
            S[_BU * W + lane], S[_BV * W + lane] = b1, b2
            if per_hit:
                geom[lane], prim[lane], u[lane], v[lane] = g, q, b1, b2
            # unsigned indices: Numba adds no negative-index wrap-around to the loads
            t = np.uint64(prim_offset[np.uint64(g)] + q)
            mt = face_material[t]
            I[_MAT * W + lane] = mt
            I[_SIDED * W + lane] = two_sided[mt]
            S[_DIF_R * W + lane], S[_DIF_G * W + lane], S[_DIF_B * W + lane] = diffuse_color(
                diffuse, mt)
            if with_specular:
                S[_SPC_R * W + lane], S[_SPC_G * W + lane], S[_SPC_B * W + lane] = (
                    specular[mt, 0], specular[mt, 1], specular[mt, 2])
            for c in range(13):
                S[(_R0 + c) * W + lane] = records[t, c]
            sm = smooth_object[np.uint64(g)]
            I[_SMOOTH * W + lane] = sm
            if sm:
                interpolated += 1
                for k in range(3):
                    for a in range(3):
                        S[(_K00 + 3 * k + a) * W + lane] = corner[t, k, a]
        counters[PRIMARY] += m
        counters[HITS] += nh
        t0 = _lap(timed, stage_cycles, 1, t1)
        if nh > 0:
            counters[INTERPOLATED] += interpolated
            _surface_lanes(S, I, lift, rel, absolute)
            if has_spheres:
                _sphere_lanes(S, I)
            if per_hit:
                for i in range(nh):
                    lane = hit_rows[i]
                    mat_h[i] = I[_MAT * W + lane]
                    p_h[i, 0], p_h[i, 1] = S[_P_X * W + lane], S[_P_Y * W + lane]
                    p_h[i, 2] = S[_P_Z * W + lane]
                    ng_h[i, 0], ng_h[i, 1] = S[_NG_X * W + lane], S[_NG_Y * W + lane]
                    ng_h[i, 2] = S[_NG_Z * W + lane]
                albedo_rows(diffuse, prim_offset, geom, prim, u, v, d, hit_rows[:nh], mat_h,
                            p_h, ng_h, np.float64(eye[0]), np.float64(eye[1]),
                            np.float64(eye[2]), spread, has_colors, corner_colors, has_uvs,
                            corner_uvs, uv_jacobian, material_texture, tex_first, tex_levels,
                            level_offset, level_width, level_height, texels, mip, c_r)
            t0 = _lap(timed, stage_cycles, 2, t0)
            for lane in range(W):
                S[_IRR_R * W + lane], S[_IRR_G * W + lane], S[_IRR_B * W + lane] = 0.0, 0.0, 0.0
                S[_HL_R * W + lane], S[_HL_G * W + lane], S[_HL_B * W + lane] = 0.0, 0.0, 0.0
            if lit:
                for k in range(n_lights):
                    kind = light_kind[k]
                    directional = kind == DIRECTIONAL
                    if directional:
                        # one (l, c_l) for every hit, rounded to float32 as
                        # render.directional_rows rounds the per-stage path's row
                        dlx, dly, dlz = (np.float32(light_vec[k, 0]), np.float32(light_vec[k, 1]),
                                         np.float32(light_vec[k, 2]))
                        dcr, dcg, dcb = (np.float32(light_color[k, 0]),
                                         np.float32(light_color[k, 1]),
                                         np.float32(light_color[k, 2]))
                        for lane in range(W):
                            S[_L_X * W + lane], S[_L_Y * W + lane], S[_L_Z * W + lane] = (
                                dlx, dly, dlz)
                            S[_C_X * W + lane], S[_C_Y * W + lane], S[_C_Z * W + lane] = (
                                dcr, dcg, dcb)
                    else:
                        vx, vy, vz = light_vec[k, 0], light_vec[k, 1], light_vec[k, 2]
                        ax, ay, az = light_axis[k, 0], light_axis[k, 1], light_axis[k, 2]
                        kr, kg, kb = light_color[k, 0], light_color[k, 1], light_color[k, 2]
                        co, ci = light_cos[k, 0], light_cos[k, 1]
                        for lane in range(W):
                            lx, ly, lz, cr, cg, cb = light_at(
                                kind, vx, vy, vz, ax, ay, az, kr, kg, kb, co, ci,
                                np.float64(S[_P_X * W + lane]), np.float64(S[_P_Y * W + lane]),
                                np.float64(S[_P_Z * W + lane]))
                            S[_L_X * W + lane], S[_L_Y * W + lane], S[_L_Z * W + lane] = lx, ly, lz
                            S[_C_X * W + lane], S[_C_Y * W + lane], S[_C_Z * W + lane] = cr, cg, cb
                    n_shadow = _facing_lanes(S, I, light_shadow[k], directional,
                                             light_pos32[k, 0], light_pos32[k, 1],
                                             light_pos32[k, 2], shrink)
                    counters[LIGHT_EVALUATIONS] += nh
                    if n_shadow > 0:
                        t0 = _lap(timed, stage_cycles, 3, t0)
                        n_cast = n_shadow
                        if has_spheres:
                            # shadow rays an exact sphere blocks are not cast
                            n_cast -= _sphere_shadow_lanes(S, I, D, sphere_data)
                        for lane in range(W):
                            svalid[lane] = -I[_WANT * W + lane]
                        for lane in range(W):
                            fspacket[e4.ORG_X * W + lane] = S[_O_X * W + lane]
                            fspacket[e4.ORG_Y * W + lane] = S[_O_Y * W + lane]
                            fspacket[e4.ORG_Z * W + lane] = S[_O_Z * W + lane]
                            fspacket[e4.DIR_X * W + lane] = S[_D_X * W + lane]
                            fspacket[e4.DIR_Y * W + lane] = S[_D_Y * W + lane]
                            fspacket[e4.DIR_Z * W + lane] = S[_D_Z * W + lane]
                            fspacket[e4.TFAR * W + lane] = S[_T * W + lane]
                        if n_cast > 0:
                            e4.occluded_lanes(occluded_fn, scene, svalid, spacket, sargs)
                        for lane in range(W):
                            blocked = (I[_WANT * W + lane] != 0) & (
                                fspacket[e4.TFAR * W + lane] == -np.inf)
                            I[_VISIBLE * W + lane] = 0 if blocked else I[_VISIBLE * W + lane]
                        counters[SHADOW] += n_shadow
                        t0 = _lap(timed, stage_cycles, 4, t0)
                    # kernels.accumulate: Lambert where the light arrives, then the highlights
                    for lane in range(W):
                        vis = I[_VISIBLE * W + lane] != 0
                        c = S[_COS * W + lane]
                        for a in range(3):
                            e = S[(_IRR_R + a) * W + lane]
                            e_lit = e + S[(_C_X + a) * W + lane] * c
                            S[(_IRR_R + a) * W + lane] = e_lit if vis else e
                    if with_specular:
                        for lane in range(W):
                            mt = I[_MAT * W + lane]
                            if not (I[_VISIBLE * W + lane] and has_specular[mt]):
                                continue
                            sgn = -1.0 if I[_FLIP * W + lane] else 1.0
                            s = _highlight(S[_NS_X * W + lane], S[_NS_Y * W + lane],
                                           S[_NS_Z * W + lane], -S[_RAY_X * W + lane],
                                           -S[_RAY_Y * W + lane], -S[_RAY_Z * W + lane],
                                           sgn * S[_L_X * W + lane], sgn * S[_L_Y * W + lane],
                                           sgn * S[_L_Z * W + lane], S[_COS * W + lane],
                                           phong[mt], exponent[mt])
                            for a in range(3):
                                S[(_HL_R + a) * W + lane] += S[(_C_X + a) * W + lane] * s
                            counters[HIGHLIGHTS] += 1
        # kernels.combine: c_r (c_a + irradiance) + c_p highlight at a hit, else the background
        _combine_lanes(S, I, amb_r, amb_g, amb_b, bg_r, bg_g, bg_b, with_specular)
        # the hits again with their own c_r (texture_kernels.combine_colored's arithmetic)
        if per_hit:
            for i in range(nh):
                lane = hit_rows[i]
                r = c_r[i, 0] * (amb_r + S[_IRR_R * W + lane])
                g_ = c_r[i, 1] * (amb_g + S[_IRR_G * W + lane])
                b = c_r[i, 2] * (amb_b + S[_IRR_B * W + lane])
                if with_specular:
                    r += S[_SPC_R * W + lane] * S[_HL_R * W + lane]
                    g_ += S[_SPC_G * W + lane] * S[_HL_G * W + lane]
                    b += S[_SPC_B * W + lane] * S[_HL_B * W + lane]
                S[_COL_R * W + lane], S[_COL_G * W + lane], S[_COL_B * W + lane] = r, g_, b
        t1 = _lap(timed, stage_cycles, 3, t0)
        # the film: a pixel's samples are consecutive rays, summed in float64 in order
        # (kernels.box_filter), the pixel written when its last sample is in
        i, k = first_pix, first_sample
        for lane in range(m):
            sum_r += S[_COL_R * W + lane]
            sum_g += S[_COL_G * W + lane]
            sum_b += S[_COL_B * W + lane]
            k += 1
            if k == samples:
                bad += _film(out, dest[i], sum_r, sum_g, sum_b, samples)
                sum_r, sum_g, sum_b = 0.0, 0.0, 0.0
                k = 0
                i += 1
        _lap(timed, stage_cycles, 5, t1)
    counters[NON_FINITE] += bad


@njit(inline="always", **_JIT)
def _surface_lanes(S, I, lift, rel, absolute):  # noqa: E741
    """kernels.surface on every lane of S (render_tile's rows): p, ng turned toward e = -d,
    ns interpolated and made unit (ng where flat or degenerate), Hanika's lift, the shadow
    offset; the same operations in the same types, branches as selects."""
    for lane in range(W):
        b1 = np.float64(S[_BU * W + lane])
        b2 = np.float64(S[_BV * W + lane])
        b0 = 1.0 - b1 - b2
        v0x, v0y, v0z = S[_R0 * W + lane], S[_R1 * W + lane], S[_R2 * W + lane]
        v1x, v1y, v1z = S[_R3 * W + lane], S[_R4 * W + lane], S[_R5 * W + lane]
        v2x, v2y, v2z = S[_R6 * W + lane], S[_R7 * W + lane], S[_R8 * W + lane]
        qx = b0 * v0x + b1 * v1x + b2 * v2x
        qy = b0 * v0y + b1 * v1y + b2 * v2y
        qz = b0 * v0z + b1 * v1z + b2 * v2z
        S[_P_X * W + lane], S[_P_Y * W + lane], S[_P_Z * W + lane] = qx, qy, qz
        ex, ey, ez = -S[_RAY_X * W + lane], -S[_RAY_Y * W + lane], -S[_RAY_Z * W + lane]
        gx, gy, gz = S[_R9 * W + lane], S[_R10 * W + lane], S[_R11 * W + lane]
        sign = -1.0 if gx * ex + gy * ey + gz * ez < 0.0 else 1.0
        sgx, sgy, sgz = sign * gx, sign * gy, sign * gz
        S[_NG_X * W + lane], S[_NG_Y * W + lane], S[_NG_Z * W + lane] = sgx, sgy, sgz
        S[_OFFSET * W + lane] = rel * S[_R12 * W + lane] + absolute
        c0x, c0y, c0z = S[_K00 * W + lane], S[_K01 * W + lane], S[_K02 * W + lane]
        c1x, c1y, c1z = S[_K10 * W + lane], S[_K11 * W + lane], S[_K12 * W + lane]
        c2x, c2y, c2z = S[_K20 * W + lane], S[_K21 * W + lane], S[_K22 * W + lane]
        nx = b0 * c0x + b1 * c1x + b2 * c2x
        ny = b0 * c0y + b1 * c1y + b2 * c2y
        nz = b0 * c0z + b1 * c1z + b2 * c2z
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        smooth = I[_SMOOTH * W + lane] != 0
        interp = smooth & (length > 1e-12)
        s = sign / length
        S[_NS_X * W + lane] = nx * s if interp else sgx
        S[_NS_Y * W + lane] = ny * s if interp else sgy
        S[_NS_Z * W + lane] = nz * s if interp else sgz
        # Hanika's lift (surface.py): p' = p - Σ_k b_k min(0, (p - p_k)·n_k) n_k, with the
        # corner normals turned to the viewer's side like ng, corner by corner in order
        lx, ly, lz = qx, qy, qz
        below = ((qx - v0x) * c0x + (qy - v0y) * c0y + (qz - v0z) * c0z) * sign
        wk = b0 * below * sign
        down = below < 0.0
        lx, ly, lz = ((lx - wk * c0x, ly - wk * c0y, lz - wk * c0z) if down else (lx, ly, lz))
        below = ((qx - v1x) * c1x + (qy - v1y) * c1y + (qz - v1z) * c1z) * sign
        wk = b1 * below * sign
        down = below < 0.0
        lx, ly, lz = ((lx - wk * c1x, ly - wk * c1y, lz - wk * c1z) if down else (lx, ly, lz))
        below = ((qx - v2x) * c2x + (qy - v2y) * c2y + (qz - v2z) * c2z) * sign
        wk = b2 * below * sign
        down = below < 0.0
        lx, ly, lz = ((lx - wk * c2x, ly - wk * c2y, lz - wk * c2z) if down else (lx, ly, lz))
        lifted = lift & smooth
        S[_LF_X * W + lane] = lx if lifted else qx
        S[_LF_Y * W + lane] = ly if lifted else qy
        S[_LF_Z * W + lane] = lz if lifted else qz


@njit(inline="always", **_JIT)
def _nearest_sphere_lanes(S, I, D, ex, ey, ez, sphere_data):  # noqa: E741
    """embree4.nearest_sphere for every lane's camera ray (from the eye (ex, ey, ez) float64
    along S's ray rows), spheres outside and lanes inside: 1/a per lane once, then per sphere
    h (sphere_near) on all lanes and, only if some lane meets the sphere (h >= 0: the cheap
    reject), sphere_hit on all lanes, the nearer hit kept by selects. The same operations in
    the same order per lane as nearest_sphere, so the same bits. Leaves the nearest t (inf if
    none) in D's best row, Ng = p - c in S's sg rows (float32) and the sphere in I's sid row
    (-1 if none)."""
    for lane in range(W):
        dx = np.float64(S[_RAY_X * W + lane])
        dy = np.float64(S[_RAY_Y * W + lane])
        dz = np.float64(S[_RAY_Z * W + lane])
        D[_D_DX * W + lane], D[_D_DY * W + lane], D[_D_DZ * W + lane] = dx, dy, dz
        D[_D_IA * W + lane] = 1.0 / (dx * dx + dy * dy + dz * dz)
        D[_D_BEST * W + lane] = np.inf
        D[_D_GX * W + lane], D[_D_GY * W + lane], D[_D_GZ * W + lane] = 0.0, 0.0, 0.0
        D[_D_K * W + lane] = -1.0
    for i in range(sphere_data.shape[0]):
        cx, cy = np.float64(sphere_data[i, 0]), np.float64(sphere_data[i, 1])
        cz, r = np.float64(sphere_data[i, 2]), np.float64(sphere_data[i, 3])
        ocx, ocy, ocz = ex - cx, ey - cy, ez - cz
        meet = 0
        for lane in range(W):
            _, _, _, _, h = e4.sphere_near(ocx, ocy, ocz, D[_D_DX * W + lane],
                                           D[_D_DY * W + lane], D[_D_DZ * W + lane],
                                           D[_D_IA * W + lane], r)
            meet += h >= 0.0
        if meet == 0:
            continue
        fi = np.float64(i)
        for lane in range(W):
            dx, dy, dz = D[_D_DX * W + lane], D[_D_DY * W + lane], D[_D_DZ * W + lane]
            b, fx, fy, fz, h = e4.sphere_near(ocx, ocy, ocz, dx, dy, dz, D[_D_IA * W + lane], r)
            best = D[_D_BEST * W + lane]
            t, ax, ay, az = e4.sphere_hit(b, fx, fy, fz, h, dx, dy, dz, best)
            closer = t < best
            D[_D_BEST * W + lane] = t if closer else best
            D[_D_GX * W + lane] = ax if closer else D[_D_GX * W + lane]
            D[_D_GY * W + lane] = ay if closer else D[_D_GY * W + lane]
            D[_D_GZ * W + lane] = az if closer else D[_D_GZ * W + lane]
            D[_D_K * W + lane] = fi if closer else D[_D_K * W + lane]
    for lane in range(W):
        S[_SG_X * W + lane] = D[_D_GX * W + lane]
        S[_SG_Y * W + lane] = D[_D_GY * W + lane]
        S[_SG_Z * W + lane] = D[_D_GZ * W + lane]
        I[_SID * W + lane] = np.int32(D[_D_K * W + lane])


@njit(inline="always", **_JIT)
def _sphere_shadow_lanes(S, I, D, sphere_data):  # noqa: E741
    """embree4.sphere_blocks for every lane that wants a shadow ray (I's want row; the ray in
    S's o, d and t rows), spheres outside and lanes inside as _nearest_sphere_lanes: h on all
    lanes, and sphere_on_segment only if some lane still unblocked meets the sphere; stops
    when every lane is blocked. A blocked lane's want and visible rows are cleared; returns
    how many were blocked."""
    left = 0
    for lane in range(W):
        dx = np.float64(S[_D_X * W + lane])
        dy = np.float64(S[_D_Y * W + lane])
        dz = np.float64(S[_D_Z * W + lane])
        D[_D_DX * W + lane], D[_D_DY * W + lane], D[_D_DZ * W + lane] = dx, dy, dz
        D[_D_OX * W + lane] = np.float64(S[_O_X * W + lane])
        D[_D_OY * W + lane] = np.float64(S[_O_Y * W + lane])
        D[_D_OZ * W + lane] = np.float64(S[_O_Z * W + lane])
        D[_D_IA * W + lane] = 1.0 / (dx * dx + dy * dy + dz * dz)
        D[_D_BEST * W + lane] = np.float64(S[_T * W + lane])
        w = I[_WANT * W + lane] != 0
        D[_D_K * W + lane] = 1.0 if w else 0.0      # 1: not blocked yet
        left += w
    for i in range(sphere_data.shape[0]):
        if left == 0:
            break
        cx, cy = np.float64(sphere_data[i, 0]), np.float64(sphere_data[i, 1])
        cz, r = np.float64(sphere_data[i, 2]), np.float64(sphere_data[i, 3])
        meet = 0
        for lane in range(W):
            _, _, _, _, h = e4.sphere_near(
                D[_D_OX * W + lane] - cx, D[_D_OY * W + lane] - cy, D[_D_OZ * W + lane] - cz,
                D[_D_DX * W + lane], D[_D_DY * W + lane], D[_D_DZ * W + lane],
                D[_D_IA * W + lane], r)
            meet += (h >= 0.0) & (D[_D_K * W + lane] != 0.0)
        if meet == 0:
            continue
        left = 0
        for lane in range(W):
            b, _, _, _, h = e4.sphere_near(
                D[_D_OX * W + lane] - cx, D[_D_OY * W + lane] - cy, D[_D_OZ * W + lane] - cz,
                D[_D_DX * W + lane], D[_D_DY * W + lane], D[_D_DZ * W + lane],
                D[_D_IA * W + lane], r)
            on = e4.sphere_on_segment(b, h, D[_D_BEST * W + lane])
            still = (D[_D_K * W + lane] != 0.0) & (not on)
            D[_D_K * W + lane] = 1.0 if still else 0.0
            left += still
    blocked_lanes = 0
    for lane in range(W):
        blocked = (I[_WANT * W + lane] != 0) & (D[_D_K * W + lane] == 0.0)
        I[_WANT * W + lane] = 0 if blocked else I[_WANT * W + lane]
        I[_VISIBLE * W + lane] = 0 if blocked else I[_VISIBLE * W + lane]
        blocked_lanes += blocked
    return blocked_lanes


@njit(inline="always", **_JIT)
def _sphere_lanes(S, I):  # noqa: E741
    """surface.sphere_frame on every lane that hit an exact sphere (I's sphere row): from the
    row's centre and radius (S's record rows 0-3) and Ng = p - c (S's sg rows, from
    _nearest_sphere_lanes), p = c + (r/|Ng|) Ng on the sphere, ng = ns = (p - c)/r turned
    toward e = -d, the lifted point p (no facets); other lanes keep _surface_lanes' values.
    The same operations in the same types as sphere_frame."""
    for lane in range(W):
        gx = np.float64(S[_SG_X * W + lane])
        gy = np.float64(S[_SG_Y * W + lane])
        gz = np.float64(S[_SG_Z * W + lane])
        cx = np.float64(S[_R0 * W + lane])
        cy = np.float64(S[_R1 * W + lane])
        cz = np.float64(S[_R2 * W + lane])
        r = np.float64(S[_R3 * W + lane])
        length = math.sqrt(gx * gx + gy * gy + gz * gz)
        k = r / (length if length > 0.0 else 1.0) if length > 0.0 else 0.0
        px, py, pz = cx + k * gx, cy + k * gy, cz + k * gz
        nx, ny, nz = (px - cx) / r, (py - cy) / r, (pz - cz) / r
        ex = -np.float64(S[_RAY_X * W + lane])
        ey = -np.float64(S[_RAY_Y * W + lane])
        ez = -np.float64(S[_RAY_Z * W + lane])
        flip = nx * ex + ny * ey + nz * ez < 0.0
        nx, ny, nz = (-nx, -ny, -nz) if flip else (nx, ny, nz)
        on = I[_SPHERE * W + lane] != 0
        S[_P_X * W + lane] = px if on else S[_P_X * W + lane]
        S[_P_Y * W + lane] = py if on else S[_P_Y * W + lane]
        S[_P_Z * W + lane] = pz if on else S[_P_Z * W + lane]
        S[_LF_X * W + lane] = px if on else S[_LF_X * W + lane]
        S[_LF_Y * W + lane] = py if on else S[_LF_Y * W + lane]
        S[_LF_Z * W + lane] = pz if on else S[_LF_Z * W + lane]
        S[_NG_X * W + lane] = nx if on else S[_NG_X * W + lane]
        S[_NG_Y * W + lane] = ny if on else S[_NG_Y * W + lane]
        S[_NG_Z * W + lane] = nz if on else S[_NG_Z * W + lane]
        S[_NS_X * W + lane] = nx if on else S[_NS_X * W + lane]
        S[_NS_Y * W + lane] = ny if on else S[_NS_Y * W + lane]
        S[_NS_Z * W + lane] = nz if on else S[_NS_Z * W + lane]


@njit(inline="always", **_JIT)
def _facing_lanes(S, I, casts, directional, px, py, pz, shrink):  # noqa: E741
    """kernels.facing on every lane for the light in S's l rows: the cosine (two-sided:
    |n·l|, flipped), visible = a lit hit, and where ``casts`` the shadow ray of each lit hit in
    its lane (origin lifted + offset·ng, direction ±l, length to the light at float32
    (px, py, pz) times ``shrink``, or inf); returns how many lanes want one."""
    n = 0
    for lane in range(W):
        lx, ly, lz = S[_L_X * W + lane], S[_L_Y * W + lane], S[_L_Z * W + lane]
        c = S[_NS_X * W + lane] * lx + S[_NS_Y * W + lane] * ly + S[_NS_Z * W + lane] * lz
        f = (c < 0.0) & (I[_SIDED * W + lane] != 0)
        c = -c if f else c
        S[_COS * W + lane] = c
        I[_FLIP * W + lane] = f
        lit_here = (I[_HIT * W + lane] != 0) & (c > 0.0)
        wants = casts & lit_here
        I[_WANT * W + lane] = wants
        n += wants
        I[_VISIBLE * W + lane] = lit_here
        sgn = -1.0 if f else 1.0
        offset = S[_OFFSET * W + lane]
        qx = S[_LF_X * W + lane] + offset * S[_NG_X * W + lane]
        qy = S[_LF_Y * W + lane] + offset * S[_NG_Y * W + lane]
        qz = S[_LF_Z * W + lane] + offset * S[_NG_Z * W + lane]
        S[_O_X * W + lane], S[_O_Y * W + lane], S[_O_Z * W + lane] = qx, qy, qz
        S[_D_X * W + lane], S[_D_Y * W + lane], S[_D_Z * W + lane] = sgn * lx, sgn * ly, sgn * lz
        tx, ty, tz = px - qx, py - qy, pz - qz
        S[_T * W + lane] = (np.float32(np.inf) if directional else
                            np.float32(math.sqrt(tx * tx + ty * ty + tz * tz)) * shrink)
    return n


@njit(inline="always", **_JIT)
def _combine_lanes(S, I, amb_r, amb_g, amb_b, bg_r, bg_g, bg_b, with_specular):  # noqa: E741
    """kernels.combine on every lane: c_r (c_a + irradiance) + c_p highlight at a hit (c_r
    and c_p in S's diffuse and specular rows), else the background."""
    for lane in range(W):
        h = I[_HIT * W + lane] != 0
        r = S[_DIF_R * W + lane] * (amb_r + S[_IRR_R * W + lane])
        g = S[_DIF_G * W + lane] * (amb_g + S[_IRR_G * W + lane])
        b = S[_DIF_B * W + lane] * (amb_b + S[_IRR_B * W + lane])
        if with_specular:
            r += S[_SPC_R * W + lane] * S[_HL_R * W + lane]
            g += S[_SPC_G * W + lane] * S[_HL_G * W + lane]
            b += S[_SPC_B * W + lane] * S[_HL_B * W + lane]
        S[_COL_R * W + lane] = r if h else bg_r
        S[_COL_G * W + lane] = g if h else bg_g
        S[_COL_B * W + lane] = b if h else bg_b
