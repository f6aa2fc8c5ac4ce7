"""Tile scheduling, the one owner of it: how many pixels a tile holds, the thread pool the tiles
run on, their pixel order, and the last guard that no NaN or Inf reaches an image.

Tiles are runs of whole pixels (all of a pixel's samples in one tile) that go through the whole
pipeline on one thread; Embree and the compiled kernels release the GIL, and working memory is
bounded by the tile, not the image. Each pixel's samples depend only on the pixel
(camera.sample_offsets), so the image is the same for any thread count or tile size.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import os
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

from .. import config

log = logging.getLogger("raytrace")


_POOLS: dict = {}


def run_tiles(fn, tiles, workers: int):
    """``fn(tile)`` for every tile, the results in the tiles' order, on ``workers`` threads:
    the calling thread and ``workers - 1`` of a persistent pool (made once per process and
    count: no start-up per render), each taking the next tile not yet started. The caller
    works rather than waits: handing every tile to the pool cost a 200x150 frame 0.3 ms before
    its first tile started (the pool threads waking) and 0.2 ms after its last."""
    n = len(tiles)
    if workers == 1 or n <= 1:
        return [fn(t) for t in tiles]
    key = (os.getpid(), workers - 1)   # a forked child has none of its parent's threads
    pool = _POOLS.get(key)
    if pool is None:
        pool = _POOLS[key] = ThreadPoolExecutor(max_workers=workers - 1,
                                                thread_name_prefix="raytrace")
    results = [None] * n
    taken = itertools.count()          # next() on it is atomic: each tile is taken once
    failed: list = []                  # (tile, exception): the first stops the others

    def drain():
        while not failed:
            i = next(taken)
            if i >= n:
                return
            try:
                results[i] = fn(tiles[i])
            except BaseException as exc:   # noqa: BLE001 (raised again below, by the caller)
                failed.append((i, exc))
                return

    helpers = [pool.submit(drain) for _ in range(min(workers - 1, n - 1))]
    # on Ctrl-C or an error, the tiles not yet started are dropped and the running ones
    # waited for: they read the scene, which must outlive them
    try:
        drain()
    except BaseException:
        failed.append((-1, None))
        raise
    finally:
        wait(helpers)
    errors = sorted((i, exc) for i, exc in failed if exc is not None)
    if errors:
        raise errors[0][1]
    return results


@functools.lru_cache(maxsize=8)
def block_order(width: int, height: int, block: int = 4) -> np.ndarray:
    """(W*H,) int64 pixel indices in ``block`` x ``block`` blocks (blocks row by row, pixels
    row by row inside a block; partial blocks at the right and bottom edges): a packet of 16
    rays at 1 spp is then a 4x4 block of neighbouring pixels. Shared: never written.

    The order of the keys (y // block, x // block, y % block, x % block), made without a sort:
    y * width + x over a (block row, block column, row in block, column in block) grid, one
    broadcast sum (a lexsort took 0.05-0.2 s of a 640x480 render's start-up; padding, a
    transpose and a copy 10-20 ms of a fresh process's page faults), partial blocks' pixels
    outside the image dropped."""
    bw, bh = -(-width // block), -(-height // block)
    y = np.arange(bh * block, dtype=np.int64).reshape(bh, 1, block, 1)
    x = np.arange(bw * block, dtype=np.int64).reshape(1, bw, 1, block)
    # writeable (never written): a read-only array would compile the tile kernel a second time
    order = (y * width + x).reshape(-1)
    if width % block or height % block:
        order = order[((y < height) & (x < width)).reshape(-1)]
    return order


def pixels_per_tile(n_pixels: int, samples: int, tile_rays: int, workers: int) -> int:
    """Pixels per tile: ``tile_rays`` rays' worth, fewer on small images so that each of the
    ``workers`` threads gets config.TILES_PER_THREAD tiles, never under config.MIN_TILE_RAYS."""
    per_tile = max(1, tile_rays // samples)
    if workers > 1:
        balanced = -(-n_pixels // (workers * config.TILES_PER_THREAD))
        per_tile = min(per_tile, max(balanced, -(-config.MIN_TILE_RAYS // samples)))
    return max(1, per_tile)


def fused_pixels_per_tile(n_pixels: int, samples: int, workers: int) -> int:
    """Pixels per tile on the compiled path: config.FUSED_TILE_RAYS rays' worth, in whole
    4x4 blocks; fewer on small images so each thread gets config.FUSED_TILES_PER_THREAD."""
    per_tile = max(1, config.FUSED_TILE_RAYS // samples)
    if workers > 1:
        per_tile = min(per_tile, -(-n_pixels // (workers * config.FUSED_TILES_PER_THREAD)))
    return max(16, -(-per_tile // 16) * 16)


def group_tiles(groups, tile_rays: int, workers: int, *, per_thread: int | None = None,
                min_rays: int | None = None, packet: int = 1) -> list[tuple[int, int, int, int]]:
    """Tiles (group, start, end, samples) over groups of (pixel count, samples per pixel) (the
    passes of an adaptive render), the largest first so the last ones to finish are short. Rays
    per tile as pixels_per_tile cuts a whole image: at least ``per_thread`` tiles per thread
    over all groups (default config.TILES_PER_THREAD), none under ``min_rays`` (default
    config.MIN_TILE_RAYS) unless its group is smaller. ``packet`` > 1: each tile a whole
    number of packets of that many rays where the group's sample count allows.

    With more than one worker the last tiles shrink (guided scheduling): no tile holds more
    than 1 / (2 workers) of the rays left after it is cut, so the threads finish within about
    a ``min_rays`` tile of each other rather than a whole tile (16,384 of an adaptive render's
    edge rays, about 10 ms here, against 1,024)."""
    per_thread = config.TILES_PER_THREAD if per_thread is None else per_thread
    min_rays = config.MIN_TILE_RAYS if min_rays is None else min_rays
    rays = sum(n * samples for n, samples in groups)
    if workers > 1:
        tile_rays = min(tile_rays, max(-(-rays // (workers * per_thread)), min_rays))
    left = rays
    tiles = []
    for g, (n, samples) in enumerate(groups):
        step = packet // math.gcd(packet, samples) if packet > 1 else 1  # pixels per packets
        s = 0
        while s < n:
            want = tile_rays
            if workers > 1:
                want = min(want, max(min_rays, -(-left // (2 * workers))))
            per_tile = (-(-max(1, -(-want // samples)) // step) * step if packet > 1
                        else max(1, want // samples))
            e = min(s + per_tile, n)
            tiles.append((g, s, e, samples))
            left -= (e - s) * samples
            s = e
    tiles.sort(key=lambda t: -(t[2] - t[1]) * t[3])
    return tiles


def fused_group_tiles(groups, workers: int) -> list[tuple[int, int, int, int]]:
    """group_tiles for the compiled path: config.FUSED_TILE_RAYS rays per tile,
    config.FUSED_TILES_PER_THREAD per thread, none under config.FUSED_MIN_TILE_RAYS, in whole
    packets. An adaptive render's refining pass is a few thousand rays on the edges, the
    dearest rays of the image: group_tiles' 4,096-ray minimum left it one tile, on one thread."""
    return group_tiles(groups, config.FUSED_TILE_RAYS, workers,
                       per_thread=config.FUSED_TILES_PER_THREAD,
                       min_rays=config.FUSED_MIN_TILE_RAYS, packet=config.EMBREE_PACKET)


def report_non_finite(count: int) -> None:
    """Say on stderr that ``count`` non-finite pixel values were replaced by 0 (none: silent)."""
    if count:
        log.warning("replaced %d non-finite pixel values with 0 (please report this scene)", count)


def guard_finite(out: np.ndarray) -> np.ndarray:
    """``out`` with every NaN or Inf replaced by 0, reported (report_non_finite): the last
    guard, so that no NaN or Inf ever reaches an image (tile_kernel.py does the same)."""
    bad = ~np.isfinite(out)
    if bad.any():
        report_non_finite(int(bad.sum()))
        out = np.where(bad, np.float32(0), out)
    return out
