"""Image regression testing: ``assert_image_matches(render, reference)``, a pytest plugin.

Installed with raytrace, the plugin is loaded by pytest automatically (the ``pytest11`` entry
point ``raytrace`` in pyproject.toml; turn it off with ``-p no:raytrace``). It adds

- the fixture ``assert_image_matches(render, reference, tolerance=None, name=None)``: compares a
  render (an (H, W, 3) linear array, or an image file) with a reference image file, and on
  failure writes the render and a heat map of the differences to the failures folder and raises
  AssertionError naming the scene, the figures and those paths;
- ``--update-references``: (re)write the reference files from the renders instead of comparing;
- the ini option ``raytrace_failures`` (default ``tests/failures``, relative to the rootdir):
  where failed renders and heat maps go (keep it git-ignored).

Without pytest, call :func:`assert_image_matches` directly. The helpers the project's own
regression suite uses (the reference render settings and the perturbations that must fail) are
here too, so ``tools/update_references.py`` and the tests render the same way.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import config

if TYPE_CHECKING:
    from .compare import Comparison

FAILURES_INI = "raytrace_failures"
DEFAULT_FAILURES = "tests/failures"


class ReferenceMissing(AssertionError):
    """The reference image does not exist (create it with ``--update-references``)."""


def assert_image_matches(render, reference: str | Path, tolerance=None, *, name: str | None = None,
                         failures_dir: str | Path | None = None, update: bool = False,
                         create_hint: str = "run pytest with --update-references") -> "Comparison":
    """Assert that ``render`` matches the reference image file ``reference``.

    ``render``: (H, W, 3) linear float array or an image path. ``tolerance``: a
    ``raytrace.compare.Tolerance`` (default: the thresholds in ``raytrace.config``). ``name``
    labels the messages (default: the reference's file stem). With ``update``, the render is
    written as the reference (EXR: half float; left alone when the render is within one
    half-float step of it) and nothing is compared. On failure, when
    ``failures_dir`` is given, ``<name>.exr`` (the render) and ``<name>.diff.png`` (the heat map)
    are written there. Returns the Comparison (None when updating).
    """
    from .compare import Tolerance, compare_images, write_heat_map
    from .errors import SceneError
    from .image_io import read_image, write_image

    reference = Path(reference)
    name = name or reference.stem
    tolerance = tolerance or Tolerance()
    image = read_image(render) if isinstance(render, (str, Path)) else np.asarray(render, dtype=np.float32)
    if update:
        if not (reference.is_file() and within_half_float(read_image(reference), image)):
            write_image(reference, image)
        return None
    if not reference.is_file():
        raise ReferenceMissing(f"{name}: no reference image {reference}; to create it, {create_hint}")
    expected = read_image(reference)
    try:
        result = compare_images(expected, image, tolerance, names=(str(reference), name))
    except SceneError as exc:
        raise AssertionError(f"{name}: {exc}; if the change is intended, {create_hint}") from None
    if result.passed:
        return result
    where = ""
    if failures_dir is not None:
        failures_dir = Path(failures_dir)
        out, diff = failures_dir / f"{name}.exr", failures_dir / f"{name}.diff.png"
        write_image(out, image)
        write_heat_map(diff, expected, image, tolerance)
        where = f"\n  render:    {out}\n  heat map:  {diff}"
    raise AssertionError(f"{name}: image differs from {reference}\n  {result.summary()}{where}\n"
                         f"  compare: raytrace compare {reference} {out if where else '<render>'}\n"
                         f"  if the change is intended, {create_hint}")


def within_half_float(stored: np.ndarray, image: np.ndarray) -> bool:
    """True when ``image`` is within one half-float step of the half-float file's ``stored``
    pixels: rewriting the file would change nothing but round-off (and churn it in git)."""
    stored, image = np.asarray(stored), np.asarray(image)
    return stored.shape == image.shape and bool(np.all(
        np.abs(stored - image) <= HALF_STEP * np.abs(image) + np.finfo(np.float16).smallest_subnormal))


HALF_STEP = 2.0 ** -10       # spacing of half floats relative to the value (10-bit mantissa)


# --------------------------------------------------------------------------------------------
# pytest plugin hooks
# --------------------------------------------------------------------------------------------

def pytest_addoption(parser):
    group = parser.getgroup("raytrace", "image regression (raytrace.testing)")
    group.addoption("--update-references", action="store_true", default=False,
                    help="write reference images from the current renders instead of comparing")
    parser.addini(FAILURES_INI, f"folder for failed renders and heat maps (default {DEFAULT_FAILURES})",
                  default=DEFAULT_FAILURES)


def _fixture():
    import pytest

    @pytest.fixture(name="assert_image_matches")
    def assert_image_matches_fixture(request):
        """``assert_image_matches(render, reference, tolerance=None, name=None)``: see
        raytrace.testing.assert_image_matches."""
        cfg = request.config
        failures = Path(cfg.rootpath) / cfg.getini(FAILURES_INI)
        update = cfg.getoption("update_references")

        def check(render, reference, tolerance=None, *, name=None,
                  create_hint="run pytest with --update-references"):
            return assert_image_matches(render, reference, tolerance, name=name, failures_dir=failures,
                                        update=update, create_hint=create_hint)
        return check

    return assert_image_matches_fixture


try:  # the fixture exists only where pytest does; the functions above work without it
    assert_image_matches_fixture = _fixture()
except ImportError:  # pragma: no cover
    pass


# --------------------------------------------------------------------------------------------
# The project's regression suite: reference renders and the changes they must catch
# --------------------------------------------------------------------------------------------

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
    from .render import render

    # the colour only: a scene's AOV channels (aov.py) are checked against the colour and closed
    # forms in tests/test_features.py
    return render(scene, threads=threads, prepared=prepared)[..., :3]


def rotate_light(light, degrees: float, pivot=(0.0, 0.0, 0.0)):
    """The light turned by ``degrees``: a directional (or spot) light's direction tilts about
    the axis perpendicular to it and to y (it rises or sinks); a point or spot light's position
    turns about the vertical axis through ``pivot``."""
    a = math.radians(degrees)
    changes = {}
    if light.type in ("directional", "spot"):
        d = np.asarray(light.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        axis = np.cross(d, [0.0, 1.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(d, [1.0, 0.0, 0.0])
        changes["direction"] = tuple(float(x) for x in _rodrigues(d, axis / np.linalg.norm(axis), a))
    if light.type in ("point", "spot"):
        rel = np.asarray(light.position, dtype=np.float64) - pivot
        changes["position"] = tuple(float(x) for x in _rodrigues(rel, np.array([0.0, 1.0, 0.0]), a) + pivot)
    return replace(light, **changes)


def _rodrigues(v, k, a):
    return v * math.cos(a) + np.cross(k, v) * math.sin(a) + k * (k @ v) * (1 - math.cos(a))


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
                    import tempfile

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
        from .geometry import load_mesh_file

        return load_mesh_file(obj.mesh)[2] is not None
    return False
