"""The parsed-document cache: a YAML file's parsed document, stored as JSON keyed by the file's
bytes, so a second read of the same scene skips PyYAML altogether (its import, 40-50 ms, is
most of a scene's loading; docs/performance.md, start-up).

What is cached is exactly what PyYAML's safe loader returned, when that is plain JSON data
(mappings with string keys, lists, strings, integers, floats, booleans, null); anything else
(dates, binary, non-string keys) is not cached and parses every time. The key (BLAKE2b-256) is
of the file's bytes, this cache's format, the raytrace version and the installed PyYAML
(its ``__init__.py``'s size and modification time: an upgrade is another key). An entry is
one line ``RTSCENE <format> <key> <CRC-32 of the rest>`` then the JSON; a truncated, corrupt or
mismatched entry is parsed again and rewritten, never used. Entries are written atomically
(io/atomic.py); the folder and the switch are io/cache.py's (``--no-cache``,
``RAYTRACE_NO_CACHE``, ``RAYTRACE_CACHE_DIR``). Any error of the cache itself costs only the
parse.
"""

from __future__ import annotations

import json
import logging
import math
import os
import zlib
from pathlib import Path

from ..io import cache
from ..io.digest import blake2b

FORMAT = 1
_MAGIC = "RTSCENE"
_MISSING = object()

log = logging.getLogger("raytrace")
stats = {"hits": 0, "misses": 0, "rebuilt": 0}      # counts, for tests


def load(data: bytes, parse):
    """The document of a file whose bytes are ``data``: from the cache, else ``parse()``
    (which may raise; nothing is stored then), stored for the next time when plain."""
    if not cache.enabled():
        return parse()
    cache.limit()                   # a bad RAYTRACE_CACHE_LIMIT stops the command here
    try:
        key = _key(data)
        path = cache.cache_dir() / "scenes" / f"{key}.json"
    except Exception as exc:                   # noqa: BLE001 - the cache must never fail a load
        log.debug("scene cache: no key: %s", exc)
        return parse()
    found = _read(path, key)
    if found is not _MISSING:
        stats["hits"] += 1
        return found
    stats["rebuilt" if path.exists() else "misses"] += 1
    doc = parse()
    if _plain(doc):
        _write(path, key, doc)
    return doc


def _key(data: bytes) -> str:
    from .. import __version__

    h = blake2b(digest_size=32)
    h.update(f"{FORMAT}\0{__version__}\0{_yaml_identity()}\0".encode())
    h.update(data)
    return h.hexdigest()


_identity = None


def _yaml_identity() -> str:
    """The installed PyYAML, without importing it: its package file's path, size and mtime."""
    global _identity
    if _identity is None:
        import importlib.util

        spec = importlib.util.find_spec("yaml")
        if spec is None or not spec.origin:
            raise OSError("PyYAML not found")
        st = os.stat(spec.origin)
        _identity = f"{spec.origin}\0{st.st_size}\0{st.st_mtime_ns}"
    return _identity


def _plain(value) -> bool:
    """Whether JSON holds ``value`` exactly (types included; finite floats: JSON has no inf)."""
    kind = type(value)
    if value is None or kind in (str, int, bool):
        return True
    if kind is float:
        return math.isfinite(value)
    if kind is list:
        return all(_plain(v) for v in value)
    if kind is dict:
        return all(type(k) is str and _plain(v) for k, v in value.items())
    return False


def _read(path: Path, key: str):
    try:
        with open(path, "rb") as f:
            raw, mtime = f.read(), os.fstat(f.fileno()).st_mtime
    except OSError:
        return _MISSING
    try:
        head, _, body = raw.partition(b"\n")
        magic, fmt, entry_key, crc = head.decode("ascii").split(" ")
        if magic != _MAGIC or int(fmt) != FORMAT or entry_key != key:
            raise ValueError("another format or key")
        if int(crc, 16) != zlib.crc32(body):
            raise ValueError("checksum mismatch")
        doc = json.loads(body)
    except Exception as exc:                  # noqa: BLE001 - anything wrong: parse again
        log.debug("scene cache: %s: %s, parsing again", path, exc)
        return _MISSING
    cache.touch(path, mtime)
    return doc


def _write(path: Path, key: str, doc) -> None:
    try:
        from ..io.atomic import atomic_output

        body = json.dumps(doc, ensure_ascii=False, allow_nan=False).encode("utf-8")
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as f:
                f.write(f"{_MAGIC} {FORMAT} {key} {zlib.crc32(body):08x}\n".encode("ascii"))
                f.write(body)
    except Exception as exc:                  # noqa: BLE001 - a read-only cache: parse next time
        log.debug("scene cache: cannot write %s: %s", path, exc)
        return
    cache.after_write()
