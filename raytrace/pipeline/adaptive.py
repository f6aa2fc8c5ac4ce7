"""Adaptive supersampling: samples only in the pixels that need them, graded by contrast.

Direct lighting from point, spot and directional lights has no noise: a pixel's colour varies
across the pixel only where the image is discontinuous (silhouettes, shadow edges) or steep
(highlight rims). So the image is first rendered with one sample at each pixel centre, and each
pixel's contrast ``d`` is measured on it: how far its centre colour is off the line through two
opposite neighbours' (``second_difference``, display-encoded units, 0..1). A pixel with
``d <= config.ADAPTIVE_CONTRAST`` keeps its centre sample, given the second-order term of its
box-filtered average from the neighbours' centre samples (``centre_correction``,
config.ADAPTIVE_CENTRE_CORRECTION); the others are rendered again with k x k stratified samples
(camera.sample_offsets), which replace the centre sample (``sample_counts``)::

    k = round(sqrt(samples) * (d / ADAPTIVE_FULL_CONTRAST) ** ADAPTIVE_EXPONENT),
    min(ADAPTIVE_MIN_SIDE, sqrt(samples)) <= k <= 2 sqrt(samples)

so a pixel with an edge of contrast ``ADAPTIVE_FULL_CONTRAST`` gets about the scene's
``samples``, a stronger edge more (up to 4x), a weaker one fewer: the squared error of a
stratified estimate at an edge falls like d^2 / k^3, and spending rays where they remove the
most of it gives k ~ d^(2/5). At least 3 x 3 (from 9 samples on): on weak contrast 2 x 2
jittered samples are worse than the centre alone. Square counts (9, 16, 25, 36, ...) keep the
strata square, so edges of every direction are sampled alike. Pixels within
``config.ADAPTIVE_GROW`` pixels of a refined one get at least the smallest refined count (0 by
default: measured, the rays are better spent on the strong edges; config.py has the figures,
tools/tune_adaptive.py measures them).

Between the passes, the contrast, the counts, the correction and the refined pixels' order
are one compiled pass per band of rows (contrast_kernel.plan_rows) on the render's threads.

Deterministic: the sample counts are a function of the first-pass image, and each pixel's
samples depend only on the pixel, its count and the seed (a corrected pixel's colour only on
its own and its neighbours' centre samples), so the result is the same for every run, thread
count and tile size.
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np

from .. import config
from ..camera import CameraFrame
from .aov import channel_count
from .fused import FusedCall, fused_reason
from .shade import render_tile
from .tiles import block_order, fused_group_tiles, group_tiles, run_tiles

log = logging.getLogger("raytrace")


def second_difference(image: np.ndarray, workers: int = 1) -> np.ndarray:
    """(H, W) the largest ``|c_prev + c_next - 2 c|`` over the four lines through a pixel
    (horizontal, vertical, both diagonals) and the channels, on display-encoded colours (clamped
    to [0, 1] and raised to 1/2.2, close to sRGB, so dark regions count as the eye sees them).

    It is 0 on a linear gradient, where the centre sample is already the pixel's average, about
    the curvature where the shading bends (the centre sample's error is about 1/24 of it), and
    the full step on both sides of an edge: a straight edge crossing a pixel separates its
    centre from a neighbour's, and never from both neighbours on one line.

    ``workers`` threads take bands of rows (each value depends only on its 3 x 3 neighbourhood:
    the same result for any count).
    """
    image = np.ascontiguousarray(image[..., :3], dtype=np.float32)
    out = np.empty(image.shape[:2], dtype=np.float32)
    h = out.shape[0]
    bands = max(1, min(2 * workers, h // 32)) if workers > 1 else 1
    edges = [h * b // bands for b in range(bands + 1)]
    # imported here: an adaptive render's centre pass (1 spp) needs no Numba
    from .contrast_kernel import second_difference_rows

    run_tiles(lambda band: second_difference_rows(image, out, *band),
              list(zip(edges[:-1], edges[1:], strict=True)), workers)
    return out


def second_difference_reference(image: np.ndarray) -> np.ndarray:
    """second_difference in NumPy: the reference the kernel is tested against."""
    # channel-major float32 planes, edge-padded in place: elementwise maxima over 2-D planes are
    # much faster than reductions over a length-3 last axis, and no temporary is made per line
    h, w = image.shape[:2]
    pad = np.empty((3, h + 2, w + 2), np.float32)
    v = pad[:, 1:-1, 1:-1]
    np.copyto(v, np.moveaxis(np.asarray(image[..., :3], np.float32), 2, 0))
    np.fmax(v, np.float32(0), out=v)                # NaN -> 0, -Inf -> 0
    np.fmin(v, np.float32(1), out=v)                # +Inf -> 1
    np.power(v, np.float32(1.0 / 2.2), out=v)
    pad[:, 0, 1:-1], pad[:, -1, 1:-1] = pad[:, 1, 1:-1], pad[:, -2, 1:-1]
    pad[:, :, 0], pad[:, :, -1] = pad[:, :, 1], pad[:, :, -2]
    twice = v + v
    out = np.zeros((h, w), dtype=np.float32)
    d = np.empty((h, w), dtype=np.float32)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        for c in range(3):
            np.add(pad[c, 1 - dy:1 - dy + h, 1 - dx:1 - dx + w],
                   pad[c, 1 + dy:1 + dy + h, 1 + dx:1 + dx + w], out=d)
            d -= twice[c]
            np.abs(d, out=d)
            np.maximum(out, d, out=out)
    return out


def centre_correction(image: np.ndarray, counts: np.ndarray, workers: int = 1) -> np.ndarray:
    """A new (H, W, C) float32 image: ``image`` (the centre pass, (H, W, C) float32) with each
    pixel of ``counts`` 1 given the second-order term of its box-filtered average, the other
    pixels and channels past the colour unchanged::

        c' = c + (c_left + c_right + c_up + c_down - 4 c) / 24     (linear, per channel)

    For a colour f smooth across the pixel, the average over the unit square around its centre
    is f(centre) + (f_xx + f_yy) / 24 + O(h^4), and the neighbours' centre samples give the
    Laplacian (edge pixels repeated at the border). It only touches pixels kept at one sample,
    whose contrast is at most config.ADAPTIVE_CONTRAST on every line through them; it is at
    least 5/6 c (colours are >= 0). ``workers`` threads take bands of rows (the same bits).
    """
    from .contrast_kernel import corrected_rows

    counts = np.ascontiguousarray(counts, np.int32)
    colour = np.ascontiguousarray(image[..., :3], np.float32)
    fixed = np.empty_like(colour)
    h = colour.shape[0]
    bands = max(1, min(2 * workers, h // 32)) if workers > 1 else 1
    edges = [h * b // bands for b in range(bands + 1)]
    run_tiles(lambda band: corrected_rows(colour, counts, fixed, *band),
              list(zip(edges[:-1], edges[1:], strict=True)), workers)
    if image.shape[2] == 3:
        return fixed
    out = np.array(image, np.float32)       # AOV channels (aov.py) as they are
    out[..., :3] = fixed
    return out


def centre_correction_reference(image: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """centre_correction in NumPy (float32, the same operations in the same order): the
    reference the kernel is tested against."""
    x = np.asarray(image, np.float32)
    c = x[..., :3]
    p = np.pad(c, ((1, 1), (1, 1), (0, 0)), mode="edge")
    lap = (p[:-2, 1:-1] + p[2:, 1:-1]) + (p[1:-1, :-2] + p[1:-1, 2:]) - np.float32(4) * c
    out = x.copy()
    one = np.asarray(counts) == 1
    out[..., :3][one] = (c + lap * np.float32(1.0 / 24.0))[one]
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


def sample_counts(contrast: np.ndarray, samples: int, threshold: float = config.ADAPTIVE_CONTRAST,
                  full: float = config.ADAPTIVE_FULL_CONTRAST, grow: int = config.ADAPTIVE_GROW,
                  exponent: float = config.ADAPTIVE_EXPONENT,
                  min_side: int = config.ADAPTIVE_MIN_SIDE) -> np.ndarray:
    """(H, W) int32 samples per pixel for the pixels' ``contrast`` (second_difference): 1 (the
    centre) at or below ``threshold``, else k * k with k = round(sqrt(samples) (d / full)^exponent)
    between min(min_side, floor(sqrt(samples))) and 2 sqrt(samples); pixels within ``grow``
    pixels of a refined one at least that minimum."""
    d = np.asarray(contrast)
    if samples <= 1:
        return np.ones(d.shape, np.int32)
    root = math.sqrt(samples)
    k_min, k_max = _side_range(root, min_side)
    # compared and raised in float64 (a float64 scalar widens a float32 array), on the refined
    # pixels' flat indices: boolean masks over the whole image took 1.5 ms of 2.9 at 640x480
    flat = d.reshape(-1)
    refined = np.flatnonzero(flat > np.float64(threshold))
    k = np.ones(d.size, np.int32)
    k[refined] = np.clip(np.rint(root * np.power(flat[refined].astype(np.float64) / full,
                                                 exponent)), k_min, k_max)
    k = k.reshape(d.shape)
    if grow > 0 and k_min >= 2:
        mask = np.zeros(d.shape, np.bool_)
        mask.reshape(-1)[refined] = True
        ring = grown(mask, grow) & (k < k_min)
        k[ring] = k_min
    k *= k
    return k


def _side_range(root: float, min_side: int) -> tuple[int, int]:
    """(k_min, k_max): a refined pixel's strata per side for sqrt(samples) = ``root``, between
    min(min_side, floor(root)) and floor(2 root) (+1e-9: a root rounded just below an integer)."""
    return (max(1, min(min_side, int(math.floor(root + 1e-9)))),
            max(1, int(math.floor(2.0 * root + 1e-9))))


def render_adaptive(prepared, frame: CameraFrame, samples: int, options, stats,
                    contrast: float = config.ADAPTIVE_CONTRAST, grow: int = config.ADAPTIVE_GROW,
                    full: float = config.ADAPTIVE_FULL_CONTRAST,
                    correct: bool = config.ADAPTIVE_CENTRE_CORRECTION):
    """(image (H, W, C) float32, samples per pixel (H, W) int32) of an adaptive render.

    ``prepared``, ``options``, ``stats`` as for render.render; ``samples`` is the count a pixel
    with an edge of contrast ``full`` gets (sample_counts; 1 renders the centre pass only);
    ``correct``: the pixels kept at one sample get centre_correction.
    """
    width, height = frame.width, frame.height
    workers = options.threads or os.cpu_count() or 1
    # the centre pass in 4 x 4 blocks, so that a packet of 16 rays holds neighbouring pixels
    # (rows of 16 pixels cost the first pass 1.5-1.8x the time); each pixel's colour is the same
    # in any order
    order = block_order(width, height)
    flat = np.empty((width * height, channel_count(prepared.scene)), np.float32)
    render_groups(prepared, frame, [(order, 1)], options, stats, flat)
    image = flat.reshape(height, width, -1)            # colour, then any AOV channels (aov.py)
    if samples <= 1:                  # the centre pass is all there is: no contrast to measure
        return image, np.ones((height, width), np.int32)
    if grow > 0 or image.shape[2] != 3:
        counts = sample_counts(second_difference(image[..., :3], workers), samples, contrast,
                               full, grow)
        if correct:                   # the refined pixels' rows are written over below
            image = centre_correction(image, counts, workers)
            flat = image.reshape(width * height, -1)
        # the refined pixels by count, then in 4 x 4 blocks: the pixels a packet or a tile
        # holds are neighbours on an edge (in index order, the pixels after one on a row are
        # often on the far side of the object)
        from .contrast_kernel import refining_order

        runs = [refining_order(counts.reshape(-1), order)]
    else:                             # the same in one compiled pass per band of rows
        image, counts, runs = _plan(image, order, samples, contrast, full, correct, workers)
        flat = image.reshape(width * height, -1)
    groups = _count_groups(runs)
    if groups:                        # their colours replace the centre samples
        render_groups(prepared, frame, groups, options, stats, flat)
    return image, counts


def _plan(image, order, samples, threshold, full, correct, workers):
    """(image, counts, runs) of contrast_kernel.plan_rows over bands of whole 4-row blocks on
    ``workers`` threads: the centre pass ``image`` (H, W, 3) float32 corrected (or as it is),
    the counts (sample_counts' with grow 0) and each band's (pixels, starts) of refining_order
    over its slice of ``order`` (block_order), the bands top to bottom: concatenated, the same
    order as one refining_order over the frame."""
    from .contrast_kernel import plan_rows

    h, w = image.shape[:2]
    root = math.sqrt(samples)
    k_min, k_max = _side_range(root, config.ADAPTIVE_MIN_SIDE)
    contrast = np.empty((h, w), np.float32)
    counts = np.empty((h, w), np.int32)
    out = np.empty_like(image) if correct else image
    blocks = -(-h // 4)
    n = max(1, min(2 * workers, blocks // 8)) if workers > 1 else 1
    edges = [min(h, 4 * (blocks * b // n)) for b in range(n + 1)]

    def band(rows):
        y0, y1 = rows
        return plan_rows(image, contrast, counts, out, order, y0, y1, y0 * w, y1 * w,
                         float(threshold), float(full), float(config.ADAPTIVE_EXPONENT), root,
                         k_min, k_max, bool(correct))

    runs = run_tiles(band, list(zip(edges[:-1], edges[1:], strict=True)), workers)
    return out, counts, runs


def _count_groups(runs):
    """[(pixels, count)] of every count with refined pixels, from refining_order's (pixels,
    starts) of consecutive slices of the frame's order."""
    top = max(len(starts) for _, starts in runs) - 1
    groups = []
    for n in range(2, top):
        parts = [pixels[starts[n]:starts[n + 1]] for pixels, starts in runs
                 if n + 1 < len(starts) and starts[n + 1] > starts[n]]
        if parts:
            groups.append((parts[0] if len(parts) == 1 else np.concatenate(parts), n))
    return groups


def render_groups(prepared, frame, groups, options, stats, image):
    """Render each (pixels (int64 flat indices), samples) group into its rows of ``image``
    (W*H, C) float32 (the compiled tiles write them in place), all the groups' tiles on one
    thread pool (a pool per group would leave a core idle at the end of each). Each pixel's
    colour is that of a uniform render at its group's count (tools/tune_adaptive.py renders
    only the pixels it needs at counts above 64 so)."""
    workers = options.threads or os.cpu_count() or 1
    fused = fused_reason(prepared, options) is None
    sizes = [(len(pixels), samples) for pixels, samples in groups]
    tiles = (fused_group_tiles(sizes, workers) if fused
             else group_tiles(sizes, options.tile_rays, workers))
    # the compiled path: one FusedCall per sample count (its arguments and kernel are made once)
    calls = {samples: FusedCall(prepared, frame, samples, options)
             for _, samples in groups} if fused else {}

    def run(tile):
        g, start, end, samples = tile
        pixels = np.ascontiguousarray(groups[g][0][start:end], np.int64)
        # both replace any non-finite value by 0 (no NaN or Inf reaches an image)
        if fused:
            calls[samples].tile(pixels, pixels, image)
            return None
        tile_stats = type(stats)()
        image[pixels] = render_tile(prepared, frame, pixels, samples, options, tile_stats)
        return tile_stats

    for r in run_tiles(run, tiles, workers):
        if r is not None:
            stats.add(r)
    for call in calls.values():
        call.collect(stats)
