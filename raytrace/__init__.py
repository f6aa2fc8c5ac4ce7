"""raytrace: an Embree-backed ray tracer for classic surface shading.

    scene = raytrace.load_scene("scenes/showcase.yaml")
    image = raytrace.render(scene)          # (H, W, 3) float32, linear RGB
    for angle, image in raytrace.turntable(scene, frames=36): ...
"""

from .errors import SceneError
from .render import RenderOptions, prepare, render
from .scene import load_scene
from .turntable import turntable  # the generator; the module is sys.modules["raytrace.turntable"]

__all__ = ["SceneError", "RenderOptions", "load_scene", "prepare", "render", "turntable"]
__version__ = "0.1.0"
