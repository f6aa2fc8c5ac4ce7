"""Image files through OpenImageIO, written atomically (temporary file, then rename).

``.exr``: linear RGB, unclamped; half-float by default (values beyond ±65504 are clamped to the
half range with a warning), 32-bit float with ``float32=True``.
``.png``: clamped to [0, 1], sRGB-encoded by OpenImageIO's colour management, 8 or 16 bits.
Other extensions OpenImageIO writes (``.tif``, ``.hdr``, ...) are written as float, linear.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from . import config
from .errors import SceneError

log = logging.getLogger("raytrace")

LINEAR = "lin_rec709"      # OCIO built-in config names: linear Rec.709 primaries (sRGB's)
SRGB = "srgb_rec709_scene"  # sRGB transfer function, Rec.709 primaries


def write_image(path: str | Path, rgb: np.ndarray, *, float32: bool = False,
                bit_depth: int = config.DEFAULT_PNG_BIT_DEPTH, channels: list[str] | None = None) -> None:
    """Write an (H, W, C) linear float image; the format follows the extension."""
    path = Path(path)
    ext = path.suffix.lower()
    pixels = np.ascontiguousarray(rgb, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    h, w, c = pixels.shape
    if ext == ".exr":
        fmt = oiio.FLOAT if float32 else oiio.HALF
        if not float32:
            over = np.abs(pixels) > config.HALF_MAX
            if over.any():
                log.warning("%s: %d values beyond the half-float range (±%g) clamped; use --float to keep them",
                            path, int(over.sum()), config.HALF_MAX)
                pixels = np.clip(pixels, -config.HALF_MAX, config.HALF_MAX)
        buf = _buffer(pixels, channels)
    elif ext == ".png":
        if bit_depth not in (8, 16):
            raise SceneError("PNG bit depth must be 8 or 16", str(path), "bit-depth")
        fmt = oiio.UINT8 if bit_depth == 8 else oiio.UINT16
        buf = _buffer(np.clip(pixels, 0.0, 1.0), channels)
        buf = to_display(buf)
    else:
        fmt = oiio.FLOAT
        buf = _buffer(pixels, channels)
    _atomic_write(buf, path, fmt)


def to_display(buf: "oiio.ImageBuf") -> "oiio.ImageBuf":
    """Linear -> sRGB-encoded, with OpenImageIO's colour management (alpha left linear)."""
    out = oiio.ImageBufAlgo.colorconvert(buf, LINEAR, SRGB)
    if out.has_error:
        raise RuntimeError(f"OpenImageIO colour conversion failed: {out.geterror()}")
    return out


def read_image(path: str | Path) -> np.ndarray:
    """Read an image as (H, W, C) float32 *linear* values (PNG/JPEG are decoded from sRGB)."""
    path = Path(path)
    if not path.is_file():
        raise SceneError("no such image file", str(path))
    buf = oiio.ImageBuf(str(path))
    # Read as float: colour-converting an 8-bit buffer in place would store the linear values
    # in 8 bits too (1/255 steps in the darks: 11% error at sRGB level 36).
    buf.read(0, 0, True, oiio.FLOAT)
    if buf.has_error:
        raise SceneError(f"cannot read image: {buf.geterror().splitlines()[0]}", str(path))
    if path.suffix.lower() in (".png", ".jpg", ".jpeg"):
        buf = oiio.ImageBufAlgo.colorconvert(buf, SRGB, LINEAR)
    return np.asarray(buf.get_pixels(oiio.FLOAT), dtype=np.float32)


def _buffer(pixels: np.ndarray, channels) -> "oiio.ImageBuf":
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
    if channels:
        spec.channelnames = tuple(channels)
    elif c == 4:
        spec.channelnames = ("R", "G", "B", "A")
        spec.alpha_channel = 3
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, c), pixels)
    return buf


def _atomic_write(buf: "oiio.ImageBuf", path: Path, fmt) -> None:
    """Write to a temporary file beside ``path`` (same extension, so OpenImageIO picks the same
    format), then rename: an interrupted write never leaves a truncated ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    # mkstemp creates the file owner-only; give the image the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        if not buf.write(tmp, fmt):
            raise SceneError(f"cannot write image: {buf.geterror() or oiio.geterror()}", str(path))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
