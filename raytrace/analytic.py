"""Closed-form renders: the yardstick the mesh renderer is tested and benchmarked against.

``analytic_render`` ray-traces a scene whose objects are spheres and planes exactly, in float64:
ray–sphere and ray–plane intersections in closed form, the sphere's true normal ``(p - c)/r``,
the same shading functions (raytrace.shading) and lights (raytrace.lights), and exact shadows
(a sphere or a plane never shadows its own lit points, so each point is tested against the
other objects only, with no epsilon). Pixel samples are placed as the renderer places them
(raytrace.camera.sample_offsets), so at equal samples the two differ only by tessellation and
float32 round-off; with many samples it converges to the pixel integral of the box filter.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import config
from .camera import CameraFrame, sample_offsets
from .lights import light_incidence
from .scene.model import Material, Scene
from .shading import blinn_phong, dot, lambert, phong

CHUNK_RAYS = 1 << 18


class NoClosedForm(ValueError):
    """The scene has an object that is not a sphere or a plane (or is transformed non-uniformly)."""


def analytic_objects(scene: Scene):
    """(kind, params) of each object in world space; raises NoClosedForm for anything else."""
    out = []
    for name, m in scene.materials.items():
        if getattr(m, "model", "standard") != "standard":
            raise NoClosedForm(f"materials.{name}: only the textbook model has a closed form here")
    for obj in scene.objects:
        t = obj.transform
        if obj.shape not in ("sphere", "plane"):
            raise NoClosedForm(f"{obj.key}: a {obj.shape} has no closed form here")
        if t.rotate != (0.0, 0.0, 0.0) or len(set(abs(s) for s in t.scale)) != 1:
            raise NoClosedForm(f"{obj.key}: only uniform scale and translation have a closed form "
                               "here")
        s = abs(t.scale[0])
        center = np.asarray(obj.center) * np.asarray(t.scale) + np.asarray(t.translate)
        if obj.shape == "sphere":
            out.append(("sphere", center, obj.radius * s, obj.material))
        else:
            n = np.asarray(obj.normal, dtype=np.float64) * np.sign(t.scale)
            n /= np.linalg.norm(n)
            out.append(("plane", center, n, obj.size[0] * s, obj.material, _plane_axes(n)))
    return out


def _plane_axes(n):
    """The in-plane axes a, b that geometry._plane uses for the square's sides."""
    axis = int(np.argmax(np.abs(n)))
    if np.count_nonzero(n) == 1:
        a = np.eye(3)[(axis + 1) % 3]
    else:
        helper = np.eye(3)[int(np.argmin(np.abs(n)))]
        a = np.cross(helper, n)
        a /= np.linalg.norm(a)
    return a, np.cross(n, a)


def _intersect(obj, o, d):
    """Distance along unit rays (N,) to ``obj``; inf where missed (t must exceed 0)."""
    if obj[0] == "sphere":
        _, c, r, _ = obj
        oc = o - c
        b = dot(oc, d)
        cc = dot(oc, oc) - r * r
        disc = b * b - cc
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        # numerically stable roots (q = -b -/+ sqrt(disc))
        t0 = -b - sq
        t1 = -b + sq
        t = np.where(t0 > 0, t0, np.where(t1 > 0, t1, np.inf))
        return np.where(ok, t, np.inf)
    _, c, n, size, _, (a, bax) = obj
    denom = dot(d, np.broadcast_to(n, d.shape))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = dot(c - o, np.broadcast_to(n, o.shape)) / denom
    t = np.where((denom != 0) & (t > 0), t, np.inf)
    p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    rel = p - c
    inside = (np.abs(rel @ a) <= size / 2) & (np.abs(rel @ bax) <= size / 2)
    return np.where(inside, t, np.inf)


def analytic_render(scene: Scene, samples: int | None = None, seed: int = config.SAMPLE_SEED,
                    threads: int | None = None) -> np.ndarray:
    """The exact image (H, W, 3) float64 of a scene of spheres and planes, box-filtered over
    ``samples`` stratified samples per pixel (default: the scene's)."""
    n = samples or scene.image.samples
    pixels = np.arange(scene.image.width * scene.image.height)
    color, _ = _render_pixels(scene, pixels, n, seed, threads)
    return color.reshape(scene.image.height, scene.image.width, 3)


def truth_render(scene: Scene, samples: int = config.TRUTH_SAMPLES,
                 edge_samples: int = config.TRUTH_EDGE_SAMPLES, seed: int = config.TRUTH_SEED,
                 threads: int | None = None) -> np.ndarray:
    """The converged box-filtered image (H, W, 3) float64: the benchmark's and the tests' truth.

    Every pixel gets ``samples`` stratified samples; a pixel with a discontinuity in it (its
    samples do not all see the same object with the same lights blocked, or ``edge_mask`` marks
    it) is rendered again with ``edge_samples``. Away from discontinuities the shading is smooth
    and stratified sampling converges fast; at a discontinuity the stratified error falls as
    about N^-3/4, so the edge pixels get the many samples. The seed differs from the renderer's
    so the truth does not share its sample positions.
    """
    width, height = scene.image.width, scene.image.height
    pixels = np.arange(width * height)
    color, mixed = _render_pixels(scene, pixels, samples, seed, threads)
    refine = np.nonzero(mixed | edge_mask(scene).ravel())[0]
    if len(refine) and edge_samples > samples:
        color[refine], _ = _render_pixels(scene, refine, edge_samples, seed, threads)
    return color.reshape(height, width, 3)


def discontinuous_pixels(scene: Scene, samples: int = 64,
                         seed: int = config.TRUTH_SEED) -> np.ndarray:
    """(H, W) bool: pixels with a discontinuity inside them (a silhouette, a plane's edge or a
    shadow edge), found by ``samples`` stratified samples not all seeing the same object with
    the same lights blocked."""
    pixels = np.arange(scene.image.width * scene.image.height)
    _, mixed = _render_pixels(scene, pixels, samples, seed, None)
    return mixed.reshape(scene.image.height, scene.image.width)


def _render_pixels(scene: Scene, pixels: np.ndarray, n: int, seed: int, threads: int | None):
    """(colour (P, 3) float64, mixed (P,) bool) of ``pixels``: box-filtered over ``n`` samples,
    and whether the samples of a pixel straddle a discontinuity. Chunks run on a thread pool
    (the large NumPy operations release the GIL); each pixel's samples depend only on the pixel,
    so the result does not depend on the thread count."""
    objs = analytic_objects(scene)
    frame = CameraFrame.from_camera(scene.camera, scene.image.width, scene.image.height)
    per = max(1, CHUNK_RAYS // n)
    chunks = [pixels[s:s + per] for s in range(0, len(pixels), per)]
    color = np.empty((len(pixels), 3))
    mixed = np.empty(len(pixels), dtype=bool)

    def run(i):
        px = chunks[i]
        offsets = sample_offsets(px, n, seed).reshape(-1, 2)
        d = frame.directions(np.repeat(px, n), offsets)
        o = np.broadcast_to(frame.origin, d.shape)
        c, label = shade_exact(scene, objs, o, d)
        label = label.reshape(len(px), n)
        sl = slice(i * per, i * per + len(px))
        color[sl] = c.reshape(len(px), n, 3).mean(axis=1)
        mixed[sl] = (label != label[:, :1]).any(axis=1)

    workers = threads or os.cpu_count() or 1
    if workers == 1 or len(chunks) == 1:
        for i in range(len(chunks)):
            run(i)
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, range(len(chunks))))
    return color, mixed


def shade_exact(scene: Scene, objs, o: np.ndarray, d: np.ndarray):
    """(colour (N, 3) float64, label (N,) int64) of unit rays (o, d) in the analytic scene.

    The label is a ray's discontinuity class: which object it hits and, per light pass, whether
    that light is blocked; two rays with equal labels lie on the same smooth piece of the image.
    """
    ts = np.stack([_intersect(obj, o, d) for obj in objs])          # (n_obj, N)
    which = np.argmin(ts, axis=0)
    t = ts[which, np.arange(len(d))]
    color = np.empty((len(d), 3))
    color[:] = scene.image.background
    hit = np.nonzero(np.isfinite(t))[0]
    label = np.zeros(len(d), dtype=np.int64)
    if len(hit) == 0:
        return color, label
    label[hit] = which[hit] + 1
    p = o[hit] + t[hit, None] * d[hit]
    obj_of = which[hit]
    normal = np.empty_like(p)
    for k, obj in enumerate(objs):
        sel = obj_of == k
        normal[sel] = (p[sel] - obj[1]) / obj[2] if obj[0] == "sphere" else obj[2]
    normal *= np.where(dot(normal, d[hit]) > 0, -1.0, 1.0)[:, None]
    e = -d[hit]
    mats = scene.materials
    material = [mats.get(objs[k][3] if objs[k][0] == "sphere" else objs[k][4], Material())
                for k in range(len(objs))]
    c_r = np.array([m.diffuse for m in material])[obj_of]
    c_p = np.array([m.specular for m in material])[obj_of]
    expo = np.array([m.exponent for m in material])[obj_of]
    is_phong = np.array([m.highlight == "phong" for m in material])[obj_of]
    two = np.array([m.two_sided for m in material])[obj_of]
    specular = any(m.has_specular for m in material)
    irradiance = np.zeros_like(p)
    highlight = np.zeros_like(p)
    bit = 8
    for light in scene.lights:
        for mirrored in (False, True):
            if mirrored and not two.any():
                continue
            l, dist, c_l = light_incidence(light, p, mirrored)  # noqa: E741 (light vector)
            ndl = dot(normal, l)
            lit = ndl > 0
            if mirrored:
                lit &= two
            if light.shadows:
                blocked = _blocked(objs, obj_of, p, l, dist)
                label[hit] |= (blocked & (ndl > 0)).astype(np.int64) << bit
                bit += 1
                lit &= ~blocked
            w = np.where(lit, 1.0, 0.0)[:, None] * c_l
            irradiance += w * lambert(ndl)[:, None]
            if specular:
                s = np.zeros(len(p))
                if is_phong.any():
                    s[is_phong] = phong(normal[is_phong], e[is_phong], l[is_phong], expo[is_phong])
                if (~is_phong).any():
                    b = ~is_phong
                    s[b] = blinn_phong(normal[b], e[b], l[b], expo[b])
                highlight += w * s[:, None]
    color[hit] = c_r * (np.asarray(scene.ambient) + irradiance) + c_p * highlight
    return color, label


def _blocked(objs, obj_of, p, l, dist):  # noqa: E741 (light vector)
    """True where another object lies between p and the light (exact: no self-test needed)."""
    blocked = np.zeros(len(p), dtype=bool)
    for k, obj in enumerate(objs):
        t = _intersect(obj, p, l)
        blocked |= (obj_of != k) & (t < dist)
    return blocked


def edge_mask(scene: Scene, margin_pixels: float = 1.5) -> np.ndarray:
    """(H, W) bool: pixels whose centre ray passes within ``margin_pixels`` of any sphere's
    silhouette or any plane's edge, plus pixels near shadow boundaries of the analytic scene.

    Tessellation moves silhouettes and shadow edges by a fraction of a pixel; tests compare
    the renderer with the closed form away from these pixels.
    """
    objs = analytic_objects(scene)
    width, height = scene.image.width, scene.image.height
    frame = CameraFrame.from_camera(scene.camera, width, height)
    px = np.arange(width * height)
    # Per pixel: classify the 3x3 sub-pixel grid; a pixel is "edge" if the classes differ.
    grid = np.linspace(0.5 - margin_pixels, 0.5 + margin_pixels, 3)
    labels = []
    for gx in grid:
        for gy in grid:
            off = np.broadcast_to([gx, gy], (len(px), 2))
            d = frame.directions(px, off)
            o = np.broadcast_to(frame.origin, d.shape)
            labels.append(_classify(scene, objs, o, d))
    labels = np.stack(labels)
    return (labels != labels[0]).any(axis=0).reshape(height, width)


def _classify(scene, objs, o, d):
    """An integer per ray: which object it hits and, per light, whether the point is shadowed
    — the discontinuities of the image."""
    return shade_exact(scene, objs, o, d)[1]
