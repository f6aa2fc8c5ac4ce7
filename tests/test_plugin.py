"""The pytest plugin (raytrace.testing) as a user's project sees it: the fixture, the
--update-references option and the failures folder, run by pytest's own pytester."""

from __future__ import annotations

import os

import pytest

pytest_plugins = ["pytester"]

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
'''


@pytest.fixture
def project(pytester):
    pytester.makepyfile(test_user=USER_TEST)
    pytester.makeini("[pytest]\nraytrace_failures = out/failed\n")
    return pytester


def run(project, *args):
    if os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD"):
        args = ("-p", "raytrace.testing") + args
    return project.runpytest(*args)


def test_plugin_missing_update_pass_and_fail(project):
    first = run(project)
    first.assert_outcomes(failed=2)
    first.stdout.fnmatch_lines(["*box: no reference image refs/box.exr; to create it, "
                                "run pytest with --update-references*"])

    run(project, "-k", "test_same", "--update-references").assert_outcomes(passed=1)
    assert (project.path / "refs" / "box.exr").is_file()

    again = run(project)
    again.assert_outcomes(passed=1, failed=1)
    failed = project.path / "out" / "failed"
    again.stdout.fnmatch_lines([
        "*box_changed: image differs from refs/box.exr*",
        "*FAIL: 200 of 1200 pixels (16.67%, limit 0.2%) differ by more than 0.004*",
        f"*render:    {failed / 'box_changed.exr'}*",
        f"*heat map:  {failed / 'box_changed.diff.png'}*"])
    assert (failed / "box_changed.exr").is_file() and (failed / "box_changed.diff.png").is_file()
