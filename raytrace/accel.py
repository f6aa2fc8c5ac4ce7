"""Acceleration: every object in one Embree scene (through embreex), built once per scene.

geomID = the object's index in the scene. Embree works in float32; rays start at tnear = 0
(embreex has no tnear), so callers offset secondary-ray origins themselves (see surface.py).

Embree traces in a frame translated by ``origin`` (``frame_origin``: about the centre of the
scene's bounding box): vertices go in as float32 ``v - origin`` and ray origins are given in that
frame.
float32 keeps 24 bits relative to a coordinate's magnitude, so a scene far from the world origin
(1e5 away) would otherwise lose its small details (ulp(1e5) = 2**-7); centred, it traces as it
would at the origin (pbrt-v4 renders in a translated "camera-world" space for the same reason).
Hit distances, barycentrics, IDs and directions do not change under a translation.
Queries are thread-safe and release the GIL, so the render pipeline calls them from a thread pool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MISS = -1


@dataclass
class Hits:
    """Closest hits of a batch of rays. ``geom``/``prim`` are -1 for a miss.

    The hit point is ``(1-u-v)·v0 + u·v1 + v·v2`` of triangle ``prim`` of object ``geom``;
    ``t`` is the distance along the (unit) ray direction, inf for a miss.
    """

    geom: np.ndarray   # (N,) int32
    prim: np.ndarray   # (N,) int32
    u: np.ndarray      # (N,) float32
    v: np.ndarray      # (N,) float32
    t: np.ndarray      # (N,) float32
    # (N, 3) float32 the geometric normal, unnormalised (Embree 4 path only): Embree's on a
    # triangle, p - c on an exact sphere (surface.sphere_frame); None from embreex
    ng: np.ndarray | None = None


def frame_origin(meshes) -> np.ndarray:
    """The translation (3,) float64 of Embree's frame: the centre of the meshes' bounding box,
    rounded to a multiple of the power of two ``g`` at or above its half-size.

    The frame's coordinates then stay within 1.5 g (under 3 half-sizes) of its origin, so
    float32 keeps the precision the scene would have at the world origin; and a scene already
    around the world origin (centre nearer than g/2) keeps the world frame (0, 0, 0) exactly,
    so adding a small object, or moving one within the scene, does not move the frame and
    change every other object's rounding.
    """
    # one column at a time: min(axis=0) over (V, 3) rows is a 3-wide loop per row (5 ms for the
    # showcase's bunny, against 0.2); the extremes are the same numbers
    lo = np.min([[m.vertices[:, k].min() for k in range(3)] for m in meshes], axis=0)
    hi = np.max([[m.vertices[:, k].max() for k in range(3)] for m in meshes], axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    if not half > 0.0:
        return centre
    grid = 2.0 ** math.ceil(math.log2(half))
    return np.round(centre / grid) * grid


class Accelerator:
    """The Embree scene of a list of world-space meshes. ``origin``: the frame's translation
    (default ``frame_origin(meshes)``); query origins are in the frame (world - origin)."""

    path = "embreex"
    description = "embreex (Python API, one ray at a time)"

    def __init__(self, meshes, origin=None):
        # imported here: a render on the Embree 4 path (embree4_scene.py) never loads embreex's API
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh as _EmbreeMesh

        self.origin = frame_origin(meshes) if origin is None else np.asarray(origin,
                                                                             dtype=np.float64)
        self._scene = rtcore_scene.EmbreeScene()
        self._meshes = []   # embreex meshes must outlive the scene
        for mesh in meshes:
            if getattr(mesh, "sphere", None) is not None:
                raise ValueError("the embreex path traces no exact spheres: they are tessellated "
                                 "for it (geometry.tessellated, prepare)")
            vertices = np.ascontiguousarray(mesh.vertices - self.origin, dtype=np.float32)
            faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
            self._meshes.append(_EmbreeMesh(self._scene, vertices, faces))
        # Embree builds its BVH lazily on the first query; do it now so the cost is counted as
        # scene set-up and concurrent first queries do not race on the build.
        probe = np.zeros((1, 3), np.float32)
        self._scene.run(probe, np.array([[0, 0, 1]], np.float32), output=1)

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """Closest hit of each ray. origins (in the frame), directions: (N, 3); directions need
        not be unit."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        r = self._scene.run(o, d, output=1)
        geom = np.asarray(r["geomID"], dtype=np.int32)
        miss = geom < 0
        t = np.asarray(r["tfar"], dtype=np.float32)
        t[miss] = np.inf
        return Hits(geom, np.asarray(r["primID"], dtype=np.int32),
                    np.asarray(r["u"], dtype=np.float32), np.asarray(r["v"], dtype=np.float32), t)

    def occluded(self, origins: np.ndarray, directions: np.ndarray,
                 max_distance=None) -> np.ndarray:
        """True where something lies between each origin and ``max_distance`` along its direction.

        ``origins`` are in the frame; ``max_distance`` (N,) in units of the direction's length;
        None or inf means unbounded.
        """
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if max_distance is None:
            # OCCLUDED must be called with output=None: it returns 0 for occluded, -1 for free
            # (shared/embreex-notes.md).
            r = self._scene.run(o, d, query="OCCLUDED")
        else:
            # embreex overwrites dists in place, so it always gets a private copy.
            dists = np.array(np.broadcast_to(max_distance, (len(o),)), dtype=np.float32)
            dists[~np.isfinite(dists)] = np.finfo(np.float32).max
            r = self._scene.run(o, d, dists=dists, query="OCCLUDED")
        return np.asarray(r) == 0


def embreex_reason() -> str | None:
    """Why build would use embreex (``RAYTRACE_RAYS=embreex``, or why the Embree 4 C API is
    unavailable), or None when it uses Embree 4."""
    import os

    from . import embree4_scene as embree4

    if os.environ.get("RAYTRACE_RAYS", "").strip().lower() == "embreex":
        return "RAYTRACE_RAYS=embreex"
    lib = embree4.load()
    return f"Embree 4 C API unavailable: {lib}" if isinstance(lib, str) else None


def build(meshes, origin=None, spheres=None):
    """The scene's ray engine: embree4.Embree4Accelerator (Embree 4's C API, packet queries),
    or this module's Accelerator (embreex) when the C API is unavailable or
    ``RAYTRACE_RAYS=embreex`` is set. Either has ``intersect``, ``occluded``, ``origin``,
    ``path``. ``spheres``: {geomID: (cx, cy, cz, r)} exact spheres in the frame (Embree 4
    only; surface.PackedGeometry.sphere_points)."""
    from . import embree4_scene as embree4

    reason = embreex_reason()
    if reason is None:
        return embree4.Embree4Accelerator(meshes, origin, embree4.load(), spheres=spheres)
    if spheres:
        raise ValueError("the embreex path traces no exact spheres: they are tessellated for it")
    out = Accelerator(meshes, origin)
    out.description = f"embreex (Python API, one ray at a time; {reason})"
    return out
