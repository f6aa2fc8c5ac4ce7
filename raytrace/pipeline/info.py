"""What a prepared scene contains and what a render of it would do (``raytrace info``).

Loads the scene and builds its geometry and render plan exactly as ``raytrace render`` does
(so the triangle counts, bounds and materials are the ones that would be rendered), but casts no
ray. Bounds are world-space axis-aligned boxes after transforms.
"""

from __future__ import annotations

import numpy as np


def scene_info(prepared) -> dict:
    """A plain-data summary (JSON-serialisable) of a prepared scene."""
    scene, geo = prepared.scene, prepared.geometry
    counts = np.diff(np.append(geo.prim_offset, len(geo.faces)))
    exact = geo.sphere if geo.sphere is not None else np.zeros(len(counts), bool)
    objects = []
    for i, obj in enumerate(scene.objects):
        first, n = int(geo.prim_offset[i]), int(counts[i])
        faces = geo.faces[first:first + n]
        # an exact sphere's vertices are its six extreme points (geometry.TriangleMesh.sphere)
        pts = (geo.vertices[np.unique(faces)] if not exact[i] else
               geo.vertices[faces[0, 0]:faces[0, 0] + 6])
        mats = np.unique(geo.face_material[first:first + n]).tolist()
        objects.append({
            "key": obj.key,
            "shape": obj.shape,
            **({"mesh": obj.mesh} if obj.shape == "mesh" else {}),
            **({"exact": True} if exact[i] else {}),
            "triangles": 0 if exact[i] else n,
            "normals": "exact (p - c)/r" if exact[i] else "smooth" if geo.smooth[i] else "flat",
            "materials": [prepared.materials[m].name for m in mats],
            "color": color_source(obj, geo, i, [prepared.materials[m] for m in mats]),
            **({"faces_per_material":
                np.bincount(geo.face_material[first:first + n])[mats].tolist()}
               if len(mats) > 1 else {}),
            "bounds": [pts.min(axis=0).tolist(), pts.max(axis=0).tolist()],
        })
    used = sorted({m for o in objects for m in o["materials"]})
    img = scene.image
    plan = prepared.plan
    primary = img.width * img.height * img.samples
    return {
        "scene": scene.path,
        "objects": objects,
        "triangles": int(len(geo.faces) - exact.sum()),
        "bounds": [geo.vertices.min(axis=0).tolist(), geo.vertices.max(axis=0).tolist()],
        "lights": [_light(light) for light in scene.lights],
        "materials": [_material(m) for m in prepared.materials if m.name in used],
        "image": {"width": img.width, "height": img.height, "samples": img.samples,
                  "background": list(img.background), "aovs": list(img.aovs), "alpha": img.alpha,
                  "channels": list(_channels(scene))},
        "ambient": list(scene.ambient),
        "plan": {
            "summary": plan.describe(),
            "ray_path": _ray_path(prepared),
            "primary_rays": primary,
            # one shadow ray per sample, per light that casts shadows, at most (back-facing
            # points and misses cast none)
            "shadow_rays_at_most": primary * len(plan.shadow_lights),
        },
    }


def color_source(obj, geo, i: int, materials) -> str:
    """Where object ``i``'s c_r comes from: ``vertex colours``, ``face colours`` (from the mesh
    file), ``texture`` (a material with a diffuse_texture, on a mesh with texture coordinates),
    ``file materials``, ``scene material`` or ``default`` (the default grey)."""
    sources = geo.color_sources[i] if i < len(geo.color_sources) else ""
    if sources:
        return sources
    textured = [m for m in materials if m.diffuse_texture]
    if textured:
        return "texture (" + ("scene material" if obj.material else "file materials") + ")"
    if obj.material:
        return "scene material"
    if any(m.name != "default" for m in materials):
        return "file materials"
    return "default"


def _ray_path(prepared) -> str:
    """The ray engine and pipeline a default render of the scene runs
    (render.pipeline_description)."""
    from .fused import pipeline_description
    from .options import RenderOptions

    return pipeline_description(prepared, RenderOptions())


def _channels(scene):
    from .aov import layout_of

    layout = layout_of(scene)
    return ("R", "G", "B") if layout is None else layout.names


def _light(light) -> dict:
    out = {"type": light.type, "color": list(light.color), "intensity": light.intensity,
           "shadows": light.shadows}
    if light.type in ("directional", "spot"):
        out["direction"] = list(light.direction)
    if light.type in ("point", "spot"):
        out["position"] = list(light.position)
    if light.type == "spot":
        out.update(inner_angle=light.inner_angle, outer_angle=light.outer_angle)
    return out


_GOOCH_ONLY = ("cool", "warm", "alpha", "beta", "silhouette", "silhouette_color")


_STANDARD_ONLY = ("specular", "exponent", "highlight", "two_sided")


def _material(m) -> dict:
    """The material's parameters that its model uses."""
    skip = ("name",) + (_STANDARD_ONLY if m.model == "gooch" else _GOOCH_ONLY)
    out = {"name": m.name}
    for k, v in vars(m).items():
        if k not in skip:
            out[k] = list(v) if isinstance(v, tuple) else v
    return out


def format_info(info: dict) -> str:
    """The summary as indented text, one fact a line."""
    def vec(v):
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"

    lines = [f"scene: {info['scene']}",
             f"objects: {len(info['objects'])}, triangles: {info['triangles']:,}, "
             f"bounds: {vec(info['bounds'][0])} to {vec(info['bounds'][1])}"]
    for o in info["objects"]:
        what = o.get("mesh", o["shape"]) + (" (exact)" if o.get("exact") else "")
        lines.append(f"  {o['key']}: {what}, {o['triangles']:,} triangles, {o['normals']} normals, "
                     f"material {', '.join(o['materials'])}, colour from {o['color']}, bounds "
                     f"{vec(o['bounds'][0])} to {vec(o['bounds'][1])}")
    lines.append(f"lights: {len(info['lights'])}")
    for i, light in enumerate(info["lights"]):
        parts = [light["type"]]
        if "position" in light:
            parts.append(f"at {vec(light['position'])}")
        if "direction" in light:
            parts.append(f"direction {vec(light['direction'])}")
        if light["type"] == "spot":
            parts.append(f"cone {light['inner_angle']:g} to {light['outer_angle']:g} degrees")
        parts.append(f"color {vec(light['color'])} x {light['intensity']:g}")
        parts.append("shadows" if light["shadows"] else "no shadows")
        lines.append(f"  lights[{i}]: " + ", ".join(parts))
    lines.append(f"materials: {len(info['materials'])}")
    for m in info["materials"]:
        rest = ", ".join(f"{k} {vec(v) if isinstance(v, list) else v}" for k, v in m.items() if k
                         != "name")
        lines.append(f"  {m['name']}: {rest}")
    img, plan = info["image"], info["plan"]
    lines.append(f"image: {img['width']}x{img['height']}, {img['samples']} samples per pixel, "
                 f"channels {' '.join(img['channels'])}")
    lines.append(f"plan: {plan['summary']}")
    lines.append(f"ray path: {plan['ray_path']}")
    lines.append(f"rays: {plan['primary_rays']:,} primary, at most {plan['shadow_rays_at_most']:,} "
                 "shadow")
    return "\n".join(lines)
