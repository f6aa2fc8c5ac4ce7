"""raytrace: an Embree-backed ray tracer for classic surface shading.

    scene = raytrace.load_scene("scenes/showcase.yaml")
    image = raytrace.render(scene)          # (H, W, 3) float32, linear RGB
    for angle, image in raytrace.turntable(scene, frames=36): ...

``import raytrace`` is cheap: the public names are imported on first use (PEP 562), so a
command or a script pays only for the modules it uses (trimesh, Embree, Numba, Dask). The
modules behind them: framing (load_scene), pipeline.render, pipeline.prepare, pipeline.options,
turntables.orbit (docs/architecture.md).
"""

from .errors import ClusterError, InputError, OutputError, SceneError

__version__ = "0.1.0"   # the one source: pyproject.toml reads it ([tool.setuptools.dynamic])

# public name -> the module that defines it
_LAZY = {"RenderOptions": "raytrace.pipeline.options", "RenderStats": "raytrace.pipeline.options",
         "prepare": "raytrace.pipeline.prepare", "render": "raytrace.pipeline.render",
         "load_scene": "raytrace.framing", "scene_from_dict": "raytrace.framing",
         "turntable": "raytrace.turntables.orbit"}

__all__ = ["InputError", "SceneError", "OutputError", "ClusterError", "RenderOptions",
           "RenderStats", "load_scene", "scene_from_dict", "prepare", "render", "turntable"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'raytrace' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
