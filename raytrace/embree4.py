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
    FORMAT_FLOAT4,
    FORMAT_UINT3,
    GEOM_ID,
    GEOMETRY_TYPE_SPHERE_POINT,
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


@njit(**_JIT)
def intersect_rays(fn, scene, width, coherent, org, dirs, geom, prim, u, v, t, ng):
    """Closest hit of each of N rays, in packets of ``width``: origins ``org`` (N, 3) or (1, 3)
    for all, directions ``dirs`` (N, 3) float32; fills geom, prim (-1 for a miss), u, v, t
    (inf for a miss) and ``ng`` (N, 3) Embree's unnormalised geometric normal (0 for a miss)."""
    valid, packet, args = packet_buffer(width)
    fpacket = packet.view(np.float32)
    args[0] = RAY_QUERY_FLAG_COHERENT if coherent else RAY_QUERY_FLAG_INCOHERENT
    args[1] = FEATURE_FLAG_ALL
    n = dirs.shape[0]
    one_origin = org.shape[0] == 1
    for start in range(0, n, width):
        m = min(width, n - start)
        for lane in range(m):
            j = start + lane
            o = 0 if one_origin else j
            set_ray(packet, fpacket, width, lane, org[o, 0], org[o, 1], org[o, 2],
                    dirs[j, 0], dirs[j, 1], dirs[j, 2], np.inf)
        intersect_packet(fn, scene, valid, packet, args, width, m)
        for lane in range(m):
            j = start + lane
            g = packet[GEOM_ID * width + lane]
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
def occluded_rays(fn, scene, width, coherent, org, dirs, tfar, out):
    """``out[j]`` True where something lies on ray j before ``tfar[j]`` (or tfar[0] for all
    when tfar has one element); org (N, 3), dirs (N, 3) or (1, 3) for all."""
    valid, packet, args = packet_buffer(width)
    fpacket = packet.view(np.float32)
    args[0] = RAY_QUERY_FLAG_COHERENT if coherent else RAY_QUERY_FLAG_INCOHERENT
    args[1] = FEATURE_FLAG_ALL
    n = org.shape[0]
    one_dir = dirs.shape[0] == 1
    one_t = tfar.shape[0] == 1
    for start in range(0, n, width):
        m = min(width, n - start)
        for lane in range(m):
            j = start + lane
            d = 0 if one_dir else j
            set_ray(packet, fpacket, width, lane, org[j, 0], org[j, 1], org[j, 2],
                    dirs[d, 0], dirs[d, 1], dirs[d, 2], tfar[0] if one_t else tfar[j])
        occluded_packet(fn, scene, valid, packet, args, width, m)
        for lane in range(m):
            out[start + lane] = fpacket[TFAR * width + lane] == -np.inf
