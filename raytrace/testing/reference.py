"""An image against a reference image file: :func:`assert_image_matches`, with or without pytest.

The render is compared as the reference file stores it (:func:`stored_as`: written in the
reference's own format and bit depth, as ``--update-references`` writes it, and read back), so
a reference just made from a render always matches it: an 8-bit PNG's rounding (up to half a
level, 0.00196) is not taken for a difference. The pytest fixture of the same name
(raytrace.testing.plugin) calls this with the test's folder, failures folder and id.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from ..io.compare import Comparison
    from ..io.report import Failure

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
    from ..errors import InputError
    from ..io.compare import Tolerance, compare_images, heat_map
    from ..io.images import read_image, write_image

    reference = Path(reference)
    name = name or reference.stem
    tolerance = tolerance or Tolerance()
    if reference.suffix.lower() not in REFERENCE_FORMATS:
        raise ValueError(f"{name}: reference {reference} must be one of "
                         f"{', '.join(REFERENCE_FORMATS)}")
    image = (read_image(render) if isinstance(render, (str, Path))
             else np.asarray(render, dtype=np.float32))
    if update:
        stored = stored_as(reference, image)
        written = not (reference.is_file() and _holds(reference, read_image(reference), image,
                                                      stored))
        if written:
            write_image(reference, image, **_write_options(reference))
        if on_update is not None:
            on_update(reference, written)
        return None
    if not reference.is_file():
        raise ReferenceMissing(f"{name}: no reference image {reference}; to create it, "
                               f"{create_hint}")
    expected = read_image(reference)
    tested = stored_as(reference, image)
    try:
        result = compare_images(expected, tested, tolerance, names=(str(reference), name))
    except InputError as exc:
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
        # as an EXR reference stores pixels (half or float), so `raytrace compare` gives these
        # figures
        write_image(out, image, **(_write_options(reference) if reference.suffix.lower() == ".exr"
                                   else {"float32": True}))
        write_image(diff, heat_map(expected, tested, tolerance))
        write_image(previews[0], expected[..., :3])
        write_image(previews[1], image[..., :3])
        where = f"\n  render:    {out}\n  heat map:  {diff}"
        if reference.suffix.lower() == ".png" and _write_options(reference).get("bit_depth") == 8:
            out = previews[1]  # the render as an 8-bit PNG stores it: compare gives these figures
        if on_failure is not None:
            from ..io.report import Failure

            on_failure(Failure(test_id=name, comparison=result, reference=str(reference),
                               render=str(failures_dir / f"{stem}.exr"),
                               images={"reference": previews[0], "render": previews[1],
                                       "diff": diff},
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
    from ..io.images import read_image, write_image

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


def safe_file_name(test_id: str) -> str:
    """A file stem from a pytest node id: ``tests/test_a.py::test_b[x-1]`` -> ``test_a.test_b-x-1``
    (the path's folders dropped; characters other than letters, digits, ``.-_`` become ``-``)."""
    path, _, rest = test_id.partition("::")
    stem = Path(path).stem + ("." + rest if rest else "")
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", stem.replace("::", ".")).strip("-") or "image"


def within_half_float(stored: np.ndarray, image: np.ndarray) -> bool:
    """True when ``image`` is within one half-float step of the half-float file's ``stored``
    pixels: rewriting the file would change nothing but round-off (and churn it in git)."""
    stored, image = np.asarray(stored), np.asarray(image)
    return stored.shape == image.shape and bool(np.all(
        np.abs(stored - image) <= HALF_STEP * np.abs(image)
        + np.finfo(np.float16).smallest_subnormal))


HALF_STEP = 2.0 ** -10       # spacing of half floats relative to the value (10-bit mantissa)

