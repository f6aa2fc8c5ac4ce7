"""The small real changes the project's regression suite must catch (tests/test_regression.py,
tools/measure_thresholds.py): the key light turned, highlight exponents scaled (in the scene's
materials and in an OBJ's MTL, through a rewritten copy), the normal mode switched. Sizes:
``config.PERTURB_LIGHT_DEGREES``, ``config.PERTURB_EXPONENT_FACTOR``.
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import config
from ..turntables.orbit import rotation


def rotate_light(light, degrees: float, pivot=(0.0, 0.0, 0.0)):
    """The light turned by ``degrees``: a directional (or spot) light's direction tilts about
    the axis perpendicular to it and to y (it rises or sinks); a point or spot light's position
    turns about the vertical axis through ``pivot``."""
    changes = {}
    if light.type in ("directional", "spot"):
        d = np.asarray(light.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        axis = np.cross(d, [0.0, 1.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(d, [1.0, 0.0, 0.0])
        changes["direction"] = tuple(float(x) for x in rotation(axis, degrees) @ d)
    if light.type in ("point", "spot"):
        rel = np.asarray(light.position, dtype=np.float64) - pivot
        changes["position"] = tuple(float(x) for x in rotation((0.0, 1.0, 0.0), degrees) @ rel
                                    + pivot)
    return replace(light, **changes)


def _key_light(scene) -> int:
    """Index of the light that most likely dominates: the largest colour times intensity
    (point and spot lights divided by their squared distance to the camera's target)."""
    target = np.asarray(scene.camera.look_at)

    def strength(light):
        s = max(light.color) * light.intensity
        if light.type != "directional":
            s /= max(float(np.sum((np.asarray(light.position) - target) ** 2)), 1e-12)
        return s
    return max(range(len(scene.lights)), key=lambda i: strength(scene.lights[i]))


PERTURBATIONS = ("light", "exponent", "normals")


def perturbations(scene, workdir: str | Path | None = None) -> dict:
    """Every change of :func:`perturbation`, as {name: changed Scene or why it does not apply}."""
    return {name: perturbation(scene, name, workdir) for name in PERTURBATIONS}


def perturbation(scene, name: str, workdir: str | Path | None = None):
    """One of the small real changes the regression suite must catch: the changed Scene, or a
    string saying why this change does not apply to the scene.

    ``light``: the key light turned by ``config.PERTURB_LIGHT_DEGREES``. ``exponent``: every
    highlight's exponent times ``config.PERTURB_EXPONENT_FACTOR`` (64 -> 48): the scene's
    materials, and those an OBJ's MTL gives an object that names none (through a copy of the
    OBJ and MTL written under ``workdir``, a new temporary folder if None). ``normals``: every
    object with averaged normals switches its weighting (angle <-> area, uniform -> angle);
    objects with exact or file normals switch to flat ones, and flat ones to smooth.
    """
    if name == "light":
        if not scene.lights:
            return "no lights"
        k = _key_light(scene)
        lights = list(scene.lights)
        lights[k] = rotate_light(lights[k], config.PERTURB_LIGHT_DEGREES, scene.camera.look_at)
        return replace(scene, lights=tuple(lights))

    if name == "exponent":
        factor = config.PERTURB_EXPONENT_FACTOR
        specular = {n: m for n, m in scene.materials.items() if m.has_specular}
        mats = dict(scene.materials)
        for n, m in specular.items():
            mats[n] = replace(m, exponent=m.exponent * factor)
        objects = list(scene.objects)
        for i, obj in enumerate(objects):
            if obj.shape == "mesh" and obj.material == "" and obj.mesh.lower().endswith(".obj"):
                if workdir is None:
                    workdir = tempfile.mkdtemp(prefix="raytrace-perturb-")
                copy = _obj_with_exponents(Path(obj.mesh), factor, Path(workdir) / f"object{i}")
                if copy is not None:
                    objects[i] = replace(obj, mesh=str(copy))
        if scene.lights and (specular or objects != list(scene.objects)):
            return replace(scene, materials=mats, objects=tuple(objects))
        return "no highlights"

    if name == "normals":
        objects = tuple(_switch_normals(o) for o in scene.objects)
        return replace(scene, objects=objects) if objects != scene.objects else "no curved objects"
    raise ValueError(f"unknown perturbation {name!r} (one of {', '.join(PERTURBATIONS)})")


_MTL_MAPS = ("map_", "bump", "disp", "decal", "refl")


def _obj_with_exponents(obj: Path, factor: float, folder: Path) -> Path | None:
    """A copy of the OBJ file ``obj`` in ``folder`` whose MTL materials with a highlight (Ks not
    zero, illum not 0 or 1) have ``Ns`` times ``factor``; None when it has no such material.
    Texture paths in the MTL are made absolute so the copy finds them."""
    lines = obj.read_text(encoding="utf-8", errors="replace").splitlines(keepends=True)
    changed = False
    for k, line in enumerate(lines):
        words = line.split()
        if not words or words[0] != "mtllib":
            continue
        names = []
        for name in words[1:]:
            mtl = obj.parent / name
            if not mtl.is_file():
                names.append(str(mtl))
                continue
            text, edited = _mtl_with_exponents(mtl, factor)
            folder.mkdir(parents=True, exist_ok=True)
            (folder / mtl.name).write_text(text, encoding="utf-8")
            names.append(mtl.name)
            changed |= edited
        lines[k] = "mtllib " + " ".join(names) + "\n"
    if not changed:
        return None
    out = folder / obj.name
    out.write_text("".join(lines), encoding="utf-8")
    return out


def _mtl_with_exponents(mtl: Path, factor: float) -> tuple[str, bool]:
    blocks, current = [], None
    for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
        words = line.split()
        if words and words[0] == "newmtl":
            current = {"lines": [line], "ks": False, "illum": 2, "ns": None}
            blocks.append(current)
            continue
        if current is None:
            blocks.append({"lines": [line], "ks": False, "illum": 0, "ns": None})
            continue
        if words and words[0].startswith(_MTL_MAPS) and len(words) > 1:
            path = mtl.parent / words[-1]
            if path.exists():
                line = line[: line.rindex(words[-1])] + str(path.resolve())
        if words and words[0] == "Ks":
            current["ks"] = any(float(w) != 0.0 for w in words[1:4])
        elif words and words[0] == "illum":
            current["illum"] = int(float(words[1]))
        elif words and words[0] == "Ns":
            current["ns"] = len(current["lines"])
        current["lines"].append(line)
    edited = False
    for b in blocks:
        if b["ks"] and b["illum"] not in (0, 1):
            if b["ns"] is None:
                b["lines"].append(f"Ns {config.DEFAULT_EXPONENT * factor!r}")
            else:
                value = float(b["lines"][b["ns"]].split()[1])
                b["lines"][b["ns"]] = f"Ns {value * factor!r}"
            edited = True
    return "\n".join(line for b in blocks for line in b["lines"]) + "\n", edited


_OTHER_WEIGHTING = {"angle": "area", "area": "angle", "uniform": "angle"}


def _switch_normals(obj):
    if obj.shape in ("plane", "box") and obj.normals in ("auto", "flat"):
        return obj                      # flat by nature: no normal mode to switch
    if obj.normals == "flat":
        return replace(obj, normals="smooth")
    if obj.normals == "file" or (obj.normals == "auto" and _has_exact_normals(obj)):
        # Exact -> averaged normals on a fine mesh is no visible change (an 81,920-triangle
        # icosphere at 160x120: at most 4.1e-4 in display values, tools/measure_thresholds.py),
        # so the other normal mode, flat, is the switch these objects must catch.
        return replace(obj, normals="flat")
    return replace(obj, normal_weighting=_OTHER_WEIGHTING[obj.normal_weighting])


def _has_exact_normals(obj) -> bool:
    """True when ``normals: auto`` uses normals from the shape or the file (not averaged)."""
    if obj.shape == "sphere":
        return True
    if obj.shape == "mesh":
        from ..geometry import load_mesh_file

        return load_mesh_file(obj.mesh)[2] is not None
    return False
