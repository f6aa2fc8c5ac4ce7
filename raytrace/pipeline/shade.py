"""The per-stage pipeline: one NumPy-level step per stage over a tile's rays (camera rays,
Embree's hits, the surface frame, per light the shadow rays and the textbook model, the film), for
what the one compiled call per tile (fused.py) does not do: AOVs and alpha, float64, Gooch
materials and the embreex ray path.

    c = c_r (c_a + Σ c_l V max(0, n·l)) + c_p Σ c_l V [n·l > 0] s   (shading.py)
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from .. import config
from ..accel import Hits
from ..camera import CameraFrame, sample_offsets
from ..lights import incidence
from ..scene.model import Light
from ..shading import dot, gooch, silhouette
from ..surface import SurfaceInteraction, surface_interaction
from .aov import attach, film, layout_of
from .fused import FusedCall, fused_reason
from .options import RenderOptions, RenderStats
from .prepare import Prepared
from .tiles import guard_finite

F32 = np.float32


@functools.lru_cache(maxsize=8)
def eye_rows(eye: tuple, n: int) -> np.ndarray:
    """(n, 3) float32 copies of the eye point, read-only: embreex takes the ray count from the
    origins, so a tile's primary rays need a row each; the tiles of a frame share one array."""
    rows = np.empty((n, 3), F32)
    rows[:] = eye
    rows.flags.writeable = False
    return rows


def render_tile(prepared: Prepared, frame: CameraFrame, pixels: np.ndarray, samples: int,
                options: RenderOptions, stats: RenderStats) -> np.ndarray:
    """Colours (P, 3) float32 of the pixels ``pixels`` (flattened indices), box-filtered
    ((P, C) with the AOV channels of aov.layout_of)."""
    from .. import kernels

    if fused_reason(prepared, options) is None:
        pixels = np.ascontiguousarray(pixels, np.int64)
        out = np.empty((len(pixels), 3), F32)
        stats.add(FusedCall(prepared, frame, samples, options)(pixels, np.arange(len(pixels)), out))
        return out
    with stats.stage("rays"):
        pixels = np.asarray(pixels, np.int64)
        offsets = sample_offsets(pixels, samples).reshape(-1, 2)
        # unit directions, row-major, as Embree and the kernels read them
        directions = frame.directions(pixels, offsets, F32, samples)

    with stats.stage("intersect"):
        eye = frame.origin - prepared.accel.origin                 # in Embree's frame (accel.py)
        hits = prepared.accel.intersect(eye_rows(tuple(eye.tolist()), len(directions)), directions)
        stats.rays["primary"] += len(directions)

    layout = layout_of(prepared.scene) if (prepared.scene.image.aovs
                                           or prepared.scene.image.alpha) else None
    if options.dtype != F32:
        directions = frame.directions(pixels, offsets, options.dtype, samples)
    color = shade_rays(prepared, hits, directions, options, stats, layout, (frame, samples))
    with stats.stage("film"):
        if layout is not None:
            out = film(color, len(pixels), samples, offsets, layout)
        else:
            out = color
            if samples > 1:
                out = np.empty((len(pixels), 3), F32)
                kernels.box_filter(color, samples, out)
        out = guard_finite(out)
    return out


def shade_rays(prepared: Prepared, hits: Hits, directions, options: RenderOptions,
               stats: RenderStats, layout=None, view=None) -> np.ndarray:
    """Colour (N, 3) float32 of each ray: the background for misses, the shading model for
    hits; with an AOV ``layout`` (aov.py), (N, C) with the AOV channels of each ray. ``view``
    (CameraFrame, samples per pixel): the rays' footprint, for texture lookups."""
    # with alpha the background is transparent black (premultiplied colour)
    background = np.asarray((0, 0, 0) if prepared.scene.image.alpha
                            else prepared.scene.image.background, F32)
    color = np.empty((len(directions), 3), F32)
    hit = np.flatnonzero(hits.geom >= 0)       # nothing is computed for misses
    if len(hit) == 0:
        color[:] = background
        return color if layout is None else attach(layout, prepared, color, hits, hit, None, None)
    with stats.stage("surface"):
        surf = surface_interaction(prepared.geometry, hits, directions, options.terminator_fix,
                                   options.dtype, rows=hit)
    stats.work["hits"] += len(hit)
    stats.work["interpolated_normals"] += surf.interpolated

    parts = None if layout is None else {}
    c_r = (hit_albedo(prepared, hits, directions, hit, surf, view) if prepared.per_hit_color
           else None)
    with stats.stage("shade"):
        shade(prepared, surf, hits, hit, background, color, stats, parts, c_r)
    if prepared.plan.gooch:
        with_gooch(prepared, surf, hit, color)
    if layout is None:
        return color
    return attach(layout, prepared, color,
                  Hits(*(a[hit] for a in (hits.geom, hits.prim, hits.u, hits.v, hits.t))),
                  hit, surf, parts)


def hit_albedo(prepared: Prepared, hits: Hits, directions, rows, surf: SurfaceInteraction, view):
    """(M, 3) float32 c_r of the hits ``surf`` (rays ``rows``): mesh colours and textures
    (texture_kernels.albedo_rows), the footprint from ``view`` (CameraFrame, samples)."""
    from ..texture_kernels import albedo_rows
    from ..textures import pixel_spread

    frame, samples = view
    fov = 2.0 * np.degrees(np.arctan(np.linalg.norm(frame.v)))
    eye = frame.origin - prepared.accel.origin
    out = np.empty((len(rows), 3), F32)
    geo = prepared.geometry
    albedo_rows(prepared.table.diffuse, geo.prim_offset, hits.geom, hits.prim, hits.u, hits.v,
                directions, rows, surf.material, surf.p, surf.ng, float(eye[0]), float(eye[1]),
                float(eye[2]), pixel_spread(fov, frame.height, samples),
                *prepared.colors.kernel_args(), out)
    return out


def shade(prepared: Prepared, surf: SurfaceInteraction, hits: Hits, rows: np.ndarray,
          background: np.ndarray, color: np.ndarray, stats: RenderStats,
          parts: dict | None = None, c_r: np.ndarray | None = None) -> None:
    """Write every ray's colour into ``color`` (N, 3): ``background`` where it missed
    (``hits.geom`` < 0), the shading model at the hits ``surf`` (of the rays ``rows``).

    Per light: the cosines and shadow rays of the hits facing it (kernels.facing), Embree's
    occlusion test, then Lambert and the highlights where it arrives (kernels.accumulate);
    last the material colours (kernels.combine). A ``parts`` dict receives the components
    (M, ...) the AOVs need: ``albedo`` c_r, ``irradiance`` Σ c_l V max(0, n·l), ``specular``
    c_p Σ c_l V s and ``shadow`` (M, lights) visibility. ``c_r`` (M, 3): per-hit diffuse
    colours (hit_albedo), else the materials'. The shadow rays' time goes to the stage
    ``shadow`` of ``stats`` (the caller times the rest, as ``shade``)."""
    from .. import kernels

    scene, plan, table = prepared.scene, prepared.plan, prepared.table
    geom, prim, u, v = hits.geom, hits.prim, hits.u, hits.v
    m, dtype = len(rows), surf.p.dtype
    irradiance = np.zeros((m, 3), dtype)
    highlight = np.zeros((m, 3) if plan.specular else (1, 3), dtype)
    if parts is not None:
        parts["shadow"] = np.zeros((m, len(scene.lights)), bool)
    if plan.lit:
        cos, flip = np.empty(m, dtype), np.empty(m, bool)
        rays = (m if plan.shadow_lights else 0, 3)
        origins, dirs = np.empty(rays, F32), np.empty(rays, F32)
        ray_rows = np.empty(rays[0], np.intp)
        for k, light in enumerate(scene.lights):
            light = in_frame(prepared, light)
            l, c_l = incidence(light, surf.p, dtype)  # noqa: E741 (light vector)
            n_rays = kernels.facing(surf.ns, surf.ng, surf.lifted, surf.offset, l, surf.material,
                                    table.two_sided, k in plan.shadow_lights, cos, flip, origins,
                                    dirs, ray_rows)
            visible = cos > 0
            stats.work["light_evaluations"] += m
            if n_rays:
                with stats.stage("shadow"):
                    max_d = None
                    if light.type != "directional":
                        max_d = (np.linalg.norm(np.asarray(light.position, F32) - origins[:n_rays],
                                                axis=1)
                                 * F32(config.SHADOW_DISTANCE_SHRINK))
                    # one direction for all when it is the same for all (a directional light, no
                    # two-sided flips): Embree then reads 12 bytes instead of a row per ray
                    same = len(l) == 1 and not (plan.two_sided and flip.any())
                    blocked = prepared.accel.occluded(origins[:n_rays],
                                                      l if same else dirs[:n_rays], max_d)
                    stats.rays["shadow"] += n_rays
                    visible[ray_rows[:n_rays][blocked]] = False
            if parts is not None:
                parts["shadow"][:, k] = visible
            stats.work["highlights"] += kernels.accumulate(
                visible, cos, flip, l, c_l, surf.ns, surf.e, surf.material, table.has_specular,
                table.exponent, table.phong, irradiance, highlight)
    kernels.combine(geom, prim, u, v, rows, surf.material, table.diffuse, table.specular,
                    np.asarray(scene.ambient, np.float64), irradiance, highlight, plan.specular,
                    background, color)
    if c_r is not None:   # the hits again, with their own c_r
        from ..texture_kernels import combine_colored

        combine_colored(geom, rows, surf.material, c_r, table.specular,
                        np.asarray(scene.ambient, np.float64),
                        irradiance, highlight, plan.specular, color)
    if parts is not None:
        if c_r is None:
            parts["albedo"] = np.empty((m, 3), F32)
            kernels.albedo(geom, prim, u, v, rows, surf.material, table.diffuse, parts["albedo"])
        else:
            parts["albedo"] = c_r
        parts["irradiance"] = irradiance
        parts["specular"] = (table.specular[surf.material] * highlight if plan.specular
                             else np.zeros((m, 3), F32))


def with_gooch(prepared: Prepared, surf: SurfaceInteraction, rows: np.ndarray, color: np.ndarray):
    """Replace the colour (in ``color`` (N, 3), at the rays ``rows`` of the hits ``surf``) of
    the hits on Gooch materials by their cool-to-warm tone (shading.gooch).

    l is that of the scene's first light (the key light; its colour, falloff and shadows do
    not enter Gooch's model), or the headlight l = e in a scene without lights."""
    mats = prepared.materials
    g = np.flatnonzero(np.asarray([m.model == "gooch" for m in mats])[surf.material])
    if len(g) == 0:
        return
    mat = surf.material[g]
    n, e = surf.ns[g].astype(np.float64), surf.e[g].astype(np.float64)
    if prepared.scene.lights:
        key = in_frame(prepared, prepared.scene.lights[0])
        l, _ = incidence(key, surf.p[g], np.float64)  # noqa: E741 (light vector)
        n_dot_l = dot(n, l)
    else:
        n_dot_l = dot(n, e)

    def per_hit(attr):
        return np.asarray([getattr(m, attr) for m in mats], np.float64)[mat]

    tone = gooch(n_dot_l, per_hit("diffuse"), per_hit("cool"), per_hit("warm"),
                 per_hit("alpha")[:, None], per_hit("beta")[:, None])
    line = silhouette(dot(n, e), per_hit("silhouette"))
    color[rows[g]] = np.where(line[:, None], per_hit("silhouette_color"), tone)


def in_frame(prepared: Prepared, light: Light) -> Light:
    """``light`` with its position in Embree's frame, where surface points are (surface.py)."""
    if light.type == "directional":
        return light
    return replace(light, position=tuple(np.subtract(light.position, prepared.geometry.origin)))
