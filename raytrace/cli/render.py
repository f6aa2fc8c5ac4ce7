"""``raytrace render SCENE -o IMAGE`` (``--stats``: the plan, rays and time per stage)."""

from __future__ import annotations

import logging
import time

from ..errors import InputError
from .common import (
    add_image_flags,
    add_output_flags,
    describe_camera,
    output_settings,
    render_options,
    scene_with_overrides,
)

log = logging.getLogger("raytrace")


def add_command(subparsers) -> None:
    r = subparsers.add_parser("render", help="render a YAML scene to an EXR or PNG")
    r.add_argument("scene", help="the YAML scene file")
    r.add_argument("-o", "--output", required=True, help="output image (.exr linear, .png sRGB)")
    add_image_flags(r)
    add_output_flags(r)
    r.add_argument("--stats", action="store_true",
                   help="print the render plan, rays cast and time per stage")
    r.set_defaults(func=cmd_render, exit_now=True)   # main._exit_now


def cmd_render(args) -> int:
    from ..pipeline.options import RenderStats
    from ..pipeline.prepare import prepare
    from ..pipeline.render import render
    from ..pipeline.warmup import preload

    out = args.output
    if not out.lower().endswith((".exr", ".png", ".tif", ".tiff", ".hdr")):
        raise InputError("output must end in .exr or .png (or .tif, .hdr)", out)
    scene = scene_with_overrides(args)
    if scene.image.aovs and not out.lower().endswith(".exr") and not args.aov:
        # AOVs listed in the scene file: a PNG preview of the same scene still works
        log.warning("%s: image.aovs not written: only an .exr output has named channels",
                    args.scene)
        scene = scene.with_image(aovs=())
    channels = _channel_settings(scene, out)
    preload(scene)   # the compiled kernel loads on the other core during set-up
    t0 = time.perf_counter()
    prepared = prepare(scene)
    t1 = time.perf_counter()
    stats = RenderStats()
    image = render(scene, options=render_options(args), prepared=prepared, stats=stats)
    t2 = time.perf_counter()
    output_settings(args).write(out, image, **channels)
    t3 = time.perf_counter()
    if stats.rays["primary"] and not stats.work["hits"]:
        log.warning("%s: nothing in view: no ray of the camera hit an object (%s)", args.scene,
                    describe_camera(scene.camera))
    if args.stats:
        print(format_stats(prepared, stats,
                           {"setup": t1 - t0, "render": t2 - t1, "write": t3 - t2}))
    return 0


def _channel_settings(scene, out: str) -> dict:
    """write_image keywords for the AOV and alpha channels of ``scene`` (aov.py); AOVs need EXR."""
    from ..pipeline.aov import layout_of

    layout = layout_of(scene)
    if layout is None:
        return {}
    if layout.aovs and not out.lower().endswith(".exr"):
        raise InputError("AOVs are written as named EXR channels: use an .exr output", out,
                         "image.aovs")
    if out.lower().endswith(".hdr"):
        raise InputError("an .hdr file has no alpha channel: use .exr or .png", out, "image.alpha")
    return {"channels": list(layout.names), "float_channels": layout.float_channels}


def format_stats(prepared, stats, wall) -> str:
    g = prepared.geometry
    lines = [
        f"scene: {len(prepared.scene.objects)} objects, {len(g.faces):,} triangles, "
        f"{len(prepared.scene.lights)} lights",
        f"plan: {prepared.plan.describe()}",
        f"ray path: {getattr(stats, 'path', '') or prepared.accel.description}",
        "rays: " + ", ".join(f"{k} {v:,}" for k, v in stats.rays.items()),
        "work: " + ", ".join(f"{k.replace('_', ' ')} {v:,}"
                             for k, v in getattr(stats, "work", {}).items()),
        "set-up (s): " + ", ".join(f"{k} {v:.3f}" for k, v in prepared.setup_seconds.items()),
        _cache_line(),
        "stages (CPU seconds, summed over threads): "
        + ", ".join(f"{k} {v:.3f}" for k, v in stats.seconds.items()),
        "wall (s): " + ", ".join(f"{k} {v:.3f}" for k, v in wall.items()),
    ]
    return "\n".join(lines)


def _cache_line() -> str:
    from .. import mesh_cache

    if not mesh_cache.enabled():
        return "mesh cache: off"
    n = mesh_cache.stats
    return (f"mesh cache: {n['hits']} hits, {n['misses']} misses, {n['rebuilt']} rebuilt; "
            f"packed geometry: {n['packed hits']} hits, {n['packed misses']} misses, "
            f"{n['packed rebuilt']} rebuilt ({mesh_cache.cache_dir()})")
