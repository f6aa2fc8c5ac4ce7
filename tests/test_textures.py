"""Texture lookups: the NumPy reference against closed forms, the compiled lookup against the
reference (to 1e-6: both compute in float64 from the same float32 texels)."""

from __future__ import annotations

import numpy as np

from raytrace import textures
from raytrace.texture_kernels import hit_albedo


def random_texture(rng, w, h):
    return textures.mip_pyramid(rng.random((h, w, 3)).astype(np.float32))


def test_pyramid_levels_halve_and_box_filter():
    rng = np.random.default_rng(0)
    img = rng.random((5, 7, 3)).astype(np.float32)
    tex = textures.mip_pyramid(img)
    sizes = [(int(w), int(h)) for w, h in zip(tex.width, tex.height, strict=True)]
    assert sizes == [(7, 5), (4, 3), (2, 2), (1, 1)]
    # an odd side repeats its first row/column (repeat wrapping), then 2x2 boxes
    padded = np.concatenate([img, img[:1]], axis=0)
    padded = np.concatenate([padded, padded[:, :1]], axis=1)
    assert np.allclose(tex.level(1), padded.reshape(3, 2, 4, 2, 3).mean(axis=(1, 3)), atol=1e-6)


def test_bilinear_hits_texel_centres_wraps_and_interpolates():
    rng = np.random.default_rng(1)
    img = rng.random((4, 8, 3)).astype(np.float32)
    tex = textures.mip_pyramid(img)
    j, i = np.meshgrid(np.arange(4), np.arange(8), indexing="ij")
    u, v = (i.ravel() + 0.5) / 8, 1 - (j.ravel() + 0.5) / 4
    assert np.allclose(textures.bilinear(tex, 0, u, v), img.reshape(-1, 3), atol=1e-6)
    # repeat
    assert np.allclose(textures.bilinear(tex, 0, u + 3, v - 2), img.reshape(-1, 3), atol=1e-6)
    # between texels 0 and 1
    mid = textures.bilinear(tex, 0, np.array([1.0 / 8]), np.array([1 - 0.5 / 4]))
    assert np.allclose(mid, 0.5 * (img[0, 0] + img[0, 1]), atol=1e-6)
    # wraps to the last column
    edge = textures.bilinear(tex, 0, np.array([0.0]), np.array([1 - 0.5 / 4]))
    assert np.allclose(edge, 0.5 * (img[0, 0] + img[0, 7]), atol=1e-6)
    # past the last level
    far = textures.trilinear(tex, np.array([0.3]), np.array([0.6]), np.array([50.0]))
    assert np.allclose(far, img.mean(axis=(0, 1)), atol=1e-6)
    half = textures.trilinear(tex, np.array([0.3]), np.array([0.6]), np.array([0.5]))
    assert np.allclose(half,
                       0.5 * (textures.bilinear(tex, 0, [0.3], [0.6])
                              + textures.bilinear(tex, 1, [0.3], [0.6])))


def table(rng, n_tri, mip=True):
    texs = [random_texture(rng, 7, 5), random_texture(rng, 16, 16)]

    class Geo:  # the fields color_table reads
        pass

    geo = Geo()
    geo.vertices = rng.normal(size=(n_tri * 3, 3))
    geo.faces = np.arange(n_tri * 3).reshape(-1, 3)
    colors = rng.random((n_tri, 3, 3)).astype(np.float32)
    colors[rng.random(n_tri) < 0.5] = -1.0
    geo.corner_colors = colors
    geo.corner_uvs = (rng.random((n_tri, 3, 2)) * 6 - 3).astype(np.float32)

    class M:
        def __init__(self, name, tex):
            self.name, self.diffuse_texture = name, tex

    idents = ["a", "b"]
    for ident, t in zip(idents, texs, strict=True):
        textures._cache[(ident, "test")] = t
    materials = [M("plain", ""), M("a", "a"), M("b", "b")]
    original = textures.load
    textures.load = lambda ident, *a, **k: textures._cache[(ident, "test")]
    try:
        return textures.color_table(materials, [], geo, mip=mip), geo.vertices
    finally:
        textures.load = original


def test_compiled_lookup_matches_the_reference():
    rng = np.random.default_rng(2)
    for mip in (True, False):
        tab, tab_vertices = table(rng, 400, mip)
        n = 5000
        tri = rng.integers(0, 400, n)
        material = rng.integers(0, 3, n).astype(np.int32)
        bu = rng.random(n)
        bv = rng.random(n) * (1 - bu)
        distance = np.exp(rng.normal(size=n) * 2)
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ng = np.cross(tab_vertices[tri * 3 + 1] - tab_vertices[tri * 3],
                      tab_vertices[tri * 3 + 2] - tab_vertices[tri * 3])
        ng /= np.linalg.norm(ng, axis=1, keepdims=True)
        ng[:10] = -d[:10]                                  # head-on hits: a round footprint
        diffuse = rng.random((3, 3)).astype(np.float32)
        spread = 1e-3
        out = np.empty((n, 3))
        hit_albedo(diffuse, tri, material, bu, bv, distance, d, ng, spread, tab.kernel_args(), out)
        ref = textures.reference_albedo(tab, diffuse, tri, material, bu, bv, distance, d, ng,
                                        spread)
        assert np.abs(out - ref).max() < 1e-6
        has_color = tab.corner_colors[tri, 0, 0] >= 0
        assert np.array_equal(out[(material == 0) & ~has_color],
                              np.repeat(diffuse[:1], ((material == 0) & ~has_color).sum(), 0))
