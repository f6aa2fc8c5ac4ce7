"""Auxiliary passes (AOVs) and alpha: extra channels rendered beside the colour, written as named
channels of one multi-channel EXR.

Channels, after ``R G B`` (and ``A`` with alpha), in this order whatever order they were asked
in (OpenEXR sorts channels by name; with more than ten lights read ``shadow.light*`` by name):

    depth         Z                          distance from the camera along the ray (world units)
    normal        N.X N.Y N.Z                world-space unit shading normal, facing the viewer
    albedo        albedo.R albedo.G albedo.B  c_r
    diffuse       diffuse.R diffuse.G diffuse.B  diffuse lighting Σ c_l V max(0, n·l), without c_r
    object_id     id.object                  index of the object in the scene's list
    primitive_id  id.primitive               the triangle's index within its object
    shadow        shadow.light0 shadow.light1 ...  per light: 1 where it reaches the point
                                             (n·l > 0 and the shadow ray is free), else 0
    specular      specular.R specular.G specular.B  the highlight c_p Σ c_l V [n·l > 0] s

so that, for the textbook model, every sample satisfies

    beauty = albedo × (ambient + diffuse) + specular.

``A`` is the fraction of a pixel's samples that hit something, and the colour is then
premultiplied (the background counts as transparent black). Every channel but the ids is
box-filtered like the colour, misses counting 0 (the OpenEXR convention of premultiplied
channels: divide by ``A`` for the average over the covered part); the identity above holds
exactly per sample, so exactly at one sample per pixel. The ids are those of the sample nearest
the pixel centre (the centre itself at one sample), -1 where it missed; they and ``Z`` are
32-bit float in any EXR (float32 holds every integer below 2^24 exactly). Gooch surfaces
(shading.gooch) have diffuse, specular and shadow 0: their colour is not the textbook model's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# In the order OpenEXR stores the channels (sorted by name, R G B A Z first, as OpenImageIO
# reads them back), so the file lists them as the layout does.
AOV_NAMES = ("depth", "normal", "albedo", "diffuse", "object_id", "primitive_id", "shadow",
             "specular")

_CHANNELS = {
    "depth": ("Z",),
    "normal": ("N.X", "N.Y", "N.Z"),
    "albedo": ("albedo.R", "albedo.G", "albedo.B"),
    "object_id": ("id.object",),
    "primitive_id": ("id.primitive",),
    "diffuse": ("diffuse.R", "diffuse.G", "diffuse.B"),
    "specular": ("specular.R", "specular.G", "specular.B"),
}
_IDS = ("object_id", "primitive_id")


@dataclass(frozen=True)
class Layout:
    """Which channels a render produces: R, G, B, then ``names[3:]``."""

    aovs: tuple[str, ...]          # in AOV_NAMES order
    alpha: bool
    names: tuple[str, ...]         # every channel's name, R G B first
    ids: tuple[int, ...]           # channel indices picked (not averaged) per pixel
    float_channels: tuple[int, ...]  # channel indices written as 32-bit float in EXR

    @property
    def width(self) -> int:
        return len(self.names)


def parse_aovs(text: str) -> tuple[str, ...]:
    """``"depth,normal"`` (or ``all``) -> the AOV names; raises ValueError naming a bad one."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if names == ["all"]:
        return AOV_NAMES
    for name in names:
        if name not in AOV_NAMES:
            raise ValueError(f"unknown AOV {name!r} (expected {', '.join(AOV_NAMES)} or all)")
    return tuple(names)


def layout_of(scene) -> Layout | None:
    """The channel layout of a scene's render, or None for plain RGB (no AOV, no alpha)."""
    image = scene.image
    if not image.aovs and not image.alpha:
        return None
    aovs = tuple(a for a in AOV_NAMES if a in image.aovs)
    names = ["R", "G", "B"] + (["A"] if image.alpha else [])
    ids, floats = [], []
    for a in aovs:
        chans = (tuple(f"shadow.light{k}" for k in range(len(scene.lights))) if a == "shadow"
                 else _CHANNELS[a])
        if a in _IDS or a == "depth":
            floats.append(len(names))
        if a in _IDS:
            ids.append(len(names))
        names.extend(chans)
    return Layout(aovs, image.alpha, tuple(names), tuple(ids), tuple(floats))


def channel_count(scene) -> int:
    layout = layout_of(scene)
    return 3 if layout is None else layout.width


def attach(layout: Layout, prepared, color, hits, hit, surf, parts) -> np.ndarray:
    """(N, C) per-sample channels: ``color`` (N, 3) of every ray, then alpha and the AOVs.

    ``hits`` and ``surf`` are those of the rays ``hit`` (indices into the N rays); ``parts`` the
    shading components render.shade recorded for them (None when nothing was hit)."""
    n = len(color)
    out = np.zeros((n, layout.width), np.float32)
    out[:, :3] = color
    col = 3
    if layout.alpha:
        out[hit, 3] = 1.0
        col = 4
    if len(hit) == 0:
        for c in layout.ids:
            out[:, c] = -1.0
        return out
    gooch = np.asarray([m.model == "gooch" for m in prepared.materials])[surf.material]
    for a in layout.aovs:
        if a == "depth":
            values = hits.t
        elif a == "normal":
            values = surf.ns
        elif a == "albedo":
            values = parts["albedo"]
        elif a in _IDS:
            out[:, col] = -1.0
            values = hits.geom if a == "object_id" else hits.prim
        else:
            values = {"shadow": "shadow", "diffuse": "irradiance", "specular": "specular"}[a]
            values = np.where(gooch[:, None], np.float32(0), parts[values])
        values = np.asarray(values, np.float32).reshape(len(hit), -1)
        out[hit, col:col + values.shape[1]] = values
        col += values.shape[1]
    return out


def film(values: np.ndarray, n_pixels: int, samples: int, offsets: np.ndarray,
         layout: Layout) -> np.ndarray:
    """(P, C) pixels from (P * samples, C) samples: the box filter, and for the id channels the
    sample nearest the pixel centre. ``offsets`` (P * samples, 2) are the samples' positions."""
    if samples == 1:
        return values
    per = values.reshape(n_pixels, samples, -1)
    out = per.mean(axis=1)
    if layout.ids:
        d2 = ((offsets.reshape(n_pixels, samples, 2) - 0.5) ** 2).sum(axis=2)
        nearest = per[np.arange(n_pixels), np.argmin(d2, axis=1)]
        out[:, list(layout.ids)] = nearest[:, list(layout.ids)]
    return out
