"""Scene description: small frozen dataclasses, and the YAML loader that validates into them.

Conventions: right-handed world space, y up by default; colours are linear RGB; angles in the
file are degrees. A light's ``direction`` is the way its light travels (Mitsuba, OSPRay), so the
unit vector toward the light is ``l = -normalize(direction)``.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

from . import config
from .errors import SceneError

Vec3 = tuple[float, float, float]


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
    ``area`` | ``uniform``; ``crease_angle`` in degrees or None.
    """

    shape: str
    material: str = ""
    mesh: str = ""                      # resolved absolute path for shape == "mesh"
    center: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 1.0
    subdivisions: int = config.DEFAULT_SPHERE_SUBDIVISIONS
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


# --------------------------------------------------------------------------------------------
# Framing: a camera placed so that the scene's bounding sphere fills the view
# --------------------------------------------------------------------------------------------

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
    n = _norm(framing.view)
    position = tuple(c - d * v / n for c, v in zip(framing.centre, framing.view))
    return Camera(position, tuple(framing.centre), tuple(up), fov, framing)


def default_view(up: Vec3 = config.DEFAULT_UP) -> Vec3:
    """The three-quarter view direction (the way the camera looks) for ``up``: from
    config.FRAMING_AZIMUTH_DEGREES to the right of the front and config.FRAMING_ELEVATION_DEGREES
    above, looking back at the centre. The front is +z for a y-up scene (glTF's and OBJ's
    convention), -y for z-up; in general the first of +z, -y, +x not along ``up``."""
    u = [x / _norm(up) for x in up]
    for axis in ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)):
        along = sum(a * b for a, b in zip(axis, u))
        front = [a - along * b for a, b in zip(axis, u)]
        if _norm(front) > 0.5:
            break
    front = [x / _norm(front) for x in front]
    right = _cross(u, front)               # the viewer's right, looking at the front face
    az, el = math.radians(config.FRAMING_AZIMUTH_DEGREES), math.radians(config.FRAMING_ELEVATION_DEGREES)
    toward_camera = [math.cos(el) * (math.cos(az) * f + math.sin(az) * r) + math.sin(el) * w
                     for f, r, w in zip(front, right, u)]
    return tuple(-x for x in toward_camera)


# --------------------------------------------------------------------------------------------
# Loader
# --------------------------------------------------------------------------------------------

# Top-level sections that other modules read from Scene.extra (validated there).
EXTRA_SECTIONS = ("turntable",)


class _Reader:
    """Typed access to a YAML mapping that reports errors with the file and key path."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, key: str, message: str):
        raise SceneError(message, self.file, key)

    def mapping(self, value, key: str, allowed: tuple[str, ...]) -> dict:
        if value is None:
            return {}
        if not isinstance(value, dict):
            self.fail(key, f"expected a mapping, got {_kind(value)}")
        for k in value:
            if not isinstance(k, str) or k not in allowed:
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                where = f"{key}.{k}" if key else str(k)
                self.fail(where, f"unknown key{hint}")
        return value

    def number(self, value, key, *, positive=False, nonneg=False, integer=False):
        if isinstance(value, str):
            # PyYAML follows YAML 1.1, which reads 1e6 and 1.0e6 as strings (it wants 1.0e+6)
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {_kind(value)}")
        if not math.isfinite(value):
            self.fail(key, "must be finite")
        if integer:
            if float(value) != int(value):
                self.fail(key, "expected a whole number")
            value = int(value)
        if positive and value <= 0:
            self.fail(key, "must be positive")
        if nonneg and value < 0:
            self.fail(key, "must not be negative")
        return value if integer else float(value)

    def vec3(self, value, key, *, nonzero=False, nonneg=False) -> Vec3:
        if isinstance(value, bool) or not isinstance(value, (list, tuple)) or len(value) != 3:
            self.fail(key, "expected 3 numbers")
        out = tuple(self.number(v, f"{key}[{i}]", nonneg=nonneg) for i, v in enumerate(value))
        if nonzero and all(v == 0.0 for v in out):
            self.fail(key, "must not be zero")
        return out

    def color(self, value, key) -> Vec3:
        """An RGB triple, or one number for grey."""
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            v = self.number(value, key, nonneg=True)
            return (v, v, v)
        return self.vec3(value, key, nonneg=True)

    def boolean(self, value, key) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false, got {_kind(value)}")
        return value

    def choice(self, value, key, options: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in options:
            self.fail(key, f"expected one of {', '.join(options)}, got {value!r}")
        return value

    def text(self, value, key) -> str:
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a non-empty string, got {_kind(value)}")
        return value


def _kind(value) -> str:
    if value is None:
        return "nothing"
    return {bool: "a boolean", int: "a number", float: "a number", str: f"'{value}'",
            list: "a list", dict: "a mapping"}.get(type(value), type(value).__name__)


def read_yaml(path: str | Path):
    """The parsed YAML document of ``path``. Raises SceneError naming the file (and the line of
    a syntax error) for a missing, unreadable or malformed file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError("no such file", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"cannot read: {exc}", str(path)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SceneError(f"malformed YAML: {problem}", str(path), where) from None


def load_scene(path: str | Path) -> Scene:
    """Read and validate a YAML scene file, or make the default scene of a mesh file
    (is_mesh_file, mesh_scene). Raises SceneError naming the file and key."""
    path = Path(path)
    if is_mesh_file(path):
        return mesh_scene(path)
    return scene_from_dict(read_yaml(path), file=str(path), base_dir=path.parent)


# Extensions of the mesh formats trimesh reads (its loaders; some need optional packages),
# listed here so that telling a mesh from a scene does not import trimesh (0.4 s).
MESH_EXTENSIONS = frozenset({"obj", "ply", "stl", "off", "glb", "gltf", "3mf", "dae", "zae", "xaml",
                             "3dxml", "xyz", "stp", "step", "igs", "iges", "brep"})
# First bytes of binary mesh files, for files whose name has no mesh extension.
_MESH_MAGIC = {b"ply": "ply", b"glTF": "glb"}


def is_mesh_file(path: str | Path) -> bool:
    """Whether ``path`` names a mesh rather than a YAML scene: by its extension (``.yaml`` and
    ``.yml`` are scenes; MESH_EXTENSIONS, trimesh's mesh formats, are meshes), else by its first bytes
    (PLY's ``ply``, GLB's ``glTF``)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix in ("yaml", "yml"):
        return False
    if suffix in MESH_EXTENSIONS:
        return True
    return sniff_mesh_type(path) is not None


def sniff_mesh_type(path: str | Path) -> str | None:
    """The mesh format of a file from its first bytes (``ply``, ``glb``), or None."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError:
        return None
    return next((kind for magic, kind in _MESH_MAGIC.items() if head.startswith(magic)), None)


def mesh_scene(path: str | Path, view: Vec3 | None = None) -> Scene:
    """The default scene of a mesh file: the mesh with its own colours and materials, framed
    from a three-quarter view (default_view, frame_objects), a key light casting shadows and a
    fill light (placed relative to the view), a grey ground plane just under the mesh's lowest
    point (y, or the axis of config.DEFAULT_UP). Paths and errors name the mesh file."""
    file = str(path)
    up = config.DEFAULT_UP
    view = default_view(up) if view is None else view
    mesh = Object(shape="mesh", mesh=str(Path(path).resolve()), key="objects[0]")
    from .geometry import build_for_framing

    built = build_for_framing((mesh,), file)[0]
    framing = framing_of([built.vertices], view)
    lowest = float((built.vertices @ _unit(up)).min())
    centre, r = framing.centre, framing.radius
    level = lowest - config.MESH_SCENE_GROUND_GAP * r
    along = sum(c * u for c, u in zip(centre, _unit(up)))
    ground = Object(shape="plane", material="ground", key="objects[1]",
                    center=tuple(c + (level - along) * u for c, u in zip(centre, _unit(up))),
                    normal=tuple(_unit(up)), size=(config.MESH_SCENE_GROUND_SIZE * r,) * 3)
    # the lights in the camera's frame: right, up, back (toward the camera)
    back = _unit(tuple(-v for v in view))
    right = _unit(_cross(view, up))
    cam_up = _cross(back, right)

    def light(spec, shadows):
        (a, b, c), intensity = spec
        toward = _unit(tuple(a * x + b * y + c * z for x, y, z in zip(right, cam_up, back)))
        return Light(type="directional", direction=tuple(-t for t in toward), intensity=intensity,
                     shadows=shadows)

    image = ImageSettings(background=config.MESH_SCENE_BACKGROUND)
    camera = framed_camera(framing, up, config.MESH_SCENE_FOV_DEGREES, image.width, image.height)
    materials = {"ground": Material(name="ground", diffuse=config.MESH_SCENE_GROUND_DIFFUSE)}
    return Scene(camera, image, config.MESH_SCENE_AMBIENT,
                 (light(config.MESH_SCENE_KEY_LIGHT, True), light(config.MESH_SCENE_FILL_LIGHT, False)),
                 materials, (mesh, ground), file)


def scene_from_dict(data, file: str = "<scene>", base_dir: str | Path = ".") -> Scene:
    """Validate a parsed YAML document (a dict) into a Scene."""
    r = _Reader(file)
    base_dir = Path(base_dir)
    if not isinstance(data, dict):
        r.fail("", "expected a mapping of sections (camera, lights, objects, ...)")
    top = r.mapping(data, "", ("camera", "image", "ambient", "lights", "materials", "objects")
                    + EXTRA_SECTIONS)

    cam = r.mapping(top.get("camera"), "camera", ("position", "look_at", "up", "fov", "view"))
    up = r.vec3(cam.get("up", config.DEFAULT_UP), "camera.up", nonzero=True)
    fov = r.number(cam.get("fov", config.DEFAULT_FOV_DEGREES), "camera.fov", positive=True)
    if fov >= 180.0:
        r.fail("camera.fov", "must be below 180 degrees")
    framed = "position" not in cam
    if framed:
        # framed once the objects are read: the view must only not be along up
        look_at = r.vec3(cam["look_at"], "camera.look_at") if "look_at" in cam else None
        view = (r.vec3(cam["view"], "camera.view", nonzero=True) if "view" in cam
                else default_view(up))
        view_key = "camera.view"
    else:
        if "view" in cam:
            r.fail("camera.view", "only for a camera placed automatically (without a position)")
        if "look_at" not in cam:
            r.fail("camera.look_at", "missing (or leave out camera.position too, to frame the objects)")
        position = r.vec3(cam["position"], "camera.position")
        look_at = r.vec3(cam["look_at"], "camera.look_at")
        if position == look_at:
            r.fail("camera.look_at", "must differ from camera.position")
        view = [a - b for a, b in zip(look_at, position)]
        view_key = "camera.up"
    if _norm(_cross(view, up)) <= 1e-12 * _norm(view) * _norm(up):
        r.fail(view_key, "must not be parallel to the view direction" if view_key == "camera.up"
               else "must not be parallel to camera.up")

    img = r.mapping(top.get("image"), "image", ("width", "height", "samples", "background", "adaptive",
                                                "aovs", "alpha"))
    image = ImageSettings(
        width=r.number(img.get("width", config.DEFAULT_WIDTH), "image.width", positive=True, integer=True),
        height=r.number(img.get("height", config.DEFAULT_HEIGHT), "image.height", positive=True, integer=True),
        samples=r.number(img.get("samples", config.DEFAULT_SAMPLES), "image.samples", positive=True, integer=True),
        background=r.color(img.get("background", config.DEFAULT_BACKGROUND), "image.background"),
        adaptive=r.boolean(img.get("adaptive", False), "image.adaptive"),
        aovs=_aovs(r, img.get("aovs", []), "image.aovs"),
        alpha=r.boolean(img.get("alpha", False), "image.alpha"),
    )

    ambient = r.color(top.get("ambient", config.DEFAULT_AMBIENT), "ambient")

    raw_lights = top.get("lights", [])
    if raw_lights is None:
        raw_lights = []
    if not isinstance(raw_lights, list):
        r.fail("lights", f"expected a list, got {_kind(raw_lights)}")
    lights = tuple(_light(r, item, f"lights[{i}]") for i, item in enumerate(raw_lights))

    raw_mats = top.get("materials", {})
    if raw_mats is None:
        raw_mats = {}
    if not isinstance(raw_mats, dict):
        r.fail("materials", f"expected a mapping of names to materials, got {_kind(raw_mats)}")
    materials = {str(name): _material(r, m, f"materials.{name}", str(name), base_dir)
                 for name, m in raw_mats.items()}

    raw_objs = top.get("objects")
    if raw_objs is None:
        r.fail("objects", "missing")
    if not isinstance(raw_objs, list) or not raw_objs:
        r.fail("objects", "expected a non-empty list")
    objects = tuple(_object(r, o, f"objects[{i}]", materials, base_dir) for i, o in enumerate(raw_objs))

    if framed:
        camera = framed_camera(frame_objects(objects, file, view, look_at), up, fov,
                               image.width, image.height)
    else:
        camera = Camera(position, look_at, up, fov)
    extra = {k: top[k] for k in EXTRA_SECTIONS if k in top}
    return Scene(camera, image, ambient, lights, materials, objects, file, extra)


def frame_objects(objects, scene_file: str, view: Vec3, centre: Vec3 | None = None) -> Framing:
    """The Framing of ``objects`` seen along ``view``: their bounding sphere, centred on the
    centre of their world-space bounding box (or on ``centre``), of radius the largest distance
    from it to a vertex. Planes are left out (they are floors and backdrops) unless there is
    nothing else. The meshes are built here (geometry.build_for_framing) and handed on to the
    render's set-up, so each is read once."""
    from .geometry import build_for_framing

    chosen = [o for o in objects if o.shape != "plane"] or list(objects)
    return framing_of([m.vertices for m in build_for_framing(chosen, scene_file)], view, centre)


def framing_of(points, view: Vec3, centre: Vec3 | None = None) -> Framing:
    """The Framing of point sets ``points`` ((n, 3) arrays) seen along ``view`` (frame_objects)."""
    lo = [min(float(p[:, k].min()) for p in points) for k in range(3)]
    hi = [max(float(p[:, k].max()) for p in points) for k in range(3)]
    c = tuple(0.5 * (a + b) for a, b in zip(lo, hi)) if centre is None else tuple(centre)
    radius = max(float(max(((p - c) ** 2).sum(axis=1).max() for p in points)) ** 0.5, 0.0)
    if not radius > 0.0:
        radius = 1.0          # a single point: any distance shows it
    return Framing(tuple(float(v) for v in view), tuple(float(x) for x in c), radius)


def _aovs(r: _Reader, value, key) -> tuple[str, ...]:
    from .aov import AOV_NAMES

    if value == "all":
        return AOV_NAMES
    if value is None:
        return ()
    if not isinstance(value, list):
        r.fail(key, f"expected a list of AOV names, got {_kind(value)}")
    return tuple(r.choice(v, f"{key}[{i}]", AOV_NAMES) for i, v in enumerate(value))


def _light(r: _Reader, item, key) -> Light:
    d = r.mapping(item, key, ("type", "direction", "position", "color", "intensity", "shadows",
                              "inner_angle", "outer_angle"))
    kind = r.choice(d.get("type", "directional"), f"{key}.type", ("directional", "point", "spot"))
    needs = {"directional": ("direction",), "point": ("position",), "spot": ("position", "direction")}[kind]
    for k in needs:
        if k not in d:
            r.fail(f"{key}.{k}", f"missing (a {kind} light needs it)")
    kw = {}
    if "direction" in d:
        kw["direction"] = r.vec3(d["direction"], f"{key}.direction", nonzero=True)
    if "position" in d:
        kw["position"] = r.vec3(d["position"], f"{key}.position")
    if kind == "spot":
        outer = r.number(d.get("outer_angle", config.DEFAULT_SPOT_OUTER_DEGREES), f"{key}.outer_angle", positive=True)
        inner = r.number(d.get("inner_angle", min(config.DEFAULT_SPOT_INNER_DEGREES, outer)),
                         f"{key}.inner_angle", nonneg=True)
        if outer >= 180.0:
            r.fail(f"{key}.outer_angle", "must be below 180 degrees")
        if inner > outer:
            r.fail(f"{key}.inner_angle", "must not exceed outer_angle")
        kw.update(inner_angle=inner, outer_angle=outer)
    elif "inner_angle" in d or "outer_angle" in d:
        r.fail(f"{key}.{'inner_angle' if 'inner_angle' in d else 'outer_angle'}", "only spot lights have cone angles")
    return Light(
        type=kind,
        color=r.color(d.get("color", config.DEFAULT_LIGHT_COLOR), f"{key}.color"),
        intensity=r.number(d.get("intensity", 1.0), f"{key}.intensity", nonneg=True),
        shadows=r.boolean(d.get("shadows", True), f"{key}.shadows"),
        **kw,
    )


_GOOCH_KEYS = ("cool", "warm", "alpha", "beta", "silhouette", "silhouette_color")


def _material(r: _Reader, item, key, name, base_dir: Path = Path(".")) -> Material:
    d = r.mapping(item, key, ("diffuse", "specular", "exponent", "highlight", "two_sided", "model",
                              "diffuse_texture") + _GOOCH_KEYS)
    model = r.choice(d.get("model", "standard"), f"{key}.model", ("standard", "gooch"))
    if model == "gooch":
        for k in ("specular", "exponent", "highlight", "two_sided"):
            if k in d:
                r.fail(f"{key}.{k}", "a gooch material has no highlight and is lit from one side")
        if "diffuse_texture" in d:
            r.fail(f"{key}.diffuse_texture", "only standard materials take a texture")
        return Material(
            name=name, model=model,
            diffuse=r.color(d.get("diffuse", config.DEFAULT_DIFFUSE), f"{key}.diffuse"),
            cool=r.color(d.get("cool", config.DEFAULT_GOOCH_COOL), f"{key}.cool"),
            warm=r.color(d.get("warm", config.DEFAULT_GOOCH_WARM), f"{key}.warm"),
            alpha=r.number(d.get("alpha", config.DEFAULT_GOOCH_ALPHA), f"{key}.alpha", nonneg=True),
            beta=r.number(d.get("beta", config.DEFAULT_GOOCH_BETA), f"{key}.beta", nonneg=True),
            silhouette=_silhouette(r, d.get("silhouette", 0.0), f"{key}.silhouette"),
            silhouette_color=r.color(d.get("silhouette_color", config.DEFAULT_SILHOUETTE_COLOR),
                                     f"{key}.silhouette_color"),
        )
    for k in _GOOCH_KEYS:
        if k in d:
            r.fail(f"{key}.{k}", "only gooch materials (model: gooch) have this")
    return Material(
        name=name,
        diffuse=r.color(d.get("diffuse", config.DEFAULT_DIFFUSE), f"{key}.diffuse"),
        specular=r.color(d.get("specular", 0.0), f"{key}.specular"),
        exponent=r.number(d.get("exponent", config.DEFAULT_EXPONENT), f"{key}.exponent", nonneg=True),
        highlight=r.choice(d.get("highlight", "blinn-phong"), f"{key}.highlight", ("blinn-phong", "phong")),
        two_sided=r.boolean(d.get("two_sided", False), f"{key}.two_sided"),
        diffuse_texture=_texture_path(r, d, key, base_dir),
    )


def _texture_path(r: _Reader, d: dict, key: str, base_dir: Path) -> str:
    """The absolute path of ``diffuse_texture`` (relative to the scene file), checked to exist."""
    if "diffuse_texture" not in d:
        return ""
    rel = r.text(d["diffuse_texture"], f"{key}.diffuse_texture")
    path = Path(rel) if Path(rel).is_absolute() else (base_dir / rel).resolve()
    if not path.is_file():
        r.fail(f"{key}.diffuse_texture", f"texture file not found: {path}")
    return str(path)


def _silhouette(r: _Reader, value, key) -> float:
    v = r.number(value, key, nonneg=True)
    if v >= 1.0:
        r.fail(key, "must be below 1 (it is a threshold on n·e; 0.2 draws a thin line)")
    return v


_COMMON_OBJECT_KEYS = ("material", "transform", "normals", "normal_weighting", "crease_angle")
_SHAPE_KEYS = {
    "sphere": ("center", "radius", "subdivisions"),
    "plane": ("center", "normal", "size"),
    "box": ("center", "size"),
}


def _object(r: _Reader, item, key, materials, base_dir: Path) -> Object:
    if not isinstance(item, dict):
        r.fail(key, f"expected a mapping, got {_kind(item)}")
    if "mesh" in item and "shape" in item:
        r.fail(key, "give either mesh or shape, not both")
    if "mesh" in item:
        d = r.mapping(item, key, ("mesh",) + _COMMON_OBJECT_KEYS)
        rel = r.text(d["mesh"], f"{key}.mesh")
        kw = {"shape": "mesh", "mesh": str((base_dir / rel).resolve()) if not Path(rel).is_absolute() else rel}
    elif "shape" in item:
        shape = r.choice(item["shape"], f"{key}.shape", tuple(_SHAPE_KEYS))
        d = r.mapping(item, key, ("shape",) + _SHAPE_KEYS[shape] + _COMMON_OBJECT_KEYS)
        kw = {"shape": shape}
        if "center" in d:
            kw["center"] = r.vec3(d["center"], f"{key}.center")
        if shape == "sphere":
            kw["radius"] = r.number(d.get("radius", 1.0), f"{key}.radius", positive=True)
            kw["subdivisions"] = r.number(d.get("subdivisions", config.DEFAULT_SPHERE_SUBDIVISIONS),
                                          f"{key}.subdivisions", nonneg=True, integer=True)
            if kw["subdivisions"] > 9:
                r.fail(f"{key}.subdivisions", "at most 9 (5 million triangles)")
        elif shape == "plane":
            kw["normal"] = r.vec3(d.get("normal", (0.0, 1.0, 0.0)), f"{key}.normal", nonzero=True)
            s = r.number(d.get("size", config.DEFAULT_PLANE_SIZE), f"{key}.size", positive=True)
            kw["size"] = (s, s, s)
        else:
            size = d.get("size", config.DEFAULT_BOX_SIZE)
            if isinstance(size, (int, float, str)) and not isinstance(size, bool):
                s = r.number(size, f"{key}.size", positive=True)
                kw["size"] = (s, s, s)
            else:
                kw["size"] = r.vec3(size, f"{key}.size")
                if min(kw["size"]) <= 0:
                    r.fail(f"{key}.size", "must be positive")
    else:
        r.fail(key, "needs a mesh or a shape")

    mat = d.get("material", "")
    if mat != "":
        mat = r.text(mat, f"{key}.material")
        if mat not in materials:
            close = difflib.get_close_matches(mat, list(materials), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            r.fail(f"{key}.material", f"unknown material '{mat}'{hint}")
    kw["material"] = mat
    if "transform" in d:
        kw["transform"] = _transform(r, d["transform"], f"{key}.transform")
    kw["normals"] = r.choice(d.get("normals", "auto"), f"{key}.normals", ("auto", "smooth", "flat", "file"))
    kw["normal_weighting"] = r.choice(d.get("normal_weighting", "angle"), f"{key}.normal_weighting",
                                      ("angle", "area", "uniform"))
    if d.get("crease_angle") is not None:
        ca = r.number(d["crease_angle"], f"{key}.crease_angle", nonneg=True)
        if ca > 180.0:
            r.fail(f"{key}.crease_angle", "must be at most 180 degrees")
        kw["crease_angle"] = ca
    return Object(key=key, **kw)


def _transform(r: _Reader, item, key) -> Transform:
    d = r.mapping(item, key, ("scale", "rotate", "translate"))
    scale = d.get("scale", 1.0)
    if isinstance(scale, (int, float, str)) and not isinstance(scale, bool):
        s = r.number(scale, f"{key}.scale")
        scale = (s, s, s)
    else:
        scale = r.vec3(scale, f"{key}.scale")
    if any(s == 0.0 for s in scale):
        r.fail(f"{key}.scale", "must not be zero")
    return Transform(
        scale=scale,
        rotate=r.vec3(d.get("rotate", (0.0, 0.0, 0.0)), f"{key}.rotate"),
        translate=r.vec3(d.get("translate", (0.0, 0.0, 0.0)), f"{key}.translate"),
    )


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a) -> float:
    return math.sqrt(sum(x * x for x in a))


def _unit(a) -> Vec3:
    n = _norm(a)
    return tuple(float(x) / n for x in a)
