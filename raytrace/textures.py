"""Diffuse textures: images read through OpenImageIO, sRGB-decoded, with a mip pyramid.

A texture is looked up at (u, v) with u to the right and v up from the image's bottom-left
corner (OBJ's convention; trimesh's glTF reader flips glTF's v to it), both wrapping with
period 1 (repeat). Texel (i, j) (column i, row j from the top) has its centre at
``u = (i + 0.5) / W``, ``v = 1 - (j + 0.5) / H``.

The mip pyramid (Williams, "Pyramidal Parametrics", SIGGRAPH 1983) is built once per texture:
level 0 is the image; level k+1 averages 2x2 texels of level k (a box filter; an odd side takes
its first column or row again, as repeat wrapping would), down to 1x1. A lookup at level of
detail ``lod`` (level 0 at lod <= 0) blends bilinear lookups in the two levels around it
(trilinear filtering), so a surface whose texels are smaller than its pixels averages them
instead of aliasing.

Integer images (8- and 16-bit PNG, JPEG, TIFF) are sRGB-encoded and decoded here with the sRGB
transfer function; float images (EXR, HDR) are linear already. Only RGB is used (alpha, and the
channels after it, are ignored; a grey image is RGB with three equal channels).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SceneError


@dataclass(frozen=True)
class Texture:
    """A mip pyramid packed in one array: level k is ``texels[offset[k]:offset[k] + w[k]*h[k]]``
    reshaped to (h[k], w[k], 3), rows top first; linear RGB float32."""

    texels: np.ndarray     # (N, 3) float32
    offset: np.ndarray     # (L,) int64
    width: np.ndarray      # (L,) int64
    height: np.ndarray     # (L,) int64

    def level(self, k: int) -> np.ndarray:
        o, w, h = int(self.offset[k]), int(self.width[k]), int(self.height[k])
        return self.texels[o:o + w * h].reshape(h, w, 3)

    @property
    def levels(self) -> int:
        return len(self.offset)


def srgb_to_linear(c):
    """The sRGB electro-optical transfer function (IEC 61966-2-1) of values in [0, 1]."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def mip_pyramid(image: np.ndarray) -> Texture:
    """The Texture of an (H, W, 3) linear float image (box-filtered levels, module docstring)."""
    levels = [np.ascontiguousarray(image, dtype=np.float32)]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        a = levels[-1].astype(np.float64)
        h, w = a.shape[:2]
        if h > 1 and h % 2:
            a = np.concatenate([a, a[:1]], axis=0)
        if w > 1 and w % 2:
            a = np.concatenate([a, a[:, :1]], axis=1)
        h, w = a.shape[:2]
        if h > 1:
            a = 0.5 * (a[0::2] + a[1::2])
        if w > 1:
            a = 0.5 * (a[:, 0::2] + a[:, 1::2])
        levels.append(a.astype(np.float32))
    sizes = np.array([lv.shape[0] * lv.shape[1] for lv in levels], np.int64)
    offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    texels = np.concatenate([lv.reshape(-1, 3) for lv in levels])
    return Texture(texels, offset, np.array([lv.shape[1] for lv in levels], np.int64),
                   np.array([lv.shape[0] for lv in levels], np.int64))


def decode_8bit(pixels: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 linear RGB of (H, W, C) uint8 sRGB-encoded pixels."""
    p = np.asarray(pixels)
    if p.ndim == 2:
        p = p[:, :, None]
    rgb = p[:, :, :3] if p.shape[2] >= 3 else np.repeat(p[:, :, :1], 3, axis=2)
    return srgb_to_linear(rgb.astype(np.float64) / 255.0).astype(np.float32)


def read_texture_image(path: str | Path, material: str = "", scene_file: str = "") -> np.ndarray:
    """(H, W, 3) float32 linear RGB of an image file, through OpenImageIO. A missing or
    unreadable file is a SceneError naming the material and the file."""
    import OpenImageIO as oiio

    path = Path(path)
    where = f"material {material}: " if material else ""
    if not path.is_file():
        raise SceneError(f"{where}texture file not found: {path}", scene_file)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        err = oiio.geterror().strip()
        raise SceneError(f"{where}cannot read texture {path}: "
                         f"{err.splitlines()[0] if err else 'unknown format'}",
                         scene_file)
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, min(spec.nchannels, 3), "float")
    finally:
        inp.close()
    if pixels is None or spec.width <= 0 or spec.height <= 0:
        raise SceneError(f"{where}cannot read texture {path}: {oiio.geterror() or 'no pixels'}",
                         scene_file)
    pixels = np.asarray(pixels, dtype=np.float64).reshape(spec.height, spec.width, -1)
    if pixels.shape[2] < 3:
        pixels = np.repeat(pixels[:, :, :1], 3, axis=2)
    if spec.format.basetype in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE):
        linear = pixels
    else:
        linear = srgb_to_linear(np.clip(pixels, 0.0, 1.0))
    linear = np.where(np.isfinite(linear), np.maximum(linear, 0.0), 0.0)
    return linear.astype(np.float32)


_cache: dict = {}
_lock = threading.Lock()


def load(ident: str, embedded: dict | None = None, material: str = "",
         scene_file: str = "") -> Texture:
    """The Texture named ``ident``: an image file path (read once per process while its size
    and mtime stay), or a ``<mesh>#<n>`` key of ``embedded`` (TriangleMesh.textures: uint8
    pixels decoded by trimesh)."""
    if embedded and ident in embedded:
        pixels = embedded[ident]
        key = (ident, pixels.shape, hash(pixels[:: max(1, len(pixels) // 64)].tobytes()))
        make = lambda: mip_pyramid(decode_8bit(pixels))        # noqa: E731
    else:
        try:
            st = Path(ident).stat()
            key = (ident, st.st_size, st.st_mtime_ns)
        except OSError:
            key = None
        make = lambda: mip_pyramid(read_texture_image(ident, material, scene_file))  # noqa: E731
    with _lock:
        if key is not None and key in _cache:
            return _cache[key]
    tex = make()
    with _lock:
        if key is not None:
            if len(_cache) >= 16:
                _cache.pop(next(iter(_cache)))
            _cache[key] = tex
    return tex


# --------------------------------------------------------------------------------------------
# Lookups: the NumPy reference (the compiled kernels are tested against it)
# --------------------------------------------------------------------------------------------

def bilinear(tex: Texture, k: int, u, v) -> np.ndarray:
    """(N, 3) bilinear lookups in level ``k`` at (u, v) (N,), repeat wrapping."""
    w, h = int(tex.width[k]), int(tex.height[k])
    img = tex.level(k).astype(np.float64)
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    u, v = u - np.floor(u), v - np.floor(v)
    x = u * w - 0.5
    y = (1.0 - v) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x1])
            + fy * ((1 - fx) * img[y1, x0] + fx * img[y1, x1]))


def trilinear(tex: Texture, u, v, lod) -> np.ndarray:
    """(N, 3) lookups at (u, v) and level of detail ``lod`` (N,): level floor(lod) and the
    next blended by lod's fraction, clamped to the pyramid (module docstring)."""
    lod = np.clip(np.nan_to_num(np.asarray(lod, np.float64), nan=0.0), 0.0, tex.levels - 1)
    k0 = np.floor(lod).astype(np.int64)
    t = (lod - k0)[:, None]
    out = np.empty((len(lod), 3))
    for k in np.unique(k0):
        sel = k0 == k
        a = bilinear(tex, int(k), np.asarray(u)[sel], np.asarray(v)[sel])
        b = bilinear(tex, min(int(k) + 1, tex.levels - 1), np.asarray(u)[sel], np.asarray(v)[sel])
        out[sel] = (1 - t[sel]) * a + t[sel] * b
    return out


# --------------------------------------------------------------------------------------------
# A scene's colour data, as the compiled lookup reads it (texture_kernels.py)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ColorTable:
    """Everything the per-hit c_r lookup reads besides the material colours: per-corner colours
    and UVs of the packed triangles, each triangle's world-to-UV map (uv_jacobian), and the
    textures' mip levels packed in one array (level ``first[k] + i`` of texture k is
    ``texels[level_offset[..]:..]`` of ``level_width`` x ``level_height``).

    ``material_texture[m]`` is material m's texture, -1 for none. ``mip`` False looks every
    texture up in level 0 (the unfiltered lookup, for comparisons)."""

    corner_colors: np.ndarray      # (F, 3, 3) float32, or (1, 3, 3) when no mesh has colours
    corner_uvs: np.ndarray         # (F, 3, 2) float32, or (1, 3, 2) when no mesh has UVs
    # (F, 2, 3) float32 d(uv)/d(position) in the triangle's plane, or (1, 2, 3)
    uv_jacobian: np.ndarray
    material_texture: np.ndarray   # (K,) int32
    first: np.ndarray              # (T,) int64 first level of each texture
    levels: np.ndarray             # (T,) int64 levels of each texture
    level_offset: np.ndarray       # (sum levels,) int64 into texels
    level_width: np.ndarray        # (sum levels,) int64
    level_height: np.ndarray       # (sum levels,) int64
    texels: np.ndarray             # (N, 3) float32 linear RGB
    has_colors: bool = False
    has_uvs: bool = False
    mip: bool = True

    @property
    def active(self) -> bool:
        """Whether any hit's c_r is other than its material's colour."""
        return self.has_colors or bool((self.material_texture >= 0).any())

    def kernel_args(self) -> tuple:
        """The tuple texture_kernels.albedo_at reads (one argument for Numba)."""
        return (self.has_colors, self.corner_colors, self.has_uvs, self.corner_uvs,
                self.uv_jacobian,
                self.material_texture, self.first, self.levels, self.level_offset, self.level_width,
                self.level_height, self.texels, self.mip)


def no_colors(n_materials: int) -> ColorTable:
    """The ColorTable of a scene without mesh colours or textures (kernel arguments of the
    same types as any other's)."""
    z = np.zeros(1, np.int64)
    return ColorTable(np.zeros((1, 3, 3), np.float32), np.zeros((1, 3, 2), np.float32),
                      np.zeros((1, 2, 3), np.float32), np.full(max(1, n_materials), -1, np.int32),
                      z, np.ones(1, np.int64), z, np.ones(1, np.int64), np.ones(1, np.int64),
                      np.zeros((1, 3), np.float32))


def uv_jacobian(vertices, faces, corner_uvs) -> np.ndarray:
    """(F, 2, 3) float32 maps J with ``d(uv) = J d(p)`` for displacements d(p) in each
    triangle's plane: ``J = T (EᵀE)⁻¹ Eᵀ``, E the (3, 2) world edges v1 - v0, v2 - v0 and T the
    (2, 2) UV edges. Zero for a triangle of zero area."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]
    e = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=2)           # (F, 3, 2)
    uv = np.asarray(corner_uvs, np.float64)
    t = np.stack([uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], axis=2)               # (F, 2, 2)
    g = np.einsum("fki,fkj->fij", e, e)                                           # EᵀE (F, 2, 2)
    det = g[:, 0, 0] * g[:, 1, 1] - g[:, 0, 1] * g[:, 1, 0]
    ok = det > 1e-30 * np.maximum(g[:, 0, 0] * g[:, 1, 1], 1e-300)
    inv = np.stack([np.stack([g[:, 1, 1], -g[:, 0, 1]], -1),
                    np.stack([-g[:, 1, 0], g[:, 0, 0]], -1)], 1)
    inv = inv / np.where(ok, det, 1.0)[:, None, None]
    j = np.einsum("fij,fjk,flk->fil", t, inv, e)                                  # T (EᵀE)⁻¹ Eᵀ
    j[~ok] = 0.0
    return np.where(np.isfinite(j), j, 0.0).astype(np.float32)


def color_table(materials, meshes, geometry, scene_file: str = "", mip: bool = True) -> ColorTable:
    """The ColorTable of a prepared scene: ``materials`` the material table (render.py's order),
    ``meshes`` the TriangleMeshes (their embedded textures), ``geometry`` the PackedGeometry
    (its corner colours and UVs). Textures are read here (load), once per file."""
    embedded = {}
    for mesh in meshes:
        embedded.update(getattr(mesh, "textures", {}) or {})
    names, material_texture = [], []
    for m in materials:
        ident = getattr(m, "diffuse_texture", "")
        if ident and ident not in names:
            names.append(ident)
        material_texture.append(names.index(ident) if ident else -1)
    loaded = [load(n, embedded,
                   next(m.name for m in materials if getattr(m, "diffuse_texture", "") == n),
                   scene_file) for n in names]
    first = np.cumsum([0] + [t.levels for t in loaded])[:-1].astype(np.int64)
    texel_start = np.cumsum([0] + [len(t.texels) for t in loaded])[:-1].astype(np.int64)
    if loaded:
        level_offset = np.concatenate([t.offset + s for t, s in zip(loaded, texel_start,
                                                                    strict=True)])
        level_width = np.concatenate([t.width for t in loaded])
        level_height = np.concatenate([t.height for t in loaded])
        texels = np.concatenate([t.texels for t in loaded])
    else:
        level_offset = level_width = level_height = np.zeros(1, np.int64)
        texels = np.zeros((1, 3), np.float32)
    colors = getattr(geometry, "corner_colors", None)
    uvs = getattr(geometry, "corner_uvs", None)
    has_uvs = uvs is not None and bool(names)
    return ColorTable(
        corner_colors=np.ascontiguousarray(colors if colors is not None else np.zeros((1, 3, 3)),
                                           np.float32),
        corner_uvs=np.ascontiguousarray(uvs if has_uvs else np.zeros((1, 3, 2)), np.float32),
        uv_jacobian=(uv_jacobian(geometry.vertices, geometry.faces, uvs) if has_uvs
                     else np.zeros((1, 2, 3), np.float32)),
        material_texture=np.asarray(material_texture, np.int32),
        first=first if loaded else np.zeros(1, np.int64),
        levels=np.array([t.levels for t in loaded] or [1], np.int64),
        level_offset=level_offset.astype(np.int64), level_width=level_width.astype(np.int64),
        level_height=level_height.astype(np.int64), texels=np.ascontiguousarray(texels, np.float32),
        has_colors=colors is not None, has_uvs=has_uvs, mip=mip)


def pixel_spread(fov_degrees: float, height: int, samples: int) -> float:
    """The spread angle (radians) of a sample's ray cone: a pixel's angle at the image centre,
    ``2 tan(fov/2) / height``, over ``sqrt(samples)`` (the samples' spacing; Akenine-Möller et
    al., "Texture Level of Detail Strategies for Real-Time Ray Tracing", Ray Tracing Gems ch.
    20)."""
    import math

    return 2.0 * math.tan(math.radians(fov_degrees) / 2.0) / height / math.sqrt(max(1, samples))


def footprint(jac, d, n, distance, spread, width, height):
    """The anisotropic texture footprint of hits (N,): (lod, probes, (N, 2) uv step between
    probes) (texture_kernels.albedo_at's equations, in NumPy). ``jac`` (N, 2, 3), ray
    directions ``d`` and geometric normals ``n`` (N, 3) unit, level 0 of ``width`` x ``height``."""
    from . import config

    c = np.einsum("ij,ij->i", d, n)
    a = d - c[:, None] * n
    la = np.linalg.norm(a, axis=1)
    # seen head-on the footprint is a circle: any direction in the plane will do
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    fallback = np.cross(n, helper)
    a = np.where((la > 1e-9)[:, None], a / np.maximum(la, 1e-300)[:, None],
                 fallback / np.linalg.norm(fallback, axis=1, keepdims=True))
    b = np.cross(n, a)
    w = distance * spread
    major = np.einsum("nij,nj->ni", jac, a) * (w / np.maximum(np.abs(c), 1e-6))[:, None]
    minor = np.einsum("nij,nj->ni", jac, b) * w[:, None]
    scale = np.array([width, height], np.float64)
    lm, ln = np.linalg.norm(major * scale, axis=1), np.linalg.norm(minor * scale, axis=1)
    swap = ln > lm
    major[swap], minor[swap] = minor[swap], major[swap].copy()
    lm, ln = np.maximum(lm, ln), np.minimum(lm, ln)
    probes = np.where(lm > 1.0, np.minimum(np.ceil(lm / np.maximum(ln, 1e-12) - 1e-3),
                                           config.TEXTURE_MAX_ANISOTROPY), 1).astype(np.int64)
    probes = np.maximum(probes, 1)
    with np.errstate(divide="ignore"):
        lod = np.log2(np.maximum(lm / probes, ln))
    lod = np.where(np.isfinite(lod), lod, 0.0)
    return lod, probes, major / probes[:, None]


def reference_albedo(table: ColorTable, diffuse, tri, material, bu, bv, distance, d, n, spread):
    """NumPy reference of texture_kernels.albedo_at for hits (N,): packed triangle ``tri``,
    ``material``, barycentrics (bu, bv) (Embree's: p = (1-u-v) v0 + u v1 + v v2), distance to
    the eye, unit ray direction ``d`` and geometric normal ``n`` (N, 3)."""
    diffuse = np.asarray(diffuse, np.float64)
    out = diffuse[material].copy()
    w = np.stack([1.0 - bu - bv, bu, bv], axis=1)[:, :, None]
    colored = np.zeros(len(tri), bool)
    if table.has_colors:
        c = table.corner_colors[tri].astype(np.float64)
        colored = c[:, 0, 0] >= 0
        out[colored] = (w * c).sum(axis=1)[colored]
    tex = table.material_texture[material]
    for k in np.unique(tex[tex >= 0]) if table.has_uvs else ():
        sel = (tex == k) & ~colored
        uv = (w[sel] * table.corner_uvs[tri[sel]].astype(np.float64)).sum(axis=1)
        f0 = int(table.first[k])
        one = Texture(table.texels, table.level_offset[f0:f0 + table.levels[k]],
                      table.level_width[f0:f0 + table.levels[k]],
                      table.level_height[f0:f0 + table.levels[k]])
        if table.mip:
            lod, probes, step = footprint(table.uv_jacobian[tri[sel]].astype(np.float64),
                                          np.asarray(d)[sel],
                                          np.asarray(n)[sel], np.asarray(distance)[sel], spread,
                                          int(one.width[0]), int(one.height[0]))
        else:
            lod, probes, step = (np.zeros(int(sel.sum())), np.ones(int(sel.sum()), np.int64),
                                 np.zeros((int(sel.sum()), 2)))
        acc = np.zeros((int(sel.sum()), 3))
        for q in range(int(probes.max()) if len(probes) else 0):
            on = probes > q
            at = uv[on] + (q + 0.5 - 0.5 * probes[on])[:, None] * step[on]
            acc[on] += trilinear(one, at[:, 0], at[:, 1], lod[on])
        out[sel] = diffuse[material[sel]] * acc / probes[:, None]
    return out
