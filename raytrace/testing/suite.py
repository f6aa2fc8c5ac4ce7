"""The project's own regression suite: its scenes, where their references live, and how a
reference is rendered (tests/test_regression.py, tools/update_references.py and
tools/measure_thresholds.py all render through here, so they render alike).

``CHECKOUT`` is the project folder this package runs from: the suite, the tools and the reports
of docs/benchmarks/ use a checkout with an editable install (``pip install -e``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import config

CHECKOUT = Path(__file__).resolve().parents[2]
SCENES = CHECKOUT / "scenes"
REFERENCES = CHECKOUT / "tests" / "references"


def scene_files() -> list[Path]:
    """Every scene of the project: each one gets a reference image."""
    return sorted(SCENES.glob("*.yaml"))


def reference_path(scene_file: Path) -> Path:
    """The reference image of a scene file: ``tests/references/<stem>.exr`` (half float)."""
    return REFERENCES / f"{Path(scene_file).stem}.exr"


def update_command(scene_file: Path) -> str:
    """The command that (re)writes a scene's reference."""
    return f"python tools/update_references.py scenes/{Path(scene_file).name}"


def reference_scene(scene):
    """The scene at the reference size: ``config.REFERENCE_WIDTH`` wide, the scene's aspect
    ratio, at most ``config.REFERENCE_MAX_SAMPLES`` samples per pixel."""
    w, h = scene.image.width, scene.image.height
    width = config.REFERENCE_WIDTH
    height = max(1, round(width * h / w))
    return scene.with_image(width=width, height=height,
                            samples=min(scene.image.samples, config.REFERENCE_MAX_SAMPLES))


def render_reference(scene, threads: int | None = None, prepared=None) -> np.ndarray:
    """Render ``scene`` (a Scene, already at reference size) the way its reference is made.
    ``prepared``: a ``render.prepare`` of a scene with the same geometry and materials."""
    from ..pipeline.render import render

    # the colour only: a scene's AOV channels (aov.py) are checked against the colour and closed
    # forms in tests/test_features.py
    return render(scene, threads=threads, prepared=prepared)[..., :3]
