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

Per-hit work is compiled loops (kernels.py), one pass per stage, which release the GIL like
Embree does; vectors inside a tile are (N, 3) row-major arrays, float32 unless
``RenderOptions.dtype`` asks for float64.
"""

from __future__ import annotations

import functools
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace

import numpy as np

from . import config
from .accel import Accelerator, Hits, build as build_accelerator
from .aov import attach, channel_count, film, layout_of
from .camera import CameraFrame, sample_offsets
from .geometry import build_meshes
from .lights import light_incidence
from .scene import Light, Material, Scene
from .shading import dot, gooch, silhouette
from .surface import PackedGeometry, SurfaceInteraction, surface_interaction
from .warmup import announce_compilation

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
        return cls(np.asarray([m.diffuse for m in materials], F32),
                   np.asarray([m.specular for m in materials], F32),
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
    colors: "ColorTable | None" = None     # textures.ColorTable: mesh colours and textures

    def __post_init__(self):
        if self.table is None:
            self.table = MaterialTable.from_materials(self.materials)

    @property
    def per_hit_color(self) -> bool:
        """Whether c_r is looked up per hit (mesh colours, textures), not per material."""
        return self.colors is not None and self.colors.active


def prepare(scene: Scene) -> Prepared:
    """Build the scene's geometry, normals and Embree scene, and its render plan."""
    t0 = time.perf_counter()
    meshes = build_meshes(scene)
    t1 = time.perf_counter()
    materials, index = material_table(scene, meshes)
    geometry = PackedGeometry.from_meshes(meshes, index)
    t2 = time.perf_counter()
    accel = build_accelerator(meshes, geometry.origin)
    t3 = time.perf_counter()
    from .textures import color_table

    colors = color_table(materials, meshes, geometry, scene.path)   # reads the textures
    t4 = time.perf_counter()
    # bincount, not np.unique: that imports numpy.ma (10-25 ms of a render's start-up)
    used = {materials[i] for i in np.flatnonzero(np.bincount(geometry.face_material, minlength=len(materials)))}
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
                    {"geometry": t1 - t0, "pack": t2 - t1, "embree": t3 - t2,
                     "textures": t4 - t3}, colors=colors)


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
    path: str = ""           # the ray path and pipeline that ran (render.pipeline_description)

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
    dtype: type = np.float32            # per-hit arrays (positions, normals, light sums): float32/64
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


@announce_compilation   # one line on stderr when the kernels compile (first run on a machine)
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
        prepared = replace(prepared, scene=scene)
    width, height, samples = scene.image.width, scene.image.height, scene.image.samples
    frame = CameraFrame.from_camera(scene.camera, width, height)
    n_pixels = width * height
    workers = options.threads or os.cpu_count() or 1
    per_tile = pixels_per_tile(n_pixels, samples, options.tile_rays, workers)
    tiles = [(s, min(s + per_tile, n_pixels)) for s in range(0, n_pixels, per_tile)]
    channels = channel_count(scene)
    image = np.empty((n_pixels, channels), dtype=np.float32)
    total = stats if stats is not None else RenderStats()
    total.path = pipeline_description(prepared, options)
    if scene.image.adaptive:  # extra samples only where the image needs them (sampling.py)
        from .sampling import render_adaptive
        return render_adaptive(prepared, frame, samples, options, total)[0]

    if fused_reason(prepared, options) is None:
        # one compiled call per tile (tile.py), pixels in 4x4 blocks so a packet's rays are
        # neighbours; each tile writes its pixels straight into the image
        order = block_order(width, height)
        per_tile = fused_pixels_per_tile(n_pixels, samples, workers)
        call = FusedCall(prepared, frame, samples, options)

        def run_fused(tile):
            pixels = order[tile[0]:tile[1]]
            return call(pixels, pixels, image)

        for r in run_tiles(run_fused, [(s, min(s + per_tile, n_pixels)) for s in range(0, n_pixels, per_tile)],
                           workers):
            total.add(r)
        total.path = f"{total.path} ({call.kernel})"
        return image.reshape(height, width, channels)

    def run(tile):
        start, end = tile
        tile_stats = RenderStats()
        out = render_tile(prepared, frame, np.arange(start, end), samples, options, tile_stats)
        image[start:end] = out
        return tile_stats

    for r in run_tiles(run, tiles, workers):
        total.add(r)
    return image.reshape(height, width, channels)


_POOLS: dict = {}


def run_tiles(fn, tiles, workers: int):
    """``fn(tile)`` for every tile, in order of the results, on a persistent pool of
    ``workers`` threads (made once per process and thread count: no start-up per render)."""
    if workers == 1 or len(tiles) <= 1:
        return [fn(t) for t in tiles]
    key = (os.getpid(), workers)       # a forked child has none of its parent's threads
    pool = _POOLS.get(key)
    if pool is None:
        pool = _POOLS[key] = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="raytrace")
    futures = [pool.submit(fn, t) for t in tiles]
    try:
        return [f.result() for f in futures]
    finally:
        # on Ctrl-C or an error, drop the tiles not yet started instead of finishing them, and
        # wait for the running ones: they read the scene, which must outlive them
        for f in futures:
            f.cancel()
        wait(futures)


def fused_reason(prepared: Prepared, options: RenderOptions) -> str | None:
    """Why a render stays on the per-stage pipeline (render_tile), or None when it runs one
    compiled call per tile (tile.py)."""
    scene = prepared.scene
    if prepared.accel.path != "embree4":
        return "embreex ray path"
    if scene.image.aovs or scene.image.alpha:
        return "AOVs/alpha"
    if np.dtype(options.dtype) != np.float32:
        return "float64"
    if prepared.plan.gooch:
        return "Gooch materials"
    return None


def pipeline_description(prepared: Prepared, options: RenderOptions) -> str:
    """The ray path and the pipeline a render runs, one line (``--stats``, ``raytrace info``)."""
    reason = fused_reason(prepared, options)
    how = "one compiled call per tile" if reason is None else f"per-stage pipeline ({reason})"
    return f"{prepared.accel.description}; {how}"


@functools.lru_cache(maxsize=8)
def block_order(width: int, height: int, block: int = 4) -> np.ndarray:
    """(W*H,) int64 pixel indices in ``block`` x ``block`` blocks (blocks row by row, pixels
    row by row inside a block; partial blocks at the right and bottom edges): a packet of 16
    rays at 1 spp is then a 4x4 block of neighbouring pixels. Shared: never written."""
    y, x = np.divmod(np.arange(width * height, dtype=np.int64), width)
    # writeable (never written): a read-only array would compile tile.render_tile a second time
    return np.lexsort((x % block, y % block, x // block, y // block))


def fused_pixels_per_tile(n_pixels: int, samples: int, workers: int) -> int:
    """Pixels per tile on the compiled path: config.FUSED_TILE_RAYS rays' worth, in whole
    4x4 blocks; fewer on small images so each thread gets config.FUSED_TILES_PER_THREAD."""
    per_tile = max(1, config.FUSED_TILE_RAYS // samples)
    if workers > 1:
        per_tile = min(per_tile, -(-n_pixels // (workers * config.FUSED_TILES_PER_THREAD)))
    return max(16, -(-per_tile // 16) * 16)


class FusedCall:
    """tile.render_tile's arguments for one frame, made once; calling it renders pixels."""

    kernel = "no kernel run"            # which one ran (aot.describe), for --stats

    def __init__(self, prepared: Prepared, frame: CameraFrame, samples: int, options: RenderOptions):
        from .camera import stratification
        from .textures import no_colors, pixel_spread

        scene, accel, geo, table, plan = prepared.scene, prepared.accel, prepared.geometry, prepared.table, prepared.plan
        kinds = {"directional": 0, "point": 1, "spot": 2}
        n = len(scene.lights)
        kind = np.zeros(n, np.int64)
        vec, axis, color = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        cosines, shadow = np.zeros((n, 2)), np.zeros(n, np.bool_)
        pos32 = np.zeros((n, 3), F32)
        for k, light in enumerate(scene.lights):
            kind[k] = kinds[light.type]
            if light.type == "directional":
                # rounded as the per-stage path rounds them (directional_rows)
                l, c = directional_rows(tuple(light.direction), tuple(light.color), light.intensity, np.dtype(F32))
                vec[k], color[k] = l[0], c[0]
            else:
                vec[k] = np.subtract(light.position, geo.origin)
                pos32[k] = vec[k].astype(F32)
                color[k] = np.asarray(light.color, np.float64) * light.intensity
                if light.type == "spot":
                    axis[k] = np.asarray(light.direction, np.float64) / np.linalg.norm(light.direction)
                    cosines[k] = (np.cos(np.radians(light.outer_angle)), np.cos(np.radians(light.inner_angle)))
            shadow[k] = k in plan.shadow_lights
        smooth = geo.smooth if geo.corner_normals is not None else np.zeros_like(geo.smooth)
        corner = geo.corner_normals if geo.corner_normals is not None else np.zeros((1, 3, 3), np.float32)
        cols, rows = stratification(samples)
        background = np.asarray((0, 0, 0) if scene.image.alpha else scene.image.background, F32)
        self.head = (accel.intersect_fn, accel.occluded_fn, accel.scene_ptr, accel.width)
        self.samples = (samples, cols, rows, config.SAMPLE_SEED, frame.width, frame.height,
                        frame.forward, frame.u, frame.v, (frame.origin - accel.origin).astype(F32))
        self.rest = (geo.records, corner, geo.prim_offset, smooth, geo.face_material,
                     bool(options.terminator_fix), config.SHADOW_OFFSET_RELATIVE, config.SHADOW_OFFSET_ABSOLUTE,
                     table.diffuse, table.specular, table.exponent, table.phong, table.two_sided,
                     table.has_specular, np.asarray(scene.ambient, np.float64), background,
                     bool(plan.specular), bool(plan.lit), kind, vec, axis, color, cosines, shadow, pos32,
                     F32(config.SHADOW_DISTANCE_SHRINK), prepared.per_hit_color,
                     pixel_spread(scene.camera.fov, frame.height, samples),
                     *(prepared.colors or no_colors(len(prepared.materials))).kernel_args())

    def arguments(self, pixels, dest, out, counters, cycles) -> tuple:
        """tile.render_tile's arguments for rendering ``pixels`` into ``out[dest]``."""
        return (*self.head, pixels, dest, *self.samples, *self.rest, out, counters, cycles)

    def __call__(self, pixels: np.ndarray, dest: np.ndarray, out: np.ndarray) -> RenderStats:
        """Render ``pixels`` into ``out[dest]``; returns the tile's RenderStats."""
        from . import aot
        from . import tile_counters as tile

        counters = np.zeros(tile.N_COUNTERS, np.int64)
        cycles = np.zeros(len(tile.STAGES), np.int64)
        args = self.arguments(pixels, dest, out, counters, cycles)
        kernel = aot.render_tile(args)      # ahead of time when it can, else Numba's
        self.kernel = aot.describe(kernel)
        t = time.thread_time()
        kernel(*args)
        cpu = time.thread_time() - t
        stats = RenderStats()
        stats.rays["primary"], stats.rays["shadow"] = int(counters[tile.PRIMARY]), int(counters[tile.SHADOW])
        stats.work.update(hits=int(counters[tile.HITS]), interpolated_normals=int(counters[tile.INTERPOLATED]),
                          light_evaluations=int(counters[tile.LIGHT_EVALUATIONS]),
                          highlights=int(counters[tile.HIGHLIGHTS]))
        total = int(cycles.sum())
        stats.seconds = {name: cpu * int(c) / total if total > 0 else 0.0 for name, c in zip(tile.STAGES, cycles)}
        if counters[tile.NON_FINITE]:  # a last guard: no NaN or Inf ever reaches an image
            log.warning("replaced %d non-finite pixel values with 0 (please report this scene)",
                        int(counters[tile.NON_FINITE]))
        return stats


def fused_placeholder_args() -> tuple:
    """tile.render_tile's arguments for no pixels at all, each of the type FusedCall.arguments
    gives (tests/test_preload.py checks them against real scenes'): a call with them loads the
    kernel (from Numba's cache, or compiles it) and renders nothing."""
    from . import tile_counters as tile
    from .textures import no_colors

    f32, f64, i32, i64, b = np.float32, np.float64, np.int32, np.int64, np.bool_
    z = np.zeros
    head = (0, 0, 0, int(config.EMBREE_PACKET))
    pixels = z(0, i64)
    samples = (1, 1, 1, int(config.SAMPLE_SEED), 1, 1, z(3, f64), z(3, f64), z(3, f64), z(3, f32))
    rest = (z((1, 7), f32), z((1, 3, 3), f32), z(1, i64), z(1, b), z(1, i32), True, 0.0, 0.0,
            z((1, 3), f32), z((1, 3), f32), z(1, f32), z(1, b), z(1, b), z(1, b), z(3, f64), z(3, f32),
            True, True, z(1, i64), z((1, 3), f64), z((1, 3), f64), z((1, 3), f64), z((1, 2), f64), z(1, b),
            z((1, 3), f32), F32(1.0), False, 0.0, *no_colors(1).kernel_args())
    return (*head, pixels, pixels, *samples, *rest, z((0, 3), f32), z(tile.N_COUNTERS, i64),
            z(len(tile.STAGES), i64))


@announce_compilation   # a cold cache compiles here: the line on stderr is the render's
def preload_fused_kernel() -> None:
    """Load the tile kernel now (aot.render_tile: the ahead-of-time module, built first on a
    new machine, else Numba's, with a call on no pixels), so that a render started later finds
    it loaded. Meant for a background thread (warmup.preload)."""
    from . import aot

    args = fused_placeholder_args()
    aot.render_tile(args)(*args)


def pixels_per_tile(n_pixels: int, samples: int, tile_rays: int, workers: int) -> int:
    """Pixels per tile: ``tile_rays`` rays' worth, fewer on small images so that each of the
    ``workers`` threads gets config.TILES_PER_THREAD tiles, never under config.MIN_TILE_RAYS."""
    per_tile = max(1, tile_rays // samples)
    if workers > 1:
        balanced = -(-n_pixels // (workers * config.TILES_PER_THREAD))
        per_tile = min(per_tile, max(balanced, -(-config.MIN_TILE_RAYS // samples)))
    return max(1, per_tile)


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
    from . import kernels

    if fused_reason(prepared, options) is None:
        pixels = np.ascontiguousarray(pixels, np.int64)
        out = np.empty((len(pixels), 3), F32)
        stats.add(FusedCall(prepared, frame, samples, options)(pixels, np.arange(len(pixels)), out))
        return out
    t = time.thread_time()
    pixels = np.asarray(pixels, np.int64)
    offsets = sample_offsets(pixels, samples).reshape(-1, 2)
    # unit directions, row-major, as Embree and the kernels read them
    directions = frame.directions(pixels, offsets, F32, samples)
    t = stats.timed("rays", t)

    eye = frame.origin - prepared.accel.origin                 # in Embree's frame (accel.py)
    hits = prepared.accel.intersect(eye_rows(tuple(eye.tolist()), len(directions)), directions)
    stats.rays["primary"] += len(directions)
    t = stats.timed("intersect", t)

    layout = layout_of(prepared.scene) if (prepared.scene.image.aovs or prepared.scene.image.alpha) else None
    if options.dtype != F32:
        directions = frame.directions(pixels, offsets, options.dtype, samples)
    color = shade_rays(prepared, hits, directions, options, stats, t, layout, (frame, samples))
    t = time.thread_time()
    if layout is not None:
        out = film(color, len(pixels), samples, offsets, layout)
    else:
        out = color
        if samples > 1:
            out = np.empty((len(pixels), 3), F32)
            kernels.box_filter(color, samples, out)
    bad = ~np.isfinite(out)
    if bad.any():  # a last guard: no NaN or Inf ever reaches an image
        log.warning("replaced %d non-finite pixel values with 0 (please report this scene)", int(bad.sum()))
        out = np.where(bad, np.float32(0), out)
    stats.timed("film", t)
    return out


def shade_rays(prepared: Prepared, hits: Hits, directions, options: RenderOptions,
               stats: RenderStats, t: float, layout=None, view=None) -> np.ndarray:
    """Colour (N, 3) float32 of each ray: the background for misses, the shading model for
    hits; with an AOV ``layout`` (aov.py), (N, C) with the AOV channels of each ray. ``view``
    (CameraFrame, samples per pixel): the rays' footprint, for texture lookups."""
    # with alpha the background is transparent black (premultiplied colour)
    background = np.asarray((0, 0, 0) if prepared.scene.image.alpha else prepared.scene.image.background, F32)
    color = np.empty((len(directions), 3), F32)
    hit = np.flatnonzero(hits.geom >= 0)       # nothing is computed for misses
    if len(hit) == 0:
        color[:] = background
        return color if layout is None else attach(layout, prepared, color, hits, hit, None, None)
    surf = surface_interaction(prepared.geometry, hits, directions, options.terminator_fix,
                               options.dtype, rows=hit)
    stats.work["hits"] += len(hit)
    stats.work["interpolated_normals"] += surf.interpolated
    t = stats.timed("surface", t)

    parts = None if layout is None else {}
    c_r = hit_albedo(prepared, hits, directions, hit, surf, view) if prepared.per_hit_color else None
    shade(prepared, surf, hits, hit, background, color, stats, t, parts, c_r)
    if prepared.plan.gooch:
        with_gooch(prepared, surf, hit, color)
    if layout is None:
        return color
    return attach(layout, prepared, color, Hits(*(a[hit] for a in (hits.geom, hits.prim, hits.u, hits.v, hits.t))),
                  hit, surf, parts)


# --------------------------------------------------------------------------------------------
# Shading: c = c_r (c_a + Σ c_l V max(0, n·l)) + c_p Σ c_l V [n·l > 0] s   (shading.py)
# --------------------------------------------------------------------------------------------

def hit_albedo(prepared: Prepared, hits: Hits, directions, rows, surf: SurfaceInteraction, view):
    """(M, 3) float32 c_r of the hits ``surf`` (rays ``rows``): mesh colours and textures
    (texture_kernels.albedo_rows), the footprint from ``view`` (CameraFrame, samples)."""
    from .texture_kernels import albedo_rows
    from .textures import pixel_spread

    frame, samples = view
    fov = 2.0 * np.degrees(np.arctan(np.linalg.norm(frame.v)))
    eye = frame.origin - prepared.accel.origin
    out = np.empty((len(rows), 3), F32)
    geo = prepared.geometry
    albedo_rows(prepared.table.diffuse, geo.prim_offset, hits.geom, hits.prim, hits.u, hits.v,
                directions, rows, surf.material, surf.p, surf.ng, float(eye[0]), float(eye[1]),
                float(eye[2]), pixel_spread(fov, frame.height, samples), *prepared.colors.kernel_args(), out)
    return out


def shade(prepared: Prepared, surf: SurfaceInteraction, hits: Hits, rows: np.ndarray,
          background: np.ndarray, color: np.ndarray, stats: RenderStats, t: float,
          parts: dict | None = None, c_r: np.ndarray | None = None) -> float:
    """Write every ray's colour into ``color`` (N, 3): ``background`` where it missed
    (``hits.geom`` < 0), the shading model at the hits ``surf`` (of the rays ``rows``).

    Per light: the cosines and shadow rays of the hits facing it (kernels.facing), Embree's
    occlusion test, then Lambert and the highlights where it arrives (kernels.accumulate);
    last the material colours (kernels.combine). A ``parts`` dict receives the components
    (M, ...) the AOVs need: ``albedo`` c_r, ``irradiance`` Σ c_l V max(0, n·l), ``specular``
    c_p Σ c_l V s and ``shadow`` (M, lights) visibility. ``c_r`` (M, 3): per-hit diffuse
    colours (hit_albedo), else the materials'. Returns the new stage start."""
    from . import kernels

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
            l, c_l = incidence(light, surf.p, dtype)
            n_rays = kernels.facing(surf.ns, surf.ng, surf.lifted, surf.offset, l, surf.material,
                                    table.two_sided, k in plan.shadow_lights, cos, flip, origins,
                                    dirs, ray_rows)
            visible = cos > 0
            stats.work["light_evaluations"] += m
            t = stats.timed("shade", t)
            if n_rays:
                max_d = None
                if light.type != "directional":
                    max_d = (np.linalg.norm(np.asarray(light.position, F32) - origins[:n_rays], axis=1)
                             * F32(config.SHADOW_DISTANCE_SHRINK))
                # one direction for all when it is the same for all (a directional light, no
                # two-sided flips): Embree then reads 12 bytes instead of a row per ray
                same = len(l) == 1 and not (plan.two_sided and flip.any())
                blocked = prepared.accel.occluded(origins[:n_rays], l if same else dirs[:n_rays], max_d)
                stats.rays["shadow"] += n_rays
                visible[ray_rows[:n_rays][blocked]] = False
                t = stats.timed("shadow", t)
            if parts is not None:
                parts["shadow"][:, k] = visible
            stats.work["highlights"] += kernels.accumulate(
                visible, cos, flip, l, c_l, surf.ns, surf.e, surf.material, table.has_specular,
                table.exponent, table.phong, irradiance, highlight)
    kernels.combine(geom, prim, u, v, rows, surf.material, table.diffuse, table.specular,
                    np.asarray(scene.ambient, np.float64), irradiance, highlight, plan.specular,
                    background, color)
    if c_r is not None:   # the hits again, with their own c_r
        from .texture_kernels import combine_colored

        combine_colored(geom, rows, surf.material, c_r, table.specular, np.asarray(scene.ambient, np.float64),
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
    return stats.timed("shade", t)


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
        l, _ = incidence(in_frame(prepared, prepared.scene.lights[0]), surf.p[g], np.float64)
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


@functools.lru_cache(maxsize=64)
def directional_rows(direction, color, intensity, dtype):
    """(l, c_l) (1, 3) rows of a directional light, shared by every tile (never written: kept
    writeable only because Numba compiles read-only arrays as another type)."""
    d = np.asarray(direction, np.float64)
    l = (-d / np.linalg.norm(d))[None, :].astype(dtype)
    c = (np.asarray(color, np.float64) * intensity)[None, :].astype(dtype)
    return l, c


def incidence(light: Light, p, dtype):
    """(l, c_l) at points p (M, 3): for a directional light (1, 3) rows for all, otherwise
    (M, 3) (lights.light_incidence); row-major, of ``dtype``."""
    if light.type == "directional":
        return directional_rows(tuple(light.direction), tuple(light.color), light.intensity, np.dtype(dtype))
    l, _, c = light_incidence(light, p)
    return np.ascontiguousarray(l, dtype), np.ascontiguousarray(c, dtype)
