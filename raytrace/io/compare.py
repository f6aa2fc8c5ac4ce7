"""Image comparison: error figures between a reference and a test image, and a heat map of
where they differ (the ``raytrace compare`` command is raytrace/cli/compare.py; ``--report``,
the HTML page of io/report.py for the pair).

The figures are NumPy's: the error statistics and fail/warn counts from the per-channel
absolute differences (as OpenImageIO's ``ImageBufAlgo.compare`` defines them), the 3x3
neighbourhood by summed slices, and NVIDIA's perceptual FLIP score from io/flip.py (its map
checked per pixel against NVIDIA's reference implementation, the ``flip-evaluator`` package, in
tests/test_flip.py); HDR FLIP of linear values is OpenImageIO's ``FLIP_diff``, and the heat map
OpenImageIO's ``color_map``. They agree with the OpenImageIO figures of the code before to the
tolerances of tests/test_compare.py (display values to 2e-5, its colour conversion's error).

Reading 8-bit PNGs (``compare_files``, the command): their display values are their codes / 255
exactly, so the figures are computed from those, and the linear values (for FLIP, the heat map
and the report) decoded from them only where needed.

Space: by default both images are compared as they are seen, *display-encoded*: linear values
clamped to [0, 1] and sRGB-encoded (what a PNG of the render holds), so one threshold means
the same visible step in shadows and highlights, and thresholds count 8-bit levels (ours in
``raytrace.config``: 0.004 ~ 1/255; Blender's 0.016 = 4/255). ``space="linear"`` compares the raw
linear values instead (for HDR images, where clamping would hide differences above 1).

Conventions: images are (H, W, C) float arrays of *linear* values (``raytrace.io.images``'s
convention; PNG files are decoded from sRGB on reading); only the first three channels (RGB) are
compared. A pixel *fails* when any of its channels differs by more than the fail threshold; the
comparison fails when more than ``fail_percent`` of the pixels fail, when any pixel is NaN or
infinite in one image only, or when the mean error over some 3x3 neighbourhood exceeds
``neighbourhood`` (OSPRay's test: it catches a change confined to a few pixels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import config
from ..errors import InputError
from . import srgb
from .flip import FlipRows
from .images import StoredImage, buffer, oiio, read_stored, write_image
from .parallel import Background

if TYPE_CHECKING:
    from pathlib import Path

SPACES = ("display", "linear")


@dataclass(frozen=True)
class Tolerance:
    """When a comparison passes. Thresholds are absolute differences of one channel in
    ``space``; percentages are of the image's pixels. Defaults: ``raytrace.config``."""

    fail: float = config.COMPARE_FAIL
    fail_percent: float = config.COMPARE_FAIL_PERCENT
    warn: float = config.COMPARE_WARN
    warn_percent: float = config.COMPARE_WARN_PERCENT
    space: str = "display"
    neighbourhood: float = config.COMPARE_NEIGHBOURHOOD   # worst 3x3 mean error; inf: not used

    def __post_init__(self):
        for name in ("fail", "fail_percent", "warn", "warn_percent"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if not self.neighbourhood >= 0:
            raise ValueError("neighbourhood must be >= 0 (inf: not used), "
                             f"got {self.neighbourhood}")
        if self.space not in SPACES:
            raise ValueError(f"space must be one of {', '.join(SPACES)}, got {self.space!r}")


@dataclass(frozen=True)
class Comparison:
    """The figures of one comparison (errors in the tolerance's space)."""

    width: int
    height: int
    mean_error: float
    rms_error: float
    max_error: float
    max_at: tuple[int, int, str]      # (x, y, channel name) of the largest difference
    psnr: float                       # dB, peak 1.0; inf for identical images
    fail_pixels: int                  # pixels with a channel over tolerance.fail
    warn_pixels: int                  # pixels with a channel over tolerance.warn
    nonfinite_pixels: int             # pixels NaN or infinite in one image and not the other
    neighbourhood_max: float          # OSPRay's figure: largest 3x3 mean of the channel-mean error
    neighbourhood_at: tuple[int, int]  # (x, y) of the centre of that 3x3 neighbourhood
    flip: float                       # mean FLIP (0 = identical, 1 = maximally different)
    tolerance: Tolerance

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def fail_fraction_percent(self) -> float:
        return 100.0 * self.fail_pixels / self.pixels

    @property
    def warn_fraction_percent(self) -> float:
        return 100.0 * self.warn_pixels / self.pixels

    @property
    def too_many_pixels(self) -> bool:
        return self.fail_fraction_percent > self.tolerance.fail_percent

    @property
    def too_strong_somewhere(self) -> bool:
        return self.neighbourhood_max > self.tolerance.neighbourhood

    @property
    def passed(self) -> bool:
        return (self.nonfinite_pixels == 0 and not self.too_many_pixels
                and not self.too_strong_somewhere)

    @property
    def warned(self) -> bool:
        return self.warn_fraction_percent > self.tolerance.warn_percent

    @property
    def verdict(self) -> str:
        return "FAIL" if not self.passed else ("WARN" if self.warned else "PASS")

    def summary(self) -> str:
        """One line: the verdict and the figures that decide it."""
        t = self.tolerance
        nonfinite = f", {self.nonfinite_pixels} non-finite pixels" if self.nonfinite_pixels else ""
        return (f"{self.verdict}: {self.fail_pixels} of {self.pixels} pixels "
                f"({self.fail_fraction_percent:.2f}%, limit {t.fail_percent:g}%) differ by more "
                f"than {t.fail:g}; worst 3x3 mean error {self.neighbourhood_max:.3g} (limit "
                f"{t.neighbourhood:g}) around (x={self.neighbourhood_at[0]}, "
                f"y={self.neighbourhood_at[1]}){nonfinite}; mean error {self.mean_error:.3g}, max "
                f"{self.max_error:.3g} at (x={self.max_at[0]}, y={self.max_at[1]}, "
                f"{self.max_at[2]}), "
                f"PSNR {self.psnr:.1f} dB, FLIP {self.flip:.4f} ({t.space} values)")

    def report(self) -> str:
        """Several lines, for the command line."""
        t = self.tolerance
        lines = [
            f"size: {self.width}x{self.height} ({self.pixels} pixels), "
            f"compared in {t.space} values",
            f"mean error {self.mean_error:.6g}   RMS {self.rms_error:.6g}   max "
            f"{self.max_error:.6g} at (x={self.max_at[0]}, y={self.max_at[1]}, {self.max_at[2]})   "
            f"PSNR {self.psnr:.2f} dB",
            f"pixels over fail {t.fail:g}: {self.fail_pixels} ({self.fail_fraction_percent:.3f}%, "
            f"limit {t.fail_percent:g}%)",
            f"pixels over warn {t.warn:g}: {self.warn_pixels} ({self.warn_fraction_percent:.3f}%, "
            f"limit {t.warn_percent:g}%)",
            f"worst 3x3 mean error: {self.neighbourhood_max:.6g} around "
            f"(x={self.neighbourhood_at[0]}, y={self.neighbourhood_at[1]}) (limit "
            f"{t.neighbourhood:g})",
            f"FLIP mean: {self.flip:.6f}",
        ]
        if self.nonfinite_pixels:
            lines.append("non-finite pixels (NaN or inf in one image only): "
                         f"{self.nonfinite_pixels}")
        lines.append(self.verdict)
        return "\n".join(lines)


def compare_images(reference: np.ndarray, test: np.ndarray, tolerance: Tolerance | None = None,
                   *, names: tuple[str, str] = ("reference", "test")) -> Comparison:
    """Compare two (H, W, C) linear images. Raises InputError (naming ``names``) when their sizes
    or channel counts differ."""
    tolerance = tolerance or Tolerance()
    ref, tst, nonfinite = _prepare(reference, test, names)

    def rows(img):
        if tolerance.space == "linear":
            return lambda y0, y1, out: np.copyto(out, img[y0:y1])
        return lambda y0, y1, out: srgb.encode(np.clip(img[y0:y1], 0.0, 1.0, out=out), out=out)

    def flip():
        if ref.shape[2] != 3:
            return _NAN
        if tolerance.space == "linear":
            return Background(_hdr_flip_mean, ref, tst)
        return _MeanFlip(*((img.shape[:2], lambda y0, y1, out, img=img: np.clip(
            img[y0:y1].transpose(2, 0, 1), 0.0, 1.0, out=out)) for img in (ref, tst)))

    return _comparison(ref.shape, rows(ref), rows(tst), nonfinite, tolerance, flip,
                       equal=np.array_equal(ref, tst))


def compare_files(reference: str | Path, test: str | Path,
                  tolerance: Tolerance | None = None) -> Comparison:
    """Compare two image files (EXR, PNG, anything OpenImageIO reads). Missing or unreadable
    files and size mismatches raise InputError naming the file."""
    ref, tst = read_pair_stored(reference, test)
    return compare_stored(ref, tst, tolerance)


def compare_stored(reference: StoredImage, test: StoredImage,
                   tolerance: Tolerance | None = None) -> Comparison:
    """``compare_images`` of two files as read (images.read_stored). Two integer sRGB files
    compared in display values are compared as their codes / (2^bits - 1), with no decoding
    and re-encoding (FLIP decodes them itself); anything else through their linear values."""
    tolerance = tolerance or Tolerance()
    names = (reference.path, test.path)
    if tolerance.space != "display" or reference.codes is None or test.codes is None:
        return compare_images(reference.linear(), test.linear(), tolerance, names=names)
    _check_shapes(reference.shape, test.shape, names)
    h, w, c = reference.shape
    c = min(c, 3)

    def rows(image):
        scale = np.float32(2 ** image.bits - 1)
        return lambda y0, y1, out: np.divide(image.codes[y0:y1, :, :3], scale, out=out)

    def flip():
        if c != 3:
            return _NAN
        return _MeanFlip(((h, w), reference.linear_rows), ((h, w), test.linear_rows))

    return _comparison((h, w, c), rows(reference), rows(test), 0, tolerance, flip,
                       equal=np.array_equal(reference.codes, test.codes))


def read_pair_stored(reference: str | Path,
                     test: str | Path) -> tuple[StoredImage, StoredImage]:
    """``read_stored`` of both files, the test image on a thread of its own (OpenImageIO's
    decoding releases the GIL); a bad reference is reported first, as when read in turn."""
    tst = Background(read_stored, test)
    try:
        ref = read_stored(reference)
    except BaseException:
        tst.join()
        raise
    return ref, tst.result()


# rows per piece of the statistics: their (rows, W, C) float32 buffers stay in the core's cache
# and few pages are new (on a fresh process each new 4 KB page costs ~5 us here)
_PIECE_PIXELS = 16384


def _comparison(shape: tuple[int, int, int], rows_a, rows_b, nonfinite: int,
                tolerance: Tolerance, flip, equal: bool = False) -> Comparison:
    """The figures of two (H, W, C) images of values in the tolerance's space, as
    ImageBufAlgo.compare defines them: mean, RMS and largest absolute channel difference, a
    pixel failing (warning) when its largest channel difference exceeds the threshold; and
    ``flip()``, the mean FLIP, unless the images are ``equal`` (or their values in the space
    are); ``flip()`` starts it and returns what gives its ``result()`` (or, not wanted,
    ``join()``s it: a Background, _MeanFlip, _NAN). ``rows_a(y0, y1, out)`` writes rows
    [y0, y1) of the first image's values into a (y1 - y0, W, C) float32 ``out``."""
    h, w, c = shape
    # FLIP (most of the time) on a thread of its own while this thread does the rest, which
    # then takes FLIP's remaining bands; stopped when the images turn out equal
    flip_running = None if equal else flip()
    rows = max(1, _PIECE_PIXELS // w)
    a, b = np.empty((rows, w, c), np.float32), np.empty((rows, w, c), np.float32)
    worst = np.empty((rows, w), np.float32)
    mean = np.empty((h, w), np.float32)              # each pixel's mean channel difference
    total = squares = 0.0
    max_error, max_index = -1.0, 0
    fail = warn = 0
    fail_at, warn_at = np.float32(tolerance.fail), np.float32(tolerance.warn)
    for y0 in range(0, h, rows):
        n = min(rows, h - y0)
        an, bn, wn = a[:n], b[:n], worst[:n]
        rows_a(y0, y0 + n, an)
        rows_b(y0, y0 + n, bn)
        diff = np.subtract(an, bn, out=an)
        np.abs(diff, out=diff)
        flat = diff.reshape(-1)
        at = int(np.argmax(flat))               # the first largest, in (y, x, channel) order
        if flat[at] > max_error:
            max_error, max_index = float(flat[at]), y0 * w * c + at
        total += float(flat.sum(dtype=np.float32))      # pairwise within the piece
        squares += float(np.square(flat, out=bn.reshape(-1)).sum(dtype=np.float32))
        np.copyto(wn, diff[:, :, 0])
        mn = mean[y0:y0 + n]
        np.copyto(mn, diff[:, :, 0])
        for k in range(1, c):
            np.maximum(wn, diff[:, :, k], out=wn)
            mn += diff[:, :, k]
        fail += int(np.count_nonzero(wn > fail_at))
        warn += int(np.count_nonzero(wn > warn_at))
    mean *= np.float32(1.0 / c)
    y, x, ch = np.unravel_index(max_index, shape)
    mse = squares / (h * w * c)
    channels = ("R", "G", "B")[:c] if c <= 3 else ()
    return Comparison(
        width=w, height=h,
        mean_error=total / (h * w * c), rms_error=math.sqrt(mse), max_error=max_error,
        max_at=(int(x), int(y), channels[ch] if ch < len(channels) else str(ch)),
        psnr=10.0 * math.log10(1.0 / mse) if max_error > 0 else math.inf,
        fail_pixels=fail, warn_pixels=warn, nonfinite_pixels=nonfinite,
        **_neighbourhood(mean), flip=_flip_of(flip_running, max_error), tolerance=tolerance,
    )


def _flip_of(running, max_error: float) -> float:
    """The mean FLIP being computed (``running``), or 0 for images equal in the space."""
    if running is None:
        return 0.0
    if max_error > 0:
        return running.result()
    running.join()
    return 0.0


def heat_map(reference: np.ndarray, test: np.ndarray,
             tolerance: Tolerance | None = None) -> np.ndarray:
    """(H, W, 3) linear image of where the images differ: the largest channel difference per
    pixel (in the tolerance's space) through the magma colour map, scaled so that black is
    equal and full brightness (pale yellow) is the fail threshold or more. Non-finite pixels
    are full brightness."""
    tolerance = tolerance or Tolerance()
    ref, tst, _ = _prepare(reference, test, ("reference", "test"))
    a, b = _display(ref, tolerance.space), _display(tst, tolerance.space)
    scale = tolerance.fail if tolerance.fail > 0 else 1.0
    error = np.abs(a - b).max(axis=2) / scale
    bad = ~(np.isfinite(np.asarray(reference)[:, :, :3]).all(axis=2)
            & np.isfinite(np.asarray(test)[:, :, :3]).all(axis=2))
    error[bad] = 1.0
    mapped = oiio.ImageBufAlgo.color_map(buffer(np.clip(error, 0.0, 1.0)[:, :, None], None), 0,
                                         "magma")
    if mapped.has_error:
        raise RuntimeError(f"OpenImageIO color_map failed: {mapped.geterror()}")
    # OpenImageIO's maps are linear values (its magma at 1.0 is matplotlib's sRGB (0.987, 0.991,
    # 0.749) decoded: (0.971, 0.981, 0.522)), so the image writers' sRGB encoding shows the map.
    return np.asarray(mapped.get_pixels(oiio.FLOAT))


def write_heat_map(path: str | Path, reference: np.ndarray, test: np.ndarray,
                   tolerance: Tolerance | None = None) -> None:
    write_image(path, heat_map(reference, test, tolerance))


def _check_shapes(ref_shape, tst_shape, names) -> None:
    for shape, name in ((ref_shape, names[0]), (tst_shape, names[1])):
        if len(shape) != 3 or min(shape) < 1:
            raise InputError(f"expected an (H, W, C) image, got shape {shape}", name)
    if ref_shape[:2] != tst_shape[:2]:
        raise InputError(f"size mismatch: {ref_shape[1]}x{ref_shape[0]} ({names[0]}) vs "
                         f"{tst_shape[1]}x{tst_shape[0]}", names[1])
    if min(ref_shape[2], 3) != min(tst_shape[2], 3):
        raise InputError(f"channel mismatch: {min(ref_shape[2], 3)} ({names[0]}) vs "
                         f"{min(tst_shape[2], 3)}", names[1])


def _prepare(reference, test, names):
    """RGB float32 copies with NaN/inf zeroed, and the number of pixels non-finite in only one."""
    ref = np.asarray(reference, dtype=np.float32)
    tst = np.asarray(test, dtype=np.float32)
    _check_shapes(ref.shape, tst.shape, names)
    ref, tst = ref[:, :, :3], tst[:, :, :3]
    fin_r, fin_t = np.isfinite(ref).all(axis=2), np.isfinite(tst).all(axis=2)
    nonfinite = int((fin_r != fin_t).sum())
    if not (fin_r.all() and fin_t.all()):
        ref = np.where(np.isfinite(ref), ref, 0.0).astype(np.float32)
        tst = np.where(np.isfinite(tst), tst, 0.0).astype(np.float32)
    return ref, tst, nonfinite


def _display(pixels: np.ndarray, space: str) -> np.ndarray:
    """(H, W, C) float32 values in ``space``: linear as they are, or clipped to [0, 1] and
    sRGB-encoded (all channels: the colour channels are the first three)."""
    if space == "linear":
        return pixels
    return srgb.encode(np.clip(pixels, 0.0, 1.0))


def _in_space(pixels: np.ndarray, space: str) -> "oiio.ImageBuf":
    """``_display`` as an OpenImageIO buffer (tools/measure_thresholds.py)."""
    return buffer(np.ascontiguousarray(_display(pixels, space)), _channel_names(pixels))


def _channel_names(pixels):
    return ["R", "G", "B"][: pixels.shape[2]] if pixels.shape[2] != 3 else None


def _neighbourhood(mean: np.ndarray) -> dict:
    """OSPRay's regression figure: the (H, W) channel-mean absolute error averaged over each
    pixel's 3x3 neighbourhood (at the border the edge pixels repeat), its largest value and
    where (the first, in row order): sums of three rows, then of three columns, in pieces."""
    h, w = mean.shape
    rows = max(1, _PIECE_PIXELS // w)
    vert = np.empty((rows, w + 2), np.float32)
    box = np.empty((rows, w), np.float32)
    best, best_at = -1.0, (0, 0)
    for y0 in range(0, h, rows):
        n = min(rows, h - y0)
        ys = np.arange(y0, y0 + n)
        v = vert[:n]
        inner = v[:, 1:-1]
        np.add(mean[y0:y0 + n], mean[np.maximum(ys - 1, 0)], out=inner)
        inner += mean[np.minimum(ys + 1, h - 1)]
        v[:, 0], v[:, -1] = inner[:, 0], inner[:, -1]
        bn = np.add(v[:, :-2], v[:, 1:-1], out=box[:n])
        bn += v[:, 2:]
        at = int(np.argmax(bn))
        if bn.flat[at] > best:
            best, best_at = float(bn.flat[at]), (at % w, y0 + at // w)
    return {"neighbourhood_max": best / 9.0, "neighbourhood_at": best_at}


class _MeanFlip:
    """Mean LDR FLIP of two linear images in [0, 1] (``flip_rows``'s arguments), under way."""

    def __init__(self, ref, tst):
        self._rows = FlipRows(ref, tst)

    def result(self) -> float:
        return float(np.mean(self._rows.result(), dtype=np.float64))

    def join(self) -> None:
        """Not wanted after all: stopped, no more bands taken."""
        self._rows.stop()


class _Nan:
    """FLIP where it is not defined (not three channels)."""

    def result(self) -> float:
        return math.nan

    def join(self) -> None:
        pass


_NAN = _Nan()


def _hdr_flip_mean(ref: np.ndarray, tst: np.ndarray) -> float:
    """Mean HDR FLIP of two (H, W, 3) linear images (OpenImageIO's FLIP_diff)."""
    a, b = buffer(np.maximum(ref, 0.0), None), buffer(np.maximum(tst, 0.0), None)
    flip = oiio.ImageBufAlgo.FLIP_diff(a, b, hdr=1)
    if flip.has_error:
        raise RuntimeError(f"OpenImageIO FLIP_diff failed: {flip.geterror()}")
    return float(np.mean(flip.get_pixels(oiio.FLOAT)[:, :, 0], dtype=np.float64))
