"""PNG files written with zlib and NumPy alone (no OpenImageIO): 8- or 16-bit grey, grey+alpha,
RGB or RGBA, atomically (atomic.py); and the sRGB encoding of linear values to PNG levels.

A render's 8-bit PNG costs this module about 20 ms at 640x480 where OpenImageIO's import, colour
processor and libpng writer took about 0.25 s (docs/performance.md, start-up).

The file: IHDR, the ``sRGB`` chunk with the ``gAMA`` and ``cHRM`` chunks the PNG specification
(11.3.3.5) recommends beside it (the values libpng and OpenImageIO write: gamma 1/2.2, the
Rec.709 primaries and D65 white), one IDAT, IEND. Every row has the Up filter (the row above
subtracted, byte by byte), then deflate at config.PNG_ZLIB_LEVEL.

Reading (``read_png_codes``): 8- and 16-bit grey and RGB files whose rows use the None, Sub or
Up filters (what this module writes), as their stored codes, for ``raytrace compare`` (which
then never imports OpenImageIO). Anything else (palette or alpha colour types, interlacing,
Average or Paeth rows, a bad chunk CRC) returns None: the caller reads the file with
OpenImageIO, which also reports what is wrong with it.
"""

from __future__ import annotations

import struct
import threading
import zlib
from typing import TYPE_CHECKING

import numpy as np

from .. import config
from ..errors import OutputError
from . import srgb
from .atomic import atomic_output

if TYPE_CHECKING:
    from pathlib import Path

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PARALLEL_BYTES = 1 << 18      # deflated on two threads from 256 KiB (a 300x300 RGB image)
_BAND_ROWS = 32                # srgb_png's rows per band: 240 KiB of float32 at 640 RGB pixels
_COLOR_TYPES = {1: 0, 2: 4, 3: 2, 4: 6}      # channels -> PNG colour type (grey, grey+alpha, ...)
_READ_CHANNELS = {0: 1, 2: 3}                 # colour type -> channels, of those read: grey, RGB
_READ_PIECE = 1 << 16                         # inflated bytes per piece of rows read
# sRGB rendering intent 3 (absolute colorimetric, as OpenImageIO's files had); gAMA 45455 is
# 1/2.2 x 100000; cHRM: white, red, green, blue chromaticities x 100000
_SRGB_CHUNKS = (
    (b"sRGB", bytes([3])),
    (b"gAMA", struct.pack(">I", 45455)),
    (b"cHRM", struct.pack(">8I", 31270, 32900, 64000, 33000, 30000, 60000, 15000, 6000)),
)

def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear values -> sRGB-encoded float32 in [0, 1]: srgb.encode (IEC 61966-2-1) of
    ``clamp(x, 0, 1)``, NaN counting as 0."""
    f32 = np.float32
    # one new array, worked in place: each image-sized temporary costs its page faults
    y = np.clip(np.asarray(linear, f32), f32(0.0), f32(1.0))
    nan = np.isnan(y)
    if nan.any():
        y[nan] = 0.0
    return srgb.encode(y, out=y)


def to_levels(values: np.ndarray) -> np.ndarray:
    """Float values -> 8-bit levels, ``round(255 * clamp(v, 0, 1))`` (half up; NaN -> 0).
    ``values`` is overwritten."""
    v = np.clip(values, np.float32(0.0), np.float32(1.0), out=values)
    v *= np.float32(255.0)
    v += np.float32(0.5)
    nan = np.isnan(v)
    if nan.any():
        v[nan] = 0.0
    return v.astype(np.uint8)


def encode_png(levels: np.ndarray, *, srgb: bool = True,
               level: int = config.PNG_ZLIB_LEVEL) -> bytes:
    """The PNG file of (H, W, C) ``levels`` (uint8 or uint16; C = 1 grey, 2 grey+alpha, 3 RGB,
    4 RGBA), with the sRGB chunks when ``srgb``; ``level``: zlib's compression level."""
    if levels.ndim == 2:
        levels = levels[:, :, None]
    h, w, c = levels.shape
    if c not in _COLOR_TYPES or levels.dtype not in (np.uint8, np.uint16) or not (h and w):
        raise ValueError(f"PNG needs (H, W, 1-4) uint8 or uint16 levels, got {levels.shape} "
                         f"{levels.dtype}")
    bits = 8 * levels.dtype.itemsize
    rows = np.ascontiguousarray(levels, ">u2" if bits == 16 else np.uint8)
    rows = rows.reshape(h, -1).view(np.uint8)          # big-endian bytes, one row each
    raw = np.empty((h, rows.shape[1] + 1), np.uint8)
    raw[:, 0] = 2                                      # filter type Up
    raw[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=raw[1:, 1:])  # modulo 256, as the filter wants
    return _file(w, h, bits, c, srgb, _deflate(raw, level))


def _file(w: int, h: int, bits: int, c: int, srgb: bool, idat: bytes) -> bytes:
    """The PNG file: IHDR, the sRGB chunks when ``srgb``, the one IDAT ``idat``, IEND."""
    chunks = [(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, _COLOR_TYPES[c], 0, 0, 0))]
    if srgb:
        chunks += _SRGB_CHUNKS
    chunks += [(b"IDAT", idat), (b"IEND", b"")]
    return SIGNATURE + b"".join(struct.pack(">I", len(body)) + kind + body
                                + struct.pack(">I", zlib.crc32(body, zlib.crc32(kind)))
                                for kind, body in chunks)


def _deflate(raw: np.ndarray, level: int, fill=None) -> bytes:
    """The zlib stream (RFC 1950) of ``raw``'s bytes, (H, stride) uint8. A large image is
    deflated in two halves of rows on two threads (zlib lets go of the GIL), as pigz does: the
    first half's raw deflate ends in a full flush (byte-aligned, no final block), the second's
    is the stream's end, and the Adler-32 is of the whole. ``fill(y0, y1)``, if given, first
    writes raw's rows y0 <= y < y1, on the thread that deflates them."""
    h = raw.shape[0]
    data = raw.reshape(-1).data
    if raw.nbytes < _PARALLEL_BYTES:
        if fill is not None:
            fill(0, h)
        return zlib.compress(data, level)
    mid = h // 2
    parts: list[bytes] = [b"", b""]
    failed: list[BaseException] = []

    def half(k: int, y0: int, y1: int) -> None:
        if fill is not None:
            fill(y0, y1)
        co = zlib.compressobj(level, zlib.DEFLATED, -15)
        parts[k] = co.compress(raw[y0:y1].reshape(-1).data) + co.flush(
            zlib.Z_FULL_FLUSH if k == 0 else zlib.Z_FINISH)

    def first() -> None:
        try:
            half(0, 0, mid)
        except BaseException as exc:  # noqa: BLE001 - raised again on the caller's thread
            failed.append(exc)

    thread = threading.Thread(target=first, name="raytrace-png")
    thread.start()
    try:
        half(1, mid, h)
    finally:
        thread.join()
    if failed:
        raise failed[0]
    return b"\x78\x9c" + parts[0] + parts[1] + struct.pack(">I", zlib.adler32(data))


def srgb_png(pixels: np.ndarray, level: int = config.PNG_ZLIB_LEVEL) -> bytes:
    """``encode_png(to_levels(srgb_encode(pixels)))`` of (H, W, C) linear float32 ``pixels``
    (C = 1 or 3), the same bytes, made on two threads: each encodes, filters and deflates the
    half of the rows that _deflate gives it, in bands of _BAND_ROWS rows (every step is
    elementwise, so a band's levels are the whole image's; band-sized temporaries stay in the
    cache, where image-sized ones cost a page fault per 4 KiB). The second half's Up filter
    starts from the levels of the row above it, computed again."""
    h, w, c = pixels.shape
    width = w * c
    if c not in (1, 3) or h < 2 or h * (width + 1) < _PARALLEL_BYTES:
        return encode_png(to_levels(srgb_encode(pixels)), level=level)
    raw = np.empty((h, width + 1), np.uint8)
    raw[:, 0] = 2                                      # filter type Up

    def fill(y0: int, y1: int) -> None:
        top = max(y0 - 1, 0)                           # the row above the half, for its filter
        levels = np.empty((y1 - top, width), np.uint8)
        for s in range(top, y1, _BAND_ROWS):
            e = min(s + _BAND_ROWS, y1)
            levels[s - top:e - top] = to_levels(srgb_encode(pixels[s:e])).reshape(e - s, width)
        rows = raw[y0:y1, 1:]
        if y0 == 0:
            rows[0] = levels[0]
            np.subtract(levels[1:], levels[:-1], out=rows[1:])
        else:
            np.subtract(levels[1:], levels[:-1], out=rows)

    return _file(w, h, 8, c, True, _deflate(raw, level, fill))


def write_srgb_png(path: str | Path, pixels: np.ndarray) -> None:
    """Write ``srgb_png(pixels)`` to ``path`` atomically (a temporary file, then renamed)."""
    _write(path, srgb_png(pixels))


def write_png(path: str | Path, levels: np.ndarray, *, srgb: bool = True) -> None:
    """Write ``encode_png(levels)`` to ``path`` atomically (a temporary file, then renamed)."""
    _write(path, encode_png(levels, srgb=srgb))


def _write(path: str | Path, data: bytes) -> None:
    try:
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as f:
                f.write(data)
    except OSError as exc:
        raise OutputError(f"cannot write image: {exc.strerror or exc}", str(path)) from None


def read_png_codes(path: str | Path) -> np.ndarray | None:
    """The (H, W, C) uint8 or uint16 codes of a PNG this module reads, else None."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    if not data.startswith(SIGNATURE):
        return None
    header, idat, pos = None, [], len(SIGNATURE)
    while pos + 12 <= len(data):
        (length,) = struct.unpack_from(">I", data, pos)
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length or pos + 12 + length > len(data):
            return None
        (crc,) = struct.unpack_from(">I", data, pos + 8 + length)
        if zlib.crc32(body, zlib.crc32(kind)) != crc:
            return None
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + length
    if header is None or not idat:
        return None
    w, h, depth, colour, compression, filtering, interlace = header
    if (colour not in _READ_CHANNELS or depth not in (8, 16) or compression or filtering
            or interlace or w == 0 or h == 0):
        return None
    c = _READ_CHANNELS[colour]
    stride = 1 + w * c * depth // 8               # bytes per row, its filter type first
    out = _unfiltered(b"".join(idat), h, stride, c * depth // 8)
    if out is None:
        return None
    if depth == 16:
        return out.view(">u2").astype(np.uint16).reshape(h, w, c)
    return out.reshape(h, w, c)


def _unfiltered(stream: bytes, h: int, stride: int, bpp: int) -> np.ndarray | None:
    """The (h, stride - 1) bytes of the zlib ``stream`` of h filtered rows (None, Sub or Up),
    unfiltered; None if the stream is damaged, too short or too long, or has other filters.
    Inflated a few rows at a time, each piece unfiltered while it is in the cache (the whole
    inflated image and a cumulative sum down it took twice as long)."""
    out = np.empty((h, stride - 1), np.uint8)
    inflate = zlib.decompressobj()
    rows = max(1, _READ_PIECE // stride)
    try:
        for y0 in range(0, h, rows):
            n = min(rows, h - y0)
            piece = inflate.decompress(stream, n * stride)
            stream = inflate.unconsumed_tail
            if len(piece) != n * stride:
                return None
            filtered = np.frombuffer(piece, np.uint8).reshape(n, stride)
            for y, kind in enumerate(filtered[:, 0].tolist(), y0):
                row = filtered[y - y0, 1:]
                if kind == 2 and y:                   # Up: plus the row above, mod 256
                    np.add(row, out[y - 1], out=out[y])
                elif kind in (0, 2):                  # None (and Up on the first row)
                    out[y] = row
                elif kind == 1:                       # Sub: a running sum along the row
                    np.cumsum(row.reshape(-1, bpp), axis=0, dtype=np.uint8,
                              out=out[y].reshape(-1, bpp))
                else:                                 # Average or Paeth
                    return None
        if inflate.decompress(stream, 1) or not inflate.eof:     # more rows, or cut short
            return None
    except zlib.error:
        return None
    return out
