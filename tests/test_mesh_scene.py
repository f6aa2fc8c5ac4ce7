"""A mesh file as the scene, framed cameras, and the warning of a render that shows nothing.

Framing is closed form: the bounding sphere's outline (the tangent cone from the eye) lands at
exactly 1/margin of the shorter half-extent of the image; a mesh scene's flat faces and its
ground have exactly the colours of the shading model under its two lights.
"""

import math
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest
import trimesh

import raytrace
from raytrace import config
from raytrace.camera import CameraFrame
from raytrace.framing import load_scene, scene_from_dict
from raytrace.scene.load import is_mesh_file
from raytrace.scene.model import frame_distance


def run(*args):
    return subprocess.run([sys.executable, "-m", "raytrace", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def flat_box_obj(path, extents=(2.0, 0.5, 1.0), translate=(3.0, 1.0, -2.0)):
    """A box whose faces have their own vertices and normals (OBJ vn): flat-shaded as loaded."""
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(translate)
    box = box.copy()
    box.unmerge_vertices()
    box.vertex_normals = box.face_normals[np.repeat(np.arange(len(box.faces)), 3)]
    path.write_text(trimesh.exchange.obj.export_obj(box, include_normals=True))
    return box


def tangent_raster(frame: CameraFrame, centre, radius, axis):
    """Raster point of the sphere's outline along the camera's ``axis`` ("up" or "right")."""
    eye = frame.origin
    d = np.linalg.norm(np.asarray(centre) - eye)
    alpha = math.asin(radius / d)
    side = frame.v if axis == "up" else frame.u
    side = side / np.linalg.norm(side)
    direction = math.cos(alpha) * frame.forward + math.sin(alpha) * side
    point = eye + math.sqrt(d * d - radius * radius) * direction
    assert abs(np.linalg.norm(point - centre) - radius) < 1e-9 * radius   # on the sphere
    return frame.project(point[None])[0]


@pytest.mark.parametrize("size", [(64, 48), (30, 60)])
def test_framed_camera_fills_the_shorter_view_with_the_bounding_sphere(tmp_path, size):
    box = flat_box_obj(tmp_path / "box.obj")
    view = (1.0, -0.5, -2.0)
    data = {"camera": {"view": list(view), "fov": 40},
            "image": {"width": size[0], "height": size[1]},
            "objects": [{"mesh": "box.obj"}, {"shape": "plane", "size": 1000}]}
    scene = scene_from_dict(data, file=str(tmp_path / "s.yaml"), base_dir=tmp_path)
    cam, framing = scene.camera, scene.camera.framing
    # the sphere: centred on the box's bounds, through its farthest vertex (the plane is left out)
    centre = 0.5 * (box.vertices.min(axis=0) + box.vertices.max(axis=0))
    radius = np.linalg.norm(box.vertices - centre, axis=1).max()
    assert np.allclose(framing.centre, centre, atol=1e-12) and math.isclose(framing.radius, radius)
    assert np.allclose(cam.look_at, centre, atol=1e-12)
    offset = np.asarray(cam.position) - centre
    assert np.allclose(offset / np.linalg.norm(offset), -np.asarray(view) / np.linalg.norm(view))
    w, h = size
    half = math.tan(math.radians(20)) * min(1.0, w / h)
    assert math.isclose(np.linalg.norm(offset),
                        radius / math.sin(math.atan(half / config.FRAMING_MARGIN)))
    frame = CameraFrame.from_camera(cam, w, h)
    if w >= h:   # the vertical view is the shorter: the outline's top is at h/2 (1 - 1/margin)
        y = tangent_raster(frame, centre, radius, "up")[1]
        assert abs(y - 0.5 * h * (1 - 1 / config.FRAMING_MARGIN)) < 1e-9 * h
    else:        # portrait: the horizontal one
        x = tangent_raster(frame, centre, radius, "right")[0]
        assert abs(x - 0.5 * w * (1 + 1 / config.FRAMING_MARGIN)) < 1e-9 * w
    px = frame.project(box.vertices)
    assert (px > 0).all() and (px[:, 0] < w).all() and (px[:, 1] < h).all()


def test_a_new_aspect_ratio_frames_again_and_width_alone_keeps_it(tmp_path):
    flat_box_obj(tmp_path / "box.obj")
    scene = scene_from_dict({"camera": {"fov": 40}, "objects": [{"mesh": "box.obj"}]},
                            file="s.yaml", base_dir=tmp_path)
    r, fov = scene.camera.framing.radius, 40
    assert scene.image.width == 640 and scene.image.height == 480
    small = scene.with_size(width=320)
    assert (small.image.width, small.image.height) == (320, 240)
    assert small.camera == scene.camera                      # same aspect: same camera
    assert scene.with_size(height=120).image.width == 160
    tall = scene.with_size(width=100, height=200)
    d = np.linalg.norm(np.subtract(tall.camera.position, tall.camera.look_at))
    assert (math.isclose(d, frame_distance(r, fov, 100, 200)) and d
            > frame_distance(r, fov, 640, 480))
    # a camera moved by hand (a turntable orbit) is no longer framed
    assert scene.with_camera(position=(9.0, 9.0, 9.0)).camera.framing is None


def test_look_at_without_position_centres_the_sphere_there(tmp_path):
    box = flat_box_obj(tmp_path / "box.obj")
    scene = scene_from_dict({"camera": {"look_at": [0, 0, 0], "view": [0, 0, -1]},
                             "objects": [{"mesh": "box.obj"}]}, file="s.yaml", base_dir=tmp_path)
    radius = np.linalg.norm(box.vertices, axis=1).max()
    assert scene.camera.look_at == (0.0, 0.0, 0.0) and math.isclose(scene.camera.framing.radius,
                                                                    radius)
    assert scene.camera.position[:2] == (0.0, 0.0) and scene.camera.position[2] > radius


def test_the_mesh_extensions_are_trimeshs():
    from trimesh.exchange.load import mesh_formats

    from raytrace.scene.load import MESH_EXTENSIONS

    assert {"obj", "ply", "stl", "off", "glb", "gltf"} <= MESH_EXTENSIONS & mesh_formats()
    assert not MESH_EXTENSIONS & {"yaml", "yml", "json", "txt"}


def test_mesh_file_is_told_from_a_scene_by_extension_and_content(tmp_path):
    box = trimesh.creation.box()
    (tmp_path / "box.ply").write_bytes(box.export(file_type="ply"))
    (tmp_path / "box.data").write_bytes(box.export(file_type="ply"))
    (tmp_path / "box.glb").write_bytes(box.export(file_type="glb"))
    (tmp_path / "scene.yml").write_text("objects: [{mesh: box.ply}]\n")
    (tmp_path / "scene.txt").write_text("objects: [{mesh: box.ply}]\n")
    assert is_mesh_file(tmp_path / "box.ply") and is_mesh_file(tmp_path / "box.glb")
    assert is_mesh_file(tmp_path / "box.data")           # PLY's magic number
    assert not is_mesh_file(tmp_path / "scene.yml") and not is_mesh_file(tmp_path / "scene.txt")
    for name in ("box.data", "box.glb", "scene.txt"):
        scene = load_scene(tmp_path / name)
        assert raytrace.prepare(scene).geometry.faces.shape[0] >= 12


def test_mesh_scene_is_framed_lit_and_grounded_in_closed_form(tmp_path):
    """Every ground pixel is the shading model lit by the key and the fill, or by the fill
    alone in the key's shadow (both occur); the box's top face, flat, is lit by both."""
    box = flat_box_obj(tmp_path / "box.obj")
    out = tmp_path / "x.exr"
    proc = run("render", tmp_path / "box.obj", "-o", out, "--width", 96, "--aov",
               "object_id,shadow,normal", "--float")
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    buf = oiio.ImageBuf(str(out))
    names = list(buf.spec().channelnames)
    px = np.asarray(buf.get_pixels(oiio.FLOAT)).reshape(-1, len(names))
    assert buf.spec().width == 96 and buf.spec().height == 72   # --width alone keeps 4:3
    scene = load_scene(tmp_path / "box.obj")
    assert [o.shape for o in scene.objects] == ["mesh", "plane"]
    key, fill = scene.lights
    assert key.shadows and not fill.shadows
    ground = scene.objects[1]
    assert ground.center[1] < box.vertices[:, 1].min() and ground.normal == (0.0, 1.0, 0.0)
    lk, lf = (-np.asarray(light.direction) / np.linalg.norm(light.direction)
              for light in (key, fill))
    amb = config.MESH_SCENE_AMBIENT[0]
    rgb = px[:, [names.index(c) for c in "RGB"]]
    obj = px[:, names.index("id.object")]
    lit = px[:, names.index("shadow.light0")]

    def shade(diffuse, with_key):   # n = +y on the top face and the ground
        return diffuse * (amb + key.intensity * lk[1] * with_key + fill.intensity * lf[1])

    g = config.MESH_SCENE_GROUND_DIFFUSE[0]
    on_ground = obj == 1
    assert on_ground.sum() > 0.3 * len(obj)
    expected = np.where(lit[on_ground] == 1, shade(g, 1), shade(g, 0))
    assert np.abs(rgb[on_ground] - expected[:, None]).max() < 1e-5
    assert 0 < (lit[on_ground] == 0).sum() < on_ground.sum()   # the key's shadow is in view
    top = (obj == 0) & (px[:, names.index("N.Y")] > 0.9999)
    assert top.sum() > 20
    assert np.abs(rgb[top] - shade(config.DEFAULT_DIFFUSE[0], 1)).max() < 1e-5


def test_info_and_turntable_take_a_mesh_file(tmp_path):
    flat_box_obj(tmp_path / "box.obj")
    proc = run("info", tmp_path / "box.obj", "--json")
    assert proc.returncode == 0, proc.stderr
    import json

    info = json.loads(proc.stdout)
    assert ([o["shape"] for o in info["objects"]] == ["mesh", "plane"]
            and info["lights"][0]["shadows"])
    proc = run("turntable", tmp_path / "box.obj", "-o", tmp_path / "tt", "--frames", 3, "--width",
               32, "--quiet")
    assert proc.returncode == 0, proc.stderr
    frames = sorted(p.name for p in (tmp_path / "tt").glob("frame_*.png"))
    assert frames == ["frame_000.png", "frame_001.png", "frame_002.png"]
    images = [np.asarray(oiio.ImageBuf(str(tmp_path / "tt" / f)).get_pixels(oiio.FLOAT))
              for f in frames]
    assert images[0].shape == (24, 32, 3) and not np.array_equal(images[0], images[1])


NOTHING = """\
camera: {position: [0, 0, 3], look_at: [0, 0, 0], fov: 40}
image: {width: 16, height: 12}
lights: [{direction: [0, 0, -1]}]
objects: [{mesh: box.ply, transform: {scale: 1000}}]
"""


@pytest.mark.parametrize("case", ["scaled-by-1000", "looking-away", "in-view"])
def test_a_render_that_shows_nothing_says_so_and_names_the_camera(tmp_path, case):
    # a box beside the origin: scaled by 1000 (millimetres read as metres) it is far out of view
    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    box.apply_translation((2.0, 0.0, 0.0) if case == "scaled-by-1000" else (0.0, 0.0, 0.0))
    (tmp_path / "box.ply").write_bytes(box.export(file_type="ply"))
    text = {"scaled-by-1000": NOTHING,
            "looking-away": NOTHING.replace("look_at: [0, 0, 0]", "look_at: [0, 0, 6]")
                                   .replace("scale: 1000", "scale: 1"),
            "in-view": NOTHING.replace("scale: 1000", "scale: 1")}[case]
    (tmp_path / "s.yaml").write_text(text)
    proc = run("render", tmp_path / "s.yaml", "-o", tmp_path / "x.png")
    assert proc.returncode == 0
    if case == "in-view":
        assert proc.stderr == ""
        return
    lines = proc.stderr.strip().splitlines()
    assert (len(lines) == 1 and "nothing in view" in lines[0] and str(tmp_path / "s.yaml")
            in lines[0])
    look = "(0, 0, 6)" if case == "looking-away" else "(0, 0, 0)"
    assert f"camera at (0, 0, 3) looking at {look}, fov 40" in lines[0]
    pixels = np.asarray(oiio.ImageBuf(str(tmp_path / "x.png")).get_pixels(oiio.FLOAT))
    assert (pixels == 0).all()       # the background


def test_width_or_height_alone_keeps_the_aspect_in_batches(tmp_path):
    flat_box_obj(tmp_path / "box.obj")
    (tmp_path / "s.yaml").write_text("camera: {view: [0, 0, -1]}\nimage: {width: 40, height: 30}\n"
                                     "objects: [{mesh: box.obj}]\n")
    (tmp_path / "jobs.yaml").write_text("jobs:\n  - {scene: s.yaml, image: {width: 20}}\n  - "
                                        "s.yaml\n")
    proc = run("batch", tmp_path / "jobs.yaml", "-o", tmp_path / "out", "--quiet")
    assert proc.returncode == 0, proc.stderr
    sizes = [oiio.ImageInput.open(str(p)).spec()
             for p in sorted((tmp_path / "out").glob("*/image.png"))]
    assert [(s.width, s.height) for s in sizes] == [(20, 15), (40, 30)]
    proc = run("batch", tmp_path / "jobs.yaml", "-o", tmp_path / "out2", "--quiet", "--height", 6)
    sizes = [oiio.ImageInput.open(str(p)).spec()
             for p in sorted((tmp_path / "out2").glob("*/image.png"))]
    assert [(s.width, s.height) for s in sizes] == [(8, 6), (8, 6)]


def test_a_turntable_that_shows_nothing_says_so_once(tmp_path):
    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    box.apply_translation((2.0, 0.0, 0.0))
    (tmp_path / "box.ply").write_bytes(box.export(file_type="ply"))
    (tmp_path / "s.yaml").write_text(NOTHING)            # the box scaled by 1000: out of view
    proc = run("turntable", tmp_path / "s.yaml", "-o", tmp_path / "tt", "--frames", 3, "--degrees",
               20, "--quiet")
    assert proc.returncode == 0
    (line,) = proc.stderr.strip().splitlines()
    assert ("nothing in view in 3 of the 3 frames rendered" in line
            and "frame 0: camera at (0, 0, 3)" in line)
    beside = NOTHING.replace("scale: 1000", "scale: 1").replace("[0, 0, 0]", "[2, 0, 0]")
    (tmp_path / "s.yaml").write_text(beside)
    proc = run("turntable", tmp_path / "s.yaml", "-o", tmp_path / "tt", "--frames", 3, "--quiet")
    assert proc.returncode == 0 and proc.stderr == ""
