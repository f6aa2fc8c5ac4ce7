"""Materials that come with a mesh file, read from trimesh's visuals.

An OBJ's MTL (trimesh's ``SimpleMaterial``): ``Kd`` -> c_r (``diffuse``), ``Ks`` -> c_p
(``specular``), ``Ns`` -> p (``exponent``); ``illum 0`` and ``illum 1`` (the MTL models without a
highlight) give c_p = 0. The values are MTL's own floats (trimesh keeps them in the material's
``kwargs``; its colour attributes are rounded to 8 bits). A glTF/GLB material (trimesh's
``PBRMaterial``): ``baseColorFactor`` -> c_r, which trimesh stores rounded to 8 bits (error at
most 1/510); glTF has no Phong highlight, so c_p = 0. Colours are taken as linear RGB, as both
formats define them.

Diffuse textures (``file_textures``): an MTL's ``map_Kd`` (the file, relative to the MTL; it
multiplies ``Kd``), a glTF's ``baseColorTexture`` (multiplying ``baseColorFactor``). A map_Kd
file is named by its path (read later through OpenImageIO, textures.py); a glTF image comes
decoded by trimesh (Pillow; embedded in a GLB or beside a .gltf) and is named
``<mesh path>#<n>``. A texture the file names that is missing or unreadable is an error
naming the material and the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import config
from .errors import SceneError
from .scene.model import Material


def material_from_visual(visual, file_name: str, texture: str = "") -> Material | None:
    """The Material of a trimesh visual, or None when it carries no material from the file.

    The name is ``"<file name>:<material name>"`` so it cannot clash with the scene's names;
    ``texture`` becomes its ``diffuse_texture`` (file_textures).
    """
    mat = getattr(visual, "material", None)
    if mat is None:
        return None
    kind = type(mat).__name__
    name = f"{file_name}:{getattr(mat, 'name', None) or 'material'}"
    if kind == "SimpleMaterial":
        kw = {k.lower(): v for k, v in (getattr(mat, "kwargs", None) or {}).items()}
        if "kd" not in kw and not texture:
            return None                      # trimesh's placeholder, not an MTL entry
        diffuse = _rgb(kw.get("kd", 1.0))    # a map_Kd without Kd: the texture alone
        specular = _rgb(kw.get("ks", 0.0))
        if _illum(kw.get("illum")) in (0, 1):
            specular = (0.0, 0.0, 0.0)
        exponent = _number(kw.get("ns"), config.DEFAULT_EXPONENT)
        return Material(name=name, diffuse=diffuse, specular=specular, exponent=exponent,
                        diffuse_texture=texture)
    if kind == "PBRMaterial":
        factor = getattr(mat, "baseColorFactor", None)
        if factor is None:
            if not texture:
                return None
            factor = (1.0, 1.0, 1.0)     # glTF's default factor: the texture alone
        rgb = np.asarray(factor, dtype=np.float64)[:3]
        if np.issubdtype(np.asarray(factor).dtype, np.integer):
            rgb = rgb / 255.0
        return Material(name=name, diffuse=_rgb(rgb), specular=(0.0, 0.0, 0.0),
                        diffuse_texture=texture)
    return None


def file_textures(path: Path, parts, scene_file: str = "", key: str = ""):
    """({part index: diffuse_texture}, {"<path>#<n>": (H, W, 3) uint8}) of a mesh file's parts.

    OBJ: each part's MTL material's ``map_Kd`` (parsed here: trimesh drops a missing map
    silently), checked to exist. glTF/GLB: each part's ``baseColorTexture`` as trimesh
    decoded it; an image URI of a .gltf that is missing on disk is an error too."""
    maps, embedded = {}, {}
    suffix = path.suffix.lower()
    if suffix == ".obj":
        named = obj_diffuse_maps(path)
        for i, m in enumerate(parts):
            mat = getattr(m.visual, "material", None)
            tex = named.get(getattr(mat, "name", None))
            if tex is None:
                continue
            if not tex.is_file():
                raise SceneError(f"material {path.name}:{mat.name}: texture file not found: {tex}",
                                 scene_file, key)
            maps[i] = str(tex)
    elif suffix in (".gltf", ".glb"):
        if suffix == ".gltf":
            _check_gltf_images(path, scene_file, key)
        seen = {}
        for i, m in enumerate(parts):
            image = getattr(getattr(m.visual, "material", None), "baseColorTexture", None)
            if image is None:
                continue
            if id(image) not in seen:
                ident = f"{path}#{len(seen)}"
                try:
                    embedded[ident] = np.ascontiguousarray(np.asarray(image.convert("RGB"),
                                                                      dtype=np.uint8))
                except Exception as exc:  # noqa: BLE001 - Pillow raises many types
                    raise SceneError("material "
                                     f"{path.name}:{getattr(m.visual.material, 'name', '')}: "
                                     f"cannot read its baseColorTexture: {exc}", scene_file,
                                     key) from None
                seen[id(image)] = ident
            maps[i] = seen[id(image)]
    return maps, embedded


def obj_diffuse_maps(path: Path) -> dict:
    """{material name: map_Kd path} of the MTL files an OBJ names (``mtllib``); the map's file
    name is the last word of its line (options such as ``-s 1 1 1`` come before it)."""
    found = {}
    try:
        with open(path, "rb") as f:
            libs = [w for line in f if line.lstrip().startswith(b"mtllib")
                    for w in line.decode("utf-8", "replace").split("#")[0].split()[1:]]
    except OSError:
        return found
    for lib in libs:
        mtl = path.parent / lib
        try:
            text = mtl.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        current = None
        for line in text.splitlines():
            words = line.split("#", 1)[0].split()
            if len(words) >= 2 and words[0] == "newmtl":
                current = " ".join(words[1:])
            elif len(words) >= 2 and words[0].lower() == "map_kd" and current is not None:
                found[current] = mtl.parent / words[-1]
    return found


def _check_gltf_images(path: Path, scene_file: str, key: str) -> None:
    """SceneError for a material whose baseColorTexture's image file (a URI) is missing."""
    import json
    from urllib.parse import unquote

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        for mat in doc.get("materials", []):
            index = mat.get("pbrMetallicRoughness", {}).get("baseColorTexture", {}).get("index")
            if index is None:
                continue
            source = doc["textures"][index].get("source")
            uri = doc["images"][source].get("uri", "") if source is not None else ""
            if uri and not uri.startswith("data:") and not (path.parent / unquote(uri)).is_file():
                raise SceneError(f"material {path.name}:{mat.get('name', index)}: texture file not "
                                 "found: "
                                 f"{path.parent / unquote(uri)}", scene_file, key)
    except (ValueError, KeyError, IndexError, TypeError, AttributeError, OSError):
        return   # trimesh reports a malformed file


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
