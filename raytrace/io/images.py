"""Image files through OpenImageIO, written atomically (temporary file, then rename).

``.exr``: linear RGB, unclamped; half-float by default (values beyond ±65504 are clamped to the
half range with a warning), 32-bit float with ``float32=True``.
``.png``: clamped to [0, 1], display-encoded, 8 or 16 bits. The plain ``srgb`` display of grey,
RGB or RGBA is encoded and written by png.py (NumPy and zlib: a render's PNG never imports
OpenImageIO); ``aces`` and other channel layouts through OpenImageIO's colour management.
Other extensions OpenImageIO writes (``.tif``, ``.hdr``, ...) are written as float, linear.
OpenImageIO is imported at its first use (``oiio``: 0.05-0.1 s of a process's start).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import config
from ..errors import InputError, OutputError
from . import srgb
from .atomic import atomic_output
from .png import read_png_codes

if TYPE_CHECKING:
    from pathlib import Path

class _Lazy:
    """The module ``name``, imported at the first attribute read (then it replaces this proxy in
    this module's globals, so later reads cost nothing)."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr):
        module = importlib.import_module(self._name)
        globals()["oiio"] = module
        return getattr(module, attr)


oiio = _Lazy("OpenImageIO")

LINEAR = "lin_rec709"      # OCIO built-in config names: linear Rec.709 primaries (sRGB's)
SRGB = "srgb_rec709_scene"  # sRGB transfer function, Rec.709 primaries


@dataclass(frozen=True)
class OutputSettings:
    """How images are written (the commands' output flags): EXR in 32-bit float rather than
    half, PNG bits per channel (8 or 16), ``exposure`` in stops (colour times 2**exposure) and
    the PNG display transform (DISPLAYS)."""

    float32: bool = False
    bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH
    exposure: float = 0.0
    display: str = config.DEFAULT_DISPLAY

    def write(self, path: str | Path, image: np.ndarray, **channels) -> None:
        """write_image with these settings (``channels``: its ``channels``, ``float_channels``)."""
        write_image(path, image, float32=self.float32, bit_depth=self.bit_depth,
                    exposure=self.exposure, display=self.display, **channels)


def write_image(path: str | Path, rgb: np.ndarray, *, float32: bool = False,
                bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH, channels: list[str] | None = None,
                exposure: float = 0.0, display: str = config.DEFAULT_DISPLAY,
                float_channels: tuple[int, ...] = ()) -> None:
    """Write an (H, W, C) linear float image; the format follows the extension.

    ``exposure`` (stops) scales the colour channels (the first three) by ``2**exposure`` in
    every format. ``display`` is the PNG's display transform (``DISPLAYS``). EXR channels in
    ``float_channels`` (depth, ids) are 32-bit float even in a half file. An ``A`` channel is
    the alpha of premultiplied colour.
    """
    path = os.fspath(path)      # os.path, not pathlib: ~10 ms of a compare's start-up
    ext = os.path.splitext(path)[1].lower()
    # no copy of the image unless something changes it: at 4096x4096 each copy is 201 MB
    pixels = np.ascontiguousarray(rgb, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    h, w, c = pixels.shape
    if exposure:
        pixels = pixels.copy()
        pixels[..., :3] *= np.float32(2.0 ** exposure)
    if ext == ".exr":
        fmt = oiio.FLOAT if float32 else oiio.HALF
        if not float32:
            halves = np.ones(c, bool)
            halves[list(float_channels)] = False
            # per channel, by its extremes first: no image-sized temporaries when nothing is over
            over = sum(int(np.count_nonzero(np.abs(plane) > config.HALF_MAX))
                       for plane in (pixels[..., k] for k in np.flatnonzero(halves))
                       if plane.max() > config.HALF_MAX or plane.min() < -config.HALF_MAX)
            if over:
                import logging  # not at the top: compare and its heat map never log

                logging.getLogger("raytrace").warning(
                    "%s: %d values beyond the half-float range (±%g) clamped; use --float to "
                    "keep them", path, over, config.HALF_MAX)
                pixels = np.where(halves, np.clip(pixels, -config.HALF_MAX, config.HALF_MAX),
                                  pixels)
            if float_channels:
                fmt = [oiio.HALF if half else oiio.FLOAT for half in halves]
        buf = buffer(pixels, channels)
    elif ext == ".png":
        if bit_depth not in (8, 16):
            raise InputError("PNG bit depth must be 8 or 16", path, "bit-depth")
        if display == "srgb" and bit_depth == 8 and _plain_layout(c, channels):
            from .png import write_png, write_srgb_png

            if c == 4:
                write_png(path, _straight_srgb(pixels))
            else:
                write_srgb_png(path, pixels)
            return
        fmt = oiio.UINT8 if bit_depth == 8 else oiio.UINT16
        buf = buffer(np.clip(pixels, 0.0, None), channels)
        buf = oiio.ImageBufAlgo.clamp(to_display(buf, display), 0.0, 1.0)
    else:
        fmt = oiio.FLOAT
        buf = buffer(pixels, channels)
    _atomic_write(buf, path, fmt)


def _plain_layout(c: int, channels) -> bool:
    """Whether png.py writes these channels: grey, RGB or RGBA (OpenImageIO's colour
    conversion of grey+alpha is another matter, kept)."""
    if channels is None:
        return c in (1, 3, 4)
    return tuple(channels) in (("Y",), ("R", "G", "B"), ("R", "G", "B", "A"))


def _straight_srgb(pixels: np.ndarray) -> np.ndarray:
    """8-bit levels of premultiplied (H, W, C) colour + alpha (last) as OpenImageIO wrote them:
    the colour un-premultiplied for the transform (alpha 0 keeps it), re-multiplied, clamped to
    [0, 1], and divided again by the clamped alpha (a PNG stores straight alpha): the sRGB of
    ``c / a``, times ``a`` where ``a > 1``."""
    colour, alpha = np.maximum(pixels[..., :-1], 0.0), np.maximum(pixels[..., -1:], 0.0)
    from .png import srgb_encode, to_levels

    y = srgb_encode(np.divide(colour, alpha, out=colour, where=alpha > 0))
    np.multiply(y, alpha, out=y, where=alpha > 1)
    return np.concatenate([to_levels(y), to_levels(np.asarray(alpha, np.float32))], axis=-1)


# Display transforms for PNG, through OpenImageIO's built-in OCIO config. "srgb": the sRGB
# transfer function, values above 1 clip (the plain encoding of a linear image). "aces": the
# config's "ACES 2.0 - SDR 100 nits (Rec.709)" view of its "sRGB - Display", a filmic tone
# curve that rolls highlights off instead of clipping them.
DISPLAYS = ("srgb", "aces")
_OCIO_VIEWS = {"aces": ("sRGB - Display", "ACES 2.0 - SDR 100 nits (Rec.709)")}


def to_display(buf: "oiio.ImageBuf", display: str = "srgb") -> "oiio.ImageBuf":
    """Linear -> display-encoded, with OpenImageIO's colour management (``DISPLAYS``). Alpha
    stays linear; premultiplied colour is un-premultiplied for the transform and re-multiplied."""
    if display == "srgb":
        out = oiio.ImageBufAlgo.colorconvert(buf, LINEAR, SRGB)
    elif display in _OCIO_VIEWS:
        out = oiio.ImageBufAlgo.ociodisplay(buf, *_OCIO_VIEWS[display], LINEAR)
    else:
        raise InputError(f"unknown display transform {display!r} (expected one of "
                         f"{', '.join(DISPLAYS)})")
    if out.has_error:
        raise RuntimeError(f"OpenImageIO colour conversion failed: {out.geterror()}")
    return out


# Files that store sRGB-encoded values (decoded to linear on reading)
SRGB_FILES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class StoredImage:
    """An image file's pixels as stored. ``codes``: the (H, W, C) integers (uint8 or uint16,
    ``bits`` wide) of an sRGB-encoded 8- or 16-bit file without alpha (PNG, JPEG), else None
    and ``pixels`` holds the (H, W, C) float32 linear values (read_image's)."""

    path: str
    codes: np.ndarray | None = None
    bits: int = 0
    pixels: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.codes if self.codes is not None else self.pixels).shape

    def linear(self) -> np.ndarray:
        """(H, W, C) float32 linear values (the codes through the exact sRGB decoding)."""
        if self.codes is None:
            return self.pixels
        return srgb.decode_table(self.bits)[self.codes]

    def linear_rows(self, y0: int, y1: int, out: np.ndarray) -> None:
        """Write rows [y0, y1) of the first three channels of ``linear`` into a planar
        (3, y1 - y0, W) float32 ``out``."""
        if self.codes is None:
            np.copyto(out, self.pixels[y0:y1, :, :3].transpose(2, 0, 1))
        else:
            np.take(srgb.decode_table(self.bits), self.codes[y0:y1, :, :3].transpose(2, 0, 1),
                    out=out, mode="clip")


def read_image(path: str | Path) -> np.ndarray:
    """Read an image as (H, W, C) float32 *linear* values (PNG/JPEG are decoded from sRGB)."""
    return read_stored(path).linear()


def read_stored(path: str | Path) -> StoredImage:
    """Read an image file: the integer codes of an 8- or 16-bit sRGB file without alpha (no
    float conversion, decoded on demand through a table: 6x faster than OpenImageIO's colour
    conversion, and exact), else its linear values as read_image gives them."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError("no such image file", path)
    ext = os.path.splitext(path)[1].lower()
    srgb_file = ext in SRGB_FILES
    if srgb_file:
        codes = read_png_codes(path) if ext == ".png" else None
        if codes is None:
            codes = _read_codes(path)
        if codes is not None:
            return StoredImage(path, codes=codes, bits=8 * codes.itemsize)
    buf = oiio.ImageBuf(path)
    # Read as float: colour-converting an 8-bit buffer in place would store the linear values
    # in 8 bits too (1/255 steps in the darks: 11% error at sRGB level 36).
    buf.read(0, 0, True, oiio.FLOAT)
    if buf.has_error:
        raise InputError(f"cannot read image: {buf.geterror().splitlines()[0]}", path)
    if srgb_file:
        buf = oiio.ImageBufAlgo.colorconvert(buf, SRGB, LINEAR)
    return StoredImage(path, pixels=np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float32))


def _read_codes(path: str) -> np.ndarray | None:
    """The (H, W, C) uint8 or uint16 pixels of an 8- or 16-bit file without alpha, as stored;
    None for anything else (or an error: read_stored's float path reports it)."""
    inp = oiio.ImageInput.open(path)
    if inp is None:
        oiio.geterror()             # (cleared: the float path reads the file again)
        return None
    try:
        spec = inp.spec()
        fmt = {oiio.UINT8: oiio.UINT8, oiio.UINT16: oiio.UINT16}.get(spec.format.basetype)
        if fmt is None or spec.alpha_channel >= 0 or spec.deep:
            return None
        pixels = inp.read_image(0, 0, 0, spec.nchannels, fmt)
        if pixels is None or inp.has_error:
            inp.geterror()
            return None
        pixels = np.asarray(pixels)
        return pixels if pixels.ndim == 3 else pixels.reshape(spec.height, spec.width, -1)
    finally:
        inp.close()


def buffer(pixels: np.ndarray, channels) -> "oiio.ImageBuf":
    """An OpenImageIO buffer of (H, W, C) float32 ``pixels`` with the channel names ``channels``
    (alpha and depth marked as such; four unnamed channels are RGBA)."""
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
    if channels:
        spec.channelnames = tuple(channels)
        if "A" in channels:
            spec.alpha_channel = list(channels).index("A")
        if "Z" in channels:
            spec.z_channel = list(channels).index("Z")
    elif c == 4:
        spec.channelnames = ("R", "G", "B", "A")
        spec.alpha_channel = 3
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, c), pixels)
    return buf


def _atomic_write(buf: "oiio.ImageBuf", path: str, fmt) -> None:
    """Write through a temporary file beside ``path``: an interrupted write never leaves a
    truncated ``path``."""
    with atomic_output(path) as tmp:
        if isinstance(fmt, list):       # one format per channel (EXR: half colour, float ids)
            buf.set_write_format(fmt)
            ok = buf.write(tmp)
        else:
            ok = buf.write(tmp, fmt)
        if not ok:
            raise OutputError(f"cannot write image: {buf.geterror() or oiio.geterror()}", path)
