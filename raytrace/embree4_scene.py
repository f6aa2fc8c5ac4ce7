"""Embree 4's C API without Numba: the library (loaded with ctypes) and the scene built from
the scene's meshes, with the packet layouts the compiled queries (embree4.py) use.

The library is the one embreex ships (``embreex.libs/libembree4-*.so.4``); the scene is one
triangle geometry per object, geomID = the object's index, vertices shared with Embree as float32
``v - origin`` in the frame of accel.frame_origin. Exact spheres are not Embree geometry: the
queries (embree4.py's intersect_rays and occluded_rays, and the tile kernel) intersect them in
closed form (embree4.sphere_hit) and ask Embree for triangles only before the nearest sphere.
Embree 4's own sphere geometry (RTC_GEOMETRY_TYPE_SPHERE_POINT) was measured and dropped: a
packet of primary rays cost as much against one sphere point as against the 81,920-triangle
icosphere (docs/performance.md, "Small images of a dense mesh").

A render whose tile kernel comes ahead of time (aot.py) builds its scene here and never
imports Numba; embree4.py holds the Numba kernels that call the queries, and re-exports these
names.

Layouts (include/embree4/rtcore_ray.h, Embree 4.4 as built for embreex: one instance level,
instance arrays on): a packet ``RTCRayHitW`` is the fields below, each an array of W 4-byte
words, in this order; ``RTCRayW`` is its first 12 fields. ``valid`` is int32[W], -1 for an
active lane; a packet must be aligned to 4W bytes (64 for W = 16).
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
from dataclasses import dataclass

import numpy as np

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
            "rtcCommitGeometry", "rtcAttachGeometryByID", "rtcSetGeometryBuildQuality") + tuple(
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
    libs = os.path.join(os.path.dirname(list(spec.submodule_search_locations)[0]),
                        "embreex.libs")
    try:                            # libembree4*.so*, without glob's import (5-15 ms)
        found = sorted(n for n in os.listdir(libs) if n.startswith("libembree4") and ".so" in n)
    except OSError:
        return None
    return os.path.join(libs, found[0]) if found else None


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
        "rtcSetGeometryBuildQuality": (None, [vp, ctypes.c_int]),
    }
    for name, (restype, argtypes) in protos.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes

    def address(name):
        return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value

    return Library(path, lib, {w: address(f"rtcIntersect{w}") for w in WIDTHS},
                   {w: address(f"rtcOccluded{w}") for w in WIDTHS})


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------

class EmbreeError(RuntimeError):
    pass


class Embree4Accelerator:
    """The Embree 4 scene of a list of world-space meshes, with accel.Accelerator's interface
    (``intersect``, ``occluded``, ``origin``) and the handles compiled code calls with
    (``scene_ptr``, ``intersect_fn``, ``occluded_fn``, ``width``).

    ``robust``/``quality`` default to config.EMBREE_ROBUST / config.EMBREE_BUILD_QUALITY;
    ``spheres`` {geomID: (cx, cy, cz, r) in the frame} are exact spheres, intersected in
    closed form in place of those objects' meshes (surface.PackedGeometry.sphere_points):
    ``sphere_geom`` (S,) int32 their geomIDs and ``sphere_data`` (S, 4) float32 their rows, in
    geomID order, which the queries and the tile kernel take."""

    path = "embree4"
    description = f"embree4 (Embree 4 C API, packets of {config.EMBREE_PACKET})"

    def __init__(self, meshes, origin=None, library: Library | None = None,
                 width: int | None = None, robust: bool | None = None, quality: str | None = None,
                 spheres: dict | None = None):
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
        spheres = spheres or {}
        if any(getattr(m, "sphere", None) is not None and i not in spheres
               for i, m in enumerate(meshes)):
            raise EmbreeError("an exact sphere's mesh without its sphere (spheres=)")
        ids = sorted(spheres)
        self.sphere_geom = np.array(ids, np.int32)
        self.sphere_data = np.array([spheres[i] for i in ids], np.float32).reshape(-1, 4)
        for i, mesh in enumerate(meshes):
            if i in spheres or len(mesh.faces) == 0:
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
            # the scene's quality for each mesh too: at "low" Embree builds a BVH per mesh
            # (Morton codes) and one over them, where the geometry's own setting counts
            c.rtcSetGeometryBuildQuality(geom, BUILD_QUALITY[self.quality])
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
        ng = np.empty((n, 3), np.float32)
        from .embree4 import intersect_rays  # Numba's: only the per-stage pipeline queries here

        intersect_rays(self.intersect_fn, self.scene_ptr, self.width, coherent, o, d, geom, prim, u,
                       v, t, ng, self.sphere_geom, self.sphere_data)
        return Hits(geom, prim, u, v, t, ng)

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
        from .embree4 import occluded_rays

        occluded_rays(self.occluded_fn, self.scene_ptr, self.width, coherent, o, d, tfar, out,
                      self.sphere_data)
        return out
