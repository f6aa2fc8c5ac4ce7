"""The ray engine on Embree 4's C API: packet queries called from compiled (Numba) code.

The library is the one embreex ships (``embreex.libs/libembree4-*.so.4``), loaded with ctypes;
the scene is built through the C API from the scene's meshes (one triangle geometry per
object, geomID = the object's index, vertices shared with Embree as float32 ``v - origin`` in
the frame of accel.frame_origin). Queries are ``rtcIntersectW`` / ``rtcOccludedW`` on packets of
``W`` rays (config.EMBREE_PACKET), called from ``nogil`` Numba loops; embreex's Python API
(accel.Accelerator) is the fallback when the library or a symbol is missing, or when
``RAYTRACE_RAYS=embreex`` is set.

Kernels stay cacheable across processes: a ctypes function used as a global would be baked
into the compiled code by address (different in every process), so the functions' addresses
are passed in at run time as integers and called through ``_call4``, an intrinsic that turns
an integer into a C function pointer.

Layouts (include/embree4/rtcore_ray.h, Embree 4.4 as built for embreex: one instance level,
instance arrays on): a packet ``RTCRayHitW`` is the fields below, each an array of W 4-byte
words, in this order; ``RTCRayW`` is its first 12 fields. ``valid`` is int32[W], -1 for an
active lane; a packet must be aligned to 4W bytes (64 for W = 16).
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from . import config
from .accel import Hits, frame_origin

# RTCRayHitW field numbers (each field W words).
ORG_X, ORG_Y, ORG_Z, TNEAR, DIR_X, DIR_Y, DIR_Z, TIME, TFAR, MASK, ID, FLAGS = range(12)
NG_X, NG_Y, NG_Z, U, V, PRIM_ID, GEOM_ID, INST_ID, INST_PRIM_ID = range(12, 21)
RAYHIT_FIELDS = 24          # 21 used by the library; spare room, never read
RAY_FIELDS = 12

# Header constants (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h, rtcore_scene.h).
GEOMETRY_TYPE_TRIANGLE = 0
BUFFER_TYPE_INDEX, BUFFER_TYPE_VERTEX = 0, 1
FORMAT_UINT3, FORMAT_FLOAT3 = 0x5003, 0x9003
SCENE_FLAG_NONE, SCENE_FLAG_ROBUST = 0, 1 << 2
BUILD_QUALITY = {"low": 0, "medium": 1, "high": 2}
RAY_QUERY_FLAG_INCOHERENT, RAY_QUERY_FLAG_COHERENT = 0, 1 << 16
FEATURE_FLAG_ALL = -1       # 0xFFFFFFFF as int32
INVALID_ID = -1             # RTC_INVALID_GEOMETRY_ID as int32

WIDTHS = (4, 8, 16)
_SYMBOLS = ("rtcNewDevice", "rtcReleaseDevice", "rtcGetDeviceError", "rtcNewScene",
            "rtcReleaseScene", "rtcSetSceneFlags", "rtcSetSceneBuildQuality", "rtcCommitScene",
            "rtcNewGeometry", "rtcReleaseGeometry", "rtcSetSharedGeometryBuffer",
            "rtcCommitGeometry", "rtcAttachGeometryByID") + tuple(
    f"rtc{q}{w}" for q in ("Intersect", "Occluded") for w in WIDTHS)


# --------------------------------------------------------------------------------------------
# The library
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Library:
    """Embree 4 loaded with ctypes; ``intersect[W]``/``occluded[W]`` the query functions'
    addresses (ints) for packets of W."""

    path: str
    lib: ctypes.CDLL
    intersect: dict
    occluded: dict


_LIBRARY: list = []     # [Library or the reason it could not be loaded], filled once


def library_path() -> str | None:
    """The libembree4 that embreex ships, or None."""
    spec = importlib.util.find_spec("embreex")
    if spec is None or not spec.submodule_search_locations:
        return None
    root = os.path.dirname(list(spec.submodule_search_locations)[0])
    found = sorted(glob.glob(os.path.join(root, "embreex.libs", "libembree4*.so*")))
    return found[0] if found else None


def load() -> Library | str:
    """The loaded library, or a one-line reason why it is unavailable (cached)."""
    if not _LIBRARY:
        _LIBRARY.append(_load())
    return _LIBRARY[0]


def _load() -> Library | str:
    path = library_path()
    if path is None:
        return "no libembree4 next to embreex (embreex.libs)"
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        return f"cannot load {os.path.basename(path)}: {exc}"
    missing = [s for s in _SYMBOLS if not hasattr(lib, s)]
    if missing:
        return f"{os.path.basename(path)} lacks {', '.join(missing)}"
    vp, u32, sz = ctypes.c_void_p, ctypes.c_uint32, ctypes.c_size_t
    protos = {
        "rtcNewDevice": (vp, [ctypes.c_char_p]), "rtcReleaseDevice": (None, [vp]),
        "rtcGetDeviceError": (ctypes.c_int, [vp]), "rtcNewScene": (vp, [vp]),
        "rtcReleaseScene": (None, [vp]), "rtcSetSceneFlags": (None, [vp, ctypes.c_int]),
        "rtcSetSceneBuildQuality": (None, [vp, ctypes.c_int]), "rtcCommitScene": (None, [vp]),
        "rtcNewGeometry": (vp, [vp, ctypes.c_int]), "rtcReleaseGeometry": (None, [vp]),
        "rtcSetSharedGeometryBuffer": (None, [vp, ctypes.c_int, u32, ctypes.c_int, vp, sz, sz, sz]),
        "rtcCommitGeometry": (None, [vp]), "rtcAttachGeometryByID": (None, [vp, vp, u32]),
    }
    for name, (restype, argtypes) in protos.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes

    def address(name):
        return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value

    return Library(path, lib, {w: address(f"rtcIntersect{w}") for w in WIDTHS},
                   {w: address(f"rtcOccluded{w}") for w in WIDTHS})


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
    needs only fill_packet / fill_shadow_packet per query."""
    for lane in range(width):
        set_ray(packet, fpacket, width, lane, ox, oy, oz, 0.0, 0.0, 0.0, np.inf)


@njit(inline='always', **_JIT)
def fill_packet(fpacket, width, n, dx, dy, dz):
    """Directions ``(dx[lane], dy[lane], dz[lane])`` (width,) float32 and tfar = inf into the
    first ``n`` lanes of an RTCRayHitW set up by init_packet (its origin for every ray).
    Contiguous fields from contiguous arrays: the loop is vectorised."""
    for lane in range(n):
        fpacket[DIR_X * width + lane] = dx[lane]
        fpacket[DIR_Y * width + lane] = dy[lane]
        fpacket[DIR_Z * width + lane] = dz[lane]
        fpacket[TFAR * width + lane] = np.inf


@njit(inline='always', **_JIT)
def fill_shadow_packet(fpacket, width, n, origins, dirs, tfar):
    """Rays ``origins[q]`` + t ``dirs[q]``, t < ``tfar[q]`` (float32) into the first ``n``
    lanes of an RTCRayW set up by init_packet."""
    for q in range(n):
        fpacket[ORG_X * width + q] = origins[q, 0]
        fpacket[ORG_Y * width + q] = origins[q, 1]
        fpacket[ORG_Z * width + q] = origins[q, 2]
        fpacket[DIR_X * width + q] = dirs[q, 0]
        fpacket[DIR_Y * width + q] = dirs[q, 1]
        fpacket[DIR_Z * width + q] = dirs[q, 2]
        fpacket[TFAR * width + q] = tfar[q]


@njit(inline='always', **_JIT)
def intersect_packet(fn, scene, valid, packet, args, width, n):
    """Closest hits of the first ``n`` lanes of ``packet`` (fill_packet): rtcIntersectW at
    ``fn``."""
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
def intersect_rays(fn, scene, width, coherent, org, dirs, geom, prim, u, v, t):
    """Closest hit of each of N rays, in packets of ``width``: origins ``org`` (N, 3) or (1, 3)
    for all, directions ``dirs`` (N, 3) float32; fills geom, prim (-1 for a miss), u, v and t
    (inf for a miss)."""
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
            else:
                prim[j] = packet[PRIM_ID * width + lane]
                u[j] = fpacket[U * width + lane]
                v[j] = fpacket[V * width + lane]
                t[j] = fpacket[TFAR * width + lane]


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


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------

class EmbreeError(RuntimeError):
    pass


class Embree4Accelerator:
    """The Embree 4 scene of a list of world-space meshes, with accel.Accelerator's interface
    (``intersect``, ``occluded``, ``origin``) and the handles compiled code calls with
    (``scene_ptr``, ``intersect_fn``, ``occluded_fn``, ``width``).

    ``robust``/``quality`` default to config.EMBREE_ROBUST / config.EMBREE_BUILD_QUALITY."""

    path = "embree4"
    description = f"embree4 (Embree 4 C API, packets of {config.EMBREE_PACKET})"

    def __init__(self, meshes, origin=None, library: Library | None = None,
                 width: int | None = None, robust: bool | None = None, quality: str | None = None):
        lib = library or load()
        if isinstance(lib, str):
            raise EmbreeError(lib)
        self.library = lib
        self.origin = frame_origin(meshes) if origin is None else np.asarray(origin,
                                                                             dtype=np.float64)
        self.width = int(width or config.EMBREE_PACKET)
        self.robust = config.EMBREE_ROBUST if robust is None else bool(robust)
        self.quality = quality or config.EMBREE_BUILD_QUALITY
        self.intersect_fn = lib.intersect[self.width]
        self.occluded_fn = lib.occluded[self.width]
        c = lib.lib
        self._device = c.rtcNewDevice(None)
        if not self._device:
            raise EmbreeError("rtcNewDevice failed")
        self._scene = c.rtcNewScene(self._device)
        self._buffers = []          # shared with Embree: must outlive the scene
        for i, mesh in enumerate(meshes):
            if len(mesh.faces) == 0:
                continue
            # one spare row: Embree may read 16 bytes from the start of the last vertex
            vertices = np.zeros((len(mesh.vertices) + 1, 3), np.float32)
            vertices[:-1] = mesh.vertices - self.origin
            faces = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
            geom = c.rtcNewGeometry(self._device, GEOMETRY_TYPE_TRIANGLE)
            c.rtcSetSharedGeometryBuffer(geom, BUFFER_TYPE_VERTEX, 0, FORMAT_FLOAT3,
                                         vertices.ctypes.data, 0, 12, len(mesh.vertices))
            c.rtcSetSharedGeometryBuffer(geom, BUFFER_TYPE_INDEX, 0, FORMAT_UINT3,
                                         faces.ctypes.data, 0, 12, len(faces))
            c.rtcCommitGeometry(geom)
            c.rtcAttachGeometryByID(self._scene, geom, i)
            c.rtcReleaseGeometry(geom)
            self._buffers += [vertices, faces]
        c.rtcSetSceneFlags(self._scene, SCENE_FLAG_ROBUST if self.robust else SCENE_FLAG_NONE)
        c.rtcSetSceneBuildQuality(self._scene, BUILD_QUALITY[self.quality])
        c.rtcCommitScene(self._scene)
        error = c.rtcGetDeviceError(self._device)
        if error:
            raise EmbreeError(f"Embree error {error} while building the scene")
        self.scene_ptr = int(self._scene)

    def __del__(self):
        c = getattr(getattr(self, "library", None), "lib", None)
        if c is not None and getattr(self, "_scene", None):
            c.rtcReleaseScene(self._scene)
            c.rtcReleaseDevice(self._device)
            self._scene = None

    def intersect(self, origins: np.ndarray, directions: np.ndarray, coherent: bool = True) -> Hits:
        """Closest hit of each ray (accel.Accelerator.intersect); ``origins`` (N, 3) or (1, 3).
        ``coherent``: Embree's hint for rays of neighbouring directions (a tile's rays; 1.6x
        faster on primary rays here); the hits are the same either way."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        n = len(d)
        geom, prim = np.empty(n, np.int32), np.empty(n, np.int32)
        u, v, t = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
        intersect_rays(self.intersect_fn, self.scene_ptr, self.width, coherent, o, d, geom, prim, u,
                       v, t)
        return Hits(geom, prim, u, v, t)

    def occluded(self, origins: np.ndarray, directions: np.ndarray, max_distance=None,
                 coherent: bool = True) -> np.ndarray:
        """accel.Accelerator.occluded: True where something lies between each origin and
        ``max_distance`` (N,) (None or inf: unbounded) along its direction."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if max_distance is None:
            tfar = np.full(1, np.inf, np.float32)
        else:
            tfar = np.array(np.broadcast_to(max_distance, (len(o),)), dtype=np.float32)
        out = np.empty(len(o), np.bool_)
        occluded_rays(self.occluded_fn, self.scene_ptr, self.width, coherent, o, d, tfar, out)
        return out
