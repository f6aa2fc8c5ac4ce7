"""8- and 16-bit grey and RGB PNGs read with zlib and NumPy alone, when their rows use the
None, Sub or Up filters (what io/png.py writes: Up): the stored codes, with no OpenImageIO
(whose import is 0.05-0.1 s of ``raytrace compare``). Anything else (palette or alpha
colour types, interlacing, Average or Paeth rows, a bad chunk CRC) returns None: the caller
reads the file with OpenImageIO, which also reports what is wrong with it.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3}              # colour type -> channels: grey, RGB


def read_png_codes(path: str | Path) -> np.ndarray | None:
    """The (H, W, C) uint8 or uint16 codes of a PNG this module reads, else None."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return None
    if not data.startswith(_SIGNATURE):
        return None
    header, idat, pos = None, [], len(_SIGNATURE)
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
    if (colour not in _CHANNELS or depth not in (8, 16) or compression or filtering
            or interlace or w == 0 or h == 0):
        return None
    c = _CHANNELS[colour]
    bpp = c * depth // 8                      # bytes per pixel
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error:
        return None
    if len(raw) != h * (1 + w * bpp):
        return None
    rows = np.frombuffer(raw, np.uint8).reshape(h, 1 + w * bpp)
    kinds, filtered = rows[:, 0], rows[:, 1:]
    if kinds.max() > 2:                       # Average or Paeth rows
        return None
    if (kinds == 2).all():                    # all Up: a running sum down the rows, mod 256
        out = np.cumsum(filtered, axis=0, dtype=np.uint8)
    else:
        out = np.empty((h, w * bpp), np.uint8)
        for y, kind in enumerate(kinds.tolist()):
            if kind == 0:
                out[y] = filtered[y]
            elif kind == 1:                   # Sub: a running sum along the row, per byte
                np.cumsum(filtered[y].reshape(w, bpp), axis=0, dtype=np.uint8,
                          out=out[y].reshape(w, bpp))
            elif y:
                np.add(filtered[y], out[y - 1], out=out[y])
            else:
                out[y] = filtered[y]
    if depth == 16:
        return out.view(">u2").astype(np.uint16).reshape(h, w, c)
    return out.reshape(h, w, c)
