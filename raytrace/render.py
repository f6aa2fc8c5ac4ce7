"""The render pipeline, top to bottom:

    scene -> geometry (meshes, normals) -> Embree scene, render plan     once per scene (Prepared)
    tile of pixels -> camera rays -> hits -> surface -> lights (shadow rays, Lambert,
        highlights) -> colour -> film                                    per tile, on a thread pool

Tiles are runs of whole pixels (all of a pixel's samples in one tile, ``config.TILE_RAYS`` rays)
that go through the whole pipeline on one thread; Embree and the large NumPy operations release
the GIL, and working memory is bounded by the tile, not the image. Each pixel's samples depend
only on the pixel (camera.sample_offsets), so the image is the same for any thread count or tile
size. The render plan, made once per scene, skips every stage the scene does not use: misses
stop after the intersection, flat objects never interpolate normals, materials without a
highlight never evaluate one, lights with ``shadows: false`` and points facing away from a light
cast no shadow ray, an ambient-only scene has no light loop at all.

Vectors inside a tile are (N, 3) float32 arrays in component-major (Fortran) order, the layout
NumPy's ufuncs and einsum run fastest on (see surface.py).
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from . import config
from .accel import Accelerator, Hits
from .aov import attach, channel_count, film, layout_of
from .camera import CameraFrame, sample_offsets
from .geometry import build_meshes
from .lights import light_incidence
from .scene import Light, Material, Scene
from .shading import blinn_phong, dot, gooch, phong, silhouette
from .surface import (PackedGeometry, SurfaceInteraction, add_rows, component_major, scaled,
                      shadow_origins, surface_interaction, take_rows)

log = logging.getLogger("raytrace")

F32 = np.float32


# --------------------------------------------------------------------------------------------
# Once per scene: geometry, Embree scene, material table, render plan
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RenderPlan:
    """What a scene needs, decided once: every stage not listed costs nothing."""

    shadow_lights: tuple[int, ...]     # lights that cast shadow rays
    specular: bool                     # any material with a highlight
    two_sided: bool                    # any two-sided material
    smooth: bool                       # any object with interpolated normals
    lit: bool                          # any light at all (else: ambient only)
    gooch: bool = False                # any Gooch material (shading.gooch, after the rest)

    def describe(self) -> str:
        return (f"lights with shadow rays: {list(self.shadow_lights) or 'none'}; "
                f"highlights: {'yes' if self.specular else 'skipped'}; "
                f"two-sided lights: {'yes' if self.two_sided else 'skipped'}; "
                f"normal interpolation: {'yes' if self.smooth else 'skipped (all flat)'}; "
                f"direct lighting: {'yes' if self.lit else 'skipped (ambient only)'}"
                + ("; gooch tones: yes" if self.gooch else ""))


@dataclass(frozen=True)
class MaterialTable:
    """The scene's materials as arrays indexed by material number (0 = the default grey)."""

    diffuse: np.ndarray      # (K, 3) float32 c_r
    specular: np.ndarray     # (K, 3) float32 c_p
    exponent: np.ndarray     # (K,) float32 p
    phong: np.ndarray        # (K,) bool: Phong (else Blinn-Phong)
    two_sided: np.ndarray    # (K,) bool
    has_specular: np.ndarray  # (K,) bool

    @classmethod
    def from_materials(cls, materials) -> "MaterialTable":
        return cls(np.asfortranarray([m.diffuse for m in materials], F32),
                   np.asfortranarray([m.specular for m in materials], F32),
                   np.asarray([m.exponent for m in materials], F32),
                   np.asarray([m.highlight == "phong" for m in materials]),
                   np.asarray([m.two_sided for m in materials]),
                   np.asarray([m.has_specular for m in materials]))


@dataclass
class Prepared:
    """Everything about a scene that does not depend on the view: built once, reused by every
    frame of a turntable."""

    scene: Scene
    geometry: PackedGeometry
    accel: Accelerator
    materials: tuple[Material, ...]
    plan: RenderPlan
    setup_seconds: dict = field(default_factory=dict)
    table: MaterialTable | None = None

    def __post_init__(self):
        if self.table is None:
            self.table = MaterialTable.from_materials(self.materials)


def prepare(scene: Scene) -> Prepared:
    """Build the scene's geometry, normals and Embree scene, and its render plan."""
    t0 = time.perf_counter()
    meshes = build_meshes(scene)
    t1 = time.perf_counter()
    materials, index = material_table(scene, meshes)
    geometry = PackedGeometry.from_meshes(meshes, index)
    t2 = time.perf_counter()
    accel = Accelerator(meshes, geometry.origin)
    t3 = time.perf_counter()
    used = {materials[i] for i in np.unique(geometry.face_material).tolist()}
    # Gooch tones replace the textbook model's colour and need no shadow rays: a scene of Gooch
    # materials only runs no light loop at all.
    lit = bool(scene.lights) and any(m.model != "gooch" for m in used)
    plan = RenderPlan(
        shadow_lights=tuple(i for i, light in enumerate(scene.lights) if light.shadows and lit),
        specular=lit and any(m.has_specular for m in used),
        two_sided=lit and any(m.two_sided for m in used),
        smooth=bool(geometry.smooth.any()),
        lit=lit,
        gooch=any(m.model == "gooch" for m in used),
    )
    return Prepared(scene, geometry, accel, materials, plan,
                    {"geometry": t1 - t0, "pack": t2 - t1, "embree": t3 - t2})


# --------------------------------------------------------------------------------------------
# Per frame: tiles on a thread pool
# --------------------------------------------------------------------------------------------

@dataclass
class RenderStats:
    """Rays cast of each kind, work done (points shaded, normals interpolated, highlights
    evaluated, light evaluations) and seconds spent per stage (summed over threads)."""

    rays: dict = field(default_factory=lambda: {"primary": 0, "shadow": 0})
    work: dict = field(default_factory=lambda: {"hits": 0, "interpolated_normals": 0,
                                                "light_evaluations": 0, "highlights": 0})
    seconds: dict = field(default_factory=dict)

    def add(self, other: "RenderStats"):
        for mine, theirs in ((self.rays, other.rays), (self.work, other.work),
                             (self.seconds, other.seconds)):
            for k, n in theirs.items():
                mine[k] = mine.get(k, 0) + n

    def timed(self, stage: str, start: float) -> float:
        """Add the CPU time of this thread since ``start`` to ``stage``; returns the new start.
        CPU time, not wall time, so a stage's share stays right on a loaded machine."""
        now = time.thread_time()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - start
        return now


@dataclass(frozen=True)
class RenderOptions:
    threads: int | None = None          # None: every core
    terminator_fix: bool = True         # Hanika's shadow-terminator offset on smooth meshes
    dtype: type = np.float32            # shading precision (float32 only; kept for callers)
    tile_rays: int = config.TILE_RAYS


def material_table(scene: Scene, meshes):
    """(materials, index): the default material, the scene's, then the meshes' file materials;
    ``index`` maps a scene name ("" = default) or a file Material to its position."""
    materials = [Material()] + list(scene.materials.values())
    index = {n: i for i, n in enumerate([""] + list(scene.materials))}
    for mesh in meshes:
        for m in mesh.file_materials:
            if m not in index:
                index[m] = len(materials)
                materials.append(m)
    return tuple(materials), index


def render(scene: Scene, threads: int | None = None, options: RenderOptions | None = None,
           prepared: Prepared | None = None, stats: RenderStats | None = None) -> np.ndarray:
    """Render ``scene`` to an (H, W, 3) float32 linear-RGB image (unclamped); with AOVs or
    alpha in ``scene.image``, to (H, W, C): the channels ``aov.layout_of(scene).names``."""
    options = options or RenderOptions(threads=threads)
    if threads is not None:
        options = RenderOptions(threads, options.terminator_fix, options.dtype, options.tile_rays)
    prepared = prepared if prepared is not None else prepare(scene)
    if prepared.scene is not scene:
        # same geometry, new view/image settings (turntables, CLI overrides)
        prepared = Prepared(scene, prepared.geometry, prepared.accel, prepared.materials,
                            prepared.plan, prepared.setup_seconds, prepared.table)
    width, height, samples = scene.image.width, scene.image.height, scene.image.samples
    frame = CameraFrame.from_camera(scene.camera, width, height)
    n_pixels = width * height
    per_tile = max(1, options.tile_rays // samples)
    tiles = [(s, min(s + per_tile, n_pixels)) for s in range(0, n_pixels, per_tile)]
    channels = channel_count(scene)
    image = np.empty((n_pixels, channels), dtype=np.float32)
    total = stats if stats is not None else RenderStats()
    if scene.image.adaptive:  # extra samples only where the image needs them (sampling.py)
        from .sampling import render_adaptive
        return render_adaptive(prepared, frame, samples, options, total)[0]

    def run(tile):
        start, end = tile
        tile_stats = RenderStats()
        out = render_tile(prepared, frame, np.arange(start, end), samples, options, tile_stats)
        bad = ~np.isfinite(out)
        if bad.any():  # a last guard: no NaN or Inf ever reaches an image
            log.warning("replaced %d non-finite pixel values with 0 (please report this scene)",
                        int(bad.sum()))
            out = np.where(bad, np.float32(0), out)
        image[start:end] = out
        return tile_stats

    workers = options.threads or os.cpu_count() or 1
    if workers == 1 or len(tiles) == 1:
        for r in map(run, tiles):
            total.add(r)
    else:
        pool = ThreadPoolExecutor(max_workers=workers)
        try:
            for r in pool.map(run, tiles):
                total.add(r)
        finally:
            # on Ctrl-C or an error, drop the tiles not yet started instead of finishing them
            pool.shutdown(wait=True, cancel_futures=True)
    return image.reshape(height, width, channels)


def render_tile(prepared: Prepared, frame: CameraFrame, pixels: np.ndarray, samples: int,
                options: RenderOptions, stats: RenderStats) -> np.ndarray:
    """Colours (P, 3) float32 of the pixels ``pixels`` (flattened indices), box-filtered
    ((P, C) with the AOV channels of aov.layout_of)."""
    t = time.thread_time()
    offsets = sample_offsets(pixels, samples).reshape(-1, 2)
    ray_pixel = np.repeat(pixels, samples) if samples > 1 else pixels
    directions = frame.directions(ray_pixel, offsets)          # (N, 3) float64, comp.-major
    t = stats.timed("rays", t)

    eye = frame.origin - prepared.accel.origin                 # in Embree's frame (accel.py)
    hits = prepared.accel.intersect(np.broadcast_to(eye, directions.shape), directions)
    stats.rays["primary"] += len(directions)
    t = stats.timed("intersect", t)

    layout = layout_of(prepared.scene) if (prepared.scene.image.aovs or prepared.scene.image.alpha) else None
    color = shade_rays(prepared, hits, directions, options, stats, t, layout)
    t = time.thread_time()
    if layout is not None:
        out = film(color, len(pixels), samples, offsets, layout)
    else:
        out = color.reshape(len(pixels), samples, 3).mean(axis=1) if samples > 1 else color
    stats.timed("film", t)
    return out


def shade_rays(prepared: Prepared, hits: Hits, directions, options: RenderOptions,
               stats: RenderStats, t: float, layout=None) -> np.ndarray:
    """Colour (N, 3) of each ray: the background for misses, the shading model for hits; with
    an AOV ``layout`` (aov.py), (N, C) with the AOV channels of each ray."""
    n = len(directions)
    # with alpha the background is transparent black (premultiplied colour)
    background = np.asarray((0, 0, 0) if prepared.scene.image.alpha else prepared.scene.image.background, F32)
    hit = np.flatnonzero(hits.geom >= 0)
    if len(hit) == 0:
        color = np.broadcast_to(background, (n, 3))
        return color if layout is None else attach(layout, prepared, color, hits, hit, None, None)
    every = len(hit) == n
    if not every:  # nothing is computed for misses
        hits = Hits(hits.geom[hit], hits.prim[hit], hits.u[hit], hits.v[hit], hits.t[hit])
        directions = take_rows(directions, hit)
    surf = surface_interaction(prepared.geometry, hits, directions, options.terminator_fix)
    stats.work["hits"] += len(hit)
    stats.work["interpolated_normals"] += surf.interpolated
    t = stats.timed("surface", t)

    parts = None if layout is None else {}
    shaded = shade(prepared, surf, stats, t, parts)
    if prepared.plan.gooch:
        shaded = with_gooch(prepared, surf, shaded)
    if every:
        color = shaded
    else:
        color = np.empty((3, n), F32)
        color[:] = background[:, None]
        color[:, hit] = shaded.T
        color = color.T
    return color if layout is None else attach(layout, prepared, color, hits, hit, surf, parts)


# --------------------------------------------------------------------------------------------
# Shading: c = c_r (c_a + Σ c_l V max(0, n·l)) + c_p Σ c_l V [n·l > 0] s   (shading.py)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Highlights:
    """Which hits of a tile evaluate a highlight, and with what: ``rows`` None means all."""

    rows: np.ndarray | None
    exponent: object            # a float for all, or (S,) float32
    phong: object               # False/True for all, or (S,) bool


def shade(prepared: Prepared, surf: SurfaceInteraction, stats: RenderStats, t: float,
          parts: dict | None = None) -> np.ndarray:
    """Colour (M, 3) float32, component-major, of the hits ``surf``. A ``parts`` dict receives
    the components (M, ...) the AOVs need: ``albedo`` c_r, ``irradiance`` Σ c_l V max(0, n·l),
    ``specular`` c_p Σ c_l V s and ``shadow`` (M, lights) visibility."""
    scene, plan, table = prepared.scene, prepared.plan, prepared.table
    m = len(surf.material)
    one = surf.material[0] if surf.material.min() == surf.material.max() else None

    def per_hit(values, rows=None):
        """A material property per hit (or one value when the tile has one material)."""
        if one is not None:
            return values[one]
        mat = surf.material if rows is None else surf.material[rows]
        return take_rows(values, mat) if values.ndim == 2 else values[mat]

    ambient = np.asarray(scene.ambient, F32)
    c_r = per_hit(table.diffuse)
    if parts is not None:
        parts.update(albedo=np.broadcast_to(c_r, (m, 3)), irradiance=np.zeros((m, 3), F32),
                     specular=np.zeros((m, 3), F32), shadow=np.zeros((m, len(scene.lights)), bool))
    if not plan.lit:
        color = np.broadcast_to(c_r * ambient, (m, 3))
        stats.timed("shade", t)
        return color

    spec = highlights_of(plan, table, surf.material, one) if plan.specular else None
    irradiance = np.zeros((3, m), F32).T
    highlight = None if spec is None else np.zeros((3, m if spec.rows is None else len(spec.rows)), F32).T
    sided = (np.flatnonzero(table.two_sided[surf.material]) if plan.two_sided else ())
    for k, light in enumerate(scene.lights):
        seen = None if parts is None else parts["shadow"][:, k]
        t = add_light(prepared, light, surf, spec, False, irradiance, highlight, stats, t, seen)
        if len(sided):
            # Two-sided: the same light mirrored through the surface, on the two-sided hits
            sub = subset(surf, sided)
            sub_spec = None if spec is None else highlights_of(plan, table, sub.material, None)
            irr = np.zeros((3, len(sided)), F32).T
            hl = None if sub_spec is None else np.zeros((3, len(sided) if sub_spec.rows is None
                                                           else len(sub_spec.rows)), F32).T
            seen_sub = None if parts is None else np.zeros(len(sided), bool)
            t = add_light(prepared, light, sub, sub_spec, True, irr, hl, stats, t, seen_sub)
            if parts is not None:
                parts["shadow"][sided, k] |= seen_sub
            add_rows(irradiance, sided, irr)
            if hl is not None:
                target = sided if sub_spec.rows is None else sided[sub_spec.rows]
                add_rows(highlight, target if spec.rows is None else np.searchsorted(spec.rows, target), hl)

    color = c_r * (ambient + irradiance)
    if parts is not None:
        parts["irradiance"] = irradiance
    if highlight is not None:
        c_p = per_hit(table.specular, spec.rows)
        if spec.rows is None:
            color += c_p * highlight
        else:
            add_rows(color, spec.rows, c_p * highlight)
        if parts is not None:
            parts["specular"][slice(None) if spec.rows is None else spec.rows] = c_p * highlight
    stats.timed("shade", t)
    return color


def with_gooch(prepared: Prepared, surf: SurfaceInteraction, color) -> np.ndarray:
    """``color`` (M, 3) with the hits of Gooch materials replaced by their cool-to-warm tone.

    l is that of the scene's first light (the key light; its colour, falloff and shadows do
    not enter Gooch's model), or the headlight l = e in a scene without lights."""
    mats = prepared.materials
    rows = np.flatnonzero(np.asarray([m.model == "gooch" for m in mats])[surf.material])
    if len(rows) == 0:
        return color
    mat = surf.material[rows]
    n, e = take_rows(surf.ns, rows), take_rows(surf.e, rows)
    if prepared.scene.lights:
        l, _, _ = incidence(in_frame(prepared, prepared.scene.lights[0]), take_rows(surf.p, rows), False)
        n_dot_l = n @ l if l.ndim == 1 else dot(n, l)
    else:
        n_dot_l = dot(n, e)

    def per_hit(attr):
        return np.asarray([getattr(m, attr) for m in mats], F32)[mat]

    tone = gooch(n_dot_l, per_hit("diffuse"), per_hit("cool"), per_hit("warm"),
                 per_hit("alpha")[:, None], per_hit("beta")[:, None])
    line = silhouette(dot(n, e), per_hit("silhouette"))
    out = np.array(color, dtype=F32, order="F")     # ``color`` may be a read-only broadcast
    out[rows] = np.where(line[:, None], per_hit("silhouette_color"), tone)
    return out


def highlights_of(plan: RenderPlan, table: MaterialTable, material, one) -> Highlights | None:
    """The hits that have a highlight, with their exponents and models (None: no hit has one)."""
    if one is not None:
        if not table.has_specular[one]:
            return None
        return Highlights(None, float(table.exponent[one]), bool(table.phong[one]))
    has = table.has_specular[material]
    rows = None if has.all() else np.flatnonzero(has)
    if rows is not None and len(rows) == 0:
        return None
    mat = material if rows is None else material[rows]
    exps, models = table.exponent[table.has_specular], table.phong[table.has_specular]
    exponent = float(exps[0]) if (exps == exps[0]).all() else table.exponent[mat]
    model = bool(models[0]) if (models == models[0]).all() else table.phong[mat]
    return Highlights(rows, exponent, model)


def subset(surf: SurfaceInteraction, rows) -> SurfaceInteraction:
    """The hits ``rows`` of ``surf``."""
    return SurfaceInteraction(*(take_rows(a, rows) for a in (surf.p, surf.ng, surf.ns, surf.e)),
                              surf.material[rows], surf.offset[rows], take_rows(surf.lifted, rows))


def in_frame(prepared: Prepared, light: Light) -> Light:
    """``light`` with its position in Embree's frame, where surface points are (surface.py)."""
    if light.type == "directional":
        return light
    return replace(light, position=tuple(np.subtract(light.position, prepared.geometry.origin)))


def incidence(light: Light, p, mirrored: bool):
    """(l, distance, c_l) at points p: for a directional light one (3,) l and c_l and no
    distance; otherwise (M, 3) component-major float32 l and c_l and (M,) distance."""
    if light.type == "directional":
        d = np.asarray(light.direction, np.float64)
        l = (-d / np.linalg.norm(d)).astype(F32)
        return (-l if mirrored else l), None, (np.asarray(light.color, np.float64) * light.intensity).astype(F32)
    l, dist, c = light_incidence(light, p, mirrored)
    return component_major(l.astype(F32)), dist, component_major(np.asarray(c, F32))


def add_light(prepared: Prepared, light: Light, surf: SurfaceInteraction, spec: Highlights | None,
              mirrored: bool, irradiance, highlight, stats: RenderStats, t: float,
              seen=None) -> float:
    """Add one light's Lambert term to ``irradiance`` (M, 3) and its highlight to
    ``highlight`` (the rows of ``spec``), casting shadow rays only from points facing it.
    ``seen`` (M,) bool, when given, is set where the light reaches the point (shadow AOV)."""
    light = in_frame(prepared, light)
    l, _, c_l = incidence(light, surf.p, mirrored)
    n_dot_l = surf.ns @ l if l.ndim == 1 else dot(surf.ns, l)
    lit = n_dot_l > 0
    n_lit = int(np.count_nonzero(lit))
    stats.work["light_evaluations"] += len(lit)
    t = stats.timed("shade", t)
    if n_lit == 0:
        return t
    if light.shadows:
        rows = None if n_lit == len(lit) else np.flatnonzero(lit)
        to_light = l if l.ndim == 1 or rows is None else take_rows(l, rows)
        origins = shadow_origins(surf, to_light, rows)
        max_d = None
        if light.type != "directional":
            max_d = (np.linalg.norm(np.asarray(light.position) - origins, axis=1)
                     * config.SHADOW_DISTANCE_SHRINK)
        blocked = prepared.accel.occluded(origins, np.atleast_2d(to_light), max_d)
        stats.rays["shadow"] += len(origins)
        if blocked.any():
            lit[blocked if rows is None else rows[blocked]] = False
        t = stats.timed("shadow", t)
    if seen is not None:
        seen |= lit
    irradiance += scaled(c_l, np.where(lit, n_dot_l, F32(0)))
    if spec is not None:
        rows = spec.rows
        pick = (lambda a: a) if rows is None else (lambda a: take_rows(a, rows))
        n, e = pick(surf.ns), pick(surf.e)
        ls = l if l.ndim == 1 else pick(l)
        s = highlight_term(n, e, ls, spec.exponent, spec.phong)
        visible = lit if rows is None else lit[rows]
        c = c_l if c_l.ndim == 1 else pick(c_l)
        highlight += scaled(c, np.where(visible, s, F32(0)))
        stats.work["highlights"] += len(s)
    return stats.timed("shade", t)


def highlight_term(n, e, l, exponent, phong_model) -> np.ndarray:
    """s per hit: Blinn-Phong or Phong (shading.py), per hit when the tile mixes them."""
    if isinstance(phong_model, bool):
        return (phong if phong_model else blinn_phong)(n, e, np.broadcast_to(l, n.shape), exponent)
    s = np.empty(len(n), F32)
    lb = np.broadcast_to(l, n.shape)
    for model, mask in ((phong, phong_model), (blinn_phong, ~phong_model)):
        if mask.any():
            p = exponent if np.ndim(exponent) == 0 else exponent[mask]
            s[mask] = model(n[mask], e[mask], lb[mask], p)
    return s
