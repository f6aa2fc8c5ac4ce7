"""The user's cache folder and its switch, shared by the set-up caches (mesh_cache.py's built
meshes, scene/documents.py's parsed scene files).

Where: ``RAYTRACE_CACHE_DIR``, else ``$XDG_CACHE_HOME/raytrace``, else ``~/.cache/raytrace``.
Off with ``RAYTRACE_NO_CACHE=1`` (``raytrace ... --no-cache`` and mesh_cache.set_enabled(False)
set it, so the processes a command starts follow it too).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path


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
