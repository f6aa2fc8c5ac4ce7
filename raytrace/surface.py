"""Surface: from Embree's (geomID, primID, u, v) to the shading frame of each hit, and the
origins of the shadow rays that leave it.

Conventions: positions are world space float64, reconstructed from the triangle's vertices and
the barycentrics (``(1-u-v)·v0 + u·v1 + v·v2``), which stays accurate far from the origin where
``o + t·d`` loses the bits of ``t``. Both normals are unit and face the viewer: they are flipped
when the ray hits the back of a face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import config
from .accel import Hits
from .shading import dot


@dataclass(frozen=True)
class PackedGeometry:
    """All meshes of a scene concatenated, indexed by ``prim_offset[geomID] + primID``."""

    vertices: np.ndarray        # (V, 3) float64
    faces: np.ndarray           # (F, 3) int64 into vertices
    face_normals: np.ndarray    # (F, 3) float64 unit
    corner_normals: np.ndarray | None  # (F, 3, 3) float32 unit (flat faces hold the face normal)
    prim_offset: np.ndarray     # (n_objects,) int64
    smooth: np.ndarray          # (n_objects,) bool
    material: np.ndarray        # (n_objects,) int32 index into the scene's material table

    @classmethod
    def from_meshes(cls, meshes, material_index) -> "PackedGeometry":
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
        return cls(np.concatenate([m.vertices for m in meshes]), faces, face_normals, corner,
                   prim_offset, smooth, np.asarray([material_index[m.material] for m in meshes], np.int32))


@dataclass(frozen=True)
class SurfaceInteraction:
    """Hits (M of them) with their shading frame. ``e`` points toward the eye."""

    p: np.ndarray          # (M, 3) float64 hit position
    ng: np.ndarray         # (M, 3) geometric normal, toward the viewer
    ns: np.ndarray         # (M, 3) shading normal, toward the viewer
    e: np.ndarray          # (M, 3) toward the eye (-ray direction)
    material: np.ndarray   # (M,) int32
    offset: np.ndarray     # (M,) shadow-ray origin offset length (scale-aware epsilon)
    lifted: np.ndarray     # (M, 3) shadow-ray base point (Hanika's, or p)


def surface_interaction(geo: PackedGeometry, hits: Hits, directions: np.ndarray,
                        terminator_fix: bool = True, dtype=np.float32) -> SurfaceInteraction:
    """Shading frames of the rays that hit (``hits.geom >= 0``); ``directions`` are theirs."""
    geom = hits.geom
    prim = geo.prim_offset[geom] + hits.prim
    u = hits.u.astype(np.float64)[:, None]
    v = hits.v.astype(np.float64)[:, None]
    w = 1.0 - u - v
    tri = geo.faces[prim]
    v0, v1, v2 = geo.vertices[tri[:, 0]], geo.vertices[tri[:, 1]], geo.vertices[tri[:, 2]]
    p = w * v0 + u * v1 + v * v2

    ng = geo.face_normals[prim]
    back = dot(ng, directions) > 0
    sign = np.where(back, -1.0, 1.0)[:, None]
    ng = ng * sign

    smooth = geo.smooth[geom]
    lifted = p
    if geo.corner_normals is not None and smooth.any():
        ns = ng.copy()
        idx = np.nonzero(smooth)[0]
        cn = geo.corner_normals[prim[idx]].astype(np.float64) * sign[idx, :, None]
        b = np.concatenate([w[idx], u[idx], v[idx]], axis=1)          # (K, 3) barycentrics
        interp = np.einsum("kc,kcj->kj", b, cn)
        length = np.linalg.norm(interp, axis=1, keepdims=True)
        ok = length[:, 0] > 1e-12
        ns[idx] = np.where(ok[:, None], interp / np.where(ok[:, None], length, 1.0), ng[idx])
        if terminator_fix:
            lifted = p.copy()
            corners = np.stack([v0[idx], v1[idx], v2[idx]], axis=1)     # (K, 3, 3)
            lifted[idx] = hanika_lift(p[idx], corners, cn, b)
    else:
        ns = ng

    scale = np.maximum(np.abs(p).max(axis=1),
                       np.maximum.reduce([np.abs(v0).max(axis=1), np.abs(v1).max(axis=1), np.abs(v2).max(axis=1)]))
    offset = config.SHADOW_OFFSET_RELATIVE * scale + config.SHADOW_OFFSET_ABSOLUTE
    return SurfaceInteraction(p, ng.astype(dtype), ns.astype(dtype), (-directions).astype(dtype),
                              geo.material[geom], offset, lifted)


def hanika_lift(p, corners, corner_normals, bary):
    """Shadow-ray base point on the smooth surface implied by the vertex normals.

    Hanika, "Hacking the Shadow Terminator" (Ray Tracing Gems II, ch. 4): project p onto each
    vertex's tangent plane where p lies below it, and interpolate the projections with the
    barycentrics: ``p' = p - Σ_i b_i min(0, (p - p_i)·n_i) n_i``. Flat regions are unchanged;
    on convex regions p' lies above the facet, so the shadow ray clears the neighbouring facets
    that cause jagged terminators on coarse meshes.
    """
    rel = p[:, None, :] - corners                                  # (K, 3, 3)
    below = np.minimum(np.einsum("kcj,kcj->kc", rel, corner_normals), 0.0)
    return p - np.einsum("kc,kcj->kj", bary * below, corner_normals)


def shadow_origins(surf: SurfaceInteraction, l: np.ndarray, index=None) -> np.ndarray:
    """Origins (K, 3) float64 of shadow rays toward unit directions ``l`` (K, 3).

    The base point is pushed along the geometric normal, on the side the ray leaves by (pbrt's
    rule), by the scale-aware offset: embreex starts rays at t = 0, so this is the only guard
    against a surface shadowing itself.
    """
    sl = slice(None) if index is None else index
    ng = surf.ng[sl].astype(np.float64)
    side = np.where(dot(ng, l) >= 0, 1.0, -1.0)
    return surf.lifted[sl] + ng * (side * surf.offset[sl])[:, None]
