"""YAML → the scene model (model.py), validated; and the default scene of a mesh file.

A camera given no ``position`` is framed on the objects' vertices, which only the geometry stage
can build: the loaders take that as ``measure(objects, scene_file) -> [(n, 3) vertices, ...]``
(raytrace/framing.py passes geometry's), so this package imports no stage.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from .. import config
from .model import (
    AOV_NAMES,
    Camera,
    Framing,
    ImageSettings,
    Light,
    Material,
    Object,
    Scene,
    Transform,
    Vec3,
    cross,
    default_view,
    framed_camera,
    framing_of,
    norm,
    unit,
)
from .validate import Reader, close_matches, kind_of, read_yaml

# Top-level sections that other modules read from Scene.extra (validated there).
EXTRA_SECTIONS = ("turntable",)


# measure(objects, scene_file) -> [(n, 3) float vertices of each object, ...] (world space)
Measure = Callable[[Sequence[Object], str], list]


def load_scene(path: str | Path, measure: Measure) -> Scene:
    """Read and validate a YAML scene file, or make the default scene of a mesh file
    (is_mesh_file, mesh_scene). Raises InputError naming the file and key."""
    path = Path(path)
    if is_mesh_file(path):
        return mesh_scene(path, measure=measure)
    return scene_from_dict(read_yaml(path), file=str(path), base_dir=path.parent, measure=measure)


# Extensions of the mesh formats trimesh reads (its loaders; some need optional packages),
# listed here so that telling a mesh from a scene does not import trimesh (0.4 s).
MESH_EXTENSIONS = frozenset({"obj", "ply", "stl", "off", "glb", "gltf", "3mf", "dae", "zae", "xaml",
                             "3dxml", "xyz", "stp", "step", "igs", "iges", "brep"})


# First bytes of binary mesh files, for files whose name has no mesh extension.
_MESH_MAGIC = {b"ply": "ply", b"glTF": "glb"}


def is_mesh_file(path: str | Path) -> bool:
    """Whether ``path`` names a mesh rather than a YAML scene: by its extension (``.yaml`` and
    ``.yml`` are scenes; MESH_EXTENSIONS, trimesh's mesh formats, are meshes), else by its first
    bytes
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


def mesh_scene(path: str | Path, view: Vec3 | None = None, *, measure: Measure) -> Scene:
    """The default scene of a mesh file: the mesh with its own colours and materials, framed
    from a three-quarter view (default_view, frame_objects), a key light casting shadows and a
    fill light (placed relative to the view), a grey ground plane just under the mesh's lowest
    point (y, or the axis of config.DEFAULT_UP). Paths and errors name the mesh file."""
    file = str(path)
    up = config.DEFAULT_UP
    view = default_view(up) if view is None else view
    mesh = Object(shape="mesh", mesh=str(Path(path).resolve()), key="objects[0]")
    vertices = measure((mesh,), file)[0]
    framing = framing_of([vertices], view)
    lowest = float((vertices @ unit(up)).min())
    centre, r = framing.centre, framing.radius
    level = lowest - config.MESH_SCENE_GROUND_GAP * r
    along = sum(c * u for c, u in zip(centre, unit(up), strict=True))
    ground = Object(shape="plane", material="ground", key="objects[1]",
                    center=tuple(c + (level - along) * u for c, u in zip(centre, unit(up),
                                                                         strict=True)),
                    normal=tuple(unit(up)), size=(config.MESH_SCENE_GROUND_SIZE * r,) * 3)
    # the lights in the camera's frame: right, up, back (toward the camera)
    back = unit(tuple(-v for v in view))
    right = unit(cross(view, up))
    cam_up = cross(back, right)

    def light(spec, shadows):
        (a, b, c), intensity = spec
        toward = unit(tuple(a * x + b * y + c * z for x, y, z in zip(right, cam_up, back,
                                                                     strict=True)))
        return Light(type="directional", direction=tuple(-t for t in toward), intensity=intensity,
                     shadows=shadows)

    image = ImageSettings(background=config.MESH_SCENE_BACKGROUND)
    camera = framed_camera(framing, up, config.MESH_SCENE_FOV_DEGREES, image.width, image.height)
    materials = {"ground": Material(name="ground", diffuse=config.MESH_SCENE_GROUND_DIFFUSE)}
    return Scene(camera, image, config.MESH_SCENE_AMBIENT,
                 (light(config.MESH_SCENE_KEY_LIGHT, True),
                  light(config.MESH_SCENE_FILL_LIGHT, False)),
                 materials, (mesh, ground), file)


def scene_from_dict(data, file: str = "<scene>", base_dir: str | Path = ".", *,
                    measure: Measure | None = None) -> Scene:
    """Validate a parsed YAML document (a dict) into a Scene; ``measure`` frames a camera given
    no position (a TypeError without it)."""
    r = Reader(file)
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
            r.fail("camera.look_at",
                   "missing (or leave out camera.position too, to frame the objects)")
        position = r.vec3(cam["position"], "camera.position")
        look_at = r.vec3(cam["look_at"], "camera.look_at")
        if position == look_at:
            r.fail("camera.look_at", "must differ from camera.position")
        view = [a - b for a, b in zip(look_at, position, strict=True)]
        view_key = "camera.up"
    if norm(cross(view, up)) <= 1e-12 * norm(view) * norm(up):
        r.fail(view_key, "must not be parallel to the view direction" if view_key == "camera.up"
               else "must not be parallel to camera.up")

    img = r.mapping(top.get("image"), "image",
                    ("width", "height", "samples", "background", "adaptive",
                                                "aovs", "alpha"))
    image = ImageSettings(
        width=r.number(img.get("width", config.DEFAULT_WIDTH), "image.width", positive=True,
                       integer=True),
        height=r.number(img.get("height", config.DEFAULT_HEIGHT), "image.height", positive=True,
                        integer=True),
        samples=r.number(img.get("samples", config.DEFAULT_SAMPLES), "image.samples", positive=True,
                         integer=True),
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
        r.fail("lights", f"expected a list, got {kind_of(raw_lights)}")
    lights = tuple(_light(r, item, f"lights[{i}]") for i, item in enumerate(raw_lights))

    raw_mats = top.get("materials", {})
    if raw_mats is None:
        raw_mats = {}
    if not isinstance(raw_mats, dict):
        r.fail("materials", f"expected a mapping of names to materials, got {kind_of(raw_mats)}")
    materials = {str(name): _material(r, m, f"materials.{name}", str(name), base_dir)
                 for name, m in raw_mats.items()}

    raw_objs = top.get("objects")
    if raw_objs is None:
        r.fail("objects", "missing")
    if not isinstance(raw_objs, list) or not raw_objs:
        r.fail("objects", "expected a non-empty list")
    objects = tuple(_object(r, o, f"objects[{i}]", materials, base_dir)
                    for i, o in enumerate(raw_objs))
    _exact_sphere_count(r, objects)

    if framed:
        if measure is None:
            raise TypeError("a camera without a position is framed on the objects: pass measure=")
        camera = framed_camera(frame_objects(objects, file, view, measure, look_at), up, fov,
                               image.width, image.height)
    else:
        camera = Camera(position, look_at, up, fov)
    extra = {k: top[k] for k in EXTRA_SECTIONS if k in top}
    return Scene(camera, image, ambient, lights, materials, objects, file, extra)


def frame_objects(objects, scene_file: str, view: Vec3, measure: Measure,
                  centre: Vec3 | None = None) -> Framing:
    """The Framing of ``objects`` seen along ``view``: their bounding sphere, centred on the
    centre of their world-space bounding box (or on ``centre``), of radius the largest distance
    from it to a vertex. Planes are left out (they are floors and backdrops) unless there is
    nothing else. ``measure`` builds the meshes (framing.measure hands them on to the render's
    set-up, so each is read once)."""
    chosen = [o for o in objects if o.shape != "plane"] or list(objects)
    return framing_of(measure(chosen, scene_file), view, centre)


def _aovs(r: Reader, value, key) -> tuple[str, ...]:
    if value == "all":
        return AOV_NAMES
    if value is None:
        return ()
    if not isinstance(value, list):
        r.fail(key, f"expected a list of AOV names, got {kind_of(value)}")
    return tuple(r.choice(v, f"{key}[{i}]", AOV_NAMES) for i, v in enumerate(value))


def _light(r: Reader, item, key) -> Light:
    d = r.mapping(item, key, ("type", "direction", "position", "color", "intensity", "shadows",
                              "inner_angle", "outer_angle"))
    kind = r.choice(d.get("type", "directional"), f"{key}.type", ("directional", "point", "spot"))
    needs = {"directional": ("direction",), "point": ("position",),
             "spot": ("position", "direction")}[kind]
    for k in needs:
        if k not in d:
            r.fail(f"{key}.{k}", f"missing (a {kind} light needs it)")
    kw = {}
    if "direction" in d:
        kw["direction"] = r.vec3(d["direction"], f"{key}.direction", nonzero=True)
    if "position" in d:
        kw["position"] = r.vec3(d["position"], f"{key}.position")
    if kind == "spot":
        outer = r.number(d.get("outer_angle", config.DEFAULT_SPOT_OUTER_DEGREES),
                         f"{key}.outer_angle", positive=True)
        inner = r.number(d.get("inner_angle", min(config.DEFAULT_SPOT_INNER_DEGREES, outer)),
                         f"{key}.inner_angle", nonneg=True)
        if outer >= 180.0:
            r.fail(f"{key}.outer_angle", "must be below 180 degrees")
        if inner > outer:
            r.fail(f"{key}.inner_angle", "must not exceed outer_angle")
        kw.update(inner_angle=inner, outer_angle=outer)
    elif "inner_angle" in d or "outer_angle" in d:
        r.fail(f"{key}.{'inner_angle' if 'inner_angle' in d else 'outer_angle'}",
               "only spot lights have cone angles")
    return Light(
        type=kind,
        color=r.color(d.get("color", config.DEFAULT_LIGHT_COLOR), f"{key}.color"),
        intensity=r.number(d.get("intensity", 1.0), f"{key}.intensity", nonneg=True),
        shadows=r.boolean(d.get("shadows", True), f"{key}.shadows"),
        **kw,
    )


_GOOCH_KEYS = ("cool", "warm", "alpha", "beta", "silhouette", "silhouette_color")


def _material(r: Reader, item, key, name, base_dir: Path = Path(".")) -> Material:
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
        exponent=r.number(d.get("exponent", config.DEFAULT_EXPONENT), f"{key}.exponent",
                          nonneg=True),
        highlight=r.choice(d.get("highlight", "blinn-phong"), f"{key}.highlight",
                           ("blinn-phong", "phong")),
        two_sided=r.boolean(d.get("two_sided", False), f"{key}.two_sided"),
        diffuse_texture=_texture_path(r, d, key, base_dir),
    )


def _texture_path(r: Reader, d: dict, key: str, base_dir: Path) -> str:
    """The absolute path of ``diffuse_texture`` (relative to the scene file), checked to exist."""
    if "diffuse_texture" not in d:
        return ""
    rel = r.text(d["diffuse_texture"], f"{key}.diffuse_texture")
    path = Path(rel) if Path(rel).is_absolute() else (base_dir / rel).resolve()
    if not path.is_file():
        r.fail(f"{key}.diffuse_texture", f"texture file not found: {path}")
    return str(path)


def _silhouette(r: Reader, value, key) -> float:
    v = r.number(value, key, nonneg=True)
    if v >= 1.0:
        r.fail(key, "must be below 1 (it is a threshold on n·e; 0.2 draws a thin line)")
    return v


_COMMON_OBJECT_KEYS = ("material", "transform", "normals", "normal_weighting", "crease_angle")


_SHAPE_KEYS = {
    "sphere": ("center", "radius", "subdivisions", "exact"),
    "plane": ("center", "normal", "size"),
    "box": ("center", "size"),
}


def _object(r: Reader, item, key, materials, base_dir: Path) -> Object:
    if not isinstance(item, dict):
        r.fail(key, f"expected a mapping, got {kind_of(item)}")
    if "mesh" in item and "shape" in item:
        r.fail(key, "give either mesh or shape, not both")
    if "mesh" in item:
        d = r.mapping(item, key, ("mesh",) + _COMMON_OBJECT_KEYS)
        rel = r.text(d["mesh"], f"{key}.mesh")
        kw = {"shape": "mesh",
              "mesh": str((base_dir / rel).resolve()) if not Path(rel).is_absolute() else rel}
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
            kw["exact"] = r.boolean(d.get("exact", False), f"{key}.exact")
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
            close = close_matches(mat, list(materials), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            r.fail(f"{key}.material", f"unknown material '{mat}'{hint}")
    kw["material"] = mat
    if "transform" in d:
        kw["transform"] = _transform(r, d["transform"], f"{key}.transform")
    kw["normals"] = r.choice(d.get("normals", "auto"), f"{key}.normals",
                             ("auto", "smooth", "flat", "file"))
    kw["normal_weighting"] = r.choice(d.get("normal_weighting", "angle"), f"{key}.normal_weighting",
                                      ("angle", "area", "uniform"))
    if d.get("crease_angle") is not None:
        ca = r.number(d["crease_angle"], f"{key}.crease_angle", nonneg=True)
        if ca > 180.0:
            r.fail(f"{key}.crease_angle", "must be at most 180 degrees")
        kw["crease_angle"] = ca
    if kw.get("exact"):
        _exact_sphere(r, d, key, kw, materials)
    return Object(key=key, **kw)


def _exact_sphere(r: Reader, d: dict, key: str, kw: dict, materials) -> None:
    """What an exact sphere (``exact: true``) does not take: triangles' settings (it has no
    triangles: its normal is (p - c)/r), a non-uniform scale (an ellipsoid), a texture (no
    texture coordinates)."""
    for k in ("subdivisions", "normals", "normal_weighting", "crease_angle"):
        if k in d:
            r.fail(f"{key}.{k}", "an exact sphere has no triangles (its normal is (p - c)/r); "
                   "leave out exact: true for an icosphere")
    scale = kw.get("transform", Transform()).scale
    if len({abs(s) for s in scale}) > 1:
        r.fail(f"{key}.transform.scale", "an exact sphere takes one scale for all three axes")
    mat = materials.get(kw["material"])
    if mat is not None and mat.diffuse_texture:
        r.fail(f"{key}.material", f"material '{kw['material']}' has a diffuse_texture, and an "
               "exact sphere has no texture coordinates")


def _exact_sphere_count(r: Reader, objects) -> None:
    """At most config.EXACT_SPHERES_MAX exact spheres: every ray tests each of them in closed
    form, so past that many an icosphere (which Embree's BVH culls) is faster; the first one
    past the cap is named."""
    exact = [o for o in objects if o.exact]
    if len(exact) > config.EXACT_SPHERES_MAX:
        r.fail(f"{exact[config.EXACT_SPHERES_MAX].key}.exact",
               f"at most {config.EXACT_SPHERES_MAX} exact spheres (every ray tests each one; "
               f"this scene has {len(exact)}): leave out exact: true for the others, as "
               "icospheres")


def _transform(r: Reader, item, key) -> Transform:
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
