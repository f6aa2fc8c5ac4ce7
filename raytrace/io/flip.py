"""NVIDIA's FLIP for LDR images, in NumPy: a per-pixel perceptual difference in [0, 1].

Andersson, Nilsson, Akenine-Möller, Oskarsson, Åström and Fairchild, "FLIP: A Difference
Evaluator for Alternating Images", Proc. ACM Comput. Graph. Interact. Tech. 3(2), 2020, with
the separable filters of NVIDIA's reference code (github.com/NVlabs/flip, ``flip-evaluator``;
its ``misc/separatedConvolutions.pdf``), which tests/test_flip.py checks this against.

Inputs: two (H, W, 3) images of display values (sRGB-encoded, clamped to [0, 1]), or of linear
values in [0, 1] (``linear=True``); the observer sees ``ppd`` pixels per degree of visual angle
(``config.FLIP_PPD``: a 0.7 m wide 4K screen from 0.7 m, the reference's default). Output: the
(H, W) float32 error map. Every step works in float32, as the reference does.

Colour pipeline, per image:
  1. linear RGB -> XYZ (D65) -> YCxCz: Y = 116 y/y_n - 16, Cx = 500 (x/x_n - y/y_n),
     Cz = 200 (y/y_n - z/z_n), an opponent space in which the eye's contrast sensitivity is
     separable by channel;
  2. each channel filtered with its contrast-sensitivity function, a sum of Gaussians
     S(x) = sum_i a_i sqrt(pi / b_i) exp(-pi^2 |x|^2 / b_i) (x in degrees; achromatic
     a = 1, b = 0.0047; red-green a = 1, b = 0.0053; blue-yellow a = (34.1, 13.5),
     b = (0.04, 0.025)), normalised to sum 1, radius ceil(3 sqrt(b_max / (2 pi^2)) ppd) pixels,
     edges replicated; one Gaussian is separable, the blue-yellow sum is two separable passes;
  3. back to linear RGB, clamped to [0, 1], -> CIELab, Hunt-adjusted: a' = 0.01 L a,
     b' = 0.01 L b.
Colour difference: HyAB, dE = |L1 - L2| + ||(a'1, b'1) - (a'2, b'2)||, then dE^0.7, mapped to
[0, 1] so that p_c c_max goes to p_t (p_c = 0.4, p_t = 0.95; c_max = the HyAB^0.7 of pure green
against pure blue): dEc = p_t dE / (p_c c_max) below, p_t + (1 - p_t)(dE - p_c c_max) /
(c_max - p_c c_max) above.
Feature pipeline, on the unfiltered Y / 116 + 16 / 116 in [0, 1]: edges (first derivative of a
Gaussian, sigma = 0.5 * 0.082 deg, positive and negative weights each normalised to +-1) and
points (second derivative), both axes; dEf = (max(| |edge1| - |edge2| |, | |point1| - |point2|
|) / sqrt 2)^0.5. FLIP = dEc^(1 - dEf).

The separable 1-D passes are matrix products with banded (Toeplitz) blocks, each small enough
that OpenBLAS runs it on the calling thread: each filter's pass down (on the band's rows and
the pad rows above and below it), then across (on the band's rows only). The images go through
in bands of rows, taken by a second thread from the top and the caller's from the bottom; each
thread keeps the input rows its next band shares with its last. A band whose input rows (its
own and the pad rows either side: the filters' reach) are the same in both images is exactly 0
without filtering (every later step is the same function of the same values for both).
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import as_strided

from .. import config
from . import srgb
from .parallel import Background

# the reference's constants (paper, section 4)
QC, PC, PT = 0.7, 0.4, 0.95          # colour: exponent, c_max share, its target
QF = 0.5                             # feature exponent
FEATURE_WIDTH = 0.082                # degrees: peak to trough of the edge detector (2 sigma)
# contrast-sensitivity functions (a, b) per YCxCz channel; a second Gaussian only for Cz
CSF_Y = ((1.0, 0.0047),)
CSF_CX = ((1.0, 0.0053),)
CSF_CZ = ((34.1, 0.04), (13.5, 0.025))
# the reference's radius takes the largest b of its table, whose unused slots are 1e-5
_B_MAX = 0.04

# D65 white and the sRGB (linear) -> XYZ matrix of the reference (image-engineering.de)
WHITE = np.array([0.950428545, 1.0, 1.088900371])
RGB_TO_XYZ = np.array([[10135552 / 24577794, 8788810 / 24577794, 4435075 / 24577794],
                       [2613072 / 12288897, 8788810 / 12288897, 887015 / 12288897],
                       [1425312 / 73733382, 8788810 / 73733382, 70074185 / 73733382]])
XYZ_TO_RGB = np.array([[3.241003275, -1.537398934, -0.498615861],
                       [-0.969224334, 1.875930071, 0.041554224],
                       [0.055639423, -0.204011202, 1.057148933]])
# (Y, Cx, Cz) = OPP (x, y, z) / white - (16, 0, 0): the same rows make CIELab from f(x, y, z)
_OPP = np.array([[0.0, 116.0, 0.0], [500.0, -500.0, 0.0], [0.0, 200.0, -200.0]])

# OpenBLAS runs a product of m x k by k x n on the calling thread when m n k < 2 * 65536 * 4
# (one thread per 65536 * 4, its GEMM_MULTITHREAD_THRESHOLD); larger, it wakes its threads,
# which on a busy 2-core machine cost 100x the product (6.4 ms instead of 0.06 ms measured
# here). The passes below are cut into products under that size; the bands run on two threads.
_GEMM_SERIAL = 2 * 65536 * 4 - 1
_BLOCK = 16                          # output rows or columns per banded block (fastest here)
# Weights below this share of a kernel's peak change no float32 sum of its terms (the
# reference adds them, to no effect): the passes leave them out.
_NEGLIGIBLE = 2.0 ** -32
_DELTA = 6.0 / 29.0                  # CIELab's f(t): t^(1/3) above DELTA^3, linear below
# Output rows per band. The images are filtered a band at a time, so that the buffers are a
# few megabytes, reused (they stay in cache, and few pages are new: on a fresh process each
# new megabyte costs ~1 ms here, ~40 ms for whole-image buffers at 640x480), for 2 x 10 rows
# of the first passes done twice.
_BAND = 64
_FILL_ROWS = 16                      # input rows read and converted at a time


def flip(reference: np.ndarray, test: np.ndarray, ppd: float = config.FLIP_PPD, *,
         linear: bool = False) -> np.ndarray:
    """The (H, W) float32 FLIP map of two (H, W, 3) images of display values (sRGB-encoded;
    clipped to [0, 1]) or, ``linear=True``, of linear values (clipped to [0, 1])."""
    ref, tst = np.asarray(reference, np.float32), np.asarray(test, np.float32)
    if ref.ndim != 3 or ref.shape[2] != 3 or ref.shape != tst.shape:
        raise ValueError(f"expected two (H, W, 3) images, got {ref.shape} and {tst.shape}")

    def source(img):
        def fill(y0, y1, out):
            np.clip(img[y0:y1].transpose(2, 0, 1), 0.0, 1.0, out=out)
            if not linear:
                srgb.decode(out, out=out)
        return img.shape[:2], fill

    return flip_rows(source(ref), source(tst), ppd)


def mean_flip(reference: np.ndarray, test: np.ndarray, ppd: float = config.FLIP_PPD, *,
              linear: bool = False) -> float:
    """The mean of ``flip``: the image's FLIP score."""
    return float(np.mean(flip(reference, test, ppd, linear=linear), dtype=np.float64))


def flip_rows(reference, test, ppd: float = config.FLIP_PPD) -> np.ndarray:
    """The (H, W) FLIP map of two linear images in [0, 1], each given as ``((H, W), fill)``:
    ``fill(y0, y1, out)`` writes its rows [y0, y1) into a planar (3, y1 - y0, W) float32
    ``out`` (called once or twice per row, on two threads)."""
    return FlipRows(reference, test, ppd).result()


class FlipRows:
    """``flip_rows`` under way: the bands of rows are taken by a thread of its own from the top
    down, from the start, and by the caller's thread in ``result()`` from the bottom up, so
    that the caller can do other work first (compare's figures) and then share the rest, on
    whichever core is free. Each thread keeps the input rows its next band shares with the last
    (the filters' overlap), so that a row is read and converted once, or twice where the
    threads meet."""

    skip_identical = True        # bands whose inputs agree are 0 without computing (tests: off)

    def __init__(self, reference, test, ppd: float = config.FLIP_PPD):
        (h, w), fill_r = reference
        if tuple(test[0]) != (h, w):
            raise ValueError(f"image sizes differ: {(h, w)} and {tuple(test[0])}")
        self._fills = (fill_r, test[1])
        self._h, self._w = h, w
        self._filters = _filters(float(ppd))
        self.out = np.empty((h, w), np.float32)
        # rows in which the two images' YCxCz differ (set by the thread that converted them)
        self._differs = np.zeros(h, bool)
        # and the first and last column in which they differ (w and -1 where they do not)
        self._cols = np.empty((h, 2), np.int64)
        self._todo = [0, -(-h // _BAND)]           # bands [lo, hi) not yet taken
        self._lock = threading.Lock()
        self._stopped = False
        self.skipped = 0                           # bands found identical (no filtering)
        self._helper = Background(self._run, True) if h > _BAND else None

    def _take(self, down: bool):
        with self._lock:
            lo, hi = self._todo
            if lo >= hi or self._stopped:
                return None
            if down:
                self._todo[0] = lo + 1
                return lo
            self._todo[1] = hi - 1
            return hi - 1

    def _run(self, down: bool) -> None:
        work = None
        while (i := self._take(down)) is not None:
            if work is None:
                work = _Work(min(_BAND, self._h), self._w, self._filters)
            y0 = i * _BAND
            self._band(work, y0, min(self._h, y0 + _BAND))

    def _band(self, work: _Work, y0: int, y1: int) -> None:
        """FLIP of rows [y0, y1) into ``out``; exactly 0 when the two images' YCxCz agree in
        every row within the filters' reach (pad rows) of the band: every later step is then
        the same function of the same values for both, which gives HyAB 0, feature difference
        0 and FLIP 0^1 = 0."""
        h, filters = self._h, self._filters
        p = filters["pad"]
        r = y1 - y0
        w, b = self._w, _BLOCK
        opp = _rows(work, y0, r + 2 * p, h, self._fills, (self._differs, self._cols), filters)
        ra, rb = max(y0 - p, 0), min(y1 + p, h)
        x0, x1 = 0, w
        if self.skip_identical:
            if not self._differs[ra:rb].any():
                self.out[y0:y1] = 0.0
                with self._lock:
                    self.skipped += 1
                return
            # the same holds for the columns beyond the reach of those that differ: only the
            # blocks of columns that reach one are filtered
            x0 = max(int(self._cols[ra:rb, 0].min()) - p, 0) // b * b
            x1 = min(-(-(int(self._cols[ra:rb, 1].max()) + 1 + p) // b) * b, w)
            self.out[y0:y1, :x0] = 0.0
            self.out[y0:y1, x1:] = 0.0
        lab_r, feat_r = _filtered(opp[0], r, filters, work, 0, x0, x1)
        lab_t, feat_t = _filtered(opp[1], r, filters, work, 1, x0, x1)
        _combine(lab_r, feat_r, lab_t, feat_t, filters, work, self.out[y0:y1, x0:x1], x0)

    def result(self) -> np.ndarray:
        """The (H, W) map, this thread taking the bands not yet taken."""
        try:
            self._run(False)
        except BaseException:
            self.stop()
            raise
        if self._helper is not None:
            self._helper.result()
        return self.out

    def stop(self) -> None:
        """No more bands: those under way are finished, and the map stays incomplete."""
        self._stopped = True
        if self._helper is not None:
            self._helper.join()


# ----------------------------------------------------------------------------------------------

class _Work:
    """One thread's buffers for bands of up to ``rows`` output rows of width ``w``: both
    images' input rows as (Y + 16, Cx, Cz) with the filters' pad rows above and below (and
    which rows they are, for the next band), a fill's rows, the seven down passes' results
    padded across, and per image (0, 1) the Lab and feature results; and the across passes'
    windows of these (made once: a strided view costs ~20 us, more than the product it feeds).
    """

    def __init__(self, rows: int, w: int, filters: dict):
        pad = filters["pad"]
        n = rows + 2 * pad
        self.opp = np.empty((2, 3, n, w), np.float32)
        self.start = None                    # image row (unclamped) of opp's first row
        self.rgb = np.empty((3, _FILL_ROWS, w), np.float32)
        self.down = np.zeros((rows, w + 2 * pad), np.float32)
        self.spare = np.empty((3, rows, w), np.float32)
        self.lab = [np.empty((3, rows, w), np.float32) for _ in range(2)]
        self.feat = [np.empty((2, rows, w), np.float32) for _ in range(2)]
        self.fy = self.spare[1:]             # free until the Lab step
        self.knee = np.full(w, _DELTA ** 3, np.float32)
        self.windows = {}
        b = _BLOCK
        for img in range(2):
            for c, kernel, _ in _PASSES_OF(filters):
                src = self.opp[img, c, pad - kernel["radius"]:]
                self.windows["opp", img, c, kernel["radius"]] = as_strided(
                    src, (rows // b, b + 2 * kernel["radius"], w),
                    (b * src.strides[0], src.strides[0], src.itemsize))
        self.windows["down rows"] = self.down[:rows // b * b].reshape(
            rows // b, b, w + 2 * pad)[:, :, pad:pad + w]
        for kernel in filters["features"] + [k for ks in filters["csf"] for k in ks]:
            rk = kernel["radius"]
            self.windows["down", rk] = _windows(self.down[:, pad - rk:], _BLOCK + 2 * rk, w)
        outs = {"fy0": self.fy[0], "fy1": self.fy[1], "spare": self.spare[0]}
        for s in range(2):
            for c in range(3):
                outs[f"lab{s}{c}"] = self.lab[s][c]
            for c in range(2):
                outs[f"feat{s}{c}"] = self.feat[s][c]
        for name, dst in outs.items():
            self.windows[name] = _windows(dst, _BLOCK, w)


def _PASSES_OF(filters: dict):
    """The seven (channel, down kernel, across kernel) pairs of the separable passes, in
    ``_Work.down``'s order: the three CSFs (Cz's two Gaussians), then g down (for the x
    derivatives across) and the two derivatives down (g across)."""
    (y,), (cx,), (cz1, cz2) = filters["csf"]
    g, dg, ddg = filters["features"]
    return ((0, y, y), (1, cx, cx), (2, cz1, cz1), (2, cz2, cz2), (0, g, None),
            (0, dg, g), (0, ddg, g))


def _windows(x: np.ndarray, k: int, w: int):
    """The (W // B, n, k) view of an (n, >= W) array whose block j is its columns
    [j B, j B + k): the across pass's operands, as one batched product."""
    b = _BLOCK
    return as_strided(x, (w // b, x.shape[0], k), (b * x.itemsize, x.strides[0], x.itemsize))


def _rows(work: _Work, y0: int, n: int, h: int, fills, differs, filters) -> np.ndarray:
    """Both images' (Y + 16, Cx, Cz) rows y0 - pad .. y0 - pad + n - 1 (edge rows repeated
    beyond the image) as work.opp (2, 3, >= n, W): the rows shared with the band before
    moved, the others filled and converted (and for them ``differs``, (rows differ, (first,
    last) column that differs), set)."""
    p = filters["pad"]
    start = y0 - p
    opp = work.opp
    todo = [(0, n)]
    if work.start is not None:                      # rows this thread converted last
        o0, o1 = max(start, work.start), min(start + n, work.start + work.n)
        if o0 < o1:
            np.copyto(opp[:, :, o0 - start:o1 - start],
                      opp[:, :, o0 - work.start:o1 - work.start])
            todo = [(s, e) for s, e in ((0, o0 - start), (o1 - start, n)) if s < e]
    work.start, work.n = start, n
    m = filters["rgb_to_opp"]
    for s, e in todo:
        a, b = max(start + s, 0), min(start + e, h)     # the image rows among them
        for a0 in range(a, b, _FILL_ROWS):
            a1 = min(b, a0 + _FILL_ROWS)
            rgb = work.rgb[:, :a1 - a0]
            for img in range(2):
                fills[img](a0, a1, rgb)
                # linear RGB -> (Y + 16, Cx, Cz): the kernels sum to 1, so filtering Y + 16
                # is filtering Y, plus 16
                np.matmul(m, rgb.transpose(1, 0, 2),
                          out=opp[img, :, a0 - start:a1 - start].transpose(1, 0, 2))
            d = (opp[0, :, a0 - start:a1 - start] != opp[1, :, a0 - start:a1 - start]).any(0)
            flags, cols = differs
            any_ = flags[a0:a1] = d.any(axis=1)
            w = d.shape[1]
            cols[a0:a1, 0] = np.where(any_, d.argmax(axis=1), w)
            cols[a0:a1, 1] = np.where(any_, w - 1 - d[:, ::-1].argmax(axis=1), -1)
        for i in range(s, e):                          # rows beyond the image: edge rows
            if start + i < 0:
                opp[:, :, i] = opp[:, :, -start]
            elif start + i >= h:
                opp[:, :, i] = opp[:, :, h - 1 - start]
    return opp


def _filtered(opp: np.ndarray, r: int, filters: dict, work: _Work, slot: int, x0: int,
              x1: int):
    """One image's band of r rows, columns [x0, x1) (x0 a multiple of the block, x1 too or
    W), from its (3, r + 2 pad, W) YCxCz rows: its (3, r, x1 - x0) Hunt-adjusted Lab after
    the spatial filters, with L + 16 for L, and its (2, r, x1 - x0) edge and point
    magnitudes; float32, in ``work``. Each filter is its down pass (on the pad rows, and the
    pad columns either side, too) and then its across pass (on the band's rows only)."""
    p = filters["pad"]
    w = opp.shape[2]
    d0, d1 = max(x0 - p, 0), min(x1 + p, w)          # the columns the across passes read
    j0, nb = x0 // _BLOCK, (x1 - x0) // _BLOCK       # their blocks
    down, win = work.down[:r], work.windows
    lab = work.lab[slot][:, :r, x0:x1]
    feat, fy = work.feat[slot][:, :r, x0:x1], work.fy[:, :r, x0:x1]
    g, dg, ddg = filters["features"]
    # contrast-sensitivity filtering (Cz: the sum of its two Gaussians' passes), then features
    # of the unfiltered (Y + 16) / 116 (the 1/116 is in g): x derivatives across of the
    # smoothed down, y derivatives smoothed across of the derivatives down. Each pass's down
    # result is used at once, while it is in cache.
    spare = work.spare[:, :r, x0:x1]
    dsts = ((lab[0], f"lab{slot}0"), (lab[1], f"lab{slot}1"), (lab[2], f"lab{slot}2"),
            (spare[0], "spare"), None, (fy[0], "fy0"), (fy[1], "fy1"))
    src = down[:, x0:]                               # column 0: image column x0 - pad
    for k, (c, kernel, across) in enumerate(_PASSES_OF(filters)):
        blocks = win["opp", slot, c, kernel["radius"]], win["down rows"]
        _down(opp[c, :, d0:d1], kernel, p, down[:, p + d0:p + d1],
              tuple(v[..., d0:d1] for v in blocks))
        if d0 == 0:                                  # edges replicated across
            down[:, :p] = down[:, p:p + 1]
        if d1 == w:
            down[:, p + w:] = down[:, p + w - 1:p + w]
        if across is None:                           # g down: both x derivatives across
            for i, d in enumerate((dg, ddg)):
                _across(src, d, p, feat[i], win["down", d["radius"]][j0:j0 + nb, :r],
                        win[f"feat{slot}{i}"][j0:j0 + nb, :r])
        else:
            dst, name = dsts[k]
            _across(src, across, p, dst, win["down", across["radius"]][j0:j0 + nb, :r],
                    win[name][j0:j0 + nb, :r])
    lab[2] += spare[0]
    np.square(feat, out=feat)
    np.square(fy, out=fy)
    feat += fy
    np.sqrt(feat, out=feat)
    _to_hunt_lab(lab, filters, spare, work.knee[:x1 - x0])
    return lab, feat


def _combine(lab_r, feat_r, lab_t, feat_t, filters: dict, work: _Work, out: np.ndarray,
             x0: int):
    """FLIP of a band's columns [x0, x0 + n) from both images' ``_filtered`` results, into
    ``out`` (r, n)."""
    r, n = out.shape
    cmax = filters["cmax"]
    pccmax = PC * cmax
    # colour: HyAB of the Hunt-adjusted Lab, ^q_c, redistributed to [0, 1]: below p_c c_max
    # the line to p_t, above it the line from p_t to 1; the map is concave (the first line is
    # the steeper), so it is the smaller of the two lines. Powers as exp2(q log2(x)): NumPy's
    # float32 power costs 3 ns a value here, log2 and exp2 0.5 ns each (log2(0) = -inf and
    # exp2(-inf) = 0: identical pixels stay exactly 0)
    d = np.subtract(lab_r, lab_t, out=work.spare[:3, :r, x0:x0 + n])
    np.square(d[1:], out=d[1:])
    de = np.add(d[1], d[2], out=d[1])
    np.sqrt(de, out=de)
    de += np.abs(d[0], out=d[0])
    with np.errstate(divide="ignore"):
        np.log2(de, out=de)
    de *= np.float32(QC)
    np.exp2(de, out=de)                                     # HyAB^q_c
    low = np.multiply(de, np.float32(PT / pccmax), out=d[0])
    de *= np.float32((1.0 - PT) / (cmax - pccmax))
    de += np.float32(PT - (1.0 - PT) * pccmax / (cmax - pccmax))
    dec = np.minimum(low, de, out=de)
    # features: the larger of the edge and point differences, (/sqrt 2)^q_f, q_f = 0.5
    f = np.subtract(feat_r, feat_t, out=feat_r)
    np.abs(f, out=f)
    fe = np.maximum(f[0], f[1], out=d[2])
    fe *= np.float32(1.0 / math.sqrt(2.0))
    np.sqrt(fe, out=fe)
    # FLIP = dEc^(1 - dEf); the exponent kept above 0 (dEf <= 1 but for rounding), so that
    # dEc = 0 gives 0 (the reference's 0^0 = 1 would need dEf = 1 exactly with dEc = 0)
    np.subtract(np.float32(1.0), fe, out=fe)
    np.maximum(fe, np.float32(2.0 ** -60), out=fe)
    with np.errstate(divide="ignore"):
        np.log2(dec, out=dec)
    dec *= fe
    np.exp2(dec, out=out)


def _to_hunt_lab(ycxcz: np.ndarray, filters: dict, spare: np.ndarray,
                 knee: np.ndarray) -> np.ndarray:
    """(3, r, W) (Y + 16, Cx, Cz) -> linear RGB clamped to [0, 1] -> Hunt-adjusted CIELab,
    as (L + 16, a', b'), in place (``spare``: a buffer of the same shape; ``knee``: (W,)
    DELTA^3)."""
    rgb = _product(filters["opp_to_rgb"], ycxcz, spare)
    np.clip(rgb, np.float32(0.0), np.float32(1.0), out=rgb)
    xyz = _product(filters["rgb_to_xyzn"], rgb, ycxcz)        # (x/x_n, y/y_n, z/z_n)
    # f(t) = t^(1/3) above DELTA^3, t / (3 DELTA^2) + 4/29 below: without branches, the cube
    # root of m = max(t, DELTA^3) plus the line's slope times t - m (0 above, t - DELTA^3
    # below; 4/29 = 2 DELTA / 3)
    f = np.maximum(xyz, knee, out=spare)
    xyz -= f
    xyz *= np.float32(1.0 / (3.0 * _DELTA ** 2))
    np.cbrt(f, out=f)
    f += xyz
    lab = _product(filters["opp"], f, ycxcz)                  # (L + 16, a, b)
    hunt = np.multiply(lab[0], np.float32(0.01), out=f[0])    # 0.01 L
    hunt -= np.float32(0.16)
    lab[1:] *= hunt
    return lab


def _product(m: np.ndarray, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """m @ x per pixel of a planar (3, r, W) ``x`` into ``out`` (another array), row by row
    (a batched product: each row's is small enough to stay on this thread)."""
    np.matmul(m, x.transpose(1, 0, 2), out=out.transpose(1, 0, 2))
    return out


def _across(src: np.ndarray, kernel: dict, pad: int, out: np.ndarray, src_windows,
            out_windows) -> np.ndarray:
    """Correlate each row of the (n, W + 2 pad) ``src`` with the kernel into (n, W) ``out``:
    block j of the output is src's columns [j B, j B + B + 2 r) times the (B + 2 r, B) banded
    block, one batched product over ``_windows`` of both (n <= 910 rows here: a product stays
    on this thread), the last W mod B columns one more."""
    w = out.shape[1]
    r, t = kernel["radius"], kernel["across"]
    b = _BLOCK
    nb, tail = divmod(w, b)
    if nb:
        np.matmul(src_windows, t, out=out_windows)
    if tail:
        np.matmul(src[:, pad - r + nb * b:pad + r + w], t[:tail + 2 * r, :tail],
                  out=out[:, nb * b:])
    return out


def _down(src: np.ndarray, kernel: dict, pad: int, out: np.ndarray,
          blocks=None) -> np.ndarray:
    """Correlate each column of the (r + 2 pad, W) ``src`` with the kernel into (r, W)
    ``out``: block j of the output is the (B, B + 2 r) banded block times src's rows
    [j B, j B + B + 2 r), in pieces of columns small enough to stay on this thread; with
    ``blocks``, (the (n, B + 2 r, W) view of src's rows of each block, the (n, B, W) view of
    out's), the whole blocks in one call."""
    h, w = out.shape
    r, t = kernel["radius"], kernel["down"]
    b, k = _BLOCK, _BLOCK + 2 * kernel["radius"]
    step = max(1, _GEMM_SERIAL // (k * b))
    off = pad - r
    start = 0
    if blocks is not None and step >= w:        # the whole blocks as one batched product
        start = (h // b) * b
        np.matmul(t, blocks[0][:h // b], out=blocks[1][:h // b])
    for y0 in range(start, h, b):
        n = min(b, h - y0)
        for x0 in range(0, w, step):
            np.matmul(t[:n, :n + 2 * r], src[off + y0:off + y0 + n + 2 * r, x0:x0 + step],
                      out=out[y0:y0 + n, x0:x0 + step])
    return out


def _kernel(weights: np.ndarray) -> dict:
    """A 1-D kernel (taps -r..r, float32) as the banded blocks of both pass directions, its
    negligible outer taps left out."""
    weights = np.asarray(weights, np.float32)
    keep = np.flatnonzero(np.abs(weights) >= _NEGLIGIBLE * np.abs(weights).max())
    r0 = (len(weights) - 1) // 2
    r = int(max(r0 - keep[0], keep[-1] - r0))
    weights = weights[r0 - r:r0 + r + 1]
    b = _BLOCK
    down = np.zeros((b, b + 2 * r), np.float32)
    for i in range(b):
        down[i, i:i + 2 * r + 1] = weights
    return {"radius": r, "weights": weights, "down": down, "across": np.ascontiguousarray(down.T)}


@lru_cache(maxsize=8)
def _filters(ppd: float) -> dict:
    """The kernels and colour matrices for ``ppd`` pixels per degree."""
    radius = int(math.ceil(3.0 * math.sqrt(_B_MAX / (2.0 * math.pi ** 2)) * ppd))
    x2 = (np.arange(-radius, radius + 1, dtype=np.float32) / np.float32(ppd)) ** 2

    def gauss(a, b, root=False):
        amp = a * math.sqrt(math.pi / b)
        return (np.float32(math.sqrt(amp) if root else amp)
                * np.exp(np.float32(-math.pi ** 2 / b) * x2))

    csf = []
    for table in (CSF_Y, CSF_CX, CSF_CZ):
        if len(table) == 1:
            g = gauss(*table[0])
            csf.append([_kernel(g / g.sum())])
        else:     # sum of two separable Gaussians: sqrt-amplitude factors, one norm for both
            parts = [gauss(a, b, root=True) for a, b in table]
            norm = np.float32(1.0) / np.sqrt(sum(p.sum() ** 2 for p in parts))
            csf.append([_kernel(p * norm) for p in parts])

    sigma = 0.5 * FEATURE_WIDTH * ppd
    fr = int(math.ceil(3.0 * sigma))
    x = np.arange(-fr, fr + 1, dtype=np.float32)
    g = np.exp(-(x * x) / np.float32(2.0 * sigma * sigma))
    dg = -x * g
    ddg = (x * x / np.float32(sigma * sigma) - np.float32(1.0)) * g

    def signed_unit(k):        # positive weights sum to 1, negative to -1
        return np.where(k > 0, k / k[k > 0].sum(), k / -k[k < 0].sum()).astype(np.float32)

    # on Y + 16: the reference's (Y + 16) / 116 is in the Gaussian, which each of the four
    # derivatives (a derivative one way, the Gaussian the other) takes once; the derivative
    # kernels sum to 0, so the 16 drops out
    features = [_kernel(g / g.sum() / np.float32(116.0)), _kernel(signed_unit(dg)),
                _kernel(signed_unit(ddg))]
    pad = max(k["radius"] for k in features + [k for ks in csf for k in ks])

    inv_white = 1.0 / WHITE
    rgb_to_xyzn = inv_white[:, None] * RGB_TO_XYZ
    opp_to_rgb = XYZ_TO_RGB @ (WHITE[:, None] * np.linalg.inv(_OPP))   # (Y + 16, Cx, Cz)
    green, blue = _hunt_lab_of(np.array([0.0, 1.0, 0.0])), _hunt_lab_of(np.array([0.0, 0.0, 1.0]))
    cmax = (abs(green[0] - blue[0]) + math.hypot(green[1] - blue[1], green[2] - blue[2])) ** QC
    return {
        "csf": csf, "features": features, "pad": pad,
        "rgb_to_opp": (_OPP @ rgb_to_xyzn).astype(np.float32),
        "opp_to_rgb": opp_to_rgb.astype(np.float32),
        "rgb_to_xyzn": rgb_to_xyzn.astype(np.float32),
        "opp": _OPP.astype(np.float32),
        "cmax": np.float32(cmax),
    }


def _hunt_lab_of(rgb: np.ndarray) -> np.ndarray:
    """Hunt-adjusted CIELab of one linear RGB colour (float64), for c_max."""
    xyz = (RGB_TO_XYZ @ rgb) / WHITE
    d = 6.0 / 29.0
    f = np.where(xyz > d ** 3, np.cbrt(xyz), xyz / (3 * d * d) + 4.0 / 29.0)
    lab = _OPP @ f - np.array([16.0, 0.0, 0.0])
    return np.array([lab[0], 0.01 * lab[0] * lab[1], 0.01 * lab[0] * lab[2]])
