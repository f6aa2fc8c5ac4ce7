"""The render pipeline, top to bottom:

    scene -> geometry (meshes, normals) -> Embree scene          once per scene  (Prepared)
    tile of pixels -> camera rays -> hits -> surface -> shadow rays -> shade -> film

Tiles are bands of whole pixels (all of a pixel's samples in one tile) that run the whole
pipeline on a thread pool; Embree and the large NumPy operations release the GIL. Each pixel's
samples depend only on the pixel (camera.sample_offsets), so the image is the same for any
thread count or tile size. A render plan, made once per scene, skips every stage the scene does
not use.
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from . import config
from .accel import Accelerator, Hits
from .camera import CameraFrame, sample_offsets
from .geometry import build_meshes
from .lights import light_incidence
from .scene import Material, Scene
from .shading import blinn_phong, combine, dot, lambert, phong
from .surface import PackedGeometry, shadow_origins, surface_interaction

log = logging.getLogger("raytrace")


@dataclass(frozen=True)
class RenderPlan:
    """What a scene needs, decided once: every stage not listed costs nothing."""

    shadow_lights: tuple[int, ...]     # lights that cast shadow rays
    specular: bool                     # any material with a highlight
    two_sided: bool                    # any two-sided material
    smooth: bool                       # any object with interpolated normals
    lit: bool                          # any light at all (else: ambient only)

    def describe(self) -> str:
        return (f"lights with shadow rays: {list(self.shadow_lights) or 'none'}; "
                f"highlights: {'yes' if self.specular else 'skipped'}; "
                f"two-sided lights: {'yes' if self.two_sided else 'skipped'}; "
                f"normal interpolation: {'yes' if self.smooth else 'skipped (all flat)'}; "
                f"direct lighting: {'yes' if self.lit else 'skipped (ambient only)'}")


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


@dataclass
class RenderStats:
    """Rays cast of each kind and seconds spent per stage (summed over threads)."""

    rays: dict = field(default_factory=lambda: {"primary": 0, "shadow": 0})
    seconds: dict = field(default_factory=dict)

    def add(self, other: "RenderStats"):
        for k, n in other.rays.items():
            self.rays[k] = self.rays.get(k, 0) + n
        for k, s in other.seconds.items():
            self.seconds[k] = self.seconds.get(k, 0.0) + s

    def timed(self, stage: str, start: float) -> float:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - start
        return now


@dataclass(frozen=True)
class RenderOptions:
    threads: int | None = None          # None: every core
    terminator_fix: bool = True         # Hanika's shadow-terminator offset on smooth meshes
    dtype: type = np.float32            # shading precision (positions are always float64)
    tile_rays: int = config.TILE_RAYS


def prepare(scene: Scene) -> Prepared:
    """Build the scene's geometry, normals and Embree scene, and its render plan."""
    t0 = time.perf_counter()
    meshes = build_meshes(scene)
    t1 = time.perf_counter()
    default = Material()
    names = [""] + list(scene.materials)
    materials = tuple([default] + list(scene.materials.values()))
    index = {n: i for i, n in enumerate(names)}
    geometry = PackedGeometry.from_meshes(meshes, index)
    accel = Accelerator(meshes)
    t2 = time.perf_counter()
    used = {materials[i] for i in set(geometry.material.tolist())}
    plan = RenderPlan(
        shadow_lights=tuple(i for i, light in enumerate(scene.lights) if light.shadows),
        specular=bool(scene.lights) and any(m.has_specular for m in used),
        two_sided=bool(scene.lights) and any(m.two_sided for m in used),
        smooth=bool(geometry.smooth.any()),
        lit=bool(scene.lights),
    )
    return Prepared(scene, geometry, accel, materials, plan,
                    {"geometry": t1 - t0, "embree": t2 - t1})


def render(scene: Scene, threads: int | None = None, options: RenderOptions | None = None,
           prepared: Prepared | None = None, stats: RenderStats | None = None) -> np.ndarray:
    """Render ``scene`` to an (H, W, 3) float32 linear-RGB image (unclamped)."""
    options = options or RenderOptions(threads=threads)
    if threads is not None:
        options = RenderOptions(threads, options.terminator_fix, options.dtype, options.tile_rays)
    prepared = prepared if prepared is not None else prepare(scene)
    if prepared.scene is not scene:
        # same geometry, new view/image settings (turntables, CLI overrides)
        prepared = Prepared(scene, prepared.geometry, prepared.accel, prepared.materials,
                            prepared.plan, prepared.setup_seconds)
    width, height, samples = scene.image.width, scene.image.height, scene.image.samples
    frame = CameraFrame.from_camera(scene.camera, width, height)
    n_pixels = width * height
    per_tile = max(1, options.tile_rays // samples)
    tiles = [(s, min(s + per_tile, n_pixels)) for s in range(0, n_pixels, per_tile)]
    image = np.empty((n_pixels, 3), dtype=np.float32)
    total = stats if stats is not None else RenderStats()

    def run(tile):
        start, end = tile
        tile_stats = RenderStats()
        image[start:end] = render_tile(prepared, frame, np.arange(start, end), samples, options, tile_stats)
        return tile_stats

    workers = options.threads or os.cpu_count() or 1
    if workers == 1 or len(tiles) == 1:
        results = [run(t) for t in tiles]
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(run, tiles))
    for r in results:
        total.add(r)
    bad = ~np.isfinite(image)
    if bad.any():  # a last guard: no NaN or Inf ever reaches an image
        log.warning("replaced %d non-finite pixel values with 0 (please report this scene)", int(bad.sum()))
        image[bad] = 0.0
    return image.reshape(height, width, 3)


def render_tile(prepared: Prepared, frame: CameraFrame, pixels: np.ndarray, samples: int,
                options: RenderOptions, stats: RenderStats) -> np.ndarray:
    """Colours (P, 3) float32 of the pixels ``pixels`` (flattened indices), box-filtered."""
    t = time.perf_counter()
    offsets = sample_offsets(pixels, samples).reshape(-1, 2)
    ray_pixel = np.repeat(pixels, samples)
    directions = frame.directions(ray_pixel, offsets)
    origins = np.broadcast_to(frame.origin, directions.shape)
    t = stats.timed("rays", t)

    hits = prepared.accel.intersect(origins, directions)
    stats.rays["primary"] += len(directions)
    t = stats.timed("intersect", t)

    color = shade_rays(prepared, hits, directions, options, stats, t)
    t = time.perf_counter()
    out = color.reshape(len(pixels), samples, 3).mean(axis=1) if samples > 1 else color
    stats.timed("film", t)
    return out


def shade_rays(prepared: Prepared, hits, directions, options: RenderOptions, stats: RenderStats, t):
    """Colour (N, 3) of each ray: the background for misses, the shading model for hits."""
    scene, plan = prepared.scene, prepared.plan
    dt = options.dtype
    color = np.empty((len(directions), 3), dtype=dt)
    color[:] = scene.image.background
    hit = np.nonzero(hits.geom >= 0)[0]
    if len(hit) == 0:
        return color
    h = Hits(hits.geom[hit], hits.prim[hit], hits.u[hit], hits.v[hit], hits.t[hit])
    surf = surface_interaction(prepared.geometry, h, directions[hit], options.terminator_fix, dt)
    t = stats.timed("surface", t)

    mats = prepared.materials
    c_r = np.asarray([m.diffuse for m in mats], dtype=dt)[surf.material]
    ambient = np.asarray(scene.ambient, dtype=dt)
    irradiance = np.zeros((len(hit), 3), dtype=dt)
    highlight = np.zeros((len(hit), 3), dtype=dt) if plan.specular else None
    if plan.specular:
        exponent = np.asarray([m.exponent for m in mats], dtype=dt)[surf.material]
        is_phong = np.asarray([m.highlight == "phong" for m in mats])[surf.material]
    two_sided_idx = (np.nonzero(np.asarray([m.two_sided for m in mats])[surf.material])[0]
                     if plan.two_sided else None)

    for k, light in enumerate(scene.lights):
        passes = [(False, None)]
        if two_sided_idx is not None and len(two_sided_idx):
            passes.append((True, two_sided_idx))
        for mirrored, idx in passes:
            sl = slice(None) if idx is None else idx
            p = surf.p[sl]
            l, dist, c_l = light_incidence(light, p, mirrored)
            l = l.astype(dt)
            n = surf.ns[sl]
            ndl = dot(n, l)
            lit = np.nonzero(ndl > 0)[0]
            t = stats.timed("shade", t)
            if len(lit) == 0:
                continue
            if k in plan.shadow_lights:
                li = lit if idx is None else idx[lit]
                origins = shadow_origins(surf, l[lit].astype(np.float64), li)
                max_d = None
                if light.type != "directional":
                    max_d = np.linalg.norm(np.asarray(light.position) - origins, axis=1) * config.SHADOW_DISTANCE_SHRINK
                blocked = prepared.accel.occluded(origins, l[lit], max_d)
                stats.rays["shadow"] += len(lit)
                lit = lit[~blocked]
                t = stats.timed("shadow", t)
            if len(lit) == 0:
                continue
            target = lit if idx is None else idx[lit]
            c = np.asarray(c_l[lit], dtype=dt)
            irradiance[target] += c * lambert(ndl[lit])[:, None]
            if plan.specular:
                s = np.empty(len(lit), dtype=dt)
                ph = is_phong[target]
                e, nl, ll, pp = surf.e[target], n[lit], l[lit], exponent[target]
                if (~ph).any():
                    s[~ph] = blinn_phong(nl[~ph], e[~ph], ll[~ph], pp[~ph])
                if ph.any():
                    s[ph] = phong(nl[ph], e[ph], ll[ph], pp[ph])
                highlight[target] += c * s[:, None]
            t = stats.timed("shade", t)

    if plan.specular:
        c_p = np.asarray([m.specular for m in mats], dtype=dt)[surf.material]
        color[hit] = combine(c_r, ambient, irradiance, c_p, highlight)
    else:
        color[hit] = c_r * (ambient + irradiance)
    stats.timed("shade", t)
    return color
