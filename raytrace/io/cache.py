"""The user's cache folder, its switch and its size limit, shared by the set-up caches
(mesh_cache.py's built meshes and packed geometry, scene/documents.py's parsed scene files).

Where: ``RAYTRACE_CACHE_DIR``, else ``$XDG_CACHE_HOME/raytrace``, else ``~/.cache/raytrace``.
Off with ``RAYTRACE_NO_CACHE=1`` (``raytrace ... --no-cache`` and mesh_cache.set_enabled(False)
set it, so the processes a command starts follow it too).

Size: the entries of ``meshes/``, ``packed/`` and ``scenes/`` together are kept under
``RAYTRACE_CACHE_LIMIT`` (bytes, or with a K, M, G or T suffix: ``500M``, ``4G``; 0: no limit),
else ``config.CACHE_LIMIT_BYTES``. After a write (at most every config.CACHE_PRUNE_EVERY_S), if
they take more, the least recently used entries are removed, oldest first, down to
``config.CACHE_PRUNE_TO`` of it (``after_write``, ``prune``); a hit marks its entry used
(``touch``: its modification time). Removing an entry another process has open or
mapped is safe on POSIX (the file lives on until closed); that process's next look-up is a miss.
The ahead-of-time kernels (``kernels/``, config.AOT_KEEP per machine) and the compiled-method
table (``code/``) keep their own bounds.
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING

from .. import config
from ..errors import InputError

if TYPE_CHECKING:
    from pathlib import Path

PRUNED = ("meshes", "packed", "scenes")     # the folders whose entries prune weighs and removes
_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
_STALE_TEMP_S = 3600.0      # a writer's temporary file this old is a crashed write's leftover
stats = {"pruned": 0, "pruned bytes": 0}    # counts, for tests


def cache_dir() -> Path:
    """The cache folder: RAYTRACE_CACHE_DIR, else $XDG_CACHE_HOME/raytrace, else
    ~/.cache/raytrace."""
    from pathlib import Path

    return Path(cache_folder())


def cache_folder() -> str:
    """``cache_dir()`` as a string, without importing pathlib (a compare's code table,
    cli/code_cache.py: pathlib's import was ~10 ms of that command's start-up)."""
    if os.environ.get("RAYTRACE_CACHE_DIR"):
        return os.path.expanduser(os.environ["RAYTRACE_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "raytrace")


def enabled() -> bool:
    """Whether the caches are on (``RAYTRACE_NO_CACHE`` unset, empty or 0)."""
    return os.environ.get("RAYTRACE_NO_CACHE", "") in ("", "0")


def limit() -> int:
    """The size limit in bytes (0: none): ``RAYTRACE_CACHE_LIMIT``, else
    config.CACHE_LIMIT_BYTES. Raises InputError naming the variable for a value that is not a
    size (the caches read it at their first look-up, so a command stops before any work)."""
    text = os.environ.get("RAYTRACE_CACHE_LIMIT", "").strip()
    if not text:
        return int(config.CACHE_LIMIT_BYTES)
    import re

    m = re.fullmatch(r"(\d+(?:\.\d*)?)\s*([KMGT]?)(?:I?B)?", text.upper())
    if m is None:
        raise InputError(f"{text!r} is not a size (bytes, or with K, M, G or T: 500M, 4G; 0 for "
                         "no limit)", "", "RAYTRACE_CACHE_LIMIT")
    return int(float(m[1]) * _UNITS[m[2]])


def touch(path: str | os.PathLike, mtime: float) -> None:
    """Mark the entry at ``path`` (last modified at ``mtime``, from the caller's stat) used now,
    when that is over config.CACHE_TOUCH_S ago: prune removes the least recently used first.
    A read-only folder just keeps the old time."""
    now = time.time()
    if now - mtime > config.CACHE_TOUCH_S:
        try:
            os.utime(path, (now, now))
        except OSError:
            pass


def after_write() -> int:
    """What a cache calls after writing an entry: prune(), at most once every
    config.CACHE_PRUNE_EVERY_S per cache folder (the time of its ``.pruned`` stamp file), so a
    burst of writes scans the folder once. Returns the bytes removed."""
    try:
        root = cache_dir()
        stamp = root / ".pruned"
        if time.time() - stamp.stat().st_mtime < config.CACHE_PRUNE_EVERY_S:
            return 0
    except FileNotFoundError:
        pass
    except OSError:
        return 0
    try:
        stamp.touch()
    except OSError:
        return 0                    # a folder we cannot write: nothing to prune either
    return prune(root)


def prune(root: Path | None = None, max_bytes: int | None = None) -> int:
    """Remove the least recently used entries (oldest modification time first) of ``root``'s
    (cache_dir()) meshes/, packed/ and scenes/ down to config.CACHE_PRUNE_TO of ``max_bytes``
    (limit()) when they take more than it, and crashed writes' temporary files over an hour
    old. Returns the bytes removed. Never raises: a cache that cannot be pruned only grows."""
    from pathlib import Path

    try:
        root = cache_dir() if root is None else Path(root)
        max_bytes = limit() if max_bytes is None else int(max_bytes)
    except InputError:
        return 0                    # said at the look-up that read it (limit())
    now, entries, total, removed = time.time(), [], 0, 0
    for name in PRUNED:
        try:
            with os.scandir(root / name) as it:
                for e in it:
                    try:
                        if not e.is_file(follow_symlinks=False):
                            continue
                        st = e.stat(follow_symlinks=False)
                    except OSError:
                        continue
                    if e.name.startswith(".") and ".tmp" in e.name:
                        if now - st.st_mtime > _STALE_TEMP_S and _remove(e.path):
                            removed += st.st_size
                        continue            # a write in progress: neither counted nor removed
                    entries.append((st.st_mtime, e.path, st.st_size))
                    total += st.st_size
        except OSError:
            continue
    if max_bytes > 0 and total > max_bytes:
        goal = config.CACHE_PRUNE_TO * max_bytes
        for _, path, size in sorted(entries):
            if total <= goal:
                break
            if _remove(path):
                total -= size
                removed += size
                stats["pruned"] += 1
    stats["pruned bytes"] += removed
    return removed


def _remove(path: str) -> bool:
    try:
        os.unlink(path)
        return True
    except OSError:
        return False
