"""Adaptive supersampling: many samples only in the pixels that need them.

Direct lighting from point, spot and directional lights has no noise: a pixel's colour varies
across the pixel only where the image is discontinuous (silhouettes, shadow edges) or steep
(highlight rims). So the image is first rendered with one sample at each pixel centre; a pixel
whose centre colour is off the line through two opposite neighbours' by more than
``config.ADAPTIVE_CONTRAST`` (``second_difference``, in display-encoded units), and every pixel
within ``config.ADAPTIVE_GROW`` pixels of one, is rendered again with the scene's full
``samples`` stratified samples (camera.sample_offsets), which replace its centre sample.
Smooth gradients keep their one sample (there the centre is the pixel's average to second
order); every pixel a straight edge crosses is refined unless the edge's two sides look alike
(and then it costs little error); growing the set catches most sub-pixel detail next to what
was found (features thinner than a pixel that fall between centres far from anything else are
missed).

Deterministic: the refined set is a function of the first-pass image, and each pixel's
samples depend only on the pixel and the seed, so the result is the same for every run,
thread count and tile size.
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import config
from .camera import CameraFrame

log = logging.getLogger("raytrace")


def second_difference(image: np.ndarray) -> np.ndarray:
    """(H, W) the largest ``|c_prev + c_next - 2 c|`` over the four lines through a pixel
    (horizontal, vertical, both diagonals) and the channels, on display-encoded colours (clamped
    to [0, 1] and raised to 1/2.2, close to sRGB, so dark regions count as the eye sees them).

    It is 0 on a linear gradient, where the centre sample is already the pixel's average, about
    the curvature where the shading bends (the centre sample's error is about 1/24 of it), and
    the full step on both sides of an edge: a straight edge crossing a pixel separates its
    centre from a neighbour's, and never from both neighbours on one line.
    """
    # channel-major float32 planes: elementwise maxima over 2-D planes are much faster than
    # reductions over a length-3 last axis
    planes = np.clip(np.nan_to_num(np.moveaxis(np.asarray(image, np.float32), 2, 0), nan=0.0), 0.0, 1.0)
    v = np.power(planes, np.float32(1.0 / 2.2))
    pad = np.pad(v, ((0, 0), (1, 1), (1, 1)), mode="edge")
    h, w = image.shape[:2]
    out = np.zeros((h, w), dtype=np.float32)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        d = pad[:, 1 - dy:1 - dy + h, 1 - dx:1 - dx + w] + pad[:, 1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        d -= 2.0 * v
        np.abs(d, out=d)
        for c in d:
            np.maximum(out, c, out=out)
    return out


def grown(mask: np.ndarray, pixels: int) -> np.ndarray:
    """(H, W) bool: ``mask`` and every pixel within ``pixels`` (Chebyshev distance) of it."""
    out = mask.copy()
    for _ in range(pixels):
        pad = np.pad(out, 1)
        h, w = out.shape
        for dy in range(3):
            for dx in range(3):
                out |= pad[dy:dy + h, dx:dx + w]
    return out


def render_adaptive(prepared, frame: CameraFrame, samples: int, options, stats,
                    contrast: float = config.ADAPTIVE_CONTRAST, grow: int = config.ADAPTIVE_GROW):
    """(image (H, W, 3) float32, samples per pixel (H, W) int32) of an adaptive render.

    ``prepared``, ``options``, ``stats`` as for render.render; ``samples`` is the count a
    refined pixel gets (1 renders the centre pass only).
    """
    from .render import render_tile

    width, height = frame.width, frame.height
    everything = np.arange(width * height)
    first = _render_pixels(render_tile, prepared, frame, everything, 1, options, stats)
    image = first.reshape(height, width, -1)           # colour, then any AOV channels (aov.py)
    counts = np.ones((height, width), dtype=np.int32)
    if samples <= 1:
        return image, counts
    refine = np.flatnonzero(grown(second_difference(image[..., :3]) > contrast, grow))
    if len(refine):
        flat = image.reshape(width * height, -1)
        flat[refine] = _render_pixels(render_tile, prepared, frame, refine, samples, options, stats)
        counts.reshape(-1)[refine] = samples
    return image, counts


def _render_pixels(render_tile, prepared, frame, pixels, samples, options, stats):
    """Colours (P, 3) float32 of ``pixels`` with ``samples`` each, in tiles on a thread pool."""
    per_tile = max(1, options.tile_rays // samples)
    tiles = [pixels[s:s + per_tile] for s in range(0, len(pixels), per_tile)]
    from .aov import channel_count

    out = np.empty((len(pixels), channel_count(prepared.scene)), dtype=np.float32)

    def run(i):
        tile_stats = type(stats)()
        color = render_tile(prepared, frame, tiles[i], samples, options, tile_stats)
        bad = ~np.isfinite(color)
        if bad.any():  # a last guard: no NaN or Inf ever reaches an image
            log.warning("replaced %d non-finite pixel values with 0 (please report this scene)",
                        int(bad.sum()))
            color = np.where(bad, np.float32(0), color)
        out[i * per_tile:i * per_tile + len(tiles[i])] = color
        return tile_stats

    workers = options.threads or os.cpu_count() or 1
    if workers == 1 or len(tiles) == 1:
        results = [run(i) for i in range(len(tiles))]
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(run, range(len(tiles))))
    for r in results:
        stats.add(r)
    return out
