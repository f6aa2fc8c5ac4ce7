"""Surface: from Embree's (geomID, primID, u, v) to the shading frame of each hit, and the
origins of the shadow rays that leave it.

Conventions: positions are in Embree's frame (world space minus ``PackedGeometry.origin``, the
centre of the scene's bounding box, accel.frame_origin), reconstructed from the triangle's
vertices and the barycentrics (``(1-u-v)·v0 + u·v1 + v·v2``): such a point lies on the
triangle to round-off, where ``o + t·d`` carries the float32 error of ``t`` off the surface
(tools/stress.py, "hit position"). They are float32 from the float32 vertices Embree
intersects (computed in float64 from them, stored in the pipeline's dtype), so a hit lies on
the very triangle Embree hit; in the centred frame float32 keeps the precision a scene has at
the origin wherever it sits in the world. Both normals are unit and face the viewer: they are
flipped when the ray hits the back of a face.

An exact sphere (geometry.TriangleMesh.sphere, intersected in closed form) has one row: its
centre in the frame, its radius and its scale (PackedGeometry.sphere marks it). Its hit point is
the queries' geometric normal (p - c, unnormalised; embree4.sphere_hit) scaled to the radius,
``p = c + r Ng/|Ng|``, so it lies on the sphere to round-off (``o + t·d`` would carry the error
of t), and both normals are ``(p - c)/r`` (sphere_frame); it is never lifted (no facets).

Shadow rays leave from Hanika's lifted point (Hanika, "Hacking the Shadow Terminator", Ray
Tracing Gems II, ch. 4) on smooth objects: p projected onto each vertex's tangent plane where p
lies below it, the projections interpolated with the barycentrics,
``p' = p - Σ_i b_i min(0, (p - p_i)·n_i) n_i``. Flat regions are unchanged; on convex regions p'
lies above the facet, so the shadow ray clears the neighbouring facets that cause jagged
terminators on coarse meshes.

The per-hit work is one compiled pass (kernels.surface); this module owns the packed geometry
it reads and the conventions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import config
from .accel import Hits, frame_origin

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
    # Colours and texture coordinates from the mesh files (geometry.TriangleMesh): per corner,
    # None when no object has any; -1 in corner_colors[f, 0, 0]: face f takes its material's c_r.
    corner_colors: np.ndarray | None = None    # (F, 3, 3) float32 linear
    corner_uvs: np.ndarray | None = None       # (F, 3, 2) float32
    color_sources: tuple = ()                  # per object: geometry.TriangleMesh.color_source
    # (n_objects,) bool: an exact sphere, whose one row of ``records`` is (cx, cy, cz, r) in
    # Embree's frame, zeros, and its scale max(|c - origin|_inf) + r; None: no exact sphere
    sphere: np.ndarray | None = None

    @classmethod
    def from_meshes(cls, meshes, material_index, origin=None) -> "PackedGeometry":
        """``material_index`` maps a scene material's name, and each of the meshes' file
        materials (the Material itself), to its index in the material table."""
        counts = np.array([len(m.faces) for m in meshes], dtype=np.int64)
        prim_offset = np.concatenate([[0], np.cumsum(counts)[:-1]])
        v_offsets = np.concatenate([[0], np.cumsum([len(m.vertices) for m in meshes])[:-1]])
        faces = np.concatenate([m.faces.astype(np.int64) + o for m, o in zip(meshes, v_offsets,
                                                                             strict=True)])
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
        colors = uvs = None
        if any(m.corner_colors is not None for m in meshes):
            colors = np.concatenate([np.full((len(m.faces), 3, 3), -1.0, np.float32)
                                     if m.corner_colors is None else m.corner_colors
                                     for m in meshes])
        if any(m.corner_uvs is not None for m in meshes):
            uvs = np.concatenate([np.zeros((len(m.faces), 3, 2), np.float32)
                                  if m.corner_uvs is None else m.corner_uvs for m in meshes])
        records = triangle_records(vertices, faces, face_normals, origin)
        spheres = [getattr(m, "sphere", None) for m in meshes]
        sphere = None
        if any(x is not None for x in spheres):
            sphere = np.array([x is not None for x in spheres])
            for i in np.flatnonzero(sphere):
                records[prim_offset[i]] = sphere_record(spheres[i], origin)
        return cls(vertices, faces, face_normals, corner, prim_offset, smooth,
                   np.concatenate([_face_materials(m, material_index) for m in meshes]),
                   records, origin, colors, uvs, tuple(m.color_source for m in meshes), sphere)

    def sphere_points(self) -> dict:
        """{geomID: (4,) float32 (cx, cy, cz, r) in Embree's frame} of the exact spheres: what
        the queries intersect (the very numbers the surface stage reads)."""
        if self.sphere is None:
            return {}
        return {int(i): np.array(self.records[self.prim_offset[i], :4], np.float32)
                for i in np.flatnonzero(self.sphere)}


def sphere_record(sphere, origin) -> np.ndarray:
    """The (13,) float32 row of an exact sphere (cx, cy, cz, r) (world space) in the frame of
    ``origin``: float32(c - origin), float32(r), zeros, the offset scale max|c - origin|_inf + r
    (|P - origin|_inf of any point of the sphere is at most that)."""
    row = np.zeros(_RECORD_WIDTH, np.float32)
    c = np.subtract(sphere[:3], np.asarray(origin, np.float64), dtype=np.float64)
    row[:3] = c
    row[3] = sphere[3]
    row[_SCALE] = np.abs(c).max() + float(sphere[3])
    return row


def sphere_frame(records, ng, directions):
    """(p, n) float64 (M, 3) of M hits on exact spheres: ``records`` their (M, 13) rows,
    ``ng`` the queries' (M, 3) float32 Ng = p - c (unnormalised), ``directions`` the
    rays' (M, 3). p = c + (r/|Ng|) Ng, n = (p - c)/r turned toward the viewer (-d); in the
    operations and types of tile_kernel._sphere_lanes, so both pipelines give the same bits."""
    c = records[:, :3].astype(np.float64)
    r = records[:, 3].astype(np.float64)
    g = ng.astype(np.float64)
    length = np.sqrt(g[:, 0] * g[:, 0] + g[:, 1] * g[:, 1] + g[:, 2] * g[:, 2])
    k = np.where(length > 0.0, r / np.where(length > 0.0, length, 1.0), 0.0)
    p = c + k[:, None] * g
    n = (p - c) / r[:, None]
    e = -directions
    e = e.astype(np.float64)
    facing = n[:, 0] * e[:, 0] + n[:, 1] * e[:, 1] + n[:, 2] * e[:, 2]
    return p, np.where((facing < 0.0)[:, None], -n, n)


def triangle_records(vertices, faces, face_normals, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The (F, 13) float32 rows of PackedGeometry.records. Vertices are rounded as Embree's are
    (accel.Accelerator): float32(v - origin), each vertex once, and the rows gather them in
    blocks that stay in the cache (the showcase's 69k triangles: 8.7 -> 5.6 ms warm against
    gathering float64 corners and rounding each row, the same bits)."""
    out = np.empty((len(faces), _RECORD_WIDTH), dtype=np.float32)
    frame = np.subtract(vertices, np.asarray(origin, np.float64), dtype=np.float64)
    frame = frame.astype(np.float32)
    # the scale from the rounded coordinates (maxima are exact): each vertex's largest |x|, then
    # the largest of a triangle's three; maxima of columns, not reductions over short rows
    a = np.abs(frame)
    vertex_scale = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
    out[:, _NG] = face_normals
    block = 1 << 13
    for s in range(0, len(faces), block):
        f = faces[s:s + block]
        rows = out[s:s + block]
        # np.take of whole rows: several times faster than frame[f] (fancy indexing)
        rows[:, :9] = np.take(frame, f.reshape(-1), axis=0).reshape(-1, 9)
        corner_scale = np.take(vertex_scale, f)
        np.maximum(np.maximum(corner_scale[:, 0], corner_scale[:, 1]), corner_scale[:, 2],
                   out=rows[:, _SCALE])
    return out


def _face_materials(mesh, material_index) -> np.ndarray:
    """(F,) int32 material-table index of each face of one mesh."""
    indices = material_indices(mesh, material_index)
    if mesh.face_material is None:
        return np.full(len(mesh.faces), indices[0], np.int32)
    return np.array(indices, np.int32)[mesh.face_material]   # -1 (no file material): the last


def material_indices(mesh, material_index) -> list[int]:
    """The material-table indices one mesh's faces take: [its material's] when it has no file
    materials, else those of its file materials followed by the default's (face_material -1).
    With the mesh itself, they make its rows of PackedGeometry.face_material."""
    if mesh.face_material is None:
        return [material_index[mesh.material]]
    return [material_index[m] for m in mesh.file_materials] + [material_index[""]]


@dataclass(frozen=True)
class SurfaceInteraction:
    """Hits (M of them) with their shading frame. ``e`` points toward the eye.

    Vectors are (M, 3) row-major arrays of the pipeline's dtype (float32 unless asked)."""

    p: np.ndarray          # (M, 3) hit position
    ng: np.ndarray         # (M, 3) geometric normal, toward the viewer
    ns: np.ndarray         # (M, 3) shading normal, toward the viewer
    e: np.ndarray          # (M, 3) toward the eye (-ray direction)
    material: np.ndarray   # (M,) int32
    offset: np.ndarray     # (M,) shadow-ray origin offset length (scale-aware epsilon)
    lifted: np.ndarray     # (M, 3) shadow-ray base point (Hanika's, or p)
    interpolated: int = 0  # how many hits got an interpolated shading normal (render stats)


def surface_interaction(geo: PackedGeometry, hits: Hits, directions: np.ndarray,
                        terminator_fix: bool = True, dtype=np.float32,
                        rows: np.ndarray | None = None) -> SurfaceInteraction:
    """Shading frames of the rays ``rows`` (default: every ray; all must hit) of a batch with
    ``hits`` and unit ``directions`` (N, 3).

    Only hits on smooth objects pay for normal interpolation (and Hanika's lift, which only
    shadow rays use, when ``terminator_fix``); the work is kernels.surface, one pass per hit.
    """
    from . import kernels

    if rows is None:
        rows = np.arange(len(hits.geom))
    m = len(rows)
    p, ng, ns, e, lifted = (np.empty((m, 3), dtype) for _ in range(5))
    offset, material = np.empty(m, dtype), np.empty(m, np.int32)
    smooth = geo.smooth if geo.corner_normals is not None else np.zeros_like(geo.smooth)
    corner = (geo.corner_normals if geo.corner_normals is not None
              else np.zeros((1, 3, 3), np.float32))
    interpolated = kernels.surface(
        geo.records, corner, geo.prim_offset, smooth, geo.face_material, hits.geom, hits.prim,
        hits.u, hits.v, np.ascontiguousarray(directions), rows, bool(terminator_fix),
        config.SHADOW_OFFSET_RELATIVE, config.SHADOW_OFFSET_ABSOLUTE,
        p, ng, ns, e, lifted, offset, material)
    if geo.sphere is not None and hits.ng is not None:
        on = np.flatnonzero(geo.sphere[hits.geom[rows]])
        if len(on):
            at = rows[on]
            q, n = sphere_frame(geo.records[geo.prim_offset[hits.geom[at]] + hits.prim[at]],
                                hits.ng[at], np.asarray(directions)[at])
            p[on], lifted[on], ng[on], ns[on] = q, q, n, n
    return SurfaceInteraction(p, ng, ns, e, material, offset, lifted, interpolated)


# Shadow-ray origins (kernels.facing): the base point (Hanika's lift, or p) is pushed along the
# geometric normal by the scale-aware offset: embreex starts rays at t = 0, so this is the only
# guard against a surface shadowing itself. The push goes to the side the *shading* normal says
# the ray leaves by (Cycles' rule). pbrt's rule, the side of the geometric normal, differs only
# where n_s·l > 0 > n_g·l, at a smooth surface's terminator: there it puts the origin under the
# facet, which undoes Hanika's lift wherever the offset exceeds the lift, and, seen from inside a
# closed mesh, pushes the origin out through the shell. Measured with pbrt's rule
# (tests/test_stability.py): a coarse sphere 1e3 from the frame centre wrongly shadowed at its
# terminator, and 23 of 3,072 pixels lit by a light outside a sphere the camera is inside.
