"""The import rule of docs/architecture.md, read from the code: every ``import`` of every module of
the package (function-level lazy imports included) goes one way,

    scene → stages → pipeline → turntables → distributed → cli

``io``, ``errors`` and ``config`` may be used from anywhere and import only each other; nothing
imports ``cli``; ``testing`` may import anything but ``cli``, and nothing in the library imports
``testing``. The checker is held to a tree with wrong-way imports planted in it (perturbations).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "raytrace"

# The layers, lowest first; a module may import its own layer and those before it.
LAYERS = ("scene", "stages", "pipeline", "turntables", "distributed", "cli")
# Modules of the package's top level that are stages (scene/ → here → pipeline/).
STAGES = {"geometry", "file_materials", "mesh_cache", "framing", "accel", "embree4",
          "embree4_scene", "camera",
          "surface", "lights", "shading", "analytic", "textures", "texture_kernels", "kernels"}
# Usable from anywhere: they import only each other.
BASE = {"io", "errors", "config"}


def layer_of(module: str) -> str:
    """The layer of a dotted module name of the package (``raytrace.pipeline.aot`` →
    pipeline)."""
    parts = module.split(".")
    if parts[0] != "raytrace":
        raise ValueError(module)
    if len(parts) == 1:
        return "api"                      # raytrace/__init__.py: the lazy public names
    head = parts[1]
    if head in ("scene", "pipeline", "turntables", "distributed", "cli", "testing"):
        return head
    if head == "__main__":
        return "cli"
    if head in BASE:
        return "base"
    if head in STAGES:
        return "stages"
    raise LookupError(f"{module}: not in any layer: add it to tests/test_layout.py and "
                      "docs/architecture.md")


def allowed(importer: str, imported: str) -> bool:
    a, b = layer_of(importer), layer_of(imported)
    if b == "cli":
        return a == "cli"                 # nothing imports the CLI but the CLI
    if b == "testing":
        return a == "testing"             # nothing in the library imports testing
    if a == "testing":
        return True
    if a == "base":
        return b == "base" or imported == "raytrace"   # io, errors, config: only each other
    if b in ("base", "api"):
        return True                       # e.g. ``from .. import __version__``
    if a == "api":
        return True
    return LAYERS.index(b) <= LAYERS.index(a)


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(module: str, source: str, is_package: bool,
               known: set[str]) -> list[tuple[int, str]]:
    """(line, dotted module) of every import in ``source``, at any depth (lazy ones too), of the
    package's own modules; ``from . import x`` counts as the module ``x`` when there is one."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                found.append((node.lineno, sub if sub in known else target))
    return [(line, m) for line, m in found if m == "raytrace" or m.startswith("raytrace.")]


def sources_of(root: Path) -> dict[str, tuple[str, bool]]:
    return {module_name(p, root): (p.read_text(encoding="utf-8"), p.name == "__init__.py")
            for p in sorted(root.rglob("*.py"))}


def violations(sources: dict[str, tuple[str, bool]]) -> list[str]:
    """Every wrong-way import of ``sources`` (module → (source, is a package)), one line each."""
    known = set(sources)
    out = []
    for module, (source, is_package) in sorted(sources.items()):
        for line, imported in imports_of(module, source, is_package, known):
            if not allowed(module, imported):
                out.append(f"{module}:{line} imports {imported} "
                           f"({layer_of(module)} → {layer_of(imported)})")
    return out


@pytest.fixture(scope="module")
def tree():
    return sources_of(PACKAGE)


def test_every_module_is_in_a_layer_and_every_import_goes_the_right_way(tree):
    assert len(tree) >= 40, sorted(tree)               # the checker sees the whole package
    for module in tree:
        layer_of(module)                               # LookupError names an unplaced module
    assert violations(tree) == []


def test_the_checker_reads_real_imports_lazy_ones_included(tree):
    """It resolves relative imports (one and two dots, ``from . import x``) and function-level
    ones: known edges of the tree are among those it reads."""
    def edges(module):
        source, is_package = tree[module]
        return {m for _, m in imports_of(module, source, is_package, set(tree))}

    assert ({"raytrace.pipeline.prepare", "raytrace.pipeline.fused", "raytrace.camera"}
            <= edges("raytrace.pipeline.render"))
    assert "raytrace.pipeline.aot" in edges("raytrace.pipeline.fused")  # lazy: from . import aot
    assert "raytrace.pipeline.tile_kernel" in edges("raytrace.pipeline.aot")  # lazy
    assert "raytrace.pipeline.warmup" in edges("raytrace.cli.render")  # lazy, in cmd_render
    assert "raytrace.config" in edges("raytrace.scene.model")  # from .. import config


@pytest.mark.parametrize("module, source, wrong", [
    # a scene module reaching into a stage, lazily (what scene.py did with geometry)
    ("raytrace.scene.load", "def f():\n    from ..geometry import build_for_framing\n",
     "raytrace.geometry"),
    # a stage importing the pipeline
    ("raytrace.camera", "from .pipeline.options import RenderOptions\n",
     "raytrace.pipeline.options"),
    # the pipeline importing turntables, and turntables importing the cluster code
    ("raytrace.pipeline.render", "from ..turntables import orbit\n", "raytrace.turntables.orbit"),
    ("raytrace.turntables.folder", "def f():\n    from ..distributed.runner import run_batch\n",
     "raytrace.distributed.runner"),
    # a library module importing the CLI, absolutely
    ("raytrace.distributed.runner", "import raytrace.cli.common\n", "raytrace.cli.common"),
    # io is used from anywhere, so it may not import a layer
    ("raytrace.io.images", "from ..pipeline.aov import layout_of\n", "raytrace.pipeline.aov"),
    # the library importing the test helpers
    ("raytrace.geometry", "from .testing import reference_scene\n", "raytrace.testing"),
    # the test helpers importing the CLI
    ("raytrace.testing.stress", "from ..cli.main import main\n", "raytrace.cli.main"),
])
def test_the_checker_flags_a_planted_wrong_way_import(tree, module, source, wrong):
    planted = dict(tree)
    old, is_package = planted.get(module, ("", False))
    planted[module] = (old + "\n" + source, is_package)
    found = violations(planted)
    assert len(found) == 1 and f"imports {wrong} " in found[0], found


def test_the_checker_lets_the_right_way_pass(tree):
    planted = dict(tree)
    for module, source in [("raytrace.cli.render", "from ..distributed import runner\n"),
                           ("raytrace.distributed.tasks", "from ..scene.model import Scene\n"),
                           ("raytrace.scene.model", "from ..io.images import write_image\n"),
                           ("raytrace.testing.stress", "from ..distributed import runner\n")]:
        old, is_package = planted[module]
        planted[module] = (old + "\n" + source, is_package)
    assert violations(planted) == []


def test_a_new_module_must_be_placed_in_a_layer():
    with pytest.raises(LookupError, match="raytrace.newthing"):
        layer_of("raytrace.newthing")
