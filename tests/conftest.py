"""Shared test set-up: the image-regression plugin, and the list of scenes.

The plugin ``raytrace.testing`` (``assert_image_matches`` fixture, ``--update-references``)
is normally loaded through its ``pytest11`` entry point; an install made before the entry point
existed, or a run with PYTEST_DISABLE_PLUGIN_AUTOLOAD set, gets it from here instead.
"""

from __future__ import annotations

import os
from importlib.metadata import entry_points
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
REFERENCES = Path(__file__).resolve().parent / "references"

if (os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD")
        or not any(ep.value == "raytrace.testing" for ep in entry_points(group="pytest11"))):
    pytest_plugins = ["raytrace.testing"]


def scene_files() -> list[Path]:
    """Every scene of the project: each one gets a reference image."""
    return sorted(SCENES.glob("*.yaml"))


def reference_path(scene_file: Path) -> Path:
    return REFERENCES / f"{scene_file.stem}.exr"


def update_command(scene_file: Path) -> str:
    return f"python tools/update_references.py scenes/{scene_file.name}"
