"""Shared test set-up: the image-regression plugin, the list of scenes, a temporary mesh cache.

The plugin ``raytrace.testing.plugin`` (``assert_image_matches`` fixture,
``--update-references``) is normally loaded through its ``pytest11`` entry point; an install
made before the entry point named it, or a run with PYTEST_DISABLE_PLUGIN_AUTOLOAD set, gets it
from here instead. The project's scenes and reference paths: raytrace.testing.suite.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from importlib.metadata import entry_points

PLUGIN = "raytrace.testing.plugin"

# The whole suite (and every process it starts) uses a mesh cache of its own, never the user's.
_CACHE = tempfile.mkdtemp(prefix="raytrace-test-cache-")
os.environ["RAYTRACE_CACHE_DIR"] = _CACHE
os.environ.pop("RAYTRACE_NO_CACHE", None)


def pytest_unconfigure(config):
    shutil.rmtree(_CACHE, ignore_errors=True)


if (os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD")
        or not any(ep.value == PLUGIN for ep in entry_points(group="pytest11"))):
    pytest_plugins = [PLUGIN]
