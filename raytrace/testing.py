"""Image regression testing: ``assert_image_matches(render, reference)``, a pytest plugin.

Installed with raytrace, the plugin is loaded by pytest automatically (the ``pytest11`` entry
point ``raytrace`` in pyproject.toml; turn it off with ``-p no:raytrace``). It adds

- the fixture ``assert_image_matches(render, reference, tolerance=None, name=None)``: compares a
  render (an (H, W, C) linear array, or an image file) with a reference image file, and on
  failure writes the render, a heat map and display previews to the failures folder and raises
  AssertionError naming the test, the figures, those paths and the command that updates the
  reference. A relative ``reference`` is relative to the test file's folder (as
  pytest-regressions' ``datadir``); failure files are named by the test id;
- ``--update-references``: (re)write the reference files from the renders instead of comparing;
- the ini option ``raytrace_failures`` (default ``tests/failures``, relative to the rootdir):
  where failed renders, heat maps and ``index.html`` (every failure of the run side by side,
  raytrace.report) go (keep it git-ignored).

The render is compared as the reference file stores it (:func:`stored_as`: written in the
reference's own format and bit depth, as ``--update-references`` writes it, and read back), so
a reference just made from a render always matches it: an 8-bit PNG's rounding (up to half a
level, 0.00196) is not taken for a difference.

Without pytest, call :func:`assert_image_matches` directly. The helpers the project's own
regression suite uses (the reference render settings and the perturbations that must fail) are
here too, so ``tools/update_references.py`` and the tests render the same way.
"""

from __future__ import annotations

import math
import re
import shlex
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from . import config

if TYPE_CHECKING:
    from .io.compare import Comparison
    from .io.report import Failure

FAILURES_INI = "raytrace_failures"
DEFAULT_FAILURES = "tests/failures"
REPORT_NAME = "index.html"
# formats a reference may have: those write_image writes losslessly for its own reading (JPEG
# would store linear values lossily; the rest OpenImageIO writes as float, linear)
REFERENCE_FORMATS = (".exr", ".png", ".tif", ".tiff", ".hdr")


class ReferenceMissing(AssertionError):
    """The reference image does not exist (create it with ``--update-references``)."""


def assert_image_matches(render, reference: str | Path, tolerance=None, *, name: str | None = None,
                         failures_dir: str | Path | None = None, update: bool = False,
                         create_hint: str = "run pytest with --update-references",
                         failure_name: str | None = None,
                         on_failure: Callable[["Failure"], None] | None = None,
                         on_update: Callable[[Path, bool], None] | None = None) -> "Comparison":
    """Assert that ``render`` matches the reference image file ``reference``.

    ``render``: (H, W, C) linear float array or an image path. ``reference``: a path (relative
    ones to the current folder; the pytest fixture makes them relative to the test file), one of
    ``REFERENCE_FORMATS``. ``tolerance``: a ``raytrace.compare.Tolerance`` (default: the
    thresholds in ``raytrace.config``). ``name`` labels the messages (default: the reference's
    file stem). The render is compared as the reference stores it (:func:`stored_as`).

    With ``update``, the render is written as the reference (EXR: half float, or float when the
    existing reference is; PNG: the existing reference's bit depth, else 8) unless the file
    already holds it (EXR: to within one half-float step), and nothing is compared: returns
    None, after calling ``on_update(reference, written)``. On failure, when ``failures_dir`` is
    given, ``<failure_name>.exr`` (the render: stored like an EXR reference, else 32-bit float),
    ``<failure_name>.diff.png`` (the heat map)
    and ``.reference.png`` / ``.render.png`` (display previews, 8-bit sRGB) are written there
    (``failure_name`` defaults to ``name``), and ``on_failure`` gets a raytrace.report.Failure
    describing it. Returns the Comparison.
    """
    __tracebackhide__ = True
    from .io.compare import Tolerance, compare_images, heat_map
    from .errors import SceneError
    from .io.images import read_image, write_image

    reference = Path(reference)
    name = name or reference.stem
    tolerance = tolerance or Tolerance()
    if reference.suffix.lower() not in REFERENCE_FORMATS:
        raise ValueError(f"{name}: reference {reference} must be one of {', '.join(REFERENCE_FORMATS)}")
    image = read_image(render) if isinstance(render, (str, Path)) else np.asarray(render, dtype=np.float32)
    if update:
        stored = stored_as(reference, image)
        written = not (reference.is_file() and _holds(reference, read_image(reference), image, stored))
        if written:
            write_image(reference, image, **_write_options(reference))
        if on_update is not None:
            on_update(reference, written)
        return None
    if not reference.is_file():
        raise ReferenceMissing(f"{name}: no reference image {reference}; to create it, {create_hint}")
    expected = read_image(reference)
    tested = stored_as(reference, image)
    try:
        result = compare_images(expected, tested, tolerance, names=(str(reference), name))
    except SceneError as exc:
        raise AssertionError(f"{name}: {exc}; if the change is intended, {create_hint}") from None
    if result.passed:
        return result
    where = ""
    out = None
    if failures_dir is not None:
        failures_dir = Path(failures_dir)
        stem = failure_name or name
        out, diff = failures_dir / f"{stem}.exr", failures_dir / f"{stem}.diff.png"
        previews = failures_dir / f"{stem}.reference.png", failures_dir / f"{stem}.render.png"
        # as an EXR reference stores pixels (half or float), so `raytrace compare` gives these figures
        write_image(out, image, **(_write_options(reference) if reference.suffix.lower() == ".exr"
                                   else {"float32": True}))
        write_image(diff, heat_map(expected, tested, tolerance))
        write_image(previews[0], expected[..., :3])
        write_image(previews[1], image[..., :3])
        where = f"\n  render:    {out}\n  heat map:  {diff}"
        if reference.suffix.lower() == ".png" and _write_options(reference).get("bit_depth") == 8:
            out = previews[1]        # the render as an 8-bit PNG stores it: compare gives these figures
        if on_failure is not None:
            from .io.report import Failure

            on_failure(Failure(test_id=name, comparison=result, reference=str(reference),
                               render=str(failures_dir / f"{stem}.exr"),
                               images={"reference": previews[0], "render": previews[1], "diff": diff},
                               update_command=_command_of(create_hint)))
    raise AssertionError(f"{name}: image differs from {reference}\n  {result.summary()}{where}\n"
                         f"  compare: raytrace compare {reference} {out if out else '<render>'}\n"
                         f"  if the change is intended, {create_hint}")


def stored_as(reference: str | Path, image: np.ndarray) -> np.ndarray:
    """``image`` as the file ``reference`` would store it: written the way ``--update-references``
    writes it (its format; an existing file's bit depth or float width) and read back.

    A half-float EXR rounds to 11 significant bits, an 8-bit PNG to 1/255 of display value
    (after clamping to [0, 1] and sRGB encoding), an RGBE .hdr to its shared exponent. Comparing
    this with the reference compares like with like: a reference made from a render matches it
    exactly, and a changed render differs by what the file can show."""
    from .io.images import read_image, write_image

    reference = Path(reference)
    with tempfile.TemporaryDirectory(prefix="raytrace-stored-") as tmp:
        path = Path(tmp) / f"stored{reference.suffix.lower()}"
        write_image(path, image, **_write_options(reference))
        return read_image(path)


def _write_options(reference: Path) -> dict:
    """write_image options that keep an existing reference's storage (bit depth, float width)."""
    ext = reference.suffix.lower()
    if not reference.is_file() or ext not in (".exr", ".png"):
        return {}
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(reference))
    if inp is None:
        return {}
    try:
        fmt = inp.spec().format
    finally:
        inp.close()
    if ext == ".png":
        return {"bit_depth": 16 if fmt == oiio.TypeDesc(oiio.UINT16) else 8}
    return {"float32": fmt == oiio.TypeDesc(oiio.FLOAT)}


def _holds(reference: Path, existing: np.ndarray, image: np.ndarray, stored: np.ndarray) -> bool:
    """True when the reference file already holds ``image`` (rewriting it would only churn it in
    git): exactly as it would store it, or for a half-float EXR within one half-float step."""
    if existing.shape != stored.shape:
        return False
    if np.array_equal(existing, stored):
        return True
    return reference.suffix.lower() == ".exr" and within_half_float(existing, image)


def _command_of(hint: str) -> str:
    """The command in a hint such as ``run python tools/x.py`` (the hint itself otherwise)."""
    return hint[4:] if hint.startswith("run ") else hint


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
    parser.addini(FAILURES_INI, f"folder for failed renders, heat maps and {REPORT_NAME} "
                  f"(default {DEFAULT_FAILURES}, relative to the rootdir)", default=DEFAULT_FAILURES)


def failures_folder(config_) -> Path:
    return Path(config_.rootpath) / config_.getini(FAILURES_INI)


def _failures_list(config_) -> list:
    """This run's image-test failures (raytrace.report.Failure), kept on the pytest config."""
    failures = getattr(config_, "_raytrace_failures", None)
    if failures is None:
        failures = config_._raytrace_failures = []
    return failures


def pytest_sessionstart(session):
    # a report left by an earlier run would describe failures this run may not have
    stale = failures_folder(session.config) / REPORT_NAME
    if stale.is_file():
        stale.unlink()


def pytest_sessionfinish(session):
    failures = _failures_list(session.config)
    if failures:
        from .io.report import write_report

        write_report(failures_folder(session.config) / REPORT_NAME, failures,
                     title=f"{len(failures)} failed image comparison{'s' if len(failures) > 1 else ''}")


def pytest_terminal_summary(terminalreporter, config):
    updates = getattr(config, "_raytrace_updates", [])
    if updates:
        written = sorted({str(p) for p, w in updates if w})
        kept = len({str(p) for p, w in updates if not w} - set(written))
        terminalreporter.write_line(f"raytrace: --update-references wrote {len(written)} reference(s), "
                                    f"left {kept} as they were (they hold the render already)")
        for path in written:
            terminalreporter.write_line(f"  {path}")
    failures = _failures_list(config)
    if failures:
        terminalreporter.write_line(f"raytrace: {len(failures)} image comparison(s) failed; reference, render "
                                    f"and heat map side by side: {failures_folder(config) / REPORT_NAME}")


def safe_file_name(test_id: str) -> str:
    """A file stem from a pytest node id: ``tests/test_a.py::test_b[x-1]`` -> ``test_a.test_b-x-1``
    (the path's folders dropped; characters other than letters, digits, ``.-_`` become ``-``)."""
    path, _, rest = test_id.partition("::")
    stem = Path(path).stem + ("." + rest if rest else "")
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", stem.replace("::", ".")).strip("-") or "image"


def update_command(test_id: str) -> str:
    return f"python -m pytest {shlex.quote(test_id)} --update-references"


def _fixture():
    import pytest

    @pytest.fixture(name="assert_image_matches")
    def assert_image_matches_fixture(request):
        """``assert_image_matches(render, reference, tolerance=None, name=None)``: see
        raytrace.testing.assert_image_matches. A relative ``reference`` is relative to the test
        file's folder; failure files are named by the test id."""
        cfg = request.config
        failures = failures_folder(cfg)
        update = cfg.getoption("update_references")
        base = Path(request.node.path).parent
        test_id = request.node.nodeid
        used = getattr(cfg, "_raytrace_failure_names", None)
        if used is None:
            used = cfg._raytrace_failure_names = {}
        calls = [0]

        def check(render, reference, tolerance=None, *, name=None, create_hint=None):
            __tracebackhide__ = True
            reference = Path(reference)
            if not reference.is_absolute():
                reference = base / reference
            calls[0] += 1
            call_id = test_id if calls[0] == 1 else f"{test_id} (comparison {calls[0]})"
            stem = safe_file_name(test_id) + ("" if calls[0] == 1 else f".{calls[0]}")
            if used.setdefault(stem, call_id) != call_id:     # two ids, one safe name
                stem = f"{stem}.{len(used)}"
                used[stem] = call_id
            hint = create_hint or f"run {update_command(test_id)}"

            def record(failure):
                _failures_list(cfg).append(replace(failure, test_id=call_id))

            def updated(path, written):
                if not hasattr(cfg, "_raytrace_updates"):
                    cfg._raytrace_updates = []
                cfg._raytrace_updates.append((path, written))
            return assert_image_matches(render, reference, tolerance, name=name, failures_dir=failures,
                                        update=update, create_hint=hint, failure_name=stem,
                                        on_failure=record, on_update=updated)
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
    from .pipeline.render import render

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
