"""The ``raytrace`` command. Bad input: one line on stderr naming the file and key, exit 2."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import time

from .errors import SceneError

log = logging.getLogger("raytrace")

# Each of these modules defines ``add_command(subparsers)`` that adds its sub-command and sets
# ``func`` (a function of the parsed args returning the exit status). Add new commands here.
COMMAND_MODULES: list[str] = ["raytrace.info", "raytrace.turntable", "raytrace.compare", "raytrace.batch"]
# (name, help) of those commands, so that ``raytrace --help`` lists them and a command imports
# only its own module (``compare`` never loads trimesh, Numba, Embree or Dask). A module not
# listed here is imported for every command; tests/test_startup.py checks that these match.
COMMAND_HELP: dict[str, tuple[str, str]] = {
    "raytrace.info": ("info", "describe a scene (objects, triangles, bounds, lights, materials, "
                              "render plan) without rendering"),
    "raytrace.turntable": ("turntable", "render a ring of views around the scene (frames, a contact "
                                        "sheet and a GIF)"),
    "raytrace.compare": ("compare", "compare an image with a reference (exit 0 pass, 1 fail, 2 bad input)"),
    "raytrace.batch": ("batch", "render a list of scenes and turntables, in-process or on a Dask cluster"),
}


def main(argv: list[str] | None = None) -> int:
    from . import __version__

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="raytrace", description="Embree-backed ray tracer for classic surface shading.")
    parser.add_argument("--version", action="version", version=f"raytrace {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a YAML scene to an EXR or PNG")
    r.add_argument("scene", help="the YAML scene file")
    r.add_argument("-o", "--output", required=True, help="output image (.exr linear, .png sRGB)")
    add_image_flags(r)
    add_output_flags(r)
    r.add_argument("--stats", action="store_true", help="print the render plan, rays cast and time per stage")
    r.set_defaults(func=cmd_render)

    chosen = next((a for a in argv if not a.startswith("-")), None)   # top-level flags take no value
    for module in COMMAND_MODULES:
        name, help_text = COMMAND_HELP.get(module, (None, None))
        if name is not None and name != chosen:
            sub.add_parser(name, help=help_text, add_help=False)   # listed, not loaded
        else:
            importlib.import_module(module).add_command(sub)

    args = parser.parse_args(argv)
    _setup_logging()
    if getattr(args, "no_cache", False):
        from . import mesh_cache
        mesh_cache.set_enabled(False)
    try:
        return args.func(args) or 0
    except SceneError as exc:
        print(f"raytrace: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("raytrace: interrupted", file=sys.stderr)
        return 130


def add_image_flags(p: argparse.ArgumentParser):
    """Flags that override the scene's ``image:`` section, and the render options."""
    p.add_argument("--width", type=int, help="image width in pixels (overrides image.width)")
    p.add_argument("--height", type=int, help="image height in pixels (overrides image.height)")
    p.add_argument("--samples", type=int, help="samples per pixel (overrides image.samples)")
    p.add_argument("--adaptive", action="store_true",
                   help="adaptive supersampling: samples only where neighbours differ, graded by the "
                        "contrast (about --samples at a medium edge, up to 4x on strong ones; sets "
                        "image.adaptive)")
    p.add_argument("--aov", metavar="NAMES",
                   help="auxiliary passes as named EXR channels, comma-separated: depth, normal, albedo, "
                        "object_id, primitive_id, shadow, diffuse, specular, or all (sets image.aovs)")
    p.add_argument("--alpha", action="store_true",
                   help="write an alpha channel; the background becomes transparent (sets image.alpha)")
    p.add_argument("--threads", type=int, default=None, help="worker threads (default: every core)")
    p.add_argument("--no-terminator-fix", action="store_true",
                   help="turn off Hanika's shadow-terminator offset on smooth meshes")
    p.add_argument("--no-cache", action="store_true",
                   help="build every mesh from its file, without the set-up cache (read or written)")


def add_output_flags(p: argparse.ArgumentParser):
    p.add_argument("--float", action="store_true", help="EXR: write 32-bit float instead of half")
    p.add_argument("--bit-depth", type=int, choices=(8, 16), default=8, help="PNG bits per channel")
    p.add_argument("--exposure", type=float, default=0.0,
                   help="scale the image by 2**EV before writing (stops; EXR and PNG)")
    p.add_argument("--display", choices=("srgb", "aces"), default="srgb",
                   help="PNG display transform (OpenImageIO/OCIO): srgb = plain sRGB encoding, "
                        "aces = ACES 2.0 SDR tone mapping")


def output_settings(args) -> dict:
    """write_image keywords from the flags of ``add_output_flags``, validated."""
    import math

    exposure = getattr(args, "exposure", 0.0)
    if not math.isfinite(exposure) or abs(exposure) > 64:
        raise SceneError("--exposure must be a finite number of stops (at most ±64)", getattr(args, "scene", ""))
    return {"float32": args.float, "bit_depth": args.bit_depth, "exposure": exposure,
            "display": getattr(args, "display", "srgb")}


def scene_with_overrides(args):
    """Load the scene and apply the command-line overrides of ``image:``."""
    from .scene import load_scene

    scene = load_scene(args.scene)
    changes = {}
    for flag in ("width", "height", "samples"):
        value = getattr(args, flag)
        if value is not None:
            if value <= 0:
                raise SceneError(f"--{flag} must be positive", args.scene, f"image.{flag}")
            changes[flag] = value
    # --width or --height alone keeps the scene's aspect ratio
    scene = scene.with_size(changes.pop("width", None), changes.pop("height", None))
    if getattr(args, "adaptive", False):
        changes["adaptive"] = True
    if getattr(args, "aov", None):
        from .aov import parse_aovs
        try:
            changes["aovs"] = parse_aovs(args.aov)
        except ValueError as exc:
            raise SceneError(f"--aov: {exc}", args.scene, "image.aovs") from None
    if getattr(args, "alpha", False):
        changes["alpha"] = True
    if args.threads is not None and args.threads <= 0:
        raise SceneError("--threads must be positive", args.scene)
    return scene.with_image(**changes) if changes else scene


def render_options(args):
    from .render import RenderOptions

    return RenderOptions(threads=args.threads, terminator_fix=not args.no_terminator_fix)


def cmd_render(args) -> int:
    from .render import RenderStats, prepare, render
    from .warmup import preload

    out = args.output
    if not out.lower().endswith((".exr", ".png", ".tif", ".tiff", ".hdr")):
        raise SceneError("output must end in .exr or .png (or .tif, .hdr)", out)
    scene = scene_with_overrides(args)
    if scene.image.aovs and not out.lower().endswith(".exr") and not args.aov:
        # AOVs listed in the scene file: a PNG preview of the same scene still works
        log.warning("%s: image.aovs not written: only an .exr output has named channels", args.scene)
        scene = scene.with_image(aovs=())
    channels = _channel_settings(scene, out)
    settings = output_settings(args)
    # the compiled kernel and the image writer load on the other core during set-up
    preload(scene, out, settings["display"])
    t0 = time.perf_counter()
    prepared = prepare(scene)
    t1 = time.perf_counter()
    stats = RenderStats()
    image = render(scene, options=render_options(args), prepared=prepared, stats=stats)
    t2 = time.perf_counter()
    from .image_io import write_image   # imported by the preload, unless the scene has no tile kernel

    write_image(out, image, **settings, **channels)
    t3 = time.perf_counter()
    if stats.rays["primary"] and not stats.work["hits"]:
        log.warning("%s: nothing in view: no ray of the camera hit an object (%s)", args.scene,
                    describe_camera(scene.camera))
    if args.stats:
        print(format_stats(prepared, stats, {"setup": t1 - t0, "render": t2 - t1, "write": t3 - t2}))
    return 0


def describe_camera(camera) -> str:
    """``camera at (x, y, z) looking at (x, y, z), fov 45``: for messages."""
    def vec(v):
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"

    return f"camera at {vec(camera.position)} looking at {vec(camera.look_at)}, fov {camera.fov:g}"


def _channel_settings(scene, out: str) -> dict:
    """write_image keywords for the AOV and alpha channels of ``scene`` (aov.py); AOVs need EXR."""
    from .aov import layout_of

    layout = layout_of(scene)
    if layout is None:
        return {}
    if layout.aovs and not out.lower().endswith(".exr"):
        raise SceneError("AOVs are written as named EXR channels: use an .exr output", out, "image.aovs")
    if out.lower().endswith(".hdr"):
        raise SceneError("an .hdr file has no alpha channel: use .exr or .png", out, "image.alpha")
    return {"channels": list(layout.names), "float_channels": layout.float_channels}


def format_stats(prepared, stats, wall) -> str:
    g = prepared.geometry
    lines = [
        f"scene: {len(prepared.scene.objects)} objects, {len(g.faces):,} triangles, "
        f"{len(prepared.scene.lights)} lights",
        f"plan: {prepared.plan.describe()}",
        f"ray path: {getattr(stats, 'path', '') or prepared.accel.description}",
        "rays: " + ", ".join(f"{k} {v:,}" for k, v in stats.rays.items()),
        "work: " + ", ".join(f"{k.replace('_', ' ')} {v:,}" for k, v in getattr(stats, "work", {}).items()),
        "set-up (s): " + ", ".join(f"{k} {v:.3f}" for k, v in prepared.setup_seconds.items()),
        _cache_line(),
        "stages (CPU seconds, summed over threads): " + ", ".join(f"{k} {v:.3f}" for k, v in stats.seconds.items()),
        "wall (s): " + ", ".join(f"{k} {v:.3f}" for k, v in wall.items()),
    ]
    return "\n".join(lines)


def _cache_line() -> str:
    from . import mesh_cache

    if not mesh_cache.enabled():
        return "mesh cache: off"
    n = mesh_cache.stats
    return (f"mesh cache: {n['hits']} hits, {n['misses']} misses, {n['rebuilt']} rebuilt "
            f"({mesh_cache.cache_dir()})")


class _OneLine(logging.Formatter):
    def format(self, record):
        return f"raytrace: {record.levelname.lower()}: {record.getMessage()}"


def _setup_logging():
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_OneLine())
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False
    # trimesh logs tracebacks for optional features (e.g. texture loading); keep stderr readable
    logging.getLogger("trimesh").setLevel(logging.ERROR)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
