"""Regression suite: every scene in scenes/ against its reference image in tests/references/.

- each scene's render matches its reference (thresholds: raytrace.config, "Image comparison");
- a real change to each scene (key light turned 2 degrees, exponents 64 -> 48, normal mode
  switched) fails that comparison, with a message naming the scene, the figures and the files;
- the references of scenes with a closed form (spheres and planes) match the exact image.

Regenerate references with ``python tools/update_references.py [scenes/NAME.yaml]`` or
``python -m pytest tests/test_regression.py --update-references``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from raytrace import config
from raytrace.analytic import NoClosedForm, analytic_objects, analytic_render, edge_mask
from raytrace.framing import load_scene
from raytrace.io.compare import Tolerance, compare_images
from raytrace.io.images import read_image
from raytrace.pipeline.prepare import prepare
from raytrace.testing import (
    PERTURBATIONS,
    ReferenceMissing,
    assert_image_matches,
    perturbation,
    reference_scene,
    render_reference,
)
from raytrace.testing.suite import CHECKOUT as ROOT
from raytrace.testing.suite import REFERENCES, reference_path, scene_files, update_command
from raytrace.testing.suite import SCENES as SCENES_DIR

SCENES = scene_files()
IDS = [p.stem for p in SCENES]


@pytest.fixture(scope="module")
def reference_renders():
    """Renders of the scenes at reference size, made once for the module."""
    cache = {}

    def get(path):
        if path not in cache:
            scene = reference_scene(load_scene(path))
            prepared = prepare(scene)
            cache[path] = (scene, prepared, render_reference(scene, prepared=prepared))
        return cache[path]
    return get


@pytest.mark.parametrize("scene_file", SCENES, ids=IDS)
def test_render_matches_reference(scene_file, reference_renders, assert_image_matches):
    _, _, image = reference_renders(scene_file)
    assert_image_matches(image, reference_path(scene_file), name=scene_file.stem,
                         create_hint=f"run {update_command(scene_file)}")


@pytest.mark.parametrize("scene_file", SCENES, ids=IDS)
def test_embreex_fallback_matches_reference(scene_file, monkeypatch, assert_image_matches):
    """The embreex ray path (RAYTRACE_RAYS=embreex, the fallback of accel.build) renders every
    scene within the same thresholds as the default Embree 4 path."""
    monkeypatch.setenv("RAYTRACE_RAYS", "embreex")
    scene = reference_scene(load_scene(scene_file))
    prepared = prepare(scene)
    assert prepared.accel.path == "embreex"
    assert_image_matches(render_reference(scene, prepared=prepared), reference_path(scene_file),
                         name=scene_file.stem, create_hint=f"run {update_command(scene_file)}")


def test_there_are_scenes_and_references_for_all_of_them():
    # after the renders above, so that --update-references has written the missing ones
    assert SCENES, "no scenes in scenes/"
    missing = [p for p in SCENES if not reference_path(p).is_file()]
    assert not missing, "scenes without a reference image: " + "; ".join(
        f"{p.name} (create it: {update_command(p)})" for p in missing)
    stale = sorted({r.stem for r in REFERENCES.glob("*.exr")} - set(IDS))
    assert not stale, f"references without a scene (delete them): {', '.join(stale)}"


@pytest.mark.parametrize("change", PERTURBATIONS)
@pytest.mark.parametrize("scene_file", SCENES, ids=IDS)
def test_a_real_change_fails_with_a_useful_message(scene_file, change, reference_renders, tmp_path):
    reference = reference_path(scene_file)
    if not reference.is_file():
        pytest.fail(f"{scene_file.name} has no reference; create it: {update_command(scene_file)}")
    scene, prepared, _ = reference_renders(scene_file)
    changed = perturbation(scene, change, tmp_path / "perturbed")
    if isinstance(changed, str):
        pytest.skip(f"{scene_file.name}: {change} change does not apply ({changed})")
    # a turned light needs no new geometry; other changes are prepared afresh
    image = render_reference(changed, prepared=prepared if change == "light" else None)
    with pytest.raises(AssertionError) as failure:
        assert_image_matches(image, reference, name=scene_file.stem, failures_dir=tmp_path,
                             create_hint=f"run {update_command(scene_file)}")
    message = str(failure.value)
    render_out, diff_out = (tmp_path / f"{scene_file.stem}.exr",
                            tmp_path / f"{scene_file.stem}.diff.png")
    assert message.startswith(f"{scene_file.stem}: image differs from {reference}")
    assert ("FAIL: " in message and "pixels (" in message
            and f"limit {config.COMPARE_FAIL_PERCENT:g}%" in message and "PSNR" in message)
    assert str(render_out) in message and str(diff_out) in message
    assert update_command(scene_file) in message
    # the written render is the changed image (half float), the heat map is the image's size
    assert abs(read_image(render_out) - image).max() <= 1e-3 * max(1.0, float(image.max()))
    assert read_image(diff_out).shape[:2] == image.shape[:2]


def test_a_missing_reference_fails_with_the_command_to_create_it(tmp_path, reference_renders):
    scene_file = SCENES[0]
    _, _, image = reference_renders(scene_file)
    with pytest.raises(ReferenceMissing) as failure:
        assert_image_matches(image, tmp_path / "nothing.exr", name="new_scene",
                             create_hint="run python tools/update_references.py "
                                         "scenes/new_scene.yaml")
    assert str(failure.value) == (f"new_scene: no reference image {tmp_path / 'nothing.exr'}; to "
                                  "create it, "
                                  "run python tools/update_references.py scenes/new_scene.yaml")


def _closed_form(path):
    try:
        analytic_objects(load_scene(path))
        return True
    except NoClosedForm:
        return False


CLOSED_FORM = [p for p in SCENES if _closed_form(p)]


def test_some_scene_has_a_closed_form():
    assert CLOSED_FORM, "no scene of spheres and planes left to check the references against"


@pytest.mark.parametrize("scene_file", CLOSED_FORM, ids=[p.stem for p in CLOSED_FORM])
def test_reference_matches_the_closed_form(scene_file):
    """The stored reference, not only stable but right: it passes the same comparison against
    the exact image of spheres and planes (raytrace.analytic) that renders must pass against
    it, and away from silhouettes and shadow edges (where tessellation moves outlines by a
    fraction of a pixel) no pixel at all is over the fail threshold. Measured on sphere.yaml:
    6 of 19,200 pixels over 0.004, all within 1.5 pixels of an edge; elsewhere at most 4.6e-4."""
    scene = reference_scene(load_scene(scene_file))
    if scene.image.adaptive:
        # measured: sphere.yaml made adaptive has 75 interior pixels over 0.004 (its skipped
        # pixels are within the adaptive contrast of the box filter, not of the exact image)
        pytest.skip(f"{scene_file.name}: adaptive sampling approximates the box filter the closed "
                    "form computes")
    exact = analytic_render(scene)
    reference = read_image(reference_path(scene_file))
    # tessellation moves silhouettes by a fraction of a pixel: a few pixels differ there, so the
    # 3x3 test (made for changes confined to a few pixels) applies only away from the edges
    result = compare_images(exact, reference, Tolerance(neighbourhood=math.inf))
    assert result.passed, (f"{scene_file.stem}: reference differs from the closed form: "
                           f"{result.summary()}")
    edges = edge_mask(scene)[:, :, None]
    interior = compare_images(exact, np.where(edges, exact, reference), Tolerance(fail_percent=0.0))
    assert interior.passed, (f"{scene_file.stem}: away from edges, reference differs from the "
                             "closed form: "
                             f"{interior.summary()}")


def test_update_mode_writes_a_reference_that_then_matches(tmp_path, reference_renders):
    _, _, image = reference_renders(SCENES[0])
    reference = tmp_path / "refs" / "made.exr"
    assert assert_image_matches(image, reference, update=True) is None and reference.is_file()
    assert assert_image_matches(image, reference).passed
    assert np.abs(read_image(reference) - image).max() <= 2.0 ** -11 * max(1.0, float(image.max()))


def test_update_references_tool_reproduces_the_committed_reference(tmp_path):
    """One command regenerates a reference, and it is the committed one to within one
    half-float step (the renderer's float32 round-off moves as the code changes)."""
    tool = [sys.executable, str(ROOT / "tools" / "update_references.py"), "--out", str(tmp_path)]
    scene = SCENES_DIR / "sphere.yaml"
    first = subprocess.run(tool + [str(scene)], capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == f"{tmp_path / 'sphere.exr'} (160x120, 4 spp): new"
    made, committed = read_image(tmp_path / "sphere.exr"), read_image(reference_path(scene))
    assert np.all(np.abs(made - committed) <= 2.0 ** -10 * np.abs(committed) + 2.0 ** -24)
    again = subprocess.run(tool + [str(scene)], capture_output=True, text=True)
    assert (again.stdout.strip() == f"{tmp_path / 'sphere.exr'}: unchanged (within half-float "
                                    "rounding)")


def test_the_light_change_is_a_two_degree_turn():
    from raytrace.scene.model import Light
    from raytrace.testing import rotate_light

    def angle(a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        return math.degrees(math.acos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1,
                                              1)))

    sun = Light(type="directional", direction=(-0.5, -1.0, -0.4))
    turned = rotate_light(sun, config.PERTURB_LIGHT_DEGREES)
    assert angle(sun.direction, turned.direction) == pytest.approx(2.0, abs=1e-9)
    assert turned.direction[1] != sun.direction[1]                 # it rises or sinks
    overhead = rotate_light(Light(type="directional", direction=(0.0, -3.0, 0.0)), 2.0)
    assert angle((0, -1, 0), overhead.direction) == pytest.approx(2.0, abs=1e-9)
    pivot = (1.0, 0.5, -2.0)
    spot = Light(type="spot", position=(3.0, 4.0, -2.0), direction=(-0.3, -1.0, -0.1))
    moved = rotate_light(spot, 2.0, pivot)
    rel_a, rel_b = np.subtract(spot.position, pivot), np.subtract(moved.position, pivot)
    assert rel_b[1] == pytest.approx(rel_a[1])                        # about the vertical axis
    assert angle(rel_a[[0, 2]], rel_b[[0, 2]]) == pytest.approx(2.0, abs=1e-9)
    assert angle(spot.direction, moved.direction) == pytest.approx(2.0, abs=1e-9)
    assert (moved.color, moved.intensity, moved.inner_angle) == (spot.color, spot.intensity,
                                                                 spot.inner_angle)


def test_the_exponent_change_reaches_the_mtl_and_nothing_else(tmp_path):
    from raytrace.framing import scene_from_dict

    src = tmp_path / "src"
    src.mkdir()
    (src / "tex.png").write_bytes(b"")
    (src / "part.obj").write_text("mtllib part.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl shiny\nf 1 2 "
                                  "3\n")
    (src / "part.mtl").write_text("\n".join([
        "newmtl shiny", "Kd 0.5 0.5 0.5", "Ks 0.5 0.5 0.5", "Ns 64", "map_Kd tex.png",
        "newmtl matte", "Kd 0.5 0.5 0.5", "Ks 0 0 0", "Ns 10",
        "newmtl lambert", "Kd 0.5 0.5 0.5", "Ks 0.5 0.5 0.5", "Ns 10", "illum 1",
        "newmtl default_exponent", "Kd 0.5 0.5 0.5", "Ks 0.2 0.2 0.2"]) + "\n")
    scene = scene_from_dict({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
                             "lights": [{"type": "directional", "direction": [0, 0, -1]}],
                             "objects": [{"mesh": "part.obj"}, {"shape": "plane"}]},
                            file="t.yaml", base_dir=src)
    changed = perturbation(scene, "exponent", tmp_path / "work")
    copy = Path(changed.objects[0].mesh)
    assert copy.parent.parent == tmp_path / "work" and changed.objects[1:] == scene.objects[1:]
    assert copy.read_text() == (src / "part.obj").read_text()
    edited = copy.with_suffix(".mtl").read_text().splitlines()
    assert edited[3] == "Ns 48.0" and edited[4] == f"map_Kd {(src / 'tex.png').resolve()}"
    assert edited[8] == "Ns 10" and edited[12] == "Ns 10"         # no highlight: Ks 0, illum 1
    assert edited[-1] == f"Ns {config.DEFAULT_EXPONENT * 0.75!r}"  # MTL without Ns: the default
