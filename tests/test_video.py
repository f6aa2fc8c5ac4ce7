"""Turntable videos (PyAV) and the turntable fixes: stale frames of longer runs, --resume
against edited meshes, MTL files and textures, batch turntables' sheet, GIF and video.

Videos are decoded back with PyAV and compared with the PNG frames: frame count, size, frame
rate, codec, pixel format, and pixels within the error of a lossy 4:2:0 codec at the configured
quality. Measured on these 128x96 frames (x264 / VP9): mean error of a channel 1.8 / 2.0 levels
of 255, most of it the halved chroma resolution at the box's colour edges; of the luma
(BT.709 weights) 0.95 / 1.04 levels, 99th percentile 5.3 / 6.8. The bounds below are about 1.5x
those; the same video against the frames in reverse order is off by 30 levels on average.
"""

from __future__ import annotations

import json
import subprocess
import sys
from fractions import Fraction

import numpy as np
import OpenImageIO as oiio
import pytest
import yaml

from raytrace.cli import main as cli

av = pytest.importorskip("av")   # in the test extra; the import is checked in test_av_is_installed

SCENE = {
    "camera": {"position": [0.0, 1.2, 4.0], "look_at": [0, 0, 0], "fov": 35},
    "image": {"width": 128, "height": 96},
    "ambient": 0.1,
    "lights": [{"type": "directional", "direction": [-1, -1, -1]}],
    "materials": {"m": {"diffuse": [0.8, 0.3, 0.1], "specular": 0.4, "exponent": 20},
                  "g": {"diffuse": [0.1, 0.5, 0.8]}},
    "objects": [{"shape": "box", "size": 1.2, "material": "m"},
                {"shape": "plane", "center": [0, -0.6, 0], "size": 6, "material": "g"}],
}

MEAN_LEVELS = 3.0        # mean |video - frame| of a channel, in 8-bit levels
LUMA_MEAN_LEVELS = 1.6   # mean |video - frame| of the luma
LUMA_P99_LEVELS = 10.0   # its 99th percentile


def luma(rgb):
    return rgb @ np.array([0.2126, 0.7152, 0.0722])


def close(video, frames):
    """``video`` (N, H, W, 3) decoded frames are ``frames`` within the codec's error."""
    err, err_y = np.abs(video - frames), np.abs(luma(video) - luma(frames))
    return (err.mean() < MEAN_LEVELS and err_y.mean() < LUMA_MEAN_LEVELS
            and np.percentile(err_y, 99) < LUMA_P99_LEVELS), (err.mean(), err_y.mean())


def write_scene(tmp_path, **changes):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump({**SCENE, **changes}))
    return path


def png(path):
    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.UINT8))[:, :, :3].astype(int)


def decode(path):
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="rgb24").astype(int) for f in container.decode(stream)]
        return stream.codec_context.name, stream.codec_context.pix_fmt, stream.average_rate, frames


def test_av_is_installed():
    import av  # noqa: F401  (the test extra installs it: no video test may be skipped silently)


@pytest.mark.parametrize("kind,codec", [("mp4", "h264"), ("webm", "vp9")])
def test_video_has_the_frames_at_the_frame_rate(tmp_path, kind, codec):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "8", "--fps", "10",
                     "--video", kind, "--quiet"]) == 0
    name, pix_fmt, rate, frames = decode(out / f"turntable.{kind}")
    assert (name, pix_fmt, rate) == (codec, "yuv420p", Fraction(10))
    assert len(frames) == 8
    pngs = [png(out / f"frame_{i:03d}.png") for i in range(8)]
    assert frames[0].shape == pngs[0].shape == (96, 128, 3)
    ok, errors = close(np.stack(frames), np.stack(pngs))
    assert ok, errors
    # the same comparison catches frames out of order
    assert not close(np.stack(frames), np.stack(pngs[::-1]))[0]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]      # no temporary files


def test_odd_sizes_are_padded_and_fractional_rates_kept(tmp_path):
    scene = write_scene(tmp_path, image={"width": 127, "height": 95})
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "3", "--fps", "12.5",
                     "--video", "mp4", "--quiet"]) == 0
    _, _, rate, frames = decode(out / "turntable.mp4")
    assert rate == Fraction(25, 2) and frames[0].shape == (96, 128, 3)
    assert close(frames[1][:95, :127], png(out / "frame_001.png"))[0]
    assert (frames[1][95] == frames[1][94]).mean() > 0.9     # the padding repeats the last row


def test_exr_frames_make_a_video_of_their_srgb_encoding(tmp_path):
    scene = write_scene(tmp_path)
    exr, pngs = tmp_path / "exr", tmp_path / "png"
    for out, fmt in ((exr, "exr"), (pngs, "png")):
        assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "2", "--format", fmt,
                         "--video", "mp4", "--quiet"]) == 0
    _, _, _, frames = decode(exr / "turntable.mp4")
    assert close(frames[1], png(pngs / "frame_001.png"))[0]


def test_a_failed_encoding_leaves_no_video_and_no_temporary_file(tmp_path, monkeypatch):
    from raytrace.io import previews

    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    real, calls = previews.display_pixels, []

    def fail_on_third(path):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(path)

    monkeypatch.setattr(previews, "display_pixels", fail_on_third)
    assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "4", "--video", "mp4",
                     "--quiet"]) == 130
    assert len(calls) == 3 and not (out / "turntable.mp4").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_without_av_video_is_one_clear_error_before_rendering(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "av", None)           # import av then raises ImportError
    scene = write_scene(tmp_path)
    assert cli.main(["turntable", str(scene), "-o", str(tmp_path / "out"), "--frames", "2",
                     "--video", "mp4", "--quiet"]) == 2
    assert "--video needs PyAV: pip install av" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("frame_*"))


def test_a_fresh_run_removes_every_frame_and_video_of_a_longer_earlier_run(tmp_path):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "12", "--video", "mp4",
                     "--quiet"]) == 0
    assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "4", "--format", "exr",
                     "--quiet"]) == 0
    assert sorted(p.name for p in out.glob("frame_*")) == [f"frame_{i:03d}.exr" for i in range(4)]
    assert not (out / "turntable.mp4").exists()
    # and 1,000 frames (4 digits) leave nothing of a 3-digit run either
    (out / "frame_0999.png").write_bytes(b"x")
    assert cli.main(["turntable", str(scene), "-o", str(out), "--frames", "2", "--quiet"]) == 0
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_000.png", "frame_001.png"]


def textured_obj(tmp_path, kd="0.8 0.2 0.1"):
    from raytrace.io.images import write_image

    write_image(tmp_path / "tex.png", np.full((4, 4, 3), 0.5, np.float32))
    (tmp_path / "m.mtl").write_text(f"newmtl red\nKd {kd}\nmap_Kd -s 1 1 1 tex.png\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nv 0 1 "
                                    "0\n"
                                    "usemtl red\nf 1 2 5\nf 2 3 5\nf 3 4 5\nf 4 1 5\n")
    return tmp_path / "m.obj"


@pytest.mark.parametrize("edit", ["m.obj", "m.mtl", "tex.png"])
def test_resume_refuses_frames_of_an_edited_mesh_mtl_or_texture(tmp_path, edit, capsys):
    textured_obj(tmp_path)
    scene = write_scene(tmp_path, objects=[{"mesh": "m.obj"}])
    out = tmp_path / "out"
    args = ["turntable", str(scene), "-o", str(out), "--frames", "3", "--quiet"]
    assert cli.main(args) == 0
    manifest = json.loads((out / "turntable.json").read_text())
    assert sorted(p.rsplit("/", 1)[-1] for p in manifest["inputs_sha256"]) == ["m.mtl", "m.obj",
                                                                               "scene.yaml",
                                                                               "tex.png"]
    (out / "frame_002.png").unlink()
    assert cli.main(args + ["--resume"]) == 0                  # nothing changed: resumes
    capsys.readouterr()
    with open(tmp_path / edit, "a") as f:
        f.write("\n# an edit\n")
    (out / "frame_002.png").unlink()
    assert cli.main(args + ["--resume"]) == 2
    err = capsys.readouterr().err
    assert f"--resume: {tmp_path / edit} changed since these frames were rendered" in err
    assert not (out / "frame_002.png").exists()


def test_resume_treats_a_mesh_file_scene_like_a_scene_file(tmp_path, capsys):
    mesh = textured_obj(tmp_path)
    out = tmp_path / "out"
    args = ["turntable", str(mesh), "-o", str(out), "--frames", "2", "--width", "32", "--quiet"]
    assert cli.main(args) == 0
    (tmp_path / "m.mtl").write_text("newmtl red\nKd 0.1 0.8 0.1\n")
    assert cli.main(args + ["--resume"]) == 2
    assert f"{tmp_path / 'm.mtl'} changed" in capsys.readouterr().err


def test_batch_turntables_write_sheet_gif_and_video_like_the_command(tmp_path):
    write_scene(tmp_path)
    (tmp_path / "jobs.yaml").write_text(
        "jobs:\n  - {scene: scene.yaml, turntable: {frames: 4, fps: 8, video: webm}}\n"
        "  - {scene: scene.yaml, turntable: {frames: 3}}\n  - scene.yaml\n")
    proc = subprocess.run([sys.executable, "-m", "raytrace", "batch", str(tmp_path / "jobs.yaml"),
                           "-o", str(tmp_path / "out"), "--quiet", "--video", "mp4"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    first, second, single = (tmp_path / "out" / d for d in ("000-scene", "001-scene", "002-scene"))
    for folder, n in ((first, 4), (second, 3)):
        assert (folder / "sheet.png").is_file() and (folder / "turntable.gif").is_file()
        sheet = oiio.ImageBuf(str(folder / "sheet.png")).spec()
        cols = int(np.ceil(np.sqrt(n)))
        assert sheet.width == cols * 128 + (cols + 1) * 2          # the frames in the squarest grid
    _, _, rate, frames = decode(first / "turntable.webm")          # the job's own video and fps
    assert rate == 8 and len(frames) == 4 and not (first / "turntable.mp4").exists()
    _, _, rate, frames = decode(second / "turntable.mp4")          # --video for the others
    assert rate == 12 and len(frames) == 3
    assert close(frames[2], png(second / "frame_002.png"))[0]
    assert sorted(p.name for p in single.iterdir()) == ["image.png"]  # a single render: no previews
