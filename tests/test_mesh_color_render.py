"""Mesh colours and textures in the rendered image, against closed forms.

A flat quad faces the camera and a directional light along its normal (n·l = 1, no ambient),
so every pixel is c_r at the point its centre ray hits, exactly: the vertex colours
interpolated with that point's barycentrics, a face's colour, or the material's colour times
the texture's bilinear lookup at the interpolated UV (texels larger than pixels: level 0).
Then the level of detail: a checkerboard receding to the horizon at 1 sample per pixel is
compared with a 64-sample render of the unfiltered texture (the box-filtered truth), and the
same comparison fails without the mip selection.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import trimesh
from PIL import Image

import raytrace
from raytrace import textures
from raytrace.camera import CameraFrame
from raytrace.framing import scene_from_dict

QUAD_V = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
QUAD_F = np.array([[0, 1, 2], [0, 2, 3]])
QUAD_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
W, H = 48, 36


def srgb_decode(c8):
    c = np.asarray(c8, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def quad_scene(tmp_path, mesh_name, **extra):
    data = {"camera": {"position": [0.0, 0.0, 3.0], "look_at": [0, 0, 0], "fov": 40},
            "image": {"width": W, "height": H},
            "lights": [{"type": "directional", "direction": [0, 0, -1], "shadows": False}],
            "objects": [{"mesh": mesh_name, **extra.pop("object", {})}]}
    data.update(extra)
    return scene_from_dict(data, file=str(tmp_path / "s.yaml"), base_dir=tmp_path)


def hit_points(scene):
    """Per pixel centre: (face index or -1, barycentrics (3,)) of the quad point it sees."""
    frame = CameraFrame.from_camera(scene.camera, W, H)
    pixels = np.arange(W * H)
    d = frame.directions(pixels, np.full((W * H, 2), 0.5))
    t = -frame.origin[2] / d[:, 2]
    p = frame.origin + t[:, None] * d
    face = np.full(W * H, -1)
    bary = np.zeros((W * H, 3))
    for f, (a, b, c) in enumerate(QUAD_F):
        v0, v1, v2 = QUAD_V[a], QUAD_V[b], QUAD_V[c]
        m = np.array([[v1[0] - v0[0], v2[0] - v0[0]], [v1[1] - v0[1], v2[1] - v0[1]]])
        uv = np.linalg.solve(m, (p[:, :2] - v0[:2]).T).T
        w = np.c_[1 - uv.sum(axis=1), uv]
        inside = (w > 1e-3).all(axis=1)          # away from the edges: no straddling pixel
        face[inside] = f
        bary[inside] = w[inside]
    return face, bary


def test_vertex_colours_interpolate_across_each_face(tmp_path):
    levels = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [250, 200, 10]], np.uint8)
    mesh = trimesh.Trimesh(QUAD_V, QUAD_F, vertex_colors=np.c_[levels, np.full(4, 255)],
                           process=False)
    (tmp_path / "q.ply").write_bytes(mesh.export(file_type="ply"))
    scene = quad_scene(tmp_path, "q.ply")
    image = raytrace.render(scene).reshape(-1, 3)
    face, bary = hit_points(scene)
    on = face >= 0
    lin = srgb_decode(levels)
    expected = np.einsum("nk,nkc->nc", bary[on], lin[QUAD_F[face[on]]])
    assert on.sum() > 0.5 * W * H
    assert np.abs(image[on] - expected).max() < 2e-6      # float32 barycentrics and colours
    # a perturbation the test must catch: the colours not decoded from sRGB
    assert np.abs(image[on] - np.einsum("nk,nkc->nc", bary[on],
                                        levels[QUAD_F[face[on]]] / 255.0)).max() > 0.1


def test_face_colours_fill_their_faces(tmp_path):
    levels = np.array([[200, 30, 90], [20, 160, 240]], np.uint8)
    mesh = trimesh.Trimesh(QUAD_V, QUAD_F, face_colors=np.c_[levels, np.full(2, 255)],
                           process=False)
    (tmp_path / "q.ply").write_bytes(mesh.export(file_type="ply"))
    scene = quad_scene(tmp_path, "q.ply")
    image = raytrace.render(scene).reshape(-1, 3)
    face, _ = hit_points(scene)
    on = face >= 0
    assert np.abs(image[on] - srgb_decode(levels)[face[on]]).max() < 1e-6


def textured_quad(tmp_path, pixels, factor=(255, 255, 255, 255)):
    img = Image.fromarray(pixels)
    img.save(tmp_path / "q.png")
    (tmp_path / "q.mtl").write_text("newmtl q\nKd 1 1 1\nmap_Kd q.png\n")    # no Ks: no highlight
    (tmp_path / "q.obj").write_text("mtllib q.mtl\n"
                                    + "".join(f"v {x} {y} {z}\n" for x, y, z in QUAD_V)
                                    + "".join(f"vt {a} {b}\n" for a, b in QUAD_UV) + "usemtl q\n"
                                    + "".join("f " + " ".join(f"{i + 1}/{i + 1}" for i in f) + "\n"
                                              for f in QUAD_F))
    pbr = trimesh.visual.material.PBRMaterial(baseColorTexture=img, baseColorFactor=list(factor))
    glb = trimesh.Trimesh(QUAD_V, QUAD_F,
                          visual=trimesh.visual.TextureVisuals(uv=QUAD_UV, material=pbr),
                          process=False)
    (tmp_path / "q.glb").write_bytes(glb.export(file_type="glb"))
    Image.fromarray(pixels).save(tmp_path / "wood.png")


def expected_textured(scene, pixels, factor):
    face, bary = hit_points(scene)
    on = face >= 0
    uv = np.einsum("nk,nkc->nc", bary[on], QUAD_UV[QUAD_F[face[on]]])
    tex = textures.mip_pyramid(srgb_decode(pixels).astype(np.float32))
    return on, np.asarray(factor) * textures.bilinear(tex, 0, uv[:, 0], uv[:, 1])


@pytest.mark.parametrize("source", ["obj-map_Kd", "glb-baseColorTexture", "scene-diffuse_texture"])
def test_textures_are_looked_up_bilinearly_at_the_interpolated_uv(tmp_path, source):
    rng = np.random.default_rng(7)
    pixels = rng.integers(0, 256, (4, 6, 3), dtype=np.uint8)
    textured_quad(tmp_path, pixels, factor=(255, 128, 64, 255))
    if source == "obj-map_Kd":
        scene, factor = quad_scene(tmp_path, "q.obj"), (1.0, 1.0, 1.0)
    elif source == "glb-baseColorTexture":
        scene, factor = quad_scene(tmp_path, "q.glb"), (1.0, 128 / 255, 64 / 255)
    else:
        scene = quad_scene(tmp_path, "q.obj", object={"material": "wood"},
                           materials={"wood": {"diffuse": [0.5, 1.0, 0.25],
                                               "diffuse_texture": "wood.png"}})
        factor = (0.5, 1.0, 0.25)
    # the quad covers about 30 x 30 pixels at this distance, the texture 6 x 4 texels: magnified,
    # level 0
    on, expected = expected_textured(scene, pixels, factor)
    image = raytrace.render(scene).reshape(-1, 3)
    assert np.abs(image[on] - expected).max() < 2e-5
    # and the albedo AOV is the textured c_r, on the per-stage pipeline
    with_aov = raytrace.render(scene.with_image(aovs=("albedo",)))
    assert np.abs(with_aov.reshape(-1, 6)[on, 3:] - expected).max() < 2e-5
    assert np.abs(with_aov.reshape(-1, 6)[:, :3] - image).max() < 1e-6      # both pipelines agree


def test_an_unreadable_texture_names_the_material_and_the_file(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"not an image at all")
    (tmp_path / "s.yaml").write_text("camera: {view: [0, 0, -1]}\nmaterials: {wood: "
                                     "{diffuse_texture: bad.png}}\n"
                                     "objects: [{shape: sphere, material: wood}]\n")
    proc = subprocess.run([sys.executable, "-m", "raytrace", "render", str(tmp_path / "s.yaml"),
                           "-o", str(tmp_path / "x.png")], capture_output=True, text=True)
    assert proc.returncode == 2 and not (tmp_path / "x.png").exists()
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"raytrace: error: {tmp_path / 's.yaml'}: material wood: cannot read "
                           "texture "
                           f"{tmp_path / 'bad.png'}"), line


# --------------------------------------------------------------------------------------------
# Level of detail: no moiré on a receding checkerboard at 1 sample
# --------------------------------------------------------------------------------------------

def checker_scene(tmp_path, samples=1):
    checks = np.kron((np.indices((2, 2)).sum(axis=0) % 2), np.ones((4, 4))).astype(np.uint8) * 255
    Image.fromarray(np.repeat(checks[:, :, None], 3, axis=2)).save(tmp_path / "checker.png")
    n = 200.0  # the plane repeats the 2x2 checks 200 times each way
    v = np.array([[-100, 0, -100], [100, 0, -100], [100, 0, 100], [-100, 0, 100]], float)
    uv = np.array([[0, 0], [n, 0], [n, n], [0, n]])
    lines = [f"v {x} {y} {z}" for x, y, z in v] + [f"vt {a} {b}" for a, b in uv]
    lines += ["usemtl c", "f 1/1 3/3 2/2", "f 1/1 4/4 3/3"]
    (tmp_path / "c.mtl").write_text("newmtl c\nKd 1 1 1\nmap_Kd checker.png\n")
    (tmp_path / "plane.obj").write_text("mtllib c.mtl\n" + "\n".join(lines) + "\n")
    return scene_from_dict({
        "camera": {"position": [0.0, 1.0, 0.0], "look_at": [0.0, 0.55, -10.0], "fov": 50},
        "image": {"width": 160, "height": 120, "samples": samples},
        "ambient": 1.0, "objects": [{"mesh": "plane.obj"}]}, file=str(tmp_path / "s.yaml"),
                           base_dir=tmp_path)


def test_a_receding_checkerboard_does_not_alias_at_one_sample(tmp_path):
    """Truth: 64 stratified samples per pixel of the unfiltered (level 0) texture. The 1-spp
    filtered render (anisotropic probes along the footprint) is within 0.06 RMSE of it
    (measured 0.039; one isotropic probe sized by the footprint's longer axis: 0.076, the
    checks a few rows from the horizon blurred away); without mip selection 1 spp is 0.19 off,
    and in the rows nearest the horizon it keeps the checks' full contrast (moiré) where the
    truth and the filtered render average them to about 0.5."""
    scene = checker_scene(tmp_path)
    prepared = raytrace.prepare(scene)
    from dataclasses import replace

    unfiltered = replace(prepared, colors=replace(prepared.colors, mip=False))
    truth = raytrace.render(scene.with_image(samples=64), prepared=unfiltered)
    mip = raytrace.render(scene, prepared=prepared)
    point = raytrace.render(scene, prepared=unfiltered)
    ground = raytrace.render(scene.with_image(aovs=("object_id",)), prepared=prepared)[:, :, 3] >= 0

    def rmse(img):
        return float(np.sqrt(((img - truth)[ground] ** 2).mean()))

    assert 0.4 * ground.size < ground.sum() < 0.6 * ground.size
    assert rmse(mip) < 0.06, rmse(mip)
    assert rmse(point) > 0.15, rmse(point)
    far = ground & (np.arange(120)[:, None] < 66)          # the rows nearest the horizon
    assert abs(mip[far].mean() - 0.5) < 0.02 and abs(truth[far].mean() - 0.5) < 0.04
    assert mip[far].std() < 0.1 and truth[far].std() < 0.15 < 0.3 < point[far].std()
