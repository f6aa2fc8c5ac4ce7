"""The pytest plugin (raytrace.testing.plugin) as a user's project sees it, run by pytest's own
pytester:
the fixture, --update-references, reference paths, failure files per test id, clean tracebacks
and the HTML report of a run's failures (raytrace.io.report)."""

from __future__ import annotations

import html.parser
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raytrace.framing import load_scene
from raytrace.io.compare import compare_images
from raytrace.io.images import read_image, write_image
from raytrace.testing import (
    REFERENCE_FORMATS,
    assert_image_matches,
    perturbation,
    reference_scene,
    render_reference,
    safe_file_name,
    stored_as,
)

pytest_plugins = ["pytester"]
ROOT = Path(__file__).resolve().parent.parent

USER_TEST = '''
import numpy as np

def image(level):
    img = np.full((30, 40, 3), 0.25, np.float32)
    img[10:20, 10:30] = level
    return img

def test_same(assert_image_matches):
    assert_image_matches(image(0.5), "refs/box.exr")

def test_changed(assert_image_matches):
    assert_image_matches(image(0.6), "refs/box.exr", name="box_changed")

def test_changed_too(assert_image_matches):
    assert_image_matches(image(0.7), "refs/box.exr")
'''


@pytest.fixture
def project(pytester):
    pytester.makepyfile(test_user=USER_TEST)
    pytester.makeini("[pytest]\nraytrace_failures = out/failed\n")
    return pytester


def run(project, *args):
    if os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD"):
        args = ("-p", "raytrace.testing.plugin") + args
    return project.runpytest(*args)


@pytest.fixture(scope="module")
def sphere_render():
    """A real render (scenes/sphere.yaml at the reference size) and the same scene with its
    key light turned 2 degrees: the 8-bit rounding of a PNG of it alone used to fail the 3x3
    limit."""
    scene = reference_scene(load_scene(ROOT / "scenes" / "sphere.yaml"))
    return render_reference(scene), render_reference(perturbation(scene, "light"))


def test_plugin_missing_update_pass_and_fail(project):
    first = run(project)
    first.assert_outcomes(failed=3)
    ref = project.path / "refs" / "box.exr"
    first.stdout.fnmatch_lines([f"*box: no reference image {ref}; to create it, run python -m "
                                "pytest test_user.py::test_same --update-references*"])

    made = run(project, "-k", "test_same", "--update-references")
    made.assert_outcomes(passed=1)
    assert ref.is_file()
    made.stdout.fnmatch_lines(["*raytrace: --update-references wrote 1 reference(s), left 0 as "
                               "they were*",
                               f"*  {ref}"])
    run(project, "-k", "test_same", "--update-references").stdout.fnmatch_lines(
        ["*raytrace: --update-references wrote 0 reference(s), left 1 as they were*"])

    again = run(project)
    again.assert_outcomes(passed=1, failed=2)
    failed = project.path / "out" / "failed"
    again.stdout.fnmatch_lines([
        f"*box_changed: image differs from {ref}*",
        "*FAIL: 200 of 1200 pixels (16.67%, limit 0.2%) differ by more than 0.004*",
        f"*render:    {failed / 'test_user.test_changed.exr'}*",
        f"*heat map:  {failed / 'test_user.test_changed.diff.png'}*",
        "*if the change is intended, run python -m pytest test_user.py::test_changed "
        "--update-references*"])
    # two tests sharing a reference: each has its own files, named by its test id
    for test, level in (("test_changed", 0.6), ("test_changed_too", 0.7)):
        render = read_image(failed / f"test_user.{test}.exr")
        assert render[15, 20, 0] == pytest.approx(level, abs=2e-4)    # its own render, half float
        for suffix in (".diff.png", ".reference.png", ".render.png"):
            assert read_image(failed / f"test_user.{test}{suffix}").shape == (30, 40, 3)
    # the plugin's own frames are hidden from the tracebacks: pytest prints the test's line only
    text = again.stdout.str()
    assert "raytrace/testing/" not in text and "def check(" not in text
    assert '>       assert_image_matches(image(0.6), "refs/box.exr", name="box_changed")' in text
    again.stdout.fnmatch_lines(["*raytrace: 2 image comparison(s) failed*index.html*"])


@pytest.mark.parametrize("suffix, bits",
                         [(".png", 8), (".png", 16), (".exr", None), (".exr", "float"),
                                          (".tif", None), (".hdr", None)])
def test_a_made_reference_passes_on_the_next_run_in_every_format(project, sphere_render, suffix,
                                                                 bits):
    """--update-references, then a plain run: it passes, for every format the plugin takes (an
    existing reference's bit depth or float width is kept), and the changed render still fails."""
    image, turned = sphere_render
    np.save(project.path / "render.npy", image)
    np.save(project.path / "turned.npy", turned)
    name = f"ref{suffix}"
    if bits in (16, "float"):        # an existing reference decides how the file stores pixels
        write_image(project.path / name, np.zeros_like(image), bit_depth=16 if bits == 16 else 8,
                    float32=bits == "float")
    project.makepyfile(test_formats=f'''
import numpy as np

def test_render(assert_image_matches):
    assert_image_matches(np.load("render.npy"), "{name}")

def test_turned(assert_image_matches):
    assert_image_matches(np.load("turned.npy"), "{name}")
''')
    run(project, "-k", "test_render", "--update-references").assert_outcomes(passed=1)
    made = (project.path / name).read_bytes()
    result = run(project, "test_formats.py")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*test_turned*image differs*"])
    # the compare command it prints gives the same verdict (for an 8-bit PNG: on the render as
    # stored)
    line = next(s for s in result.stdout.lines if "compare: raytrace compare" in s)
    ref_file, test_file = line.split("raytrace compare ", 1)[1].split()
    assert compare_images(read_image(ref_file), read_image(test_file)).passed is False
    if suffix == ".exr" or (suffix, bits) == (".png", 8):        # the same figures as the plugin's
        c = compare_images(read_image(ref_file), read_image(test_file))
        assert c == compare_images(read_image(ref_file), stored_as(ref_file, turned))
    if (suffix, bits) == (".png", 8):
        assert test_file.endswith(".render.png")
        assert compare_images(read_image(ref_file), read_image(test_file)).fail_pixels == \
            compare_images(read_image(ref_file), stored_as(ref_file, turned)).fail_pixels
    # updating again leaves the file as it is (no churn in git)
    run(project, "-k", "test_render", "--update-references").assert_outcomes(passed=1)
    assert (project.path / name).read_bytes() == made


def test_png_reference_of_a_real_render_compares_in_its_own_quantisation(tmp_path, sphere_render):
    """The case that used to fail: the 8-bit rounding of a PNG of the render exceeds the 3x3 limit
    when the float render is compared with it. Compared as the PNG stores it, it passes, and the
    light turned 2 degrees still fails."""
    image, turned = sphere_render
    png = tmp_path / "sphere.png"
    assert_image_matches(image, png, update=True)
    raw = compare_images(read_image(png), image)
    assert (raw.fail_pixels == 0 and raw.neighbourhood_max > raw.tolerance.neighbourhood and
            not raw.passed)
    stored = stored_as(png, image)
    assert np.array_equal(stored, read_image(png))
    assert assert_image_matches(image, png).passed
    with pytest.raises(AssertionError, match="image differs"):
        assert_image_matches(turned, png)


def test_references_not_in_the_plugins_formats_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"must be one of \.exr, \.png"):
        assert_image_matches(np.zeros((4, 4, 3), np.float32), tmp_path / "ref.jpg", update=True)
    assert set(REFERENCE_FORMATS) >= {".exr", ".png"}


def test_relative_references_are_relative_to_the_test_file(project):
    """Run from another folder, a relative path names the file beside the test (like
    pytest-regressions' datadir); an absolute path is taken as given."""
    sub = project.mkpydir("suite")
    absolute = project.path / "elsewhere" / "abs.exr"
    (sub / "test_here.py").write_text(f'''
import numpy as np

def test_relative(assert_image_matches):
    assert_image_matches(np.full((8, 8, 3), 0.5, np.float32), "refs/rel.exr")

def test_absolute(assert_image_matches):
    assert_image_matches(np.full((8, 8, 3), 0.5, np.float32), {str(absolute)!r})
''')
    run(project, "suite/test_here.py", "--update-references").assert_outcomes(passed=2)
    assert (sub / "refs" / "rel.exr").is_file() and absolute.is_file()
    assert not (project.path / "refs" / "rel.exr").exists()
    # from another folder, the same files are found
    plugin = (["-p", "raytrace.testing.plugin"] if os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD")
              else [])
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", *plugin,
                             str(sub / "test_here.py")],
                            cwd=project.path / "elsewhere",
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 passed" in result.stdout


def test_failure_file_names_come_from_the_test_id():
    assert safe_file_name("tests/test_a.py::test_b[x-1]") == "test_a.test_b-x-1"
    assert safe_file_name("test_a.py::TestK::test_b[a b/c]") == "test_a.TestK.test_b-a-b-c"
    assert safe_file_name("t.py::test_x") == "t.test_x"


class _Page(html.parser.HTMLParser):
    """The parts of the report page the tests read: sections, their images and figure rows."""

    def __init__(self):
        super().__init__()
        self.sections: list[dict] = []
        self.scripts = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section" and a.get("class") == "failure":
            self.sections.append({"id": a["data-test-id"], "images": {}, "wipe": [], "figures": {}})
        elif tag == "img" and self.sections:
            if "data-role" in a:
                self.sections[-1]["images"][a["data-role"]] = a
            else:
                self.sections[-1]["wipe"].append(a)
        elif tag == "tr" and "data-figure" in a:
            self.sections[-1]["figures"][a["data-figure"]] = float(a["data-value"])
        elif tag == "script":
            self.scripts += 1


def parse_page(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def test_failed_run_writes_an_html_report_per_test_id(project):
    """index.html: one section per failed test (named by its id), its three images present and
    decodable as the display previews of reference, render and heat map, the figures those of
    the comparison, and the command that updates the reference. A passing run removes it."""
    run(project, "-k", "test_same", "--update-references")
    run(project).assert_outcomes(passed=1, failed=2)
    failed = project.path / "out" / "failed"
    index = failed / "index.html"
    page = parse_page(index)
    assert [s["id"] for s in page.sections] == ["test_user.py::test_changed",
                                                "test_user.py::test_changed_too"]
    text = index.read_text(encoding="utf-8")
    reference = read_image(project.path / "refs" / "box.exr")
    for section, level in zip(page.sections, (0.6, 0.7), strict=True):
        images = {k: read_image(index.parent / v["src"]) for k, v in section["images"].items()}
        assert set(images) == {"reference", "render", "diff"}
        assert all(im.shape == (30, 40, 3) for im in images.values())
        # previews are the display encoding (8-bit sRGB) of the linear images
        assert images["reference"][15, 20, 0] == pytest.approx(0.5, abs=0.004)
        assert images["render"][15, 20, 0] == pytest.approx(level, abs=0.004)
        # dark equal, bright changed
        assert images["diff"][0, 0].max() < 0.01 and images["diff"][15, 20].min() > 0.5
        assert [w["src"] for w in section["wipe"]] == [section["images"]["reference"]["src"],
                                                      section["images"]["render"]["src"]]
        render = np.full((30, 40, 3), 0.25, np.float32)
        render[10:20, 10:30] = level
        c = compare_images(reference, stored_as(project.path / "refs" / "box.exr", render))
        figures = section["figures"]
        assert figures["fail_pixels"] == c.fail_pixels == 200
        assert figures["neighbourhood_max"] == pytest.approx(c.neighbourhood_max, rel=1e-12)
        assert figures["flip"] == pytest.approx(c.flip, rel=1e-12)
        assert figures["max_error"] == pytest.approx(c.max_error, rel=1e-12)
        test = section["id"].split("::")[1]
        assert f"python -m pytest test_user.py::{test} --update-references" in text
    # no server, no web
    assert page.scripts == 1 and "http://" not in text and "https://" not in text

    run(project, "-k", "test_same").assert_outcomes(passed=1)
    assert not index.exists()
