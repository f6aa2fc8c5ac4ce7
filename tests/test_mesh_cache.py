"""The set-up cache (raytrace/mesh_cache.py): a hit is the uncached build bit for bit, a bad or
stale entry is rebuilt, a changed file (or a file it references) is a miss, and the controls
(RAYTRACE_CACHE_DIR, --no-cache) work. conftest.py points the suite at a temporary cache."""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from raytrace import geometry, mesh_cache
from raytrace.framing import load_scene, scene_from_dict
from raytrace.io.images import read_image
from raytrace.pipeline.prepare import material_table, prepare
from raytrace.pipeline.render import render
from raytrace.scene.model import Object, Transform
from raytrace.surface import PackedGeometry

ROOT = Path(__file__).resolve().parent.parent
MESHES = ROOT / "scenes" / "meshes"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder of this test's own, the counters at zero."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(folder))
    monkeypatch.setattr(mesh_cache, "stats", dict.fromkeys(mesh_cache.stats, 0))
    return folder


def entries(folder: Path) -> list[Path]:
    return sorted((folder / "meshes").glob("*.mesh"))


def assert_same_mesh(a, b):
    """Every field equal; arrays (also inside tuples and dicts) with the same dtype, shape and
    bytes."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        assert same(getattr(a, f.name), getattr(b, f.name)), f.name


def same(x, y) -> bool:
    if isinstance(x, np.ndarray):
        return (isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
                and x.tobytes() == y.tobytes())
    if isinstance(x, (tuple, list)):
        return type(x) is type(y) and len(x) == len(y) and all(map(same, x, y))
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
    return type(x) is type(y) and x == y


OBJECTS = {
    "file normals, rotated": Object(shape="mesh", mesh=str(MESHES / "suzanne.obj"),
                                    key="objects[0]",
                                    transform=Transform(scale=(1.0, 2.0, 1.0),
                                                        rotate=(10.0, 20.0, 30.0))),
    "creased, area weights": Object(shape="mesh", mesh=str(MESHES / "fandisk.obj"),
                                    normals="smooth",
                                    normal_weighting="area", crease_angle=40.0, key="objects[1]"),
    "file materials": Object(shape="mesh", mesh=str(MESHES / "house.obj"), key="objects[2]"),
    "mirrored sphere": Object(shape="sphere", subdivisions=3, radius=0.5, material="m",
                              transform=Transform(scale=(-1.0, 1.0, 1.0)), key="objects[3]"),
}


@pytest.mark.parametrize("name", OBJECTS)
def test_a_hit_is_the_uncached_build_bit_for_bit(cache, name):
    obj = OBJECTS[name]
    plain = geometry.build_object(obj)
    first = geometry.build_object_cached(obj)
    assert mesh_cache.stats["misses"] == 1 and len(entries(cache)) == 1
    second = geometry.build_object_cached(obj)
    assert mesh_cache.stats["hits"] == 1
    assert_same_mesh(first, plain)
    assert_same_mesh(second, plain)
    assert second.vertices.flags.writeable and second.vertices.flags.aligned
    if name == "file materials":
        assert second.face_material is not None and len(second.file_materials) >= 2
    # the object's key path and material name are set on the loaded mesh, not cached
    renamed = dataclasses.replace(obj, key="objects[9]", material="other" if obj.material else "")
    third = geometry.build_object_cached(renamed)
    assert mesh_cache.stats["hits"] == 2 and (third.key, third.material) == (renamed.key,
                                                                             renamed.material)


def test_a_cached_render_is_the_uncached_render(cache):
    scene = load_scene(ROOT / "scenes" / "showcase.yaml").with_image(width=64, height=48)
    mesh_cache.set_enabled(False)
    try:
        uncached = render(scene, prepared=prepare(scene))
    finally:
        mesh_cache.set_enabled(True)
    assert entries(cache) == []
    miss = render(scene, prepared=prepare(scene))
    hit = render(scene, prepared=prepare(scene))
    # the plane is not cached; the hit is the scene's packed geometry, which reads no mesh
    assert mesh_cache.stats["misses"] == 1 and mesh_cache.stats["hits"] == 0
    assert mesh_cache.stats["packed misses"] == 1 and mesh_cache.stats["packed hits"] == 1
    np.testing.assert_array_equal(miss, uncached)
    np.testing.assert_array_equal(hit, uncached)
    assert uncached.max() > 0.3


@pytest.mark.parametrize("damage",
                         ["flip a byte", "truncate", "empty", "another key", "another format"])
def test_a_bad_entry_is_rebuilt_never_used(cache, damage):
    obj = OBJECTS["creased, area weights"]
    good = geometry.build_object_cached(obj)
    (entry,) = entries(cache)
    data = bytearray(entry.read_bytes())
    if damage == "flip a byte":
        data[len(data) // 2] ^= 0x10                        # inside the corner normals
    elif damage == "truncate":
        data = data[:len(data) - 100]
    elif damage == "empty":
        data = bytearray()
    elif damage == "another key":
        other = OBJECTS["file normals, rotated"]
        geometry.build_object_cached(other)
        data = bytearray((cache / "meshes" / f"{mesh_cache.entry_key(other)}.mesh").read_bytes())
    else:
        data[8] += 1                                        # the format number after the magic
    entry.write_bytes(bytes(data))
    again = geometry.build_object_cached(obj)
    assert mesh_cache.stats["rebuilt"] == 1 and mesh_cache.stats["hits"] == 0
    assert_same_mesh(again, good)
    assert entry.read_bytes() != bytes(data)                 # rewritten, and good again:
    assert_same_mesh(geometry.build_object_cached(obj), good)
    assert mesh_cache.stats["hits"] == 1


def test_a_changed_file_or_setting_is_a_miss(cache, tmp_path):
    for name in ("house.obj", "house.mtl"):
        shutil.copy(MESHES / name, tmp_path / name)
    obj = Object(shape="mesh", mesh=str(tmp_path / "house.obj"), key="objects[0]")
    before = geometry.build_object_cached(obj)
    assert mesh_cache.stats["misses"] == 1
    # the mesh file itself
    (tmp_path / "house.obj").write_text((tmp_path / "house.obj").read_text() + "\n# edited\n")
    geometry.build_object_cached(obj)
    assert mesh_cache.stats["misses"] == 2
    # its MTL file (the materials change)
    mtl = (tmp_path / "house.mtl").read_text()
    assert "Kd" in mtl
    (tmp_path / "house.mtl").write_text(mtl.replace("Kd", "Kd 0.1 0.2 0.3\n#", 1))
    changed = geometry.build_object_cached(obj)
    assert mesh_cache.stats["misses"] == 3 and changed.file_materials != before.file_materials
    # a setting that changes the result
    geometry.build_object_cached(dataclasses.replace(obj, normals="flat"))
    moved = Transform(translate=(0.0, 1e-9, 0.0))
    geometry.build_object_cached(dataclasses.replace(obj, transform=moved))
    assert mesh_cache.stats["misses"] == 5 and mesh_cache.stats["hits"] == 0
    # the same bytes in another place (file materials and textures are named after the path)
    (tmp_path / "copy").mkdir()
    for name in ("house.obj", "house.mtl"):
        shutil.copy(tmp_path / name, tmp_path / "copy" / name)
    geometry.build_object_cached(dataclasses.replace(obj,
                                                     mesh=str(tmp_path / "copy" / "house.obj")))
    assert mesh_cache.stats["misses"] == 6 and mesh_cache.stats["hits"] == 0
    assert len(entries(cache)) == 6


def test_a_hit_maps_the_entry_and_never_writes_it(cache):
    obj = OBJECTS["creased, area weights"]
    plain = geometry.build_object(obj)
    geometry.build_object_cached(obj)
    (entry,) = entries(cache)
    before = entry.read_bytes()
    hit = geometry.build_object_cached(obj)
    assert mesh_cache.stats["hits"] == 1
    hit.vertices[0] += 1.0                                   # a private copy of the page
    hit.corner_normals[-1] = 0.0
    assert entry.read_bytes() == before
    assert_same_mesh(geometry.build_object_cached(obj), plain)


# A scene of every kind of packed object: file materials (per-face indices), named materials, a
# plane (not cached itself), a smooth and a flat mesh
PACKED_SCENE = {
    "camera": {"position": [0, 1, 6], "look_at": [0, 0, 0]},
    "materials": {"a": {"diffuse": [0.8, 0.2, 0.2]}, "b": {"diffuse": [0.2, 0.8, 0.2]}},
    "objects": [{"mesh": str(MESHES / "house.obj")},
                {"shape": "sphere", "subdivisions": 2, "material": "a",
                 "transform": {"translate": [2, 0, 0]}},
                {"mesh": str(MESHES / "suzanne.obj"), "material": "b", "normals": "flat"},
                {"shape": "plane", "center": [0, -1, 0], "normal": [0, 1, 0], "size": 9,
                 "material": "a"}],
}


def plain_pack(scene):
    meshes = [geometry.build_object(o, scene.path) for o in scene.objects]
    return PackedGeometry.from_meshes(meshes, material_table(scene, meshes)[1])


def packed_entries(cache):
    return sorted((cache / "packed").glob("*.pack"))


def test_a_packed_hit_is_the_uncached_pack_bit_for_bit_and_reads_no_mesh(cache):
    scene = scene_from_dict(PACKED_SCENE)
    plain = plain_pack(scene)
    assert plain.corner_normals is not None and len(set(plain.face_material.tolist())) >= 3
    miss = prepare(scene)
    assert_same_mesh(miss.geometry, plain)
    assert mesh_cache.stats["packed misses"] == 1 and mesh_cache.stats["misses"] == 3
    assert len(packed_entries(cache)) == 1
    hit = prepare(scene)
    assert mesh_cache.stats["packed hits"] == 1 and mesh_cache.stats["hits"] == 0
    assert_same_mesh(hit.geometry, plain)
    assert hit.materials == miss.materials and len(hit.materials) >= 5     # file materials too
    origins = np.array([[0.0, 1.0, 6.0], [2.0, 3.0, 0.0]]) - hit.accel.origin
    directions = np.array([[0.0, -1.0, -6.0], [0.0, -1.0, 0.0]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    assert (hit.accel.intersect(origins, directions).geom >= 0).all()
    for name in ("geom", "prim", "u", "v", "t"):
        a = getattr(hit.accel.intersect(origins, directions), name)
        assert same(a, getattr(miss.accel.intersect(origins, directions), name)), name
    # another material assignment of the same meshes is another entry
    swapped = scene_from_dict({**PACKED_SCENE, "materials": {
        "b": PACKED_SCENE["materials"]["b"], "a": PACKED_SCENE["materials"]["a"]}})
    assert_same_mesh(prepare(swapped).geometry, plain_pack(swapped))
    assert mesh_cache.stats["packed misses"] == 2 and mesh_cache.stats["packed hits"] == 1
    assert not np.array_equal(plain_pack(swapped).face_material, plain.face_material)
    # meshes the cache did not make are never stored as the scene's
    meshes = [geometry.build_object(o, scene.path) for o in swapped.objects]
    key = mesh_cache.packed_key(swapped)
    for entry in packed_entries(cache):
        entry.unlink()
    mesh_cache.write_packed(swapped, key, meshes, plain_pack(swapped))
    assert packed_entries(cache) == []


@pytest.mark.parametrize("damage", ["flip a byte", "truncate", "another key"])
def test_a_bad_packed_entry_is_rebuilt_never_used(cache, damage):
    scene = scene_from_dict(PACKED_SCENE)
    plain = plain_pack(scene)
    prepare(scene)
    (entry,) = packed_entries(cache)
    data = bytearray(entry.read_bytes())
    if damage == "flip a byte":
        data[len(data) - 4000] ^= 0x04                      # inside the packed arrays
    elif damage == "truncate":
        data = data[:len(data) // 2]
    else:
        prepare(scene_from_dict({**PACKED_SCENE, "objects": PACKED_SCENE["objects"][1:]}))
        (other,) = set(packed_entries(cache)) - {entry}
        data = bytearray(other.read_bytes())
    entry.write_bytes(bytes(data))
    misses = mesh_cache.stats["packed misses"]
    assert_same_mesh(prepare(scene).geometry, plain)
    assert mesh_cache.stats["packed rebuilt"] == 1 and mesh_cache.stats["packed hits"] == 0
    assert mesh_cache.stats["packed misses"] == misses
    assert entry.read_bytes() != bytes(data)                # rewritten, and good again:
    assert_same_mesh(prepare(scene).geometry, plain)
    assert mesh_cache.stats["packed hits"] == 1


def test_a_packed_hit_repeats_the_build_warnings(cache, tmp_path, caplog):
    (tmp_path / "d.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n")
    scene = scene_from_dict({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
                             "objects": [{"shape": "sphere", "subdivisions": 1},
                                         {"mesh": "d.obj"}]}, file="s.yaml", base_dir=tmp_path)
    with caplog.at_level(logging.WARNING, logger="raytrace"):
        prepare(scene)
        prepare(scene)
    assert mesh_cache.stats["packed hits"] == 1
    messages = [r.getMessage() for r in caplog.records if "degenerate" in r.getMessage()]
    assert messages == ["s.yaml: objects[1]: dropped 1 degenerate (zero-area) triangle"] * 2


def test_the_key_follows_the_textures_an_mtl_names(tmp_path):
    (tmp_path / "a.obj").write_text("mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n")
    (tmp_path / "a.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd -bm 1 tex.png\n")
    obj = Object(shape="mesh", mesh=str(tmp_path / "a.obj"))
    without = mesh_cache.entry_key(obj)                       # tex.png missing
    (tmp_path / "tex.png").write_bytes(b"one")
    one = mesh_cache.entry_key(obj)
    (tmp_path / "tex.png").write_bytes(b"two")
    two = mesh_cache.entry_key(obj)
    assert len({without, one, two}) == 3
    named = mesh_cache.referenced_files(tmp_path / "a.obj", (tmp_path / "a.obj").read_bytes())
    assert named.keys() >= {"a.mtl", "a.mtl/tex.png"}


def test_new_array_fields_are_cached_without_changes(cache, monkeypatch):
    # a mesh record that grows fields (per-vertex colours, UVs, a texture) is stored whole
    @dataclasses.dataclass(frozen=True)
    class Grown(geometry.TriangleMesh):
        colors: np.ndarray | None = None
        texture: tuple = ()

    Grown.__module__, Grown.__qualname__ = "raytrace.geometry", "Grown"
    monkeypatch.setattr(geometry, "Grown", Grown, raising=False)
    rng = np.random.default_rng(1)

    def builder(obj, scene_file):
        base = geometry.build_object(obj, scene_file)
        fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
        return Grown(**fields, colors=rng.random((len(base.vertices), 3)).astype(np.float16),
                     texture=(np.arange(12, dtype=np.uint8).reshape(2, 2, 3), {"size": [2, 2]},
                              np.empty((0, 3), np.int64), np.float32(0.5), None))

    obj = OBJECTS["mirrored sphere"]
    first = mesh_cache.build(obj, "", builder)
    second = mesh_cache.build(obj, "", builder)
    assert mesh_cache.stats["hits"] == 1 and isinstance(second, Grown)
    assert_same_mesh(second, first)


def test_the_build_warnings_are_repeated_on_a_hit(cache, tmp_path, caplog):
    (tmp_path / "d.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n")
    obj = Object(shape="mesh", mesh=str(tmp_path / "d.obj"), key="objects[4]")
    with caplog.at_level(logging.WARNING, logger="raytrace"):
        geometry.build_object_cached(obj, "first.yaml")
        geometry.build_object_cached(dataclasses.replace(obj, key="objects[7]"), "second.yaml")
    messages = [r.getMessage() for r in caplog.records if "degenerate" in r.getMessage()]
    assert mesh_cache.stats["hits"] == 1
    assert messages == ["first.yaml: objects[4]: dropped 1 degenerate (zero-area) triangle",
                        "second.yaml: objects[7]: dropped 1 degenerate (zero-area) triangle"]


def test_writers_at_once_leave_one_good_entry(cache):
    obj = OBJECTS["creased, area weights"]
    plain = geometry.build_object(obj)
    results = [None] * 4

    def work(i):
        results[i] = geometry.build_object_cached(obj)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        assert_same_mesh(r, plain)
    assert len(entries(cache)) == 1 and not list((cache / "meshes").glob(".*"))   # no temp files
    assert_same_mesh(geometry.build_object_cached(obj), plain)


def test_the_cache_folder_and_its_controls(tmp_path, monkeypatch):
    monkeypatch.delenv("RAYTRACE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert mesh_cache.cache_dir() == tmp_path / "xdg" / "raytrace"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert mesh_cache.cache_dir() == tmp_path / "home" / ".cache" / "raytrace"
    # RAYTRACE_CACHE_DIR and --no-cache through the command line
    scene = tmp_path / "s.yaml"
    scene.write_text("camera: {position: [0, 0, 3], look_at: [0, 0, 0]}\nimage: "
                     "{width: 16, height: 12}\n"
                     f"objects: [{{mesh: {MESHES / 'suzanne.obj'}}}]\n")
    env = {**os.environ, "RAYTRACE_CACHE_DIR": str(tmp_path / "mine")}

    def run(*flags):
        out = tmp_path / f"o{len(list(tmp_path.glob('o*.exr')))}.exr"
        subprocess.run([sys.executable, "-m", "raytrace", "render", str(scene), "-o", str(out),
                        "--float", *flags], check=True, env=env)
        return read_image(out)

    off = run("--no-cache")
    assert not (tmp_path / "mine").exists()
    on = run()
    assert len(entries(tmp_path / "mine")) == 1
    np.testing.assert_array_equal(on, off)
    np.testing.assert_array_equal(run(), off)                 # from the entry
    stats = subprocess.run([sys.executable, "-m", "raytrace", "render", str(scene), "-o",
                            str(tmp_path / "s.png"),
                            "--stats"], check=True, env=env, capture_output=True, text=True).stdout
    assert (f"mesh cache: 0 hits, 0 misses, 0 rebuilt; packed geometry: 1 hits, 0 misses, "
            f"0 rebuilt ({tmp_path / 'mine'})") in stats
    env["RAYTRACE_NO_CACHE"] = "1"
    shutil.rmtree(tmp_path / "mine")
    np.testing.assert_array_equal(run(), off)
    assert not (tmp_path / "mine").exists()


def test_an_unwritable_cache_only_costs_the_rebuild(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("RAYTRACE_CACHE_DIR", str(blocker))
    obj = OBJECTS["mirrored sphere"]
    assert_same_mesh(geometry.build_object_cached(obj), geometry.build_object(obj))


def test_the_transform_without_trimesh_is_trimeshs_bit_for_bit():
    # geometry._rotation replaces trimesh.transformations.rotation_matrix so that a cached
    # render imports no trimesh; it must give the same bits, or cached and uncached scenes differ
    import math

    import trimesh

    angles = ([math.radians(a) for a in range(-360, 361, 7)]
              + list(np.random.default_rng(5).uniform(-7, 7, 200)))
    for angle in angles:
        for axis in range(3):
            assert geometry._rotation(angle, axis).tobytes() == \
                trimesh.transformations.rotation_matrix(angle, np.eye(3)[axis]).tobytes()
