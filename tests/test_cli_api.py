"""The Python API and the CLI, used the way a user would, and what lands in the files."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

import raytrace
from raytrace.framing import scene_from_dict

ROOT = Path(__file__).resolve().parent.parent
SHOWCASE = ROOT / "scenes" / "showcase.yaml"


def cli(*args):
    return subprocess.run([sys.executable, "-m", "raytrace", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def read(path):
    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT))


def srgb_encode(x):
    """IEC 61966-2-1, written out here independently of OpenImageIO."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


@pytest.fixture(scope="module")
def small_showcase():
    scene = raytrace.load_scene(SHOWCASE).with_image(width=80, height=60)
    return scene, raytrace.render(scene)


def test_python_api_renders_the_showcase(small_showcase):
    scene, image = small_showcase
    assert image.shape == (60, 80, 3) and image.dtype == np.float32
    assert np.isfinite(image).all()
    # the top row looks past the ground plane into the background
    np.testing.assert_allclose(image[0], np.broadcast_to(scene.image.background, (80, 3)),
                               rtol=1e-6)
    # the bunny (porcelain: red > green > blue) sits in the middle, lit
    centre = image[25:40, 30:50].reshape(-1, 3)
    assert (centre[:, 0] > centre[:, 2]).mean() > 0.9 and centre.max() > 0.5
    # and it casts a shadow: some ground pixels are at ambient only (0.6 * 0.06 = 0.036)
    ground_shadow = np.isclose(image[..., 0], 0.6 * 0.06 + 0.6 * 0.2 * 0, atol=0.02)
    assert ground_shadow.any()


def test_exr_is_linear_half_and_float_is_exact(tmp_path, small_showcase):
    scene, image = small_showcase
    half, full = tmp_path / "h.exr", tmp_path / "f.exr"
    assert cli("render", SHOWCASE, "-o", half, "--width", 80, "--height", 60).returncode == 0
    assert cli("render", SHOWCASE, "-o", full, "--width", 80, "--height", 60,
               "--float").returncode == 0
    assert oiio.ImageInput.open(str(half)).spec().format == oiio.HALF
    assert oiio.ImageInput.open(str(full)).spec().format == oiio.FLOAT
    np.testing.assert_array_equal(read(full), image)
    np.testing.assert_allclose(read(half), image, rtol=2 ** -10, atol=1e-7)


@pytest.mark.parametrize("bits", [8, 16])
def test_png_is_clamped_and_srgb_encoded(tmp_path, small_showcase, bits):
    scene, image = small_showcase
    out = tmp_path / "o.png"
    proc = cli("render", SHOWCASE, "-o", out, "--width", 80, "--height", 60, "--bit-depth", bits)
    assert proc.returncode == 0, proc.stderr
    spec = oiio.ImageInput.open(str(out)).spec()
    assert spec.format == (oiio.UINT8 if bits == 8 else oiio.UINT16)
    levels = 2 ** bits - 1
    # half a level of quantisation, plus OpenImageIO's own transfer-curve error (~1e-5, which
    # is most of a 16-bit level)
    np.testing.assert_allclose(read(out), srgb_encode(image), atol=0.51 / levels + 2e-5)


def test_half_overflow_is_clamped_with_a_warning_and_float_keeps_it(tmp_path):
    scene = tmp_path / "hot.yaml"
    scene.write_text("camera: {position: [0, 0, 3], look_at: [0, 0, 0]}\n"
                     "image: {width: 8, height: 6}\n"
                     "lights: [{direction: [0, 0, -1], intensity: 1.0e6, shadows: false}]\n"
                     "objects: [{shape: plane, normal: [0, 0, 1], size: 100}]\n")
    half, full = tmp_path / "h.exr", tmp_path / "f.exr"
    p = cli("render", scene, "-o", half)
    assert p.returncode == 0 and "half-float range" in p.stderr
    assert read(half).max() == 65504.0
    assert cli("render", scene, "-o", full, "--float").returncode == 0
    np.testing.assert_allclose(read(full), 0.8e6, rtol=1e-6)


def test_cli_flags_override_the_image_section(tmp_path):
    out = tmp_path / "o.exr"
    assert cli("render", SHOWCASE, "-o", out, "--width", 33, "--height", 21, "--samples",
               2).returncode == 0
    assert read(out).shape == (21, 33, 3)


def test_samples_are_deterministic_and_independent_of_threads():
    scene = raytrace.load_scene(SHOWCASE).with_image(width=64, height=48, samples=4)
    one = raytrace.render(scene, threads=1)
    two = raytrace.render(scene, threads=2)
    again = raytrace.render(scene, threads=2)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(two, again)
    # supersampling really changes edge pixels (and only averages them)
    centre = raytrace.render(scene.with_image(samples=1), threads=2)
    assert np.abs(centre - one).max() > 0.05


def test_supersampling_converges_to_the_pixel_average():
    """A pixel partly covered by a black square converges to the covered fraction."""
    data = {"camera": {"position": [0, 0, 2], "look_at": [0, 0, 0], "fov": 90},
            "image": {"width": 2, "height": 1, "samples": 64, "background": [1, 1, 1]},
            "ambient": [0, 0, 0],
            "objects": [{"shape": "plane", "center": [0, 0, 0], "normal": [0, 0, 1], "size": 2.0}]}
    # at the square's depth the image spans x in [-4, 4], y in [-2, 2]; pixel 0 covers
    # [-4, 0] x [-2, 2], of which the unlit square covers [-1, 0] x [-1, 1]: 1/8 of it
    image = raytrace.render(scene_from_dict(data))
    assert abs(image[0, 0, 0] - 0.875) < 0.01 and abs(image[0, 1, 0] - 0.875) < 0.01
    assert raytrace.render(scene_from_dict(data).with_image(samples=1))[0, 0, 0] == 1.0


def test_render_stats_report_the_plan_and_rays(tmp_path):
    p = cli("render", SHOWCASE, "-o", tmp_path / "o.png", "--width", 40, "--height", 30, "--stats")
    assert p.returncode == 0
    assert "primary 1,200" in p.stdout and "shadow" in p.stdout and "plan:" in p.stdout
