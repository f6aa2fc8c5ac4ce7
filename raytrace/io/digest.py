"""BLAKE2b and SHA-256 without ``hashlib``: its import loads OpenSSL's libcrypto for the
algorithms raytrace never uses (8-24 ms of a render's imports here, ``python -X importtime``).
These are the functions ``hashlib`` itself serves (its ``blake2b`` is ``_blake2.blake2b``; its
``sha256`` OpenSSL's, giving the same digests), from CPython's built-in modules when present."""

from __future__ import annotations

try:
    from _blake2 import blake2b
except ImportError:                 # not CPython's build
    from hashlib import blake2b

try:
    from _sha256 import sha256  # Python 3.11
except ImportError:
    try:
        from _sha2 import sha256  # 3.12 on
    except ImportError:
        from hashlib import sha256

__all__ = ["blake2b", "sha256"]
