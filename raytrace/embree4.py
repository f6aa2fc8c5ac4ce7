"""The ray engine on Embree 4's C API: packet queries called from compiled (Numba) code.

The library and the scene (loaded with ctypes, built through the C API; embreex's Python API,
accel.Accelerator, is the fallback) are embree4_scene.py's, Numba-free, and re-exported here; this
module holds the Numba code that fills packets and calls ``rtcIntersectW`` / ``rtcOccludedW`` on
packets of ``W`` rays (config.EMBREE_PACKET) from ``nogil`` loops.

Kernels stay cacheable across processes: a ctypes function used as a global would be baked
into the compiled code by address (different in every process), so the functions' addresses
are passed in at run time as integers and called through ``_call4``, an intrinsic that turns
an integer into a C function pointer (the same holds for the ahead-of-time kernel, aot.py).
Layouts: embree4_scene.py's docstring.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# the library, the scene and the layouts (Numba-free: a render served by the ahead-of-time
# kernel never imports this module)
from .embree4_scene import (  # noqa: F401  (embree4.X stays as it was)
    _LIBRARY,
    _SYMBOLS,
    BUFFER_TYPE_INDEX,
    BUFFER_TYPE_VERTEX,
    BUILD_QUALITY,
    DIR_X,
    DIR_Y,
    DIR_Z,
    FEATURE_FLAG_ALL,
    FLAGS,
    FORMAT_FLOAT3,
    FORMAT_UINT3,
    GEOM_ID,
    GEOMETRY_TYPE_TRIANGLE,
    ID,
    INST_ID,
    INST_PRIM_ID,
    INVALID_ID,
    MASK,
    NG_X,
    NG_Y,
    NG_Z,
    ORG_X,
    ORG_Y,
    ORG_Z,
    PRIM_ID,
    RAY_FIELDS,
    RAY_QUERY_FLAG_COHERENT,
    RAY_QUERY_FLAG_INCOHERENT,
    RAYHIT_FIELDS,
    SCENE_FLAG_NONE,
    SCENE_FLAG_ROBUST,
    TFAR,
    TIME,
    TNEAR,
    WIDTHS,
    Embree4Accelerator,
    EmbreeError,
    Library,
    U,
    V,
    library_path,
    load,
)

# --------------------------------------------------------------------------------------------
# Calling C from compiled code
# --------------------------------------------------------------------------------------------

@intrinsic
def _call4(typingctx, fn, a, b, c, d):
    """``((void (*)(void*, void*, void*, void*)) fn)(a, b, c, d)``: all five integers
    (addresses). The address is a run-time value, so the compiled code caches."""
    if not all(isinstance(x, types.Integer) for x in (fn, a, b, c, d)):
        return None

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr] * 4)
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(x, ptr) for x in args[1:]])
        return context.get_dummy_value()

    return types.void(fn, a, b, c, d), codegen


_JIT = dict(nogil=True, cache=True, error_model="numpy", boundscheck=False)


@njit(**_JIT)
def packet_buffer(width):
    """(valid, packet, args): int32 arrays for one packet query, ``packet`` aligned to 64
    bytes with room for an RTCRayHitW; ``args`` zeroed room for RTCIntersect/OccludedArguments."""
    raw = np.empty(16 + 16 + RAYHIT_FIELDS * width, np.int32)
    shift = ((64 - raw.ctypes.data % 64) % 64) // 4
    valid = raw[shift:shift + 16]
    packet = raw[shift + 16:shift + 16 + RAYHIT_FIELDS * width]
    args = np.zeros(16, np.int32)
    return valid, packet, args


@njit(inline='always', **_JIT)
def set_ray(packet, fpacket, width, lane, ox, oy, oz, dx, dy, dz, tfar):
    """Lane ``lane`` of an RTCRayW (or the ray of an RTCRayHitW): origin, direction, tnear 0,
    time 0, ``tfar``, every mask bit, id = lane, no flags. Scalars, so inlined per lane."""
    fpacket[ORG_X * width + lane] = ox
    fpacket[ORG_Y * width + lane] = oy
    fpacket[ORG_Z * width + lane] = oz
    fpacket[TNEAR * width + lane] = 0.0
    fpacket[DIR_X * width + lane] = dx
    fpacket[DIR_Y * width + lane] = dy
    fpacket[DIR_Z * width + lane] = dz
    fpacket[TIME * width + lane] = 0.0
    fpacket[TFAR * width + lane] = tfar
    packet[MASK * width + lane] = -1
    packet[ID * width + lane] = lane
    packet[FLAGS * width + lane] = 0


@njit(inline='always', **_JIT)
def init_packet(packet, fpacket, width, ox, oy, oz):
    """The fields of every lane of an RTCRayW (or the rays of an RTCRayHitW) that stay the same
    from one query to the next: origin (ox, oy, oz), tnear 0, time 0, every mask bit,
    id = lane, no flags. Embree writes only tfar and the hit, so a packet set up once per tile
    needs only the directions, tfar (and a shadow ray's origin) per query."""
    for lane in range(width):
        set_ray(packet, fpacket, width, lane, ox, oy, oz, 0.0, 0.0, 0.0, np.inf)


@njit(inline='always', **_JIT)
def occluded_lanes(fn, scene, valid, packet, args):
    """Occlusion of the lanes ``valid`` marks (-1; 0 for a lane not cast), filled by the caller
    (the tile kernel keeps each shadow ray in its hit's lane): rtcOccludedW at ``fn``; an
    occluded lane comes back with tfar = -inf."""
    _call4(fn, valid.ctypes.data, scene, packet.ctypes.data, args.ctypes.data)


@njit(inline='always', **_JIT)
def intersect_packet(fn, scene, valid, packet, args, width, n):
    """Closest hits of the first ``n`` lanes of ``packet`` (directions and tfar filled):
    rtcIntersectW at ``fn``."""
    for lane in range(width):
        valid[lane] = -1 if lane < n else 0
        packet[GEOM_ID * width + lane] = INVALID_ID
        packet[INST_ID * width + lane] = INVALID_ID
    _call4(fn, valid.ctypes.data, scene, packet.ctypes.data, args.ctypes.data)


@njit(inline='always', **_JIT)
def occluded_packet(fn, scene, valid, packet, args, width, n):
    """Occlusion of the first ``n`` lanes of ``packet``: rtcOccludedW at ``fn``; an occluded
    lane comes back with tfar = -inf."""
    for lane in range(width):
        valid[lane] = -1 if lane < n else 0
    _call4(fn, valid.ctypes.data, scene, packet.ctypes.data, args.ctypes.data)


@njit(inline='always', **_JIT)
def sphere_near(ocx, ocy, ocz, dx, dy, dz, inv_a, r):
    """(b, fx, fy, fz, h) of the ray o + t d and the sphere (c, r), float64 scalars, oc = o - c,
    ``inv_a`` = 1/(d·d) (one per ray, hoisted out of the loops over spheres): the ray is
    nearest c at t = -b, f = oc - b d is the perpendicular from c to it, and h = (r² - |f|²)/a
    is the squared half chord over a, negative where the ray passes the sphere by (the cheap
    reject, before sphere_hit's sqrt)."""
    b = (ocx * dx + ocy * dy + ocz * dz) * inv_a
    fx, fy, fz = ocx - b * dx, ocy - b * dy, ocz - b * dz
    h = (r * r - (fx * fx + fy * fy + fz * fz)) * inv_a
    return b, fx, fy, fz, h


@njit(inline='always', **_JIT)
def sphere_hit(b, fx, fy, fz, h, dx, dy, dz, tfar):
    """(t, Ngx, Ngy, Ngz) of the nearest intersection with 0 < t < ``tfar`` of the ray o + t d
    with a sphere from its sphere_near values, float64 scalars; (inf, 0, 0, 0) if none.
    Ng = o + t d - c, unnormalised. The ray-sphere quadratic (Shirley & Marschner, "Ray-Sphere
    Intersection") in the form Embree's own sphere intersector uses: t = -b -/+ sqrt(h), which
    loses no digits to cancellation where b² - ac does (kernels/geometry/sphere_intersector.h);
    Ng = f -/+ sqrt(h) d the same way. A ray from inside the sphere hits its far side
    (two-sided), a ray leaving its surface outward (a shadow ray) has both roots at t <= 0 and
    hits nothing. Branch-free (selects), so that the tile kernel's lane loops vectorise."""
    sq = math.sqrt(h if h > 0.0 else 0.0)
    t0, t1 = -b - sq, -b + sq
    meets = h >= 0.0
    front = meets & (t0 > 0.0) & (t0 < tfar)
    back = meets & (t1 > 0.0) & (t1 < tfar)
    t = t0 if front else (t1 if back else np.inf)
    s = -sq if front else sq
    hit = front | back
    return (t, fx + s * dx if hit else 0.0, fy + s * dy if hit else 0.0,
            fz + s * dz if hit else 0.0)


@njit(inline='always', **_JIT)
def sphere_on_segment(b, h, tfar):
    """Whether the sphere of sphere_near's (b, h) lies on the ray at some 0 < t < ``tfar``
    (sphere_hit's roots and tests, without the normal)."""
    sq = math.sqrt(h if h > 0.0 else 0.0)
    t0, t1 = -b - sq, -b + sq
    return (h >= 0.0) & (((t0 > 0.0) & (t0 < tfar)) | ((t1 > 0.0) & (t1 < tfar)))


@njit(inline='always', **_JIT)
def nearest_sphere(ox, oy, oz, dx, dy, dz, sphere_data, tfar):
    """(k, t, Ngx, Ngy, Ngz): the nearest of the spheres ``sphere_data`` (S, 4) float32 rows
    (cx, cy, cz, r) that the ray (float64 scalars) meets before ``tfar`` (sphere_near,
    sphere_hit), k = -1 (t = tfar) if none. The tile kernel's _nearest_sphere_lanes does the
    same operations lane by lane: the same bits."""
    inv_a = 1.0 / (dx * dx + dy * dy + dz * dz)
    best, k, gx, gy, gz = tfar, -1, 0.0, 0.0, 0.0
    for i in range(sphere_data.shape[0]):
        b, fx, fy, fz, h = sphere_near(
            ox - np.float64(sphere_data[i, 0]), oy - np.float64(sphere_data[i, 1]),
            oz - np.float64(sphere_data[i, 2]), dx, dy, dz, inv_a, np.float64(sphere_data[i, 3]))
        if h < 0.0:
            continue
        t, ax, ay, az = sphere_hit(b, fx, fy, fz, h, dx, dy, dz, best)
        if t < best:
            best, k, gx, gy, gz = t, i, ax, ay, az
    return k, best, gx, gy, gz


@njit(inline='always', **_JIT)
def sphere_blocks(ox, oy, oz, dx, dy, dz, sphere_data, tfar):
    """Whether any of the spheres ``sphere_data`` lies on the ray before ``tfar`` (0 < t);
    the tile kernel's _sphere_shadow_lanes does the same operations lane by lane."""
    inv_a = 1.0 / (dx * dx + dy * dy + dz * dz)
    for i in range(sphere_data.shape[0]):
        b, _, _, _, h = sphere_near(
            ox - np.float64(sphere_data[i, 0]), oy - np.float64(sphere_data[i, 1]),
            oz - np.float64(sphere_data[i, 2]), dx, dy, dz, inv_a, np.float64(sphere_data[i, 3]))
        if h >= 0.0 and sphere_on_segment(b, h, tfar):
            return True
    return False


@njit(**_JIT)
def intersect_rays(fn, scene, width, coherent, org, dirs, geom, prim, u, v, t, ng, sphere_geom,
                   sphere_data):
    """Closest hit of each of N rays, in packets of ``width``: origins ``org`` (N, 3) or (1, 3)
    for all, directions ``dirs`` (N, 3) float32; fills geom, prim (-1 for a miss), u, v, t
    (inf for a miss) and ``ng`` (N, 3) the unnormalised geometric normal (0 for a miss). The
    exact spheres ``sphere_data`` (S, 4) of geomIDs ``sphere_geom`` (S,) are intersected here
    (nearest_sphere) and Embree's triangles only before the nearest sphere; a sphere hit has
    prim 0, u = v = 0 and Ng = p - c."""
    valid, packet, args = packet_buffer(width)
    fpacket = packet.view(np.float32)
    args[0] = RAY_QUERY_FLAG_COHERENT if coherent else RAY_QUERY_FLAG_INCOHERENT
    args[1] = FEATURE_FLAG_ALL
    n = dirs.shape[0]
    one_origin = org.shape[0] == 1
    near = np.full(width, -1, np.int64)
    sng = np.zeros((width, 3), np.float32)
    for start in range(0, n, width):
        m = min(width, n - start)
        for lane in range(m):
            j = start + lane
            o = 0 if one_origin else j
            tfar = np.float32(np.inf)
            if sphere_data.shape[0] > 0:
                k, ts, gx, gy, gz = nearest_sphere(
                    np.float64(org[o, 0]), np.float64(org[o, 1]), np.float64(org[o, 2]),
                    np.float64(dirs[j, 0]), np.float64(dirs[j, 1]), np.float64(dirs[j, 2]),
                    sphere_data, np.inf)
                near[lane] = k
                tfar = np.float32(ts)
                sng[lane, 0], sng[lane, 1], sng[lane, 2] = gx, gy, gz
            set_ray(packet, fpacket, width, lane, org[o, 0], org[o, 1], org[o, 2],
                    dirs[j, 0], dirs[j, 1], dirs[j, 2], tfar)
        intersect_packet(fn, scene, valid, packet, args, width, m)
        for lane in range(m):
            j = start + lane
            g = packet[GEOM_ID * width + lane]
            if g == INVALID_ID and sphere_data.shape[0] > 0 and near[lane] >= 0:
                geom[j] = sphere_geom[near[lane]]
                prim[j] = 0
                u[j] = 0.0
                v[j] = 0.0
                t[j] = fpacket[TFAR * width + lane]
                ng[j, 0], ng[j, 1], ng[j, 2] = sng[lane, 0], sng[lane, 1], sng[lane, 2]
                continue
            geom[j] = g
            if g == INVALID_ID:
                prim[j] = -1
                u[j] = 0.0
                v[j] = 0.0
                t[j] = np.inf
                ng[j, 0], ng[j, 1], ng[j, 2] = 0.0, 0.0, 0.0
            else:
                prim[j] = packet[PRIM_ID * width + lane]
                u[j] = fpacket[U * width + lane]
                v[j] = fpacket[V * width + lane]
                t[j] = fpacket[TFAR * width + lane]
                ng[j, 0] = fpacket[NG_X * width + lane]
                ng[j, 1] = fpacket[NG_Y * width + lane]
                ng[j, 2] = fpacket[NG_Z * width + lane]


@njit(**_JIT)
def occluded_rays(fn, scene, width, coherent, org, dirs, tfar, out, sphere_data):
    """``out[j]`` True where something lies on ray j before ``tfar[j]`` (or tfar[0] for all
    when tfar has one element); org (N, 3), dirs (N, 3) or (1, 3) for all. The exact spheres
    ``sphere_data`` (S, 4) are tested here (sphere_blocks); only the rays they do not block
    are cast."""
    valid, packet, args = packet_buffer(width)
    fpacket = packet.view(np.float32)
    args[0] = RAY_QUERY_FLAG_COHERENT if coherent else RAY_QUERY_FLAG_INCOHERENT
    args[1] = FEATURE_FLAG_ALL
    n = org.shape[0]
    one_dir = dirs.shape[0] == 1
    one_t = tfar.shape[0] == 1
    for start in range(0, n, width):
        m = min(width, n - start)
        cast = 0
        for lane in range(m):
            j = start + lane
            d = 0 if one_dir else j
            tj = tfar[0] if one_t else tfar[j]
            set_ray(packet, fpacket, width, lane, org[j, 0], org[j, 1], org[j, 2],
                    dirs[d, 0], dirs[d, 1], dirs[d, 2], tj)
            blocked = sphere_data.shape[0] > 0 and sphere_blocks(
                np.float64(org[j, 0]), np.float64(org[j, 1]), np.float64(org[j, 2]),
                np.float64(dirs[d, 0]), np.float64(dirs[d, 1]), np.float64(dirs[d, 2]),
                sphere_data, np.float64(tj))
            out[j] = blocked
            valid[lane] = 0 if blocked else -1
            cast += not blocked
        for lane in range(m, width):
            valid[lane] = 0
        if cast > 0:
            occluded_lanes(fn, scene, valid, packet, args)
            for lane in range(m):
                out[start + lane] |= (valid[lane] != 0) & (fpacket[TFAR * width + lane] == -np.inf)
