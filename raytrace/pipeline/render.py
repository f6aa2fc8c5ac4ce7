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

import os

import numpy as np

from ..camera import CameraFrame
from ..scene.model import Scene
from .aov import channel_count
from .fused import FusedCall, fused_reason, pipeline_description
from .options import RenderOptions, RenderStats
from .prepare import Prepared, prepare
from .shade import render_tile
from .tiles import block_order, fused_pixels_per_tile, pixels_per_tile, run_tiles
from .warmup import announce_compilation


@announce_compilation   # one line on stderr when the kernels compile (first run on a machine)
def render(scene: Scene, threads: int | None = None, options: RenderOptions | None = None,
           prepared: Prepared | None = None, stats: RenderStats | None = None) -> np.ndarray:
    """Render ``scene`` to an (H, W, 3) float32 linear-RGB image (unclamped); with AOVs or
    alpha in ``scene.image``, to (H, W, C): the channels ``aov.layout_of(scene).names``."""
    options = options or RenderOptions(threads=threads)
    if threads is not None:
        options = RenderOptions(threads, options.terminator_fix, options.dtype, options.tile_rays)
    prepared = prepared if prepared is not None else prepare(scene)
    prepared = prepared.for_scene(scene)   # same geometry, new view/image settings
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
        from .adaptive import render_adaptive
        return render_adaptive(prepared, frame, samples, options, total)[0]

    if fused_reason(prepared, options) is None:
        # one compiled call per tile (tile_kernel.py), pixels in 4x4 blocks so a packet's rays are
        # neighbours; each tile writes its pixels straight into the image
        order = block_order(width, height)
        per_tile = fused_pixels_per_tile(n_pixels, samples, workers)
        call = FusedCall(prepared, frame, samples, options)

        def run_fused(tile):
            pixels = order[tile[0]:tile[1]]
            call.tile(pixels, pixels, image)

        run_tiles(run_fused,
                  [(s, min(s + per_tile, n_pixels)) for s in range(0, n_pixels, per_tile)], workers)
        call.collect(total)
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
