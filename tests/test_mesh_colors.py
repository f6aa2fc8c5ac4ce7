"""Colours, texture coordinates and textures read from mesh files (the loading side).

Every value is checked against the file's own numbers: 8-bit colours through the sRGB transfer
function (PLY, OBJ), glTF's COLOR_0 as linear, per-corner alignment under mirrors and dropped
triangles, texture coordinates at each corner, diffuse maps and their mip pyramids (box
filter), and the mesh cache returning all of it unchanged.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import trimesh
from PIL import Image

from raytrace import textures
from raytrace.framing import scene_from_dict
from raytrace.geometry import build_object, build_object_cached


def srgb_decode(c8):
    c = np.asarray(c8, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def colored_box(kind="vertex"):
    box = trimesh.creation.box()
    rng = np.random.default_rng(3)
    if kind == "vertex":
        colors = np.c_[rng.integers(0, 256, (8, 3)), np.full(8, 255)].astype(np.uint8)
        return trimesh.Trimesh(box.vertices, box.faces, vertex_colors=colors, process=False), colors
    colors = np.c_[rng.integers(0, 256, (12, 3)), np.full(12, 255)].astype(np.uint8)
    return trimesh.Trimesh(box.vertices, box.faces, face_colors=colors, process=False), colors


def built(tmp_path, name, **obj):
    scene = scene_from_dict({"camera": {"view": [0, 0, -1]}, "objects": [{"mesh": name, **obj}]},
                            file=str(tmp_path / "s.yaml"), base_dir=tmp_path)
    return build_object(scene.objects[0], scene.path)


def corner_positions(mesh):
    return mesh.vertices[mesh.faces]          # (F, 3, 3)


def colour_at(box, colors, points):
    """The file's colour of the vertex at each point (exact positions)."""
    index = {tuple(v): i for i, v in enumerate(np.asarray(box.vertices))}
    return np.array([[colors[index[tuple(p)]][:3] for p in corner] for corner in points])


def test_ply_vertex_colours_are_srgb_decoded_per_corner(tmp_path):
    box, colors = colored_box("vertex")
    (tmp_path / "c.ply").write_bytes(box.export(file_type="ply"))
    mesh = built(tmp_path, "c.ply")
    assert mesh.color_source == "vertex colours"
    expected = srgb_decode(colour_at(box, colors, corner_positions(mesh)))
    assert np.abs(mesh.corner_colors - expected).max() < 1e-7


def test_a_mirror_and_a_dropped_triangle_keep_colours_on_their_corners(tmp_path):
    box, colors = colored_box("vertex")
    faces = np.vstack([box.faces, [[0, 0, 1]]])               # one degenerate triangle, dropped
    bad = trimesh.Trimesh(box.vertices, faces, vertex_colors=colors, process=False)
    (tmp_path / "c.ply").write_bytes(bad.export(file_type="ply"))
    mesh = built(tmp_path, "c.ply", transform={"scale": [-1, 1, 1]})
    assert len(mesh.faces) == 12
    mirrored = corner_positions(mesh) * [-1, 1, 1]           # back to the file's positions
    assert np.abs(mesh.corner_colors - srgb_decode(colour_at(box, colors, mirrored))).max() < 1e-7


def test_ply_face_colours_cover_their_faces(tmp_path):
    box, colors = colored_box("face")
    (tmp_path / "f.ply").write_bytes(box.export(file_type="ply"))
    mesh = built(tmp_path, "f.ply")
    assert mesh.color_source == "face colours"
    expected = np.repeat(srgb_decode(colors[:, :3])[:, None, :], 3, axis=1)
    assert np.abs(mesh.corner_colors - expected).max() < 1e-7


def test_obj_vertex_colours(tmp_path):
    levels = np.array([[0, 51, 255], [128, 64, 32], [10, 200, 100]])
    lines = [f"v {x} 0 {z} " + " ".join(f"{c / 255:.8f}" for c in rgb)
             for (x, z), rgb in zip([(0, 0), (1, 0), (0, 1)], levels, strict=True)]
    (tmp_path / "t.obj").write_text("\n".join(lines) + "\nf 1 2 3\n")
    mesh = built(tmp_path, "t.obj")
    # trimesh keeps the floats in 8 bits: k/255 comes back as k exactly
    assert np.abs(mesh.corner_colors[0] - srgb_decode(levels)[mesh.faces[0]]).max() < 1e-7


def test_gltf_color_0_is_linear(tmp_path):
    box, colors = colored_box("vertex")
    (tmp_path / "c.glb").write_bytes(box.export(file_type="glb"))
    mesh = built(tmp_path, "c.glb")
    expected = colour_at(box, colors, corner_positions(mesh)) / 255.0
    assert np.abs(mesh.corner_colors - expected).max() < 1e-7


def test_a_scene_material_overrides_the_file_colours(tmp_path):
    box, _ = colored_box("vertex")
    (tmp_path / "c.ply").write_bytes(box.export(file_type="ply"))
    scene = scene_from_dict({"camera": {"view": [0, 0, -1]}, "materials": {"m": {}},
                             "objects": [{"mesh": "c.ply", "material": "m"}]}, file="s",
                            base_dir=tmp_path)
    assert build_object(scene.objects[0]).corner_colors is None


def textured_box(tmp_path, size=(8, 4)):
    """A box with random UVs and an 8x4 random texture, as OBJ+MTL+PNG and GLB."""
    rng = np.random.default_rng(5)
    pixels = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    box = trimesh.creation.box()
    uv = rng.random((8, 2))
    mat = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(pixels),
                                                 diffuse=[255, 255, 255, 255])
    mesh = trimesh.Trimesh(box.vertices, box.faces,
                           visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)
    mesh.export(tmp_path / "t.obj")
    pbr = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(pixels),
                                              baseColorFactor=[255, 128, 64, 255])
    glb = trimesh.Trimesh(box.vertices, box.faces,
                          visual=trimesh.visual.TextureVisuals(uv=uv, material=pbr), process=False)
    (tmp_path / "t.glb").write_bytes(glb.export(file_type="glb"))
    return box, uv, pixels


def test_obj_uvs_and_map_kd(tmp_path):
    box, uv, pixels = textured_box(tmp_path)
    mesh = built(tmp_path, "t.obj")
    index = {tuple(v): i for i, v in enumerate(box.vertices)}
    expected = np.array([[uv[index[tuple(p)]] for p in c] for c in corner_positions(mesh)])
    assert np.abs(mesh.corner_uvs - expected).max() < 1e-6  # OBJ's vt are written with 8 decimals
    (mat,) = mesh.file_materials
    assert (mat.diffuse == (1.0, 1.0, 1.0) and mat.diffuse_texture
            == str(tmp_path / "material_0.png"))
    tex = textures.load(mat.diffuse_texture)
    assert np.abs(tex.level(0) - srgb_decode(pixels)).max() < 1e-6
    sizes = [(int(w), int(h)) for w, h in zip(tex.width, tex.height, strict=True)]
    assert sizes == [(8, 4), (4, 2), (2, 1), (1, 1)]
    lin = srgb_decode(pixels)
    assert np.abs(tex.level(1) - lin.reshape(2, 2, 4, 2, 3).mean(axis=(1, 3))).max() < 1e-6
    assert np.abs(tex.level(3)[0, 0] - lin.mean(axis=(0, 1))).max() < 1e-6


def test_glb_base_color_texture_times_factor(tmp_path):
    box, uv, pixels = textured_box(tmp_path)
    mesh = built(tmp_path, "t.glb")
    (mat,) = mesh.file_materials
    assert np.allclose(mat.diffuse, (1.0, 128 / 255, 64 / 255))
    assert mat.diffuse_texture in mesh.textures
    assert np.array_equal(mesh.textures[mat.diffuse_texture], pixels)
    index = {tuple(v): i for i, v in enumerate(box.vertices)}
    expected = np.array([[uv[index[tuple(p)]] for p in c] for c in corner_positions(mesh)])
    assert np.abs(mesh.corner_uvs - expected).max() < 1e-6     # trimesh flips glTF's v back


def test_colours_uvs_and_textures_survive_the_mesh_cache(tmp_path, monkeypatch):
    from raytrace import mesh_cache

    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path / "cache"))
    mesh_cache.set_enabled(True)
    textured_box(tmp_path)
    box, _ = colored_box("vertex")
    (tmp_path / "c.ply").write_bytes(box.export(file_type="ply"))
    for name in ("t.glb", "c.ply"):
        scene = scene_from_dict({"camera": {"view": [0, 0, -1]}, "objects": [{"mesh": name}]},
                                file="s", base_dir=tmp_path)
        first = build_object_cached(scene.objects[0])
        hits = mesh_cache.stats["hits"]
        again = build_object_cached(scene.objects[0])
        assert mesh_cache.stats["hits"] == hits + 1
        for field in ("corner_colors", "corner_uvs"):
            a, b = getattr(first, field), getattr(again, field)
            assert (a is None and b is None) or np.array_equal(a, b)
        assert (again.color_source == first.color_source
                and again.file_materials == first.file_materials)
        assert first.textures.keys() == again.textures.keys()
        assert all(np.array_equal(first.textures[k], again.textures[k]) for k in first.textures)


def test_a_packed_hit_keeps_the_embedded_textures(tmp_path, monkeypatch):
    # mesh_cache.read_packed: the GLB's embedded texture comes from the scene's packed entry
    from raytrace import mesh_cache
    from raytrace.pipeline.prepare import prepare
    from raytrace.pipeline.render import render

    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(tmp_path / "cache"))
    mesh_cache.set_enabled(True)
    textured_box(tmp_path)
    scene = scene_from_dict({"camera": {"view": [0, 0, -1]}, "image": {"width": 24, "height": 16},
                             "ambient": 0.5, "objects": [{"mesh": "t.glb"}]},
                            file="s", base_dir=tmp_path)
    hits = mesh_cache.stats["packed hits"]
    miss = render(scene, prepared=prepare(scene))
    hit_prepared = prepare(scene)
    assert mesh_cache.stats["packed hits"] == hits + 1 and hit_prepared.colors.active
    np.testing.assert_array_equal(render(scene, prepared=hit_prepared), miss)
    assert len(np.unique(miss.reshape(-1, 3), axis=0)) > 20          # the texture shows


def test_missing_textures_name_the_material_and_the_file(tmp_path):
    textured_box(tmp_path)
    (tmp_path / "material_0.png").unlink()
    (tmp_path / "s.yaml").write_text("camera: {view: [0, 0, -1]}\nobjects: [{mesh: t.obj}]\n")
    proc = subprocess.run([sys.executable, "-m", "raytrace", "render", str(tmp_path / "s.yaml"),
                           "-o", str(tmp_path / "x.png")], capture_output=True, text=True)
    assert proc.returncode == 2 and not (tmp_path / "x.png").exists()
    assert proc.stderr.strip().splitlines() == [
        f"raytrace: error: {tmp_path / 's.yaml'}: objects[0].mesh: material t.obj:material_0: "
        f"texture file not found: {tmp_path / 'material_0.png'}"]
    (tmp_path / "s.yaml").write_text("camera: {view: [0, 0, -1]}\nmaterials: {wood: "
                                     "{diffuse_texture: nope.png}}\n"
                                     "objects: [{shape: sphere, material: wood}]\n")
    proc = subprocess.run([sys.executable, "-m", "raytrace", "render", str(tmp_path / "s.yaml"),
                           "-o", str(tmp_path / "x.png")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"raytrace: error: {tmp_path / 's.yaml'}: "
                                   "materials.wood.diffuse_texture: "
                                   f"texture file not found: {tmp_path / 'nope.png'}")


def test_info_says_where_each_colour_comes_from(tmp_path):
    textured_box(tmp_path)
    for kind, name in (("vertex", "v.ply"), ("face", "f.ply")):
        (tmp_path / name).write_bytes(colored_box(kind)[0].export(file_type="ply"))
    (tmp_path / "plain.ply").write_bytes(trimesh.creation.box().export(file_type="ply"))
    (tmp_path / "m.mtl").write_text("newmtl red\nKd 0.8 0.1 0.1\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"
                                    "usemtl red\nf 1 2 3\n")
    from raytrace.io.images import write_image

    write_image(tmp_path / "wood.png", np.full((2, 2, 3), 0.5, np.float32))
    (tmp_path / "s.yaml").write_text(json.dumps({
        "camera": {"view": [0, 0, -1]},
        "materials": {"red": {"diffuse": 0.5}, "wood": {"diffuse_texture": "wood.png"}},
        "objects": [{"mesh": "v.ply"}, {"mesh": "f.ply"}, {"mesh": "t.obj"}, {"mesh": "m.obj"},
                    {"mesh": "plain.ply", "material": "red"}, {"mesh": "plain.ply"},
                    {"mesh": "t.obj", "material": "wood"}]}))
    proc = subprocess.run([sys.executable, "-m", "raytrace", "info", str(tmp_path / "s.yaml"),
                           "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    sources = [o["color"] for o in json.loads(proc.stdout)["objects"]]
    assert sources == ["vertex colours", "face colours", "texture (file materials)",
                       "file materials", "scene material", "default", "texture (scene material)"]
