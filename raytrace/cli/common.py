"""What the commands share: the image, output and cluster flags, the overrides they make of a
scene, and the messages that describe a camera. Library modules never import this package."""

from __future__ import annotations

import argparse
import math

from ..errors import InputError
from ..io.images import OutputSettings


def add_image_flags(p: argparse.ArgumentParser):
    """Flags that override the scene's ``image:`` section, and the render options."""
    p.add_argument("--width", type=int, help="image width in pixels (overrides image.width)")
    p.add_argument("--height", type=int, help="image height in pixels (overrides image.height)")
    p.add_argument("--samples", type=int, help="samples per pixel (overrides image.samples)")
    p.add_argument("--adaptive", action="store_true",
                   help="adaptive supersampling: samples only where neighbours differ, graded by "
                        "the contrast (about --samples at a medium edge, up to 4x on strong ones; "
                        "sets "
                        "image.adaptive)")
    p.add_argument("--aov", metavar="NAMES",
                   help="auxiliary passes as named EXR channels, comma-separated: depth, normal, "
                        "albedo, "
                        "object_id, primitive_id, shadow, diffuse, specular, or all (sets "
                        "image.aovs)")
    p.add_argument("--alpha", action="store_true",
                   help="write an alpha channel; the background becomes transparent (sets "
                        "image.alpha)")
    p.add_argument("--threads", type=int, default=None, help="worker threads (default: every core)")
    p.add_argument("--no-terminator-fix", action="store_true",
                   help="turn off Hanika's shadow-terminator offset on smooth meshes")
    p.add_argument("--no-cache", action="store_true",
                   help="build every mesh from its file, without the set-up cache (read or "
                        "written)")


def add_output_flags(p: argparse.ArgumentParser):
    p.add_argument("--float", action="store_true", help="EXR: write 32-bit float instead of half")
    p.add_argument("--bit-depth", type=int, choices=(8, 16), default=8, help="PNG bits per channel")
    p.add_argument("--exposure", type=float, default=0.0,
                   help="scale the image by 2**EV before writing (stops; EXR and PNG)")
    p.add_argument("--display", choices=("srgb", "aces"), default="srgb",
                   help="PNG display transform (OpenImageIO/OCIO): srgb = plain sRGB encoding, "
                        "aces = ACES 2.0 SDR tone mapping")


def output_settings(args) -> OutputSettings:
    """The OutputSettings of the flags of ``add_output_flags``, validated."""
    exposure = getattr(args, "exposure", 0.0)
    if not math.isfinite(exposure) or abs(exposure) > 64:
        raise InputError("--exposure must be a finite number of stops (at most ±64)",
                         getattr(args, "scene", ""))
    return OutputSettings(args.float, args.bit_depth, exposure, getattr(args, "display", "srgb"))


def scene_with_overrides(args):
    """Load the scene and apply the command-line overrides of ``image:``."""
    from ..framing import load_scene

    scene = load_scene(args.scene)
    changes = {}
    for flag in ("width", "height", "samples"):
        value = getattr(args, flag)
        if value is not None:
            if value <= 0:
                raise InputError(f"--{flag} must be positive", args.scene, f"image.{flag}")
            changes[flag] = value
    # --width or --height alone keeps the scene's aspect ratio
    scene = scene.with_size(changes.pop("width", None), changes.pop("height", None))
    if getattr(args, "adaptive", False):
        changes["adaptive"] = True
    if getattr(args, "aov", None):
        from ..pipeline.aov import parse_aovs
        try:
            changes["aovs"] = parse_aovs(args.aov)
        except ValueError as exc:
            raise InputError(f"--aov: {exc}", args.scene, "image.aovs") from None
    if getattr(args, "alpha", False):
        changes["alpha"] = True
    if args.threads is not None and args.threads <= 0:
        raise InputError("--threads must be positive", args.scene)
    return scene.with_image(**changes) if changes else scene


def render_options(args):
    from ..pipeline.options import RenderOptions

    return RenderOptions(threads=args.threads, terminator_fix=not args.no_terminator_fix)


def describe_camera(camera) -> str:
    """``camera at (x, y, z) looking at (x, y, z), fov 45``: for messages."""
    def vec(v):
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"

    return f"camera at {vec(camera.position)} looking at {vec(camera.look_at)}, fov {camera.fov:g}"



def add_cluster_flags(p) -> None:
    """``--scheduler`` and ``--workers``, for every sub-command that can run on Dask."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786)")
    g.add_argument("--workers", type=int, metavar="N",
                   help="start a local Dask cluster of N worker processes (one thread each)")
    p.add_argument("--gather", action="store_true",
                   help="with a cluster: send the pixels back and write them here, for workers "
                        "that do not share the output folder")
