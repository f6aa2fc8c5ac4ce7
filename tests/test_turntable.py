"""Turntables: orbit maths, frames against closed forms (half-vector highlights, Lambert's law
in world space), the folder outputs, --resume, Ctrl-C and the turntable: section's errors."""

from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
import yaml

import raytrace
from raytrace import config
from raytrace.camera import CameraFrame
from raytrace.cli import main as cli
from raytrace.errors import SceneError
from raytrace.framing import scene_from_dict
from raytrace.io import previews
from raytrace.io.images import read_image
from raytrace.turntables import folder, orbit

# The light of the highlight test: from above, in front and to the right, so that for every
# camera azimuth the half-vector point stays well inside the sphere's silhouette.
L_HIGH = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])


def sphere_scene(material, light_dir, width=96, height=96, **extra):
    data = {
        "camera": {"position": [0.0, 0.6, 4.0], "look_at": [0, 0, 0], "fov": 32},
        "image": {"width": width, "height": height},
        "lights": [{"type": "directional", "direction": [float(x) for x in light_dir],
                    "shadows": False}],
        "materials": {"m": material},
        "objects": [{"shape": "sphere", "radius": 1.0, "subdivisions": 5, "material": "m"}],
    }
    data.update(extra)
    return scene_from_dict(data, file="sphere.yaml")


# ---------------------------------------------------------------------------------------------
# Settings and orbit maths
# ---------------------------------------------------------------------------------------------

def test_angles_are_evenly_spaced_and_a_full_turn_does_not_repeat_frame_0():
    s = orbit.TurntableSettings(frames=4, degrees=360, start_angle=30)
    assert s.angles() == [30.0, 120.0, 210.0, 300.0]
    assert orbit.TurntableSettings(frames=3, degrees=-90).angles() == [0.0, -30.0, -60.0]
    with pytest.raises(IndexError):
        s.angle(4)


def test_yaml_section_then_arguments_override_it():
    scene = sphere_scene({"diffuse": 0.5}, (0, -1, 0), width=8, height=8,
                         turntable={"frames": 5, "degrees": 100, "start_angle": 10,
                                    "light_follows": True})
    s = orbit.settings_from_scene(scene)
    assert (s.frames, s.degrees, s.start_angle, s.light_follows) == (5, 100.0, 10.0, True)
    s = orbit.settings_from_scene(scene, frames=2, light_follows=False)
    assert (s.frames, s.degrees, s.light_follows) == (2, 100.0, False)
    assert orbit.settings_from_scene(sphere_scene({}, (0, -1, 0))) == orbit.TurntableSettings()


def test_orbit_about_y_matches_the_closed_form_circle():
    scene = sphere_scene({}, (0, -1, 0))        # camera at (0, 0.6, 4) looking at the origin
    for angle in (0.0, 30.0, 90.0, 200.0, -45.0):
        pos = np.array(orbit.orbit_scene(scene, angle).camera.position)
        a = math.radians(angle)
        # right-handed about +y: +z turns toward +x, which is the camera's right
        np.testing.assert_allclose(pos, [4 * math.sin(a), 0.6, 4 * math.cos(a)], atol=1e-12)
    right = CameraFrame.from_camera(scene.camera, 8, 8).u
    step = np.array(orbit.orbit_scene(scene, 1.0).camera.position) - np.array(scene.camera.position)
    assert step @ right > 0


def test_orbit_about_a_tilted_up_keeps_distance_elevation_and_up():
    scene = scene_from_dict({
        "camera": {"position": [1.0, 2.0, 3.0], "look_at": [0.5, -1.0, 0.25],
                   "up": [0.2, 1.0, -0.3]},
        "objects": [{"shape": "box"}]})
    look, up = np.array(scene.camera.look_at), np.array(scene.camera.up)
    k = up / np.linalg.norm(up)
    rel0 = np.array(scene.camera.position) - look
    for angle in (17.0, 90.0, 233.0):
        view = orbit.orbit_scene(scene, angle)
        rel = np.array(view.camera.position) - look
        assert view.camera.look_at == scene.camera.look_at and view.camera.up == scene.camera.up
        assert np.linalg.norm(rel) == pytest.approx(np.linalg.norm(rel0), rel=1e-12)
        assert rel @ k == pytest.approx(rel0 @ k, rel=1e-12)            # elevation along up
        # the angle between the projections onto the plane normal to up is the orbit angle
        a, b = rel0 - (rel0 @ k) * k, rel - (rel @ k) * k
        turned = math.degrees(math.atan2(np.cross(a, b) @ k, a @ b)) % 360.0
        assert turned == pytest.approx(angle, abs=1e-9)


def test_lights_stay_unless_they_follow_the_camera():
    scene = scene_from_dict({
        "camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
        "lights": [{"type": "point", "position": [2, 0, 0]},
                   {"type": "spot", "position": [0, 3, 1], "direction": [1, 0, 0]},
                   {"type": "directional", "direction": [0, 0, -1]}],
        "objects": [{"shape": "box"}]})
    assert orbit.orbit_scene(scene, 90.0).lights == scene.lights
    lights = orbit.orbit_scene(scene, 90.0, light_follows=True).lights
    # about +y by 90 degrees: x -> -z, z -> x
    np.testing.assert_allclose(lights[0].position, [0, 0, -2], atol=1e-12)
    np.testing.assert_allclose(lights[1].position, [1, 3, 0], atol=1e-12)
    np.testing.assert_allclose(lights[1].direction, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(lights[2].direction, [-1, 0, 0], atol=1e-12)
    assert orbit.orbit_scene(scene, 360.0, light_follows=True) is scene


# ---------------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------------

def test_frame_count_angles_and_frame_0_is_a_plain_render():
    scene = sphere_scene({"diffuse": 0.7, "specular": 0.5, "exponent": 40}, (-1, -1, -1), width=48,
                         height=36)
    frames = list(raytrace.turntable(scene, frames=5, degrees=180, start_angle=0))
    assert [a for a, _ in frames] == [0.0, 36.0, 72.0, 108.0, 144.0]
    assert all(img.shape == (36, 48, 3) and img.dtype == np.float32 for _, img in frames)
    plain = raytrace.render(scene)
    assert np.array_equal(frames[0][1], plain)
    # the other frames are other views (a renderer that ignores the orbit would fail here)
    assert all(np.abs(img - plain).max() > 0.05 for _, img in frames[1:])
    # render_frame by index from one prepared scene gives the same frames in any order
    prepared = raytrace.prepare(scene)
    settings = orbit.TurntableSettings(frames=5, degrees=180)
    for i in (3, 0):
        angle, img = orbit.render_frame(prepared, i, settings)
        assert angle == frames[i][0] and np.array_equal(img, frames[i][1])


def predicted_highlight(eye: np.ndarray, l: np.ndarray) -> np.ndarray:  # noqa: E741 (light vector)
    """The point of the unit sphere at the origin whose normal is the Blinn-Phong half-vector
    n = normalize(l + e(p)), e(p) = normalize(eye - p): fixed-point iteration (contracts
    because |p| = 1 << |eye|)."""
    n = l + eye / np.linalg.norm(eye)
    n /= np.linalg.norm(n)
    for _ in range(100):
        e = eye - n
        n = l + e / np.linalg.norm(e)
        n /= np.linalg.norm(n)
    return n


def highlight_centroid(image: np.ndarray) -> np.ndarray:
    """Raster position (x, y) of the highlight: brightness-weighted centroid of the pixels above
    half the peak (pixel centres at +0.5)."""
    lum = image.sum(axis=2)
    ys, xs = np.nonzero(lum > 0.5 * lum.max())
    w = lum[ys, xs]
    return np.array([(xs + 0.5) @ w, (ys + 0.5) @ w]) / w.sum()


def test_highlight_moves_as_the_half_vector_predicts():
    # Pure specular sphere (c_r = 0), p = 200: the image is the highlight alone.
    scene = sphere_scene({"diffuse": 0.0, "specular": 1.0, "exponent": 200}, -L_HIGH)
    predicted = []
    for angle, image in raytrace.turntable(scene, frames=8):
        view = orbit.orbit_scene(scene, angle)
        frame = CameraFrame.from_camera(view.camera, 96, 96)
        q = frame.project(predicted_highlight(np.array(view.camera.position), L_HIGH)[None])[0]
        c = highlight_centroid(image)
        # measured 0.09-0.27 px at 96x96 (the icosphere's interpolated normals and pixel grid)
        assert np.linalg.norm(c - q) < 0.75, (angle, c, q)
        predicted.append(q)
    predicted = np.array(predicted)
    assert np.ptp(predicted[:, 0]) > 25 and np.ptp(predicted[:, 1]) > 15   # it really moves


def test_headlight_highlight_stays_put_in_the_image():
    scene = sphere_scene({"diffuse": 0.0, "specular": 1.0, "exponent": 200}, -L_HIGH)
    centroids = np.array([highlight_centroid(img) for _, img in
                          raytrace.turntable(scene, frames=4, start_angle=20, light_follows=True)])
    # the frame-0 light relative to the camera is the same in every frame (sphere: symmetric)
    view = orbit.orbit_scene(scene, 20.0, light_follows=False)
    l0 = orbit.rotation(scene.camera.up, 20.0) @ L_HIGH
    q = CameraFrame.from_camera(view.camera, 96, 96).project(
        predicted_highlight(np.array(view.camera.position), l0)[None])[0]
    assert np.abs(centroids - q).max() < 0.75


def lambert_check(light_follows: bool):
    """Sample visible points of a diffuse sphere, project them into each frame, and compare the
    pixel there with c_r max(0, n·l), l fixed in the world or turned with the camera."""
    c_r, l_world = 0.8, np.array([1.0, 0.0, 0.0])           # lit side: world +x
    scene = sphere_scene({"diffuse": c_r}, -l_world, width=128, height=128)
    theta, phi = np.meshgrid(np.radians(np.arange(-60, 61, 15)), np.radians(np.arange(0, 360, 10)))
    normals = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta), np.cos(theta) * np.cos(phi)],
                       -1).reshape(-1, 3)
    lit_plus_x, lit_minus_x, compared = [], [], 0
    for angle, image in raytrace.turntable(scene, frames=6, light_follows=light_follows):
        view = orbit.orbit_scene(scene, angle)
        eye = np.array(view.camera.position)
        turn = orbit.rotation(scene.camera.up, angle)
        l = turn @ l_world if light_follows else l_world  # noqa: E741 (light vector)
        e = eye - normals
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        visible = np.einsum("ij,ij->i", normals, e) > 0.4     # well inside the silhouette
        xy = CameraFrame.from_camera(view.camera, 128, 128).project(normals[visible])
        px = image[np.floor(xy[:, 1]).astype(int), np.floor(xy[:, 0]).astype(int), 0]
        expected = c_r * np.maximum(normals[visible] @ l, 0.0)
        # the pixel centre is up to 0.7 px from the projected point: 0.06 covers that slope
        np.testing.assert_allclose(px, expected, atol=0.06, err_msg=f"angle {angle}")
        compared += int(visible.sum())
        side = normals[visible] @ l_world
        lit_plus_x.append(px[side > 0.5].mean() if (side > 0.5).any() else np.nan)
        lit_minus_x.append(px[side < -0.5].mean() if (side < -0.5).any() else np.nan)
    assert compared > 300
    return np.array(lit_plus_x), np.array(lit_minus_x)


def test_light_stays_fixed_in_the_world():
    plus_x, minus_x = lambert_check(light_follows=False)
    # whenever the world's +x side is in view it is lit, and the -x side is dark
    assert np.nanmin(plus_x) > 0.4 and np.nanmax(minus_x) == 0.0


def test_light_follows_the_camera():
    plus_x, minus_x = lambert_check(light_follows=True)
    # the headlight turns with the camera: the world's -x side gets lit in some frames
    assert np.nanmax(minus_x) > 0.4


# ---------------------------------------------------------------------------------------------
# The folder: frames, contact sheet, GIF, --resume, Ctrl-C
# ---------------------------------------------------------------------------------------------

def write_scene(tmp_path, data=None, **extra):
    data = data or {
        "camera": {"position": [0.0, 1.0, 4.0], "look_at": [0, 0, 0], "fov": 35},
        "image": {"width": 40, "height": 30},
        "lights": [{"type": "directional", "direction": [-1, -1, -1]}],
        "materials": {"m": {"diffuse": [0.7, 0.3, 0.2], "specular": 0.5, "exponent": 30}},
        "objects": [{"shape": "box", "size": 1.2, "material": "m"},
                    {"shape": "plane", "center": [0, -0.6, 0], "size": 6}],
    }
    data = {**data, **extra}
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def pixels(path):
    return oiio.ImageBuf(str(path)).get_pixels(oiio.UINT8)


def test_folder_frames_sheet_and_gif(tmp_path, capsys):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "--frames", "5", "--fps", "10", "-o", str(out),
                     "--quiet"]) == 0
    assert capsys.readouterr().out == ""                      # --quiet: nothing on stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == [f"frame_{i:03d}.png" for i in range(5)] + ["sheet.png", "turntable.gif",
                                                                "turntable.json"]
    # frame 0 is the plain `raytrace render` of the scene, byte for byte in its pixels
    assert cli.main(["render", str(scene), "-o", str(tmp_path / "plain.png")]) == 0
    assert np.array_equal(pixels(out / "frame_000.png"), pixels(tmp_path / "plain.png"))
    # contact sheet: a 3x2 grid, row by row, of the (already small) frames, 2 px apart
    sheet = pixels(out / "sheet.png")
    gap = config.TURNTABLE_SHEET_GAP
    assert sheet.shape == (2 * 30 + 3 * gap, 3 * 40 + 4 * gap, 3)
    for k in range(5):
        r, c = divmod(k, 3)
        cell = sheet[gap + r * (30 + gap):][:30, gap + c * (40 + gap):][:, :40]
        assert np.array_equal(cell, pixels(out / f"frame_{k:03d}.png")), k
    # gaps (and the empty sixth cell) in the gap colour: 0.2 linear is 124 in 8-bit sRGB
    assert (sheet[:gap] == 124).all() and (sheet[:, :gap] == 124).all()
    assert (sheet[gap + 30 + gap:, gap + 2 * (40 + gap):] == 124).all()
    # animated GIF: one subimage per frame, 10 fps (GIF delay 10 cs), looping
    gif = oiio.ImageInput.open(str(out / "turntable.gif"))
    specs = []
    while gif.seek_subimage(len(specs), 0):
        specs.append(gif.spec())
        # GIF is paletted; each subimage is its frame within the quantisation error
        diff = np.abs(gif.read_image(oiio.UINT8)[:, :, :3].astype(int)
                      - pixels(out / f"frame_{len(specs) - 1:03d}.png").astype(int))
        assert np.median(diff) <= 4
    gif.close()
    assert len(specs) == 5 and (specs[0].width, specs[0].height) == (40, 30)
    fps = specs[0].getattribute("FramesPerSecond")
    assert fps[0] / fps[1] == pytest.approx(10.0)


def test_exr_frames_and_large_frames_are_downsized_in_previews(tmp_path):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "--frames", "2", "--format", "exr", "--width", "300",
                     "--height", "150", "-o", str(out), "--quiet"]) == 0
    img = read_image(out / "frame_001.exr")
    assert img.shape == (150, 300, 3)
    size = config.TURNTABLE_PREVIEW_SIZE
    assert oiio.ImageInput.open(str(out / "turntable.gif")).spec().width == size
    sheet = oiio.ImageBuf(str(out / "sheet.png")).spec()
    assert (sheet.width, sheet.height) == (2 * size + 3 * 2, size // 2 + 2 * 2)


def test_preview_downsizes_without_moving_or_scaling_the_image():
    # a linear ramp in x (value = pixel-centre x / width) stays the same ramp: the filter is
    # normalised and symmetric, and the preview covers the same extent as the frame
    w, h = 400, 100
    ramp = np.broadcast_to(((np.arange(w) + 0.5) / w)[None, :, None], (h, w, 3)).astype(np.float32)
    small = previews.preview(ramp, size=160)
    assert small.shape == (40, 160, 3)
    expected = (np.arange(160) + 0.5) / 160
    # away from the borders
    np.testing.assert_allclose(small[20, 4:-4, 0], expected[4:-4], atol=1e-4)
    assert (previews.preview(ramp, size=400) is not ramp
            and np.array_equal(previews.preview(ramp, size=400), ramp))


def test_resume_renders_only_the_missing_frames(tmp_path, monkeypatch, capsys):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    args = ["turntable", str(scene), "--frames", "4", "-o", str(out)]
    assert cli.main(args + ["--quiet"]) == 0
    first = {i: pixels(out / f"frame_{i:03d}.png") for i in range(4)}
    (out / "frame_001.png").unlink()
    (out / "frame_003.png").unlink()
    (out / "sheet.png").unlink()
    kept = {i: os.stat(out / f"frame_{i:03d}.png").st_ino for i in (0, 2)}

    calls = []
    real = orbit.render_frame

    def counting(prepared, index, *a, **kw):
        calls.append(index)
        return real(prepared, index, *a, **kw)

    monkeypatch.setattr(folder, "render_frame", counting)
    assert cli.main(args + ["--resume"]) == 0
    assert calls == [1, 3]
    captured = capsys.readouterr()
    assert "2 frames rendered, 2 already there (of 4)" in captured.out
    assert captured.err == ""                                # stderr is no terminal: no bar
    assert {i: os.stat(out / f"frame_{i:03d}.png").st_ino for i in (0, 2)} == kept   # untouched
    for i in range(4):
        assert np.array_equal(pixels(out / f"frame_{i:03d}.png"), first[i])
    assert (out / "sheet.png").is_file()

    calls.clear()
    assert cli.main(args + ["--resume", "--quiet"]) == 0     # all there: nothing to render
    assert calls == []
    assert cli.main(args + ["--quiet"]) == 0                 # without --resume: everything again
    assert calls == [0, 1, 2, 3]


def test_an_interrupted_fresh_run_leaves_no_old_frame_for_resume(tmp_path, monkeypatch):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "--frames", "3", "--start-angle", "45", "-o",
                     str(out), "--quiet"]) == 0
    real = orbit.render_frame

    def stop_at_1(prepared, index, *a, **kw):
        if index == 1:
            raise KeyboardInterrupt
        return real(prepared, index, *a, **kw)

    monkeypatch.setattr(folder, "render_frame", stop_at_1)
    args = ["turntable", str(scene), "--frames", "3", "-o", str(out), "--quiet"]
    assert cli.main(args) == 130
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_000.png"]  # 45-degree frames gone
    monkeypatch.setattr(folder, "render_frame", real)
    assert cli.main(args + ["--resume"]) == 0
    fresh = tmp_path / "fresh"
    assert cli.main(["turntable", str(scene), "--frames", "3", "-o", str(fresh), "--quiet"]) == 0
    for i in range(3):
        assert np.array_equal(pixels(out / f"frame_{i:03d}.png"),
                              pixels(fresh / f"frame_{i:03d}.png"))


def test_resume_refuses_frames_of_other_settings(tmp_path, capsys):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "--frames", "3", "-o", str(out), "--quiet"]) == 0
    assert cli.main(["turntable", str(scene), "--frames", "6", "-o", str(out), "--quiet",
                     "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err]
    assert err.startswith(f"raytrace: error: {out / 'turntable.json'}: frames: --resume: ")
    assert "frames = 3, not 6" in err
    assert not (out / "frame_005.png").exists()
    for flags, key in ((["--samples", "4"], "samples"), (["--adaptive"], "adaptive"),
                       (["--bit-depth", "16"], "bit_depth"),
                       (["--light-follows"], "light_follows")):
        assert cli.main(["turntable", str(scene), "--frames", "3", "-o", str(out), "--quiet",
                         "--resume"] + flags) == 2
        assert f"turntable.json: {key}: --resume: " in capsys.readouterr().err
    scene.write_text(scene.read_text() + "\n# an edit\n")
    assert cli.main(["turntable", str(scene), "--frames", "3", "-o", str(out), "--quiet",
                     "--resume"]) == 2
    assert "inputs_sha256: --resume: the scene file changed" in capsys.readouterr().err


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_a_terminal_only_without_quiet(tmp_path, monkeypatch):
    scene = write_scene(tmp_path)
    args = ["turntable", str(scene), "--frames", "3", "-o", str(tmp_path / "out")]
    for quiet in (False, True):
        terminal = FakeTerminal()
        monkeypatch.setattr(sys, "stderr", terminal)
        assert cli.main(args + (["--quiet"] if quiet else [])) == 0
        shown = terminal.getvalue()
        if quiet:
            assert shown == ""
        else:
            assert "3/3" in shown and "frame/s" in shown    # frames done and rate


def test_ctrl_c_stops_cleanly_with_no_partial_frame(tmp_path):
    scene = write_scene(tmp_path, image={"width": 160, "height": 120, "samples": 4})
    out = tmp_path / "out"
    # SIG_DFL in the child: Python then installs its KeyboardInterrupt handler even when the
    # test runner was started with SIGINT ignored (background jobs of a non-interactive shell)
    proc = subprocess.Popen([sys.executable, "-m", "raytrace", "turntable", str(scene), "--frames",
                             "500", "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while not (out / "frame_002.png").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "run again with --resume" in stderr
    files = sorted(p.name for p in out.iterdir())
    assert not [f for f in files if f.startswith(".")]       # no temporary file left behind
    frames = [f for f in files if f.startswith("frame_")]
    assert 3 <= len(frames) < 500
    assert frames == [f"frame_{i:03d}.png" for i in range(len(frames))]
    assert "sheet.png" not in files and "turntable.gif" not in files
    for f in frames:                                          # every frame present is complete
        assert pixels(out / f).shape == (120, 160, 3)


# ---------------------------------------------------------------------------------------------
# Bad input: one line naming the file and the key, exit 2, nothing written
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("section, flags, message", [
    ({"frames": 0}, [], "turntable.frames: must be positive"),
    ({"frames": 2.5}, [], "turntable.frames: expected a whole number"),
    ({"frame": 3}, [], "turntable.frame: unknown key (did you mean 'frames'?)"),
    ({"degrees": "full"}, [], "turntable.degrees: expected a number, got 'full'"),
    ({"degrees": 0}, [], "turntable.degrees: must not be zero"),
    ({"light_follows": "yes"}, [], "turntable.light_follows: expected true or false, got 'yes'"),
    ({"fps": -1}, [], "turntable.fps: must be positive"),
    ([36], [], "turntable: expected a mapping, got a list"),
    (None, ["--frames", "0"], "turntable.frames: --frames must be positive"),
    (None, ["--degrees", "nan"], "turntable.degrees: must be finite"),
])
def test_bad_turntable_input(tmp_path, capsys, section, flags, message):
    scene = write_scene(tmp_path) if section is None else write_scene(tmp_path, turntable=section)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "-o", str(out)] + flags) == 2
    assert capsys.readouterr().err == f"raytrace: error: {scene}: {message}\n"
    assert not out.exists()


def test_bad_turntable_key_from_the_command_line(tmp_path):
    scene = write_scene(tmp_path, turntable={"frames": -3})
    r = subprocess.run([sys.executable, "-m", "raytrace", "turntable", str(scene), "-o",
                        str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr == f"raytrace: error: {scene}: turntable.frames: must be positive\n"


def test_api_checks_arguments_like_the_yaml():
    scene = sphere_scene({}, (0, -1, 0))
    with pytest.raises(SceneError, match=r"turntable\.frames"):
        raytrace.turntable(scene, frames=0)           # at the call, before any frame
    with pytest.raises(SceneError, match=r"turntable\.degrees: must be finite"):
        raytrace.turntable(scene, degrees=math.inf)
    with pytest.raises(IndexError):
        raytrace.turntable(scene, frames=4, indices=[1, 4])
    small = scene.with_image(width=16, height=16)
    assert [a for a, _ in raytrace.turntable(small, frames=4, indices=[3, 1])] == [270.0, 90.0]


def test_exposure_reaches_the_frames(tmp_path):
    """--exposure 1 doubles every frame's linear values (EXR, so no clamping or encoding)."""
    import OpenImageIO as oiio

    from raytrace.cli.main import main

    scene = Path(__file__).resolve().parent.parent / "scenes" / "turntable.yaml"
    plain, bright = tmp_path / "plain", tmp_path / "bright"
    common = ["turntable", str(scene), "--frames", "2", "--width", "32", "--height", "24",
              "--format", "exr", "--float", "--quiet"]
    assert main(common + ["-o", str(plain)]) == 0
    assert main(common + ["-o", str(bright), "--exposure", "1"]) == 0
    for name in ("frame_000.exr", "frame_001.exr"):
        a = oiio.ImageBuf(str(plain / name)).get_pixels(oiio.FLOAT)
        b = oiio.ImageBuf(str(bright / name)).get_pixels(oiio.FLOAT)
        assert a.max() > 0.1
        np.testing.assert_allclose(b, 2 * a, rtol=1e-6)
