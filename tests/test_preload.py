"""The tile kernel's preload (warmup.preload, render.fused_placeholder_args): the call on no
pixels has exactly the argument types of a real render's, so it loads the one specialisation
a render uses and adds none; and it starts for exactly the scenes that run that kernel."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from raytrace import embree4
from raytrace.camera import CameraFrame
from raytrace.framing import load_scene, scene_from_dict
from raytrace.io.images import write_image
from raytrace.pipeline import warmup
from raytrace.pipeline.fused import FusedCall, fused_placeholder_args, fused_reason
from raytrace.pipeline.options import RenderOptions
from raytrace.pipeline.prepare import prepare
from raytrace.testing.suite import CHECKOUT as ROOT
from raytrace.testing.suite import scene_files

pytestmark = pytest.mark.skipif(isinstance(embree4.load(), str), reason="no Embree 4 C API here")


def real_arguments(scene):
    prepared = prepare(scene)
    assert fused_reason(prepared, RenderOptions()) is None
    frame = CameraFrame.from_camera(scene.camera, scene.image.width, scene.image.height)
    call = FusedCall(prepared, frame, scene.image.samples, RenderOptions())
    pixels = np.arange(4, dtype=np.int64)
    return call.arguments(pixels, pixels, np.empty((4, 3), np.float32), np.zeros(7, np.int64),
                          np.zeros(6, np.int64))


def textured(tmp_path):
    write_image(tmp_path / "wood.png",
                np.random.default_rng(0).random((8, 8, 3)).astype(np.float32))
    (tmp_path / "quad.obj").write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
                                       "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 "
                                       "4/4\n")
    return scene_from_dict({
        "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
        "image": {"width": 16, "height": 12, "samples": 4},
        "lights": [{"type": "spot", "position": [0, 0, 2], "direction": [0, 0, -1]},
                   {"type": "point", "position": [1, 1, 2]}],
        "materials": {"wood": {"diffuse_texture": "wood.png"}},
        "objects": [{"mesh": "quad.obj", "material": "wood"}]}, str(tmp_path / "s.yaml"), tmp_path)


@pytest.mark.parametrize("which", ["showcase", "textured, spot and point lights", "no lights"])
def test_the_placeholder_call_has_the_argument_types_of_real_renders(which, tmp_path):
    if which == "showcase":
        scene = load_scene(ROOT / "scenes" / "showcase.yaml")
    elif which == "no lights":
        scene = scene_from_dict({"camera": {"position": [0, 1, 3], "look_at": [0, 0, 0]},
                                 "image": {"width": 8, "height": 8},
                                 "objects": [{"shape": "sphere", "center": [0, 0, 0],
                                              "radius": 1}]})
    else:
        scene = textured(tmp_path)
    real = tuple(numba.typeof(a) for a in real_arguments(scene))
    placeholder = tuple(numba.typeof(a) for a in fused_placeholder_args())
    assert len(placeholder) == len(real)
    assert [i for i, (p, r) in enumerate(zip(placeholder, real, strict=True)) if p != r] == []


# a fresh process each: the signatures a render leaves, with and without the preload first
SIGNATURES = """
import json, sys
from raytrace.pipeline import tile_kernel
from raytrace.cli.main import main
{before}
main(["render", "scenes/showcase.yaml", "-o", sys.argv[1]])
print(json.dumps(sorted(str(s) for s in tile_kernel.render_tile.signatures)))
"""
NO_PRELOAD = "import raytrace.pipeline.warmup as w; w.preload = lambda scene: None"


def test_the_preload_adds_no_specialisation(tmp_path):
    """On the JIT path (RAYTRACE_AOT=0; the ahead-of-time module has one signature anyway)."""
    out = {}
    env = {**os.environ, "RAYTRACE_AOT": "0"}
    for name, before in (("plain", NO_PRELOAD), ("preloaded", "")):
        p = subprocess.run([sys.executable, "-c", SIGNATURES.format(before=before),
                            str(tmp_path / f"{name}.png")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
        assert p.returncode == 0, p.stderr[-2000:]
        out[name] = json.loads(p.stdout.strip().splitlines()[-1])
    assert len(out["plain"]) == 1
    assert out["preloaded"] == out["plain"]


def test_the_preload_starts_for_exactly_the_scenes_that_run_the_tile_kernel(monkeypatch):
    for path in scene_files():
        scene = load_scene(path)
        fused = fused_reason(prepare(scene), RenderOptions()) is None and not scene.image.adaptive
        assert warmup.runs_tile_kernel(scene) == fused, path.name
    scene = load_scene(ROOT / "scenes" / "showcase.yaml")
    assert warmup.runs_tile_kernel(scene)
    assert not warmup.runs_tile_kernel(scene.with_image(adaptive=True))
    assert not warmup.runs_tile_kernel(scene.with_image(alpha=True))
    monkeypatch.setenv("RAYTRACE_RAYS", "embreex")
    assert not warmup.runs_tile_kernel(scene)
    assert warmup.preload(scene) is None
