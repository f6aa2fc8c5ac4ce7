"""Scenes built in code for the project's tests and tools, as ``scene_from_dict`` dicts.

One builder, :func:`sphere_on_plane`, for the scene most tests measure against a closed form: a
sphere (an icosphere in the renderer; exact in raytrace.analytic) above or on a square ground
plane, directional lights. :func:`showcase_like` is its named variant of the showcase
(silhouette, shadow edge, highlight rim), which the accuracy benchmark and tests share.
:func:`shading_term_scenes`: the panels of docs/shading-model.md's figure.
"""

from __future__ import annotations

import numpy as np

from .suite import SCENES

# the default key light of sphere_on_plane: from above, left and in front (travel direction)
KEY_DIRECTION = (-0.5, -1.0, -0.3)


def sphere_on_plane(width: int = 160, height: int = 120, *, samples: int | None = None,
                    background=None, ambient=None, camera=((0.0, 2.5, 5.0), (0.0, 0.7, 0.0), 40),
                    center=(0.0, 1.0, 0.0), radius: float = 1.0, sphere: dict | None = None,
                    plane: bool = True, floor=(0.0, 0.0, 0.0), plane_size: float = 8.0,
                    plane_normal=(0, 1, 0), plane_material: str | None = None, lights=None,
                    materials: dict | None = None, extra_objects=(), scale: float = 1.0,
                    shift: float = 0.0) -> dict:
    """A sphere of ``radius`` at ``center`` over a square plane (side ``plane_size``) through
    ``floor``, seen from ``camera`` = (position, look_at, vertical fov in degrees), as a dict for
    ``raytrace.scene.scene_from_dict``.

    ``sphere``: further keys of the sphere (``subdivisions``, ``normals``, ``material``, ...);
    ``plane=False`` leaves the plane out; ``plane_normal=None`` leaves the plane's normal key to
    its default. ``lights``: the scene's lights (default: one directional light along
    ``KEY_DIRECTION`` casting shadows). ``samples``, ``background``, ``ambient``: the image's and
    scene's keys, left out (to their defaults) when None. ``scale`` and ``shift`` move the whole
    scene but its lights: every position p becomes ``shift * (1, 1, 1) + scale * p``, radius and
    plane size are multiplied by ``scale`` (at 1 and 0 the numbers are the ones given).
    """
    t = np.full(3, float(shift))

    def place(p):
        return (t + np.asarray(p, dtype=np.float64) * scale).tolist()

    objects = [{"shape": "sphere", "center": place(center), "radius": radius * scale,
                **(sphere or {})}]
    if plane:
        floor_object = {"shape": "plane", "center": place(floor), "size": plane_size * scale}
        if plane_normal is not None:
            floor_object["normal"] = list(plane_normal)
        if plane_material is not None:
            floor_object["material"] = plane_material
        objects.append(floor_object)
    objects.extend(extra_objects)
    image = {"width": width, "height": height}
    if samples is not None:
        image["samples"] = samples
    if background is not None:
        image["background"] = list(background)
    position, look_at, fov = camera
    d = {"camera": {"position": place(position), "look_at": place(look_at), "fov": fov},
         "image": image,
         "lights": list(lights) if lights is not None else [
             {"type": "directional", "direction": list(KEY_DIRECTION), "shadows": True}],
         "materials": dict(materials or {}),
         "objects": objects}
    if ambient is not None:
        d["ambient"] = ambient
    return d


# the showcase's lights: a warm key casting shadows, a cool fill from the other side
SHOWCASE_KEY = {"direction": [-0.6, -1.0, -0.5], "color": [1.0, 0.96, 0.9], "shadows": True}
SHOWCASE_FILL = {"direction": [0.8, -0.4, 0.3], "color": [0.2, 0.25, 0.35], "shadows": False}


def showcase_like(width: int = 64, height: int = 48, samples: int = 16, subdivisions: int = 6, *,
                  sphere: dict | None = None, diffuse_only: bool = False) -> dict:
    """A Blinn-Phong sphere (material ``ball``) of radius 0.7 resting on a 40-wide ground plane
    (``floor``), a key light with shadows and a fill light: every discontinuity of the showcase.
    ``diffuse_only``: Lambert only, the key light alone, no ambient or background (the scene
    Mitsuba renders alike). ``sphere``: further keys of the sphere (``normals``, ...)."""
    ball = {"diffuse": [0.8, 0.55, 0.45]}
    if not diffuse_only:
        ball.update(specular=0.5, exponent=64)
    return sphere_on_plane(
        width, height, samples=samples,
        background=None if diffuse_only else (0.02, 0.02, 0.03),
        ambient=None if diffuse_only else [0.06, 0.06, 0.07],
        camera=((0.0, 1.4, 4.2), (0.0, 0.7, 0.0), 35), center=(0, 0.7, 0), radius=0.7,
        # an exact sphere (sphere={"exact": True}) takes no subdivisions
        sphere={**({} if (sphere or {}).get("exact") else {"subdivisions": subdivisions}),
                "material": "ball", **(sphere or {})},
        plane_size=40, plane_material="floor",
        lights=[dict(SHOWCASE_KEY)] if diffuse_only else [dict(SHOWCASE_KEY), dict(SHOWCASE_FILL)],
        materials={"ball": ball, "floor": {"diffuse": 0.6}})


# The figure of docs/shading-model.md (tools/shading_terms.py, tests/test_docs.py): the teapot of
# scenes/turntable.yaml under one shadowed directional light from the right, once per term.
TERMS_DIFFUSE = [0.55, 0.12, 0.08]
TERMS_SPECULAR = 0.6
TERMS_EXPONENT = 32
TERMS_AMBIENT = 0.12
TERMS_LIGHT = {"type": "directional", "direction": [-1.0, -0.45, -0.35], "color": [1.0, 0.97, 0.92]}

# (label, formula, material changes (None: the key removed), ambient, lit)
SHADING_TERMS = [
    ("ambient", "c_r c_a", {"specular": 0}, TERMS_AMBIENT, False),
    ("Lambert", "c_r c_l V max(0, n·l)", {"specular": 0}, 0.0, True),
    ("two-sided", "c_r c_l V |n·l|", {"specular": 0, "two_sided": True}, 0.0, True),
    ("Phong highlight", "c_p c_l V max(0, e·r)^p", {"diffuse": 0, "highlight": "phong"}, 0.0, True),
    ("Blinn-Phong highlight", "c_p c_l V max(0, n·h)^p", {"diffuse": 0}, 0.0, True),
    ("sum", "ambient + Lambert + Blinn-Phong", {}, TERMS_AMBIENT, True),
    ("Gooch", "t k_warm + (1 - t) k_cool", {"model": "gooch", "specular": None, "exponent": None,
                                            "highlight": None, "silhouette": 0.2}, 0.0, True),
]


def shading_term_scene(width: int, height: int, samples: int, changes: dict, ambient: float,
                       lit: bool) -> dict:
    """The teapot with the figure's material changed by ``changes``, lit or not."""
    material = {"diffuse": TERMS_DIFFUSE, "specular": TERMS_SPECULAR, "exponent": TERMS_EXPONENT,
                "highlight": "blinn-phong"}
    material.update(changes)
    material = {k: v for k, v in material.items() if v is not None}
    return {
        "camera": {"position": [0.0, 1.2, 3.4], "look_at": [0.0, 0.42, 0.0], "fov": 26},
        "image": {"width": width, "height": height, "samples": samples, "background": [0, 0, 0]},
        "ambient": ambient,
        "lights": [TERMS_LIGHT] if lit else [],
        "materials": {"glaze": material},
        "objects": [{"mesh": str(SCENES / "meshes" / "teapot.obj"), "material": "glaze",
                     "normals": "smooth",
                     "transform": {"scale": 0.3, "translate": [-0.065, 0.0, 0.0]}}],
    }


def shading_term_scenes(width: int, height: int, samples: int) -> list[tuple[str, str, dict]]:
    """(label, formula, scene dict) of every panel of the figure, in order."""
    return [(label, formula, shading_term_scene(width, height, samples, changes, ambient, lit))
            for label, formula, changes, ambient, lit in SHADING_TERMS]
