"""Surface: from Embree's (geomID, primID, u, v) to the shading frame of each hit, and the
origins of the shadow rays that leave it.

Conventions: positions are in Embree's frame (world space minus ``PackedGeometry.origin``, the
centre of the scene's bounding box, accel.frame_origin), reconstructed from the triangle's
vertices and the barycentrics (``(1-u-v)·v0 + u·v1 + v·v2``): such a point lies on the
triangle to round-off, where ``o + t·d`` carries the float32 error of ``t`` off the surface
(tools/stress.py, "hit position"). They are float32 from the float32 vertices Embree
intersects, so a hit lies on the very triangle Embree hit; in the centred frame float32 keeps
the precision a scene has at the origin wherever it sits in the world. Both normals are unit and face the
viewer: they are flipped when the ray hits the back of a face.

Layout: every (M, 3) array here is component-major (Fortran order: x of all hits, then y, then
z), which is what NumPy's ufuncs and einsum run fastest on for 3-vectors; ``take_rows`` gathers
rows of such arrays without a slow strided fancy-index.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import config
from .accel import Hits, frame_origin
from .shading import dot

# Columns of PackedGeometry.records: one row per triangle, gathered with one np.take per tile.
_V0, _V1, _V2, _NG, _SCALE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), 12
_RECORD_WIDTH = 13


@dataclass(frozen=True)
class PackedGeometry:
    """All meshes of a scene concatenated, indexed by ``prim_offset[geomID] + primID``."""

    vertices: np.ndarray        # (V, 3) float64
    faces: np.ndarray           # (F, 3) int64 into vertices
    face_normals: np.ndarray    # (F, 3) float64 unit
    corner_normals: np.ndarray | None  # (F, 3, 3) float32 unit (flat faces hold the face normal)
    prim_offset: np.ndarray     # (n_objects,) int64
    smooth: np.ndarray          # (n_objects,) bool
    face_material: np.ndarray   # (F,) int32 index into the scene's material table
    # (F, 13) float32 per triangle: v0, v1, v2 in Embree's frame, unit face normal, and the scale
    # of its shadow offset, max(|v_i - origin|_inf) (|P - origin|_inf of any point of the
    # triangle is at most that).
    records: np.ndarray | None = None
    # (3,) float64: the translation of Embree's frame (accel.frame_origin); frame = world - origin
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_meshes(cls, meshes, material_index, origin=None) -> "PackedGeometry":
        """``material_index`` maps a scene material's name, and each of the meshes' file
        materials (the Material itself), to its index in the material table."""
        counts = np.array([len(m.faces) for m in meshes], dtype=np.int64)
        prim_offset = np.concatenate([[0], np.cumsum(counts)[:-1]])
        v_offsets = np.concatenate([[0], np.cumsum([len(m.vertices) for m in meshes])[:-1]])
        faces = np.concatenate([m.faces.astype(np.int64) + o for m, o in zip(meshes, v_offsets)])
        face_normals = np.concatenate([m.face_normals for m in meshes])
        smooth = np.array([m.smooth for m in meshes], dtype=bool)
        corner = None
        if smooth.any():
            corner = np.concatenate([
                m.corner_normals if m.smooth
                else np.repeat(m.face_normals[:, None, :], 3, axis=1).astype(np.float32)
                for m in meshes])
        vertices = np.concatenate([m.vertices for m in meshes])
        origin = frame_origin(meshes) if origin is None else np.asarray(origin, dtype=np.float64)
        return cls(vertices, faces, face_normals, corner, prim_offset, smooth,
                   np.concatenate([_face_materials(m, material_index) for m in meshes]),
                   triangle_records(vertices, faces, face_normals, origin), origin)


def triangle_records(vertices, faces, face_normals, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The (F, 13) float32 rows of PackedGeometry.records, built in blocks to bound memory.
    Vertices are rounded as Embree's are (accel.Accelerator): float32(v - origin)."""
    out = np.empty((len(faces), _RECORD_WIDTH), dtype=np.float32)
    origin = np.asarray(origin, dtype=np.float64)
    block = 1 << 18
    for s in range(0, len(faces), block):
        tri = vertices[faces[s:s + block]] - origin                 # (B, 3, 3) float64
        out[s:s + block, :9] = tri.reshape(-1, 9)
        out[s:s + block, _NG] = face_normals[s:s + block]
        out[s:s + block, _SCALE] = np.abs(tri).max(axis=(1, 2))
    return out


def take_rows(a: np.ndarray, index) -> np.ndarray:
    """``a[index]`` for a component-major (M, k) array, keeping that layout."""
    return np.take(a.T, index, axis=1).T


def put_rows(a: np.ndarray, index, values: np.ndarray):
    """``a[index] = values`` for component-major (M, k) arrays: a column at a time, 4x faster
    than NumPy's fancy assignment over the strided rows."""
    for j in range(a.shape[1]):
        a[:, j][index] = values[:, j]


def add_rows(a: np.ndarray, index, values: np.ndarray):
    """``a[index] += values`` (``index`` without repeats) for component-major (M, k) arrays."""
    for j in range(a.shape[1]):
        column = a[:, j]
        column[index] += values[:, j]


def scaled(c: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``c * w[:, None]``, component-major: a colour ``c`` ((3,) for all, or (M, 3)) times
    per-hit weights ``w`` (M,). (With a (3,) colour NumPy would lay the product out row-major.)"""
    return (c[:, None] * w).T if c.ndim == 1 else c * w[:, None]


def component_major(a: np.ndarray) -> np.ndarray:
    return np.asfortranarray(a)


def _face_materials(mesh, material_index) -> np.ndarray:
    """(F,) int32 material-table index of each face of one mesh."""
    if mesh.face_material is None:
        return np.full(len(mesh.faces), material_index[mesh.material], np.int32)
    table = np.array([material_index[m] for m in mesh.file_materials] + [material_index[""]], np.int32)
    return table[mesh.face_material]          # -1 (no file material) picks the default, last


@dataclass(frozen=True)
class SurfaceInteraction:
    """Hits (M of them) with their shading frame. ``e`` points toward the eye.

    Vectors are (M, 3) float32, component-major (see the module docstring)."""

    p: np.ndarray          # (M, 3) hit position
    ng: np.ndarray         # (M, 3) geometric normal, toward the viewer
    ns: np.ndarray         # (M, 3) shading normal, toward the viewer
    e: np.ndarray          # (M, 3) toward the eye (-ray direction)
    material: np.ndarray   # (M,) int32
    offset: np.ndarray     # (M,) shadow-ray origin offset length (scale-aware epsilon)
    lifted: np.ndarray     # (M, 3) shadow-ray base point (Hanika's, or p)
    interpolated: int = 0  # how many hits got an interpolated shading normal (render stats)


def surface_interaction(geo: PackedGeometry, hits: Hits, directions: np.ndarray,
                        terminator_fix: bool = True, dtype=np.float32) -> SurfaceInteraction:
    """Shading frames of the rays that hit (``hits.geom >= 0``); ``directions`` (M, 3) are theirs.

    Only hits on smooth objects pay for normal interpolation (and Hanika's lift, which only
    shadow rays use, when ``terminator_fix``)."""
    geom = hits.geom
    prim = hits.prim if len(geo.prim_offset) == 1 else geo.prim_offset[geom] + hits.prim
    rec = component_major(np.take(geo.records, prim, axis=0))       # (M, 13)
    u = hits.u.astype(np.float32, copy=False)[:, None]
    v = hits.v.astype(np.float32, copy=False)[:, None]
    w = np.float32(1.0) - u - v
    v0, v1, v2 = rec[:, _V0], rec[:, _V1], rec[:, _V2]
    p = w * v0 + u * v1 + v * v2
    e = -component_major(np.asarray(directions, dtype=np.float32))

    ng = rec[:, _NG]
    sign = (np.float32(1.0) - np.float32(2.0) * (dot(ng, e) < 0))[:, None]    # -1: back face
    ng = ng * sign

    ns, lifted, interpolated = ng, p, 0
    if geo.corner_normals is not None:
        smooth = geo.smooth[geom]
        every = bool(smooth.all())
        idx = None if every else np.flatnonzero(smooth)
        if every or len(idx):
            cn = np.take(geo.corner_normals, prim if every else prim[idx], axis=0)   # (K, 3, 3)
            cn = np.ascontiguousarray(cn.transpose(1, 2, 0))       # (corner, component, K)
            cn = tuple(c.T for c in cn)                            # per corner, (K, 3) comp.-major
            b = (w, u, v) if every else (w[idx], u[idx], v[idx])
            s = sign if every else sign[idx]
            interp = (b[0] * cn[0] + b[1] * cn[1] + b[2] * cn[2]) * s
            length = np.sqrt(dot(interp, interp))[:, None]
            ok = length > 1e-12
            ng_k = ng if every else take_rows(ng, idx)
            ns_k = np.where(ok, interp / np.where(ok, length, np.float32(1.0)), ng_k)
            interpolated = len(ns_k)
            if every:
                ns = ns_k
            else:
                ns = ng.copy(order="F")
                put_rows(ns, idx, ns_k)
            if terminator_fix:
                p_k = p if every else take_rows(p, idx)
                corners = (v0, v1, v2) if every else tuple(take_rows(c, idx) for c in (v0, v1, v2))
                lift_k = hanika_lift(p_k, corners, tuple(c * s for c in cn), b)
                if every:
                    lifted = lift_k
                else:
                    lifted = p.copy(order="F")
                    put_rows(lifted, idx, lift_k)

    offset = (np.float32(config.SHADOW_OFFSET_RELATIVE) * rec[:, _SCALE]
              + np.float32(config.SHADOW_OFFSET_ABSOLUTE))
    return SurfaceInteraction(p, ng, ns, e, geo.face_material[prim], offset, lifted, interpolated)


def hanika_lift(p, corners, corner_normals, bary):
    """Shadow-ray base point on the smooth surface implied by the vertex normals.

    Hanika, "Hacking the Shadow Terminator" (Ray Tracing Gems II, ch. 4): project p onto each
    vertex's tangent plane where p lies below it, and interpolate the projections with the
    barycentrics: ``p' = p - Σ_i b_i min(0, (p - p_i)·n_i) n_i``. Flat regions are unchanged;
    on convex regions p' lies above the facet, so the shadow ray clears the neighbouring facets
    that cause jagged terminators on coarse meshes. ``corners``, ``corner_normals`` and ``bary``
    are the three corners' (K, 3) positions, (K, 3) unit normals and (K, 1) barycentrics.
    """
    lifted = p
    for p_i, n_i, b_i in zip(corners, corner_normals, bary):
        below = np.minimum(dot(p - p_i, n_i), 0)[:, None]
        lifted = lifted - (b_i * below) * n_i
    return lifted


def shadow_origins(surf: SurfaceInteraction, l: np.ndarray, index=None) -> np.ndarray:
    """Origins (K, 3) float32, C order (as Embree takes them), of shadow rays toward unit
    directions ``l`` ((K, 3), or one (3,) direction for all).

    The base point is pushed along the geometric normal by the scale-aware offset: embreex starts
    rays at t = 0, so this is the only guard against a surface shadowing itself. The push goes to
    the side the *shading* normal says the ray leaves by (Cycles' rule). pbrt's rule, the side of
    the geometric normal, differs only where n_s·l > 0 > n_g·l, at a smooth surface's terminator:
    there it puts the origin under the facet, which undoes Hanika's lift wherever the offset
    exceeds the lift, and, seen from inside a closed mesh, pushes the origin out through the
    shell. Measured with pbrt's rule (tests/test_stability.py): a coarse sphere 1e3 from the
    frame centre wrongly shadowed at its terminator, and 23 of 3,072 pixels lit by a light
    outside a sphere the camera is inside.
    """
    if index is None:
        ns, ng, base, offset = surf.ns, surf.ng, surf.lifted, surf.offset
    else:
        ns, ng = take_rows(surf.ns, index), take_rows(surf.ng, index)
        base, offset = take_rows(surf.lifted, index), surf.offset[index]
    cos = ns @ np.asarray(l, np.float32) if np.ndim(l) == 1 else dot(ns, l)
    side = np.where(cos >= 0, offset, -offset)[:, None]
    return np.ascontiguousarray(base + ng * side, dtype=np.float32)
