"""The compiled contrast measure of adaptive sampling (pipeline/adaptive.py's
``second_difference``), in a module of its own so that the adaptive module, and a render's
centre pass, load no Numba until a contrast is measured."""

import numpy as np
from numba import njit


@njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def second_difference_rows(image, out, y0, y1):
    """adaptive.second_difference of rows y0 <= y < y1, written to ``out`` (H, W) float32, in one
    pass over the pixels of ``image`` (H, W, 3) float32: second_difference_reference's
    arithmetic in float32, edge pixels repeated at the border."""
    h, w = out.shape
    lo, hi = max(y0 - 1, 0), min(y1 + 1, h)       # the band and the rows bordering it
    v = np.empty((hi - lo, w, 3), np.float32)
    gamma = np.float32(1.0 / 2.2)
    # powf is most of this function (20-25 ns a call here), and most of an image repeats its
    # left neighbour's value (background, flat surfaces under a directional light: 85% of the
    # 200x150 diffuse scene's): the same input gives the same bits, so it is computed once
    last_in = np.zeros(3, np.float32)
    last_out = np.zeros(3, np.float32)      # 0 ** gamma == 0
    for y in range(lo, hi):
        for x in range(w):
            for c in range(3):
                a = image[y, x, c]
                if not a > 0:               # NaN, -Inf and negatives
                    a = np.float32(0)
                elif a > 1:
                    a = np.float32(1)
                if a != last_in[c]:
                    last_in[c] = a
                    last_out[c] = a ** gamma
                v[y - lo, x, c] = last_out[c]
    for y in range(y0, y1):
        ym, yc, yp = max(y - 1, 0) - lo, y - lo, min(y + 1, h - 1) - lo
        # the interior without the border clamps, in a loop LLVM vectorises; the same float32
        # operations in the same order for every pixel, so the same bits
        for x in range(1, w - 1):
            out[y, x] = _contrast(v, ym, yc, yp, x - 1, x, x + 1)
        for x in range(0, w, max(w - 1, 1)):          # the first and last columns
            out[y, x] = _contrast(v, ym, yc, yp, max(x - 1, 0), x, min(x + 1, w - 1))


@njit(inline="always", nogil=True, cache=True, error_model="numpy", boundscheck=False)
def _contrast(v, ym, yc, yp, xm, x, xp):
    """The largest |a + b - 2 c| over the four lines through v[yc, x] and the channels."""
    best = np.float32(0)
    for c in range(3):
        twice = np.float32(2) * v[yc, x, c]
        best = max(best, abs((v[yc, xm, c] + v[yc, xp, c]) - twice))
        best = max(best, abs((v[ym, x, c] + v[yp, x, c]) - twice))
        best = max(best, abs((v[ym, xm, c] + v[yp, xp, c]) - twice))
        best = max(best, abs((v[ym, xp, c] + v[yp, xm, c]) - twice))
    return best


@njit(nogil=True, cache=True, boundscheck=False)
def refining_order(counts, order):
    """(pixels, starts): the pixels of ``order`` (int64) whose ``counts`` (flat int32) exceed 1,
    by count and in ``order``'s order within a count (a stable counting sort: the same as
    np.argsort(kind="stable") of their counts), and ``starts`` (max count + 2,) int64 where
    each count's run begins (count n: pixels[starts[n]:starts[n + 1]]). One pass over
    ``order``, the rest over the refined pixels: the NumPy masks, sort and unique took 2.7 ms
    at 640x480."""
    found = np.empty(order.size, np.int64)
    m, top = 0, 1
    for i in range(order.size):
        p = order[i]
        found[m] = p
        n = counts[p]
        m += n > 1                  # kept only when refined: no branch
        top = max(top, n)
    starts = np.zeros(top + 2, np.int64)
    for i in range(m):
        starts[counts[found[i]] + 1] += 1
    for n in range(1, top + 2):
        starts[n] += starts[n - 1]
    pixels = np.empty(m, np.int64)
    fill = starts[:top + 1].copy()
    for i in range(m):
        p = found[i]
        n = counts[p]
        pixels[fill[n]] = p
        fill[n] += 1
    return pixels, starts
