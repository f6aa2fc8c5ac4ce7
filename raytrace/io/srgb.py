"""The sRGB transfer function (IEC 61966-2-1) in NumPy: float32 encoding and decoding, and the
decoding tables of 8- and 16-bit codes (what a PNG or JPEG stores).

decode(v) = v / 12.92 for v <= 0.04045, ((v + 0.055) / 1.055)^2.4 above;
encode(x) = 12.92 x for x <= 0.0031308, 1.055 x^(1/2.4) - 0.055 above.
Both work without branches (no masks or ``np.where``, the slow part at image sizes): the power
piece of max(v, v0), plus the line's slope times min(v - v0, 0), minus the small step between
the two pieces at v0 (1.3e-6 in encoded values, 1e-8 decoded) where v < v0. Float32 results
are within a few ulps of the float64 formula (tests/test_compare.py).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

_DECODE_KNEE = 0.04045
_ENCODE_KNEE = 0.0031308
# the power piece at the knee minus the line at the knee (float64)
_DECODE_STEP = ((_DECODE_KNEE + 0.055) / 1.055) ** 2.4 - _DECODE_KNEE / 12.92
_ENCODE_STEP = 1.055 * _ENCODE_KNEE ** (1 / 2.4) - 0.055 - 12.92 * _ENCODE_KNEE


def decode(v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear, float32."""
    v = np.asarray(v, np.float32)
    knee = np.float32(_DECODE_KNEE)
    line = np.minimum(v, knee)
    line -= knee
    line *= np.float32(1.0 / 12.92)
    line -= (v < knee) * np.float32(_DECODE_STEP)
    out = np.maximum(v, knee, out=out)
    out += np.float32(0.055)
    out *= np.float32(1.0 / 1.055)
    np.power(out, np.float32(2.4), out=out)
    out += line
    return out


def encode(x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Linear values in [0, 1] -> sRGB-encoded, float32."""
    x = np.asarray(x, np.float32)
    knee = np.float32(_ENCODE_KNEE)
    line = np.minimum(x, knee)
    line -= knee
    line *= np.float32(12.92)
    line -= (x < knee) * np.float32(_ENCODE_STEP)
    out = np.maximum(x, knee, out=out)
    np.power(out, np.float32(1 / 2.4), out=out)
    out *= np.float32(1.055)
    out -= np.float32(0.055)
    out += line
    return out


@lru_cache(maxsize=2)
def decode_table(bits: int) -> np.ndarray:
    """The linear value (float32, from the float64 formula) of each ``bits``-bit code."""
    v = np.arange(2 ** bits, dtype=np.float64) / (2 ** bits - 1)
    return np.where(v <= _DECODE_KNEE, v / 12.92,
                    ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)
