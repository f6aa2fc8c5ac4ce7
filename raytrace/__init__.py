"""raytrace: an Embree-backed ray tracer for classic surface shading.

    scene = raytrace.load_scene("scenes/showcase.yaml")
    image = raytrace.render(scene)          # (H, W, 3) float32, linear RGB
    for angle, image in raytrace.turntable(scene, frames=36): ...

``import raytrace`` is cheap: the public names are imported on first use (PEP 562), so a
command or a script pays only for the modules it uses (trimesh, Embree, Numba, Dask).
"""

import sys
import types

from .errors import SceneError

__version__ = "0.1.0"   # the one source: pyproject.toml reads it ([tool.setuptools.dynamic])

# public name -> the module that defines it
_LAZY = {"RenderOptions": "raytrace.render", "prepare": "raytrace.render", "render": "raytrace.render",
         "load_scene": "raytrace.scene", "turntable": "raytrace.turntable"}

__all__ = ["SceneError", "RenderOptions", "load_scene", "prepare", "render", "turntable"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'raytrace' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


class _Package(types.ModuleType):
    """``raytrace.render`` and ``raytrace.turntable`` are the functions, not the submodules of the
    same names: the import system binds a submodule to its package when it first loads it, and
    this keeps the function there instead (the submodule stays in ``sys.modules``)."""

    def __setattr__(self, name, value):
        if name in ("render", "turntable") and isinstance(value, types.ModuleType):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
