"""The scene model: small frozen dataclasses, and the camera framing that needs no geometry.

Conventions: right-handed world space, y up by default; colours are linear RGB; angles in the
file are degrees. A light's ``direction`` is the way its light travels (Mitsuba, OSPRay), so the
unit vector toward the light is ``l = -normalize(direction)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from .. import config

Vec3 = tuple[float, float, float]

# The auxiliary passes a scene may ask for (``image.aovs``; pipeline/aov.py renders them), in the
# order OpenEXR stores the channels (sorted by name, R G B A Z first, as OpenImageIO reads them
# back), so the file lists them as the layout does.
AOV_NAMES = ("depth", "normal", "albedo", "diffuse", "object_id", "primitive_id", "shadow",
             "specular")


@dataclass(frozen=True)
class Framing:
    """How a camera given no ``position`` is placed: looking along ``view`` at ``centre``, from
    the distance at which the sphere (``centre``, ``radius``) fills the shorter of the image's
    two fields of view up to ``margin`` (frame_distance)."""

    view: Vec3
    centre: Vec3
    radius: float
    margin: float = config.FRAMING_MARGIN


@dataclass(frozen=True)
class Camera:
    """Pinhole camera; ``fov`` is the vertical field of view in degrees. ``framing`` is set when
    the position was computed (a framed camera): a new image size re-frames it."""

    position: Vec3
    look_at: Vec3
    up: Vec3 = config.DEFAULT_UP
    fov: float = config.DEFAULT_FOV_DEGREES
    framing: Framing | None = None


@dataclass(frozen=True)
class ImageSettings:
    width: int = config.DEFAULT_WIDTH
    height: int = config.DEFAULT_HEIGHT
    samples: int = config.DEFAULT_SAMPLES
    background: Vec3 = config.DEFAULT_BACKGROUND
    adaptive: bool = False      # samples only where the image needs them (sampling.py)
    aovs: tuple[str, ...] = ()  # auxiliary passes written beside the colour (aov.py)
    alpha: bool = False         # an alpha channel; the background is then transparent


@dataclass(frozen=True)
class Light:
    """A light. ``type`` is ``directional``, ``point`` or ``spot``.

    ``color`` is c_l (linear RGB) and ``intensity`` a scalar multiplier. Directional lights use
    ``direction`` (the way light travels); point lights ``position`` with inverse-square falloff;
    spot lights both, with full strength inside ``inner_angle`` and none outside ``outer_angle``
    (half-angles in degrees, smoothstep between).
    """

    type: str = "directional"
    direction: Vec3 = (0.0, -1.0, 0.0)
    position: Vec3 = (0.0, 0.0, 0.0)
    color: Vec3 = config.DEFAULT_LIGHT_COLOR
    intensity: float = 1.0
    shadows: bool = True
    inner_angle: float = config.DEFAULT_SPOT_INNER_DEGREES
    outer_angle: float = config.DEFAULT_SPOT_OUTER_DEGREES


@dataclass(frozen=True)
class Material:
    """Textbook surface shading parameters.

    ``diffuse`` is c_r, ``specular`` c_p (RGB; zero means no highlight), ``exponent`` p,
    ``highlight`` ``blinn-phong`` or ``phong``; ``two_sided`` lights the surface from -l too.
    ``diffuse_texture``: an image (absolute path, or ``<mesh file>#<n>`` for the n-th image
    embedded in a glTF/GLB) whose sRGB-decoded texels multiply ``diffuse`` at the hit's UV.
    ``model`` ``gooch``: cool-to-warm shading (shading.gooch) from ``cool``, ``warm``,
    ``alpha``, ``beta``; hits with n_s·e below ``silhouette`` take ``silhouette_color``.
    """

    name: str = "default"
    diffuse: Vec3 = config.DEFAULT_DIFFUSE
    specular: Vec3 = (0.0, 0.0, 0.0)
    exponent: float = config.DEFAULT_EXPONENT
    highlight: str = "blinn-phong"
    two_sided: bool = False
    model: str = "standard"             # "standard" (the textbook model) or "gooch"
    cool: Vec3 = config.DEFAULT_GOOCH_COOL
    warm: Vec3 = config.DEFAULT_GOOCH_WARM
    alpha: float = config.DEFAULT_GOOCH_ALPHA
    beta: float = config.DEFAULT_GOOCH_BETA
    silhouette: float = 0.0             # n_s·e threshold of silhouette lines; 0 = none
    silhouette_color: Vec3 = config.DEFAULT_SILHOUETTE_COLOR
    diffuse_texture: str = ""           # "" = none

    @property
    def has_specular(self) -> bool:
        return any(c != 0.0 for c in self.specular)


@dataclass(frozen=True)
class Transform:
    """Applied in order: scale, rotate about X then Y then Z (degrees), translate."""

    scale: Vec3 = (1.0, 1.0, 1.0)
    rotate: Vec3 = (0.0, 0.0, 0.0)
    translate: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Object:
    """One scene object: a mesh file (``shape == "mesh"``) or a built-in shape.

    ``normals``: ``auto`` | ``smooth`` | ``flat`` | ``file``; ``normal_weighting``: ``angle`` |
    ``area`` | ``uniform``; ``crease_angle`` in degrees or None. ``exact``: a sphere traced as
    the sphere itself (in closed form), not an icosphere of ``subdivisions``.
    """

    shape: str
    material: str = ""
    mesh: str = ""                      # resolved absolute path for shape == "mesh"
    center: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 1.0
    subdivisions: int = config.DEFAULT_SPHERE_SUBDIVISIONS
    exact: bool = False
    normal: Vec3 = (0.0, 1.0, 0.0)
    size: Vec3 = (1.0, 1.0, 1.0)
    transform: Transform = Transform()
    normals: str = "auto"
    normal_weighting: str = "angle"
    crease_angle: float | None = None
    key: str = ""                       # key path in the scene file, for error messages


@dataclass(frozen=True)
class Scene:
    camera: Camera
    image: ImageSettings = ImageSettings()
    ambient: Vec3 = config.DEFAULT_AMBIENT
    lights: tuple[Light, ...] = ()
    materials: Mapping[str, Material] = field(default_factory=dict)
    objects: tuple[Object, ...] = ()
    path: str = ""                      # the scene file, for error messages
    extra: Mapping[str, Any] = field(default_factory=dict)  # sections owned by other modules

    def with_image(self, **changes) -> "Scene":
        """A copy with some ``image:`` settings replaced (how CLI flags override the file). A
        framed camera is placed again for a new aspect ratio."""
        out = replace(self, image=replace(self.image, **changes))
        cam = self.camera
        if cam.framing is not None and ("width" in changes or "height" in changes):
            out = replace(out, camera=framed_camera(cam.framing, cam.up, cam.fov, out.image.width,
                                                    out.image.height))
        return out

    def with_size(self, width: int | None = None, height: int | None = None) -> "Scene":
        """A copy at another image size; given only one of ``width`` and ``height``, the other
        keeps the scene's aspect ratio (rounded, at least 1 pixel)."""
        w, h = self.image.width, self.image.height
        if width is not None and height is None:
            height = max(1, round(width * h / w))
        elif height is not None and width is None:
            width = max(1, round(height * w / h))
        if width is None:
            return self
        return self.with_image(width=int(width), height=int(height))

    def with_camera(self, **changes) -> "Scene":
        """A copy with camera fields replaced; a camera moved by hand is no longer framed."""
        if ("position" in changes or "look_at" in changes) and "framing" not in changes:
            changes["framing"] = None
        return replace(self, camera=replace(self.camera, **changes))


def frame_distance(radius: float, fov: float, width: int, height: int,
                   margin: float = config.FRAMING_MARGIN) -> float:
    """Distance from a sphere's centre at which a pinhole camera aimed at it sees the sphere's
    outline (a circle in the image, of angular radius ``asin(radius / d)``) fill ``1/margin``
    of the shorter half-extent of the image: ``tan(asin(r/d)) = tan(phi/2) / margin``, phi the
    shorter field of view (``fov`` is vertical, degrees; the horizontal one has
    ``tan(phi_h/2) = tan(fov/2) width/height``), so ``d = r / sin(atan(tan(phi/2) / margin))``."""
    half = math.tan(math.radians(fov) / 2.0) * min(1.0, width / height)
    return radius / math.sin(math.atan(half / margin))


def framed_camera(framing: Framing, up: Vec3, fov: float, width: int, height: int) -> Camera:
    """The camera of ``framing`` for an image of ``width`` x ``height`` (frame_distance)."""
    d = frame_distance(framing.radius, fov, width, height, framing.margin)
    n = norm(framing.view)
    position = tuple(c - d * v / n for c, v in zip(framing.centre, framing.view, strict=True))
    return Camera(position, tuple(framing.centre), tuple(up), fov, framing)


def default_view(up: Vec3 = config.DEFAULT_UP) -> Vec3:
    """The three-quarter view direction (the way the camera looks) for ``up``: from
    config.FRAMING_AZIMUTH_DEGREES to the right of the front and config.FRAMING_ELEVATION_DEGREES
    above, looking back at the centre. The front is +z for a y-up scene (glTF's and OBJ's
    convention), -y for z-up; in general the first of +z, -y, +x not along ``up``."""
    u = [x / norm(up) for x in up]
    for axis in ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)):
        along = sum(a * b for a, b in zip(axis, u, strict=True))
        front = [a - along * b for a, b in zip(axis, u, strict=True)]
        if norm(front) > 0.5:
            break
    front = [x / norm(front) for x in front]
    right = cross(u, front)               # the viewer's right, looking at the front face
    az, el = (math.radians(config.FRAMING_AZIMUTH_DEGREES),
              math.radians(config.FRAMING_ELEVATION_DEGREES))
    toward_camera = [math.cos(el) * (math.cos(az) * f + math.sin(az) * r) + math.sin(el) * w
                     for f, r, w in zip(front, right, u, strict=True)]
    return tuple(-x for x in toward_camera)


def framing_of(points, view: Vec3, centre: Vec3 | None = None) -> Framing:
    """The Framing of point sets ``points`` ((n, 3) arrays) seen along ``view`` (frame_objects)."""
    lo = [min(float(p[:, k].min()) for p in points) for k in range(3)]
    hi = [max(float(p[:, k].max()) for p in points) for k in range(3)]
    c = (tuple(0.5 * (a + b) for a, b in zip(lo, hi, strict=True)) if centre is None
         else tuple(centre))
    radius = max(float(max(((p - c) ** 2).sum(axis=1).max() for p in points)) ** 0.5, 0.0)
    if not radius > 0.0:
        radius = 1.0          # a single point: any distance shows it
    return Framing(tuple(float(v) for v in view), tuple(float(x) for x in c), radius)


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a) -> float:
    return math.sqrt(sum(x * x for x in a))


def unit(a) -> Vec3:
    n = norm(a)
    return tuple(float(x) / n for x in a)
