"""Bad input: one line on stderr naming the file and the key, exit 2, no output file."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

GOOD_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n"

BASE = """\
camera: {position: [0, 0, 3], look_at: [0, 0, 0], fov: 40}
image: {width: 16, height: 12}
lights:
  - {type: directional, direction: [0, 0, -1]}
materials:
  red: {diffuse: [0.8, 0.1, 0.1]}
objects:
  - {mesh: tri.obj, material: red}
"""


def run_cli(tmp_path, scene_text, files=None, out="out.png"):
    scene = tmp_path / "scene.yaml"
    scene.write_text(textwrap.dedent(scene_text))
    (tmp_path / "tri.obj").write_text(GOOD_OBJ)
    for name, content in (files or {}).items():
        mode = "wb" if isinstance(content, bytes) else "w"
        with open(tmp_path / name, mode) as f:
            f.write(content)
    output = tmp_path / "render" / out
    proc = subprocess.run([sys.executable, "-m", "raytrace", "render", str(scene), "-o",
                           str(output)],
                          capture_output=True, text=True, timeout=120)
    return proc, scene, output


CASES = [
    ("malformed-yaml", BASE.replace("lights:", "lights: [oops"), {}, "malformed YAML"),
    ("missing-look-at", BASE.replace("look_at: [0, 0, 0], ", ""), {}, "camera.look_at: missing"),
    ("view-with-position", BASE.replace("fov: 40", "fov: 40, view: [0, 0, -1]"), {},
     "camera.view: only for a camera placed automatically"),
    ("view-along-up", BASE.replace("position: [0, 0, 3], look_at: [0, 0, 0]", "view: [0, -2, 0]"),
     {}, "camera.view: must not be parallel to camera.up"),
    ("zero-view", BASE.replace("position: [0, 0, 3], look_at: [0, 0, 0]", "view: [0, 0, 0]"), {},
     "camera.view: must not be zero"),
    ("framed-missing-mesh", BASE.replace("position: [0, 0, 3], look_at: [0, 0, 0], ", "")
     .replace("tri.obj", "nothere.obj"), {}, "objects[0].mesh: mesh file not found"),
    ("wrong-type", BASE.replace("width: 16", "width: sixteen"), {},
     "image.width: expected a number"),
    ("unknown-key", BASE.replace("fov: 40", "fvo: 40"), {},
     "camera.fvo: unknown key (did you mean 'fov'?)"),
    ("unknown-material", BASE.replace("material: red}", "material: blue}"), {},
     "objects[0].material: unknown material 'blue'"),
    ("missing-mesh", BASE.replace("tri.obj", "nothere.obj"), {},
     "objects[0].mesh: mesh file not found"),
    ("unreadable-mesh", BASE.replace("tri.obj", "bad.ply"),
     {"bad.ply": b"ply\nformat nonsense\n\x00\x01"}, "objects[0].mesh: cannot read mesh"),
    ("nan-vertex", BASE.replace("tri.obj", "nan.obj"),
     {"nan.obj": GOOD_OBJ.replace("v 1 0 0", "v nan 0 0")}, "objects[0].mesh: mesh"),
    ("empty-mesh", BASE.replace("tri.obj", "empty.obj"), {"empty.obj": "v 0 0 0\nv 1 0 0\n"},
     "objects[0].mesh: mesh"),
    ("zero-direction", BASE.replace("direction: [0, 0, -1]", "direction: [0, 0, 0]"), {},
     "lights[0].direction: must not be zero"),
    ("short-direction", BASE.replace("direction: [0, 0, -1]", "direction: [0, -1]"), {},
     "lights[0].direction: expected 3 numbers"),
    ("zero-fov", BASE.replace("fov: 40", "fov: 0"), {}, "camera.fov: must be positive"),
    ("up-parallel", BASE.replace("fov: 40", "fov: 40, up: [0, 0, 1]"), {},
     "camera.up: must not be parallel to the view direction"),
    ("no-objects", BASE.split("objects:")[0] + "objects: []\n", {},
     "objects: expected a non-empty list"),
    ("bad-light-type", BASE.replace("type: directional", "type: area"), {},
     "lights[0].type: expected one of"),
    ("exact-not-bool", BASE.replace("{mesh: tri.obj, material: red}",
                                    "{shape: sphere, exact: 1, material: red}"), {},
     "objects[0].exact: expected true or false"),
]


@pytest.mark.parametrize("name,text,files,message", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line_exit_2_and_no_output(tmp_path, name, text, files, message):
    proc, scene, output = run_cli(tmp_path, text, files)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert str(scene) in lines[0] and message in lines[0], lines[0]
    assert not output.exists()
    assert not output.parent.exists() or not any(output.parent.iterdir())   # no temp files either


def test_nan_vertex_message_says_what_is_wrong(tmp_path):
    proc, _, _ = run_cli(tmp_path, BASE.replace("tri.obj", "nan.obj"),
                         {"nan.obj": GOOD_OBJ.replace("v 1 0 0", "v nan 0 0")})
    assert "NaN or infinite" in proc.stderr


def test_degenerate_triangles_are_dropped_with_a_warning(tmp_path):
    obj = GOOD_OBJ + "v 2 2 0\nf 1 2 5\nf 1 1 2\n"  # 1-2-5 is not degenerate; add collinear ones
    obj += "v 3 0 0\nf 1 2 6\n"                          # 1, 2, 6 on a line: zero area
    proc, _, output = run_cli(tmp_path, BASE.replace("tri.obj", "deg.obj"), {"deg.obj": obj},
                              out="out.exr")
    assert proc.returncode == 0, proc.stderr
    assert "dropped 2 degenerate" in proc.stderr and "objects[0]" in proc.stderr
    import OpenImageIO as oiio
    pixels = oiio.ImageBuf(str(output)).get_pixels(oiio.FLOAT)
    assert np.isfinite(pixels).all() and pixels.max() > 0.1


def test_unknown_output_extension_is_refused(tmp_path):
    proc, _, output = run_cli(tmp_path, BASE, out="out.xyz")
    assert proc.returncode == 2 and "out.xyz" in proc.stderr and not output.exists()


def test_bad_flag_values_name_the_key(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text(BASE)
    (tmp_path / "tri.obj").write_text(GOOD_OBJ)
    proc = subprocess.run([sys.executable, "-m", "raytrace", "render", str(scene), "-o",
                           str(tmp_path / "o.png"),
                           "--samples", "0"], capture_output=True, text=True)
    assert (proc.returncode == 2 and "image.samples" in proc.stderr and
            not (tmp_path / "o.png").exists())


def test_an_output_that_cannot_be_written_is_an_output_error_exit_2_and_no_file(
        tmp_path, monkeypatch, capsys):
    """A temporary file that cannot be made is not bad input: OutputError (an InputError, so the
    command still says one line and exits 2), naming the output, and nothing is left."""
    import os

    from raytrace.cli.main import main
    from raytrace.errors import InputError, OutputError
    from raytrace.io import atomic

    scene = tmp_path / "scene.yaml"
    scene.write_text(BASE)
    (tmp_path / "tri.obj").write_text(GOOD_OBJ)
    out = tmp_path / "out.png"

    class TakenNames:             # os, as atomic.py sees it, where every temporary name is taken
        def __getattr__(self, name):
            return getattr(os, name)

        @staticmethod
        def open(*args, **kwargs):
            raise FileExistsError

    monkeypatch.setattr(atomic, "os", TakenNames())
    with pytest.raises(OutputError) as err:
        with atomic.atomic_output(out):
            pass
    assert isinstance(err.value, InputError) and err.value.file == str(out)
    assert main(["render", str(scene), "-o", str(out)]) == 2
    assert (capsys.readouterr().err
            == f"raytrace: error: {out}: cannot create a temporary file for this output\n")
    assert sorted(os.listdir(tmp_path)) == ["scene.yaml", "tri.obj"]


def test_ctrl_c_just_after_the_temporary_file_is_made_leaves_nothing(tmp_path, monkeypatch):
    """Ctrl-C is raised between bytecodes: landing after os.open made the temporary file and
    before atomic_output's try covers it, it must still leave no file behind."""
    import os

    from raytrace.io import atomic

    class InterruptedClose:       # os, as atomic.py sees it: Ctrl-C arrives at os.close
        def __getattr__(self, name):
            return getattr(os, name)

        @staticmethod
        def close(fd):
            os.close(fd)
            raise KeyboardInterrupt

    monkeypatch.setattr(atomic, "os", InterruptedClose())
    with pytest.raises(KeyboardInterrupt):
        with atomic.atomic_output(tmp_path / "out.png"):
            pass
    assert os.listdir(tmp_path) == []


def test_a_cluster_that_cannot_be_used_is_a_cluster_error():
    from raytrace.distributed.cluster import connect
    from raytrace.errors import ClusterError, InputError

    for kwargs, message in [({"scheduler": "tcp://127.0.0.1:8786", "workers": 2},
                             "give either --scheduler or --workers, not both"),
                            ({"workers": 0}, "--workers must be positive")]:
        with pytest.raises(ClusterError) as err:
            connect(**kwargs)
        assert isinstance(err.value, InputError) and str(err.value) == message
