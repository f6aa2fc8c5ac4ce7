"""Image comparison: error figures between a reference and a test image, and a heat map of
where they differ (the ``raytrace compare`` command is raytrace/cli/compare.py; ``--report``,
the HTML page of io/report.py for the pair).

Built on OpenImageIO: ``ImageBufAlgo.compare`` for the error statistics and the per-pixel
fail/warn counts, ``ImageBufAlgo.FLIP_diff`` for NVIDIA's perceptual FLIP score (its mean agrees
with NVIDIA's reference implementation, the ``flip-evaluator`` package, to 0.1% in
tests/test_compare.py; per pixel the two differed by at most 7e-5 on a sphere render), and
``color_map`` for the heat map.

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
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .. import config
from ..errors import InputError
from .images import buffer, read_image, to_display, write_image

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
    a, b = _in_space(ref, tolerance.space), _in_space(tst, tolerance.space)
    # FLIP (most of the time) on a thread of its own while the other figures are computed:
    # OpenImageIO releases the GIL. Display-encoded RGB buffers are its inputs too (the same
    # clip and encoding): made once.
    encoded = (a, b) if tolerance.space == "display" and ref.shape[2] == 3 else None
    with ThreadPoolExecutor(max_workers=1) as pool:
        flip = pool.submit(_flip_mean, ref, tst, tolerance.space, encoded)
        # (CompareResults.error is set whenever a pixel fails; the sizes were checked above)
        r = oiio.ImageBufAlgo.compare(b, a, tolerance.fail, tolerance.warn)
        neighbourhood = _neighbourhood(a, b)
        flip_mean = flip.result()
    h, w = ref.shape[:2]
    channels = ("R", "G", "B")[: ref.shape[2]] if ref.shape[2] <= 3 else ()
    channel = channels[r.maxc] if 0 <= r.maxc < len(channels) else str(r.maxc)
    return Comparison(
        width=w, height=h,
        mean_error=float(r.meanerror), rms_error=float(r.rms_error), max_error=float(r.maxerror),
        max_at=(int(r.maxx), int(r.maxy), channel),
        psnr=float(r.PSNR) if r.maxerror > 0 else math.inf,
        fail_pixels=int(r.nfail), warn_pixels=int(r.nwarn), nonfinite_pixels=nonfinite,
        **neighbourhood, flip=flip_mean, tolerance=tolerance,
    )


def compare_files(reference: str | Path, test: str | Path,
                  tolerance: Tolerance | None = None) -> Comparison:
    """Compare two image files (EXR, PNG, anything OpenImageIO reads). Missing or unreadable
    files and size mismatches raise InputError naming the file."""
    ref, tst = read_pair(reference, test)
    return compare_images(ref, tst, tolerance, names=(str(reference), str(test)))


def read_pair(reference: str | Path, test: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``read_image`` of both files, the test image on a thread of its own (OpenImageIO's
    decoding releases the GIL); a bad reference is reported first, as when read in turn."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        tst = pool.submit(read_image, test)
        ref = read_image(reference)
        return ref, tst.result()


def heat_map(reference: np.ndarray, test: np.ndarray,
             tolerance: Tolerance | None = None) -> np.ndarray:
    """(H, W, 3) linear image of where the images differ: the largest channel difference per
    pixel (in the tolerance's space) through the magma colour map, scaled so that black is
    equal and full brightness (pale yellow) is the fail threshold or more. Non-finite pixels
    are full brightness."""
    tolerance = tolerance or Tolerance()
    ref, tst, _ = _prepare(reference, test, ("reference", "test"))
    a = _in_space(ref, tolerance.space).get_pixels(oiio.FLOAT)
    b = _in_space(tst, tolerance.space).get_pixels(oiio.FLOAT)
    scale = tolerance.fail if tolerance.fail > 0 else 1.0
    error = np.abs(a - b).max(axis=2) / scale
    bad = ~(np.isfinite(ref).all(axis=2) & np.isfinite(tst).all(axis=2))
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


def _prepare(reference, test, names):
    """RGB float32 copies with NaN/inf zeroed, and the number of pixels non-finite in only one."""
    ref = np.asarray(reference, dtype=np.float32)
    tst = np.asarray(test, dtype=np.float32)
    for img, name in ((ref, names[0]), (tst, names[1])):
        if img.ndim != 3 or img.shape[2] < 1 or img.shape[0] < 1 or img.shape[1] < 1:
            raise InputError(f"expected an (H, W, C) image, got shape {img.shape}", name)
    if ref.shape[:2] != tst.shape[:2]:
        raise InputError(f"size mismatch: {ref.shape[1]}x{ref.shape[0]} ({names[0]}) vs "
                         f"{tst.shape[1]}x{tst.shape[0]}", names[1])
    ref, tst = ref[:, :, :3], tst[:, :, :3]
    if ref.shape[2] != tst.shape[2]:
        raise InputError(f"channel mismatch: {ref.shape[2]} ({names[0]}) vs {tst.shape[2]}",
                         names[1])
    fin_r, fin_t = np.isfinite(ref).all(axis=2), np.isfinite(tst).all(axis=2)
    nonfinite = int((fin_r != fin_t).sum())
    ref = np.where(np.isfinite(ref), ref, 0.0).astype(np.float32)
    tst = np.where(np.isfinite(tst), tst, 0.0).astype(np.float32)
    return ref, tst, nonfinite


def _in_space(pixels: np.ndarray, space: str) -> "oiio.ImageBuf":
    if space == "linear":
        return buffer(pixels, _channel_names(pixels))
    return to_display(buffer(np.clip(pixels, 0.0, 1.0), _channel_names(pixels)))


def _channel_names(pixels):
    return ["R", "G", "B"][: pixels.shape[2]] if pixels.shape[2] != 3 else None


def _neighbourhood(a: "oiio.ImageBuf", b: "oiio.ImageBuf") -> dict:
    """OSPRay's regression figure: the channel-mean absolute error averaged over each pixel's
    3x3 neighbourhood (at the border the edge pixels repeat), its largest value and where."""
    diff = oiio.ImageBufAlgo.absdiff(a, b)
    mean = oiio.ImageBufAlgo.channel_sum(diff, tuple([1.0 / diff.nchannels] * diff.nchannels))
    box = oiio.ImageBufAlgo.convolve(mean, oiio.ImageBufAlgo.make_kernel("box", 3, 3))
    values = box.get_pixels(oiio.FLOAT)[:, :, 0]
    y, x = np.unravel_index(int(np.argmax(values)), values.shape)
    return {"neighbourhood_max": float(values[y, x]), "neighbourhood_at": (int(x), int(y))}


def _flip_mean(ref: np.ndarray, tst: np.ndarray, space: str, encoded=None) -> float:
    """Mean FLIP error: LDR FLIP of the display images, or HDR FLIP of linear ones.
    ``encoded``: the display-encoded (reference, test) buffers of ``_in_space``, if at hand."""
    if ref.shape[2] != 3:
        return math.nan
    if encoded is not None:
        (a, b), hdr = encoded, 0
    elif space == "linear":
        a, b = buffer(np.maximum(ref, 0.0), None), buffer(np.maximum(tst, 0.0), None)
        hdr = 1
    else:
        a, b = (to_display(buffer(np.clip(ref, 0.0, 1.0), None)),
                to_display(buffer(np.clip(tst, 0.0, 1.0), None)))
        hdr = 0
    flip = oiio.ImageBufAlgo.FLIP_diff(a, b, hdr=hdr)
    if flip.has_error:
        raise RuntimeError(f"OpenImageIO FLIP_diff failed: {flip.geterror()}")
    return float(np.mean(flip.get_pixels(oiio.FLOAT)[:, :, 0]))
