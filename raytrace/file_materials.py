"""Materials that come with a mesh file, read from trimesh's visuals.

An OBJ's MTL (trimesh's ``SimpleMaterial``): ``Kd`` -> c_r (``diffuse``), ``Ks`` -> c_p
(``specular``), ``Ns`` -> p (``exponent``); ``illum 0`` and ``illum 1`` (the MTL models without a
highlight) give c_p = 0. The values are MTL's own floats (trimesh keeps them in the material's
``kwargs``; its colour attributes are rounded to 8 bits). A glTF/GLB material (trimesh's
``PBRMaterial``): ``baseColorFactor`` -> c_r, which trimesh stores rounded to 8 bits (error at
most 1/510); glTF has no Phong highlight, so c_p = 0. Textures are not read: a textured material
uses its constant colour. Colours are taken as linear RGB, as both formats define them.
"""

from __future__ import annotations

import numpy as np

from . import config
from .scene import Material


def material_from_visual(visual, file_name: str) -> Material | None:
    """The Material of a trimesh visual, or None when it carries no material from the file.

    The name is ``"<file name>:<material name>"`` so it cannot clash with the scene's names.
    """
    mat = getattr(visual, "material", None)
    if mat is None:
        return None
    kind = type(mat).__name__
    name = f"{file_name}:{getattr(mat, 'name', None) or 'material'}"
    if kind == "SimpleMaterial":
        kw = {k.lower(): v for k, v in (getattr(mat, "kwargs", None) or {}).items()}
        if "kd" not in kw:
            return None                      # trimesh's placeholder, not an MTL entry
        diffuse = _rgb(kw["kd"])
        specular = _rgb(kw.get("ks", 0.0))
        if _illum(kw.get("illum")) in (0, 1):
            specular = (0.0, 0.0, 0.0)
        exponent = _number(kw.get("ns"), config.DEFAULT_EXPONENT)
        return Material(name=name, diffuse=diffuse, specular=specular, exponent=exponent)
    if kind == "PBRMaterial":
        factor = getattr(mat, "baseColorFactor", None)
        if factor is None:
            return None
        rgb = np.asarray(factor, dtype=np.float64)[:3]
        if np.issubdtype(np.asarray(factor).dtype, np.integer):
            rgb = rgb / 255.0
        return Material(name=name, diffuse=_rgb(rgb), specular=(0.0, 0.0, 0.0))
    return None


def _rgb(value) -> tuple[float, float, float]:
    """Three finite non-negative floats (one number means grey); bad values become 0."""
    v = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
    if v.size == 1:
        v = np.repeat(v, 3)
    v = v[:3] if v.size >= 3 else np.pad(v, (0, 3 - v.size))
    v = np.where(np.isfinite(v), np.maximum(v, 0.0), 0.0)
    return tuple(float(x) for x in v)


def _number(value, default: float) -> float:
    try:
        x = float(np.asarray(value, dtype=np.float64).ravel()[0])
    except (TypeError, ValueError, IndexError):
        return default
    return x if np.isfinite(x) and x >= 0 else default


def _illum(value):
    try:
        return int(np.asarray(value).ravel()[0])
    except (TypeError, ValueError, IndexError):
        return None
