"""Vertex normals: the averaging modes on a cube, crease angles on fandisk, file normals."""

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from raytrace import render
from raytrace.framing import scene_from_dict
from raytrace.geometry import averaged_corner_normals, build_object
from raytrace.scene.model import Object, Transform

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def reference_vertex_normals(vertices, faces, weighting):
    """A plain loop over faces: the textbook average, written independently of geometry.py."""
    summed = np.zeros((len(vertices), 3))
    for f in faces:
        p = vertices[f]
        cross = np.cross(p[1] - p[0], p[2] - p[0])
        n = cross / np.linalg.norm(cross)
        for k in range(3):
            a, b = p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]
            w = {"uniform": 1.0,
                 "area": 0.5 * np.linalg.norm(cross),
                 "angle": math.acos(np.dot(a, b) / np.linalg.norm(a)
                                    / np.linalg.norm(b))}[weighting]
            summed[f[k]] += w * n
    return summed / np.linalg.norm(summed, axis=1, keepdims=True)


@pytest.mark.parametrize("weighting", ["angle", "area", "uniform"])
def test_cube_vertex_normals_follow_the_weighting(weighting):
    mesh = build_object(Object(shape="box", size=(1.0, 2.0, 4.0), normals="smooth",
                               normal_weighting=weighting))
    expected = reference_vertex_normals(mesh.vertices, mesh.faces, weighting)[mesh.faces]
    np.testing.assert_allclose(mesh.corner_normals, expected, atol=1e-6)


def test_angle_weighting_is_independent_of_triangulation():
    # every corner of a box gets the diagonal direction, whatever the diagonals of its squares
    mesh = build_object(Object(shape="box", size=(1.0, 2.0, 4.0), normals="smooth",
                               normal_weighting="angle"))
    signs = np.sign(mesh.vertices[mesh.faces])
    np.testing.assert_allclose(mesh.corner_normals, signs / math.sqrt(3), atol=1e-6)
    area = build_object(Object(shape="box", size=(1.0, 2.0, 4.0), normals="smooth",
                               normal_weighting="area"))
    assert np.abs(area.corner_normals - signs / math.sqrt(3)).max() > 0.1


def cube_scene(normals, weighting="angle"):
    return scene_from_dict({
        "camera": {"position": [2.5, 2.0, 3.0], "look_at": [0, 0, 0], "fov": 40},
        "image": {"width": 96, "height": 72},
        "lights": [{"direction": [-0.3, -1.0, -0.5], "shadows": False}],
        "materials": {"m": {"diffuse": [1, 1, 1]}},
        "objects": [{"shape": "box", "size": 1.5, "material": "m", "normals": normals,
                     "normal_weighting": weighting}],
    })


def test_flat_cube_faces_are_constant_and_exact():
    image = render(cube_scene("flat"))[..., 0]
    toward = np.array([-0.3, -1.0, -0.5])
    l = -toward / np.linalg.norm(toward)  # noqa: E741 (light vector)
    visible = {round(float(max(0.0, c)), 5) for c in l}          # n·l of the +x, +y, +z faces
    values = {round(float(v), 5) for v in np.unique(image[image > 0])}
    assert values == visible


def test_smooth_cube_shading_depends_on_the_weighting():
    flat = render(cube_scene("flat"))
    angle = render(cube_scene("smooth", "angle"))
    area = render(cube_scene("smooth", "area"))
    assert len(np.unique(angle[..., 0])) > 100                     # varies across each face
    assert np.abs(angle - flat).max() > 0.1
    assert np.abs(angle - area).max() > 0.02


def fandisk(crease=None, normals="auto"):
    return build_object(Object(shape="mesh", mesh=str(SCENES / "meshes" / "fandisk.obj"),
                               normals=normals, crease_angle=crease, key="objects[0]"))


def angle_to_face(mesh):
    cos = np.einsum("fkj,fj->fk", mesh.corner_normals.astype(np.float64), mesh.face_normals)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def test_fandisk_crease_angle_keeps_sharp_edges_sharp():
    smooth = fandisk()
    creased = fandisk(crease=30.0)
    # plain averaging bends normals across the CAD part's sharp edges ...
    assert angle_to_face(smooth).max() > 40.0
    # ... a 30° crease keeps every corner within 30° of its own face (an average of unit
    # vectors inside a cone stays inside it)
    assert angle_to_face(creased).max() <= 30.0 + 1e-6
    # and where no face around a vertex is beyond the crease, the corner is the plain average
    same = np.isclose(creased.corner_normals, smooth.corner_normals, atol=1e-6).all(axis=2)
    assert same.mean() > 0.7
    # a crease of 180° is plain averaging
    np.testing.assert_allclose(fandisk(crease=180.0).corner_normals, smooth.corner_normals,
                               atol=1e-6)


def test_fandisk_crease_changes_the_render_only_near_edges():
    def scene(crease):
        obj = {"mesh": "meshes/fandisk.obj", "material": "m",
               "transform": {"translate": [-2.4, -15.2, 1.3]}}
        if crease is not None:
            obj["crease_angle"] = crease
        return scene_from_dict({
            "camera": {"position": [6, 4, 8], "look_at": [0, 0, 0], "fov": 40},
            "image": {"width": 96, "height": 72},
            "lights": [{"direction": [-1, -1, -1], "shadows": False}],
            "materials": {"m": {"diffuse": [0.8, 0.8, 0.8]}},
            "objects": [obj],
        }, file=str(SCENES / "x.yaml"), base_dir=SCENES)
    a, b = render(scene(None)), render(scene(30.0))
    differ = np.abs(a - b).max(axis=2) > 0.02
    assert 0.005 < differ.mean() < 0.5


def test_file_normals_are_used_and_rotate_with_the_object():
    path = str(SCENES / "meshes" / "suzanne.obj")
    raw = trimesh.load(path, process=False)
    plain = build_object(Object(shape="mesh", mesh=path, normals="file"))
    file_n = np.asarray(raw.vertex_normals)
    file_n = file_n / np.linalg.norm(file_n, axis=1, keepdims=True)
    np.testing.assert_allclose(plain.corner_normals, file_n[raw.faces], atol=1e-6)
    turned = build_object(Object(shape="mesh", mesh=path, normals="file",
                                 transform=Transform(rotate=(0.0, 90.0, 0.0))))
    rot = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)    # +90° about y
    np.testing.assert_allclose(turned.corner_normals, file_n[raw.faces] @ rot.T, atol=1e-6)


def test_back_to_back_faces_fall_back_to_the_face_normal():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 1]])
    fn = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    corner = averaged_corner_normals(v, faces, fn)
    assert np.isfinite(corner).all()
    np.testing.assert_allclose(corner[0], np.tile([0, 0, 1.0], (3, 1)))
    np.testing.assert_allclose(corner[1], np.tile([0, 0, -1.0], (3, 1)))
