"""The compiled contrast measure of adaptive sampling (pipeline/adaptive.py's
``second_difference``), in a module of its own so that the adaptive module, and a render's
centre pass, load no Numba until a contrast is measured."""

import numpy as np
from numba import njit


@njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def second_difference_rows(image, out, y0, y1):
    """adaptive.second_difference of rows y0 <= y < y1, written to ``out`` (H, W) float32, from
    ``image`` (H, W, 3) float32: second_difference_reference's arithmetic in float32, edge
    pixels repeated at the border.

    The display-encoded band is kept channel-major with a repeated column at each end, so that
    the contrast is one loop over each row and channel with no border case and unit-stride
    loads, which LLVM vectorises: pixel-major (H, W, 3) values and a clamped border per pixel
    took 9.3 ms against 5.9 on one thread (fastest of 30) on the bunny showcase's 640x480
    centre pass, with the same bits."""
    h, w = out.shape
    lo, hi = max(y0 - 1, 0), min(y1 + 1, h)       # the band and the rows bordering it
    v = np.empty((3, hi - lo, w + 2), np.float32)
    gamma = np.float32(1.0 / 2.2)
    # powf is most of this loop (20-25 ns a call here), and most of an image repeats its left
    # neighbour's value (background, flat surfaces under a directional light: 85% of the
    # 200x150 diffuse scene's, 76% of the bunny's): the same input gives the same bits, so it
    # is computed once, and a pixel equal to its left neighbour costs three comparisons
    last_in = np.zeros(3, np.float32)
    last_out = np.zeros(3, np.float32)      # 0 ** gamma == 0
    for y in range(lo, hi):
        r = y - lo
        for x in range(w):
            a0, a1, a2 = _unit(image[y, x, 0]), _unit(image[y, x, 1]), _unit(image[y, x, 2])
            if a0 != last_in[0] or a1 != last_in[1] or a2 != last_in[2]:
                for c, a in ((0, a0), (1, a1), (2, a2)):
                    if a != last_in[c]:
                        last_in[c] = a
                        last_out[c] = a ** gamma
            v[0, r, x + 1] = last_out[0]
            v[1, r, x + 1] = last_out[1]
            v[2, r, x + 1] = last_out[2]
        for c in range(3):
            v[c, r, 0] = v[c, r, 1]
            v[c, r, w + 1] = v[c, r, w]
    for y in range(y0, y1):
        above, here, below = v[:, max(y - 1, 0) - lo], v[:, y - lo], v[:, min(y + 1, h - 1) - lo]
        row = out[y]
        row[:] = 0
        for c in range(3):
            a, b, p = above[c], here[c], below[c]
            # the same float32 operations in the same order for every pixel: the same bits
            for x in range(w):
                twice = b[x + 1] + b[x + 1]
                m = abs((b[x] + b[x + 2]) - twice)
                m = max(m, abs((a[x + 1] + p[x + 1]) - twice))
                m = max(m, abs((a[x] + p[x + 2]) - twice))
                m = max(m, abs((a[x + 2] + p[x]) - twice))
                row[x] = max(row[x], m)


@njit(inline="always", nogil=True, cache=True, error_model="numpy", boundscheck=False)
def _unit(a):
    """``a`` clamped to [0, 1], NaN to 0."""
    if not a > 0:                   # NaN, -Inf and negatives
        return np.float32(0)
    return min(a, np.float32(1))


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


@njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def corrected_rows(image, counts, out, y0, y1):
    """adaptive.centre_correction of rows y0 <= y < y1: ``out`` (H, W, 3) float32 from
    ``image`` (H, W, 3) float32 and ``counts`` (H, W) int32, in centre_correction_reference's
    float32 operations and order (the same bits). Each row is one loop over its W * 3 values
    with the pixel's count as a select (no branch, unit strides: LLVM vectorises it); the first
    and last pixel of a row repeat themselves as their outer neighbour."""
    h, w = counts.shape
    n = 3 * w
    w24 = np.float32(1.0 / 24.0)
    four = np.float32(4.0)
    flat_in = image.reshape(h, n)
    flat_out = out.reshape(h, n)
    ones = np.empty(n, np.bool_)
    for y in range(y0, y1):
        a, b, p = flat_in[max(y - 1, 0)], flat_in[y], flat_in[min(y + 1, h - 1)]
        o = flat_out[y]
        for x in range(w):
            one = counts[y, x] == 1
            ones[3 * x], ones[3 * x + 1], ones[3 * x + 2] = one, one, one
        for j in range(n):
            v = b[j]
            left = b[j - 3] if j >= 3 else v
            right = b[j + 3] if j < n - 3 else v
            lap = (a[j] + p[j]) + (left + right) - four * v
            o[j] = v + lap * w24 if ones[j] else v


@njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def plan_rows(image, contrast, counts, out, order, y0, y1, i0, i1, threshold, full, exponent,
              root, k_min, k_max, correct):
    """An adaptive render's plan for the rows y0 <= y < y1 of its centre pass ``image`` (H, W, 3)
    float32, in one pass on one thread (adaptive.render_adaptive runs bands of rows on its
    threads): their ``contrast`` (H, W) float32 (second_difference_rows), ``counts`` (H, W)
    int32 (adaptive.sample_counts' rule, grow 0, in its float64 operations), with ``correct``
    their colours in ``out`` (H, W, 3) float32 (corrected_rows), and refining_order of
    ``order[i0:i1]``, which must hold exactly these rows' pixels."""
    second_difference_rows(image, contrast, y0, y1)
    w = counts.shape[1]
    for y in range(y0, y1):
        row, out_counts = contrast[y], counts[y]
        for x in range(w):
            out_counts[x] = 1
        for x in range(w):
            d = np.float64(row[x])
            if d > threshold:
                # round() is np.rint's half-to-even; np.rint on a scalar took 10 ms a frame
                k = min(max(round(root * (d / full) ** exponent), k_min), k_max)
                out_counts[x] = k * k
    if correct:
        corrected_rows(image, counts, out, y0, y1)
    return refining_order(counts.reshape(-1), order[i0:i1])
