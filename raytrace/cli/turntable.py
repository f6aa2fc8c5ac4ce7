"""``raytrace turntable SCENE -o FOLDER``: frames, a contact sheet, a GIF (turntables/)."""

from __future__ import annotations

import argparse
import logging
import sys

from .. import config
from ..errors import InputError
from ..io.previews import VIDEO_FILES
from ..turntables.folder import FORMATS, TurntableInterrupted, write_turntable
from ..turntables.orbit import SECTION, orbit_scene, settings_from_scene
from .common import (
    add_cluster_flags,
    add_image_flags,
    add_output_flags,
    describe_camera,
    output_settings,
    render_options,
    scene_with_overrides,
)

log = logging.getLogger("raytrace")


def add_command(subparsers) -> None:
    p = subparsers.add_parser("turntable", help="render a ring of views around the scene "
                              "(frames, a contact sheet and a GIF)")
    p.add_argument("scene", help="the YAML scene file")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--frames", type=int, help=f"number of frames (turntable.frames; "
                   f"default {config.DEFAULT_TURNTABLE_FRAMES})")
    p.add_argument("--degrees", type=float, help="total orbit in degrees (turntable.degrees; "
                   f"default {config.DEFAULT_TURNTABLE_DEGREES:g})")
    p.add_argument("--start-angle", type=float,
                   help="angle of frame 0 in degrees (turntable.start_angle; default 0)")
    p.add_argument("--light-follows", action=argparse.BooleanOptionalAction, default=None,
                   help="turn the lights with the camera (a headlight) instead of keeping them "
                        "fixed in the world (turntable.light_follows)")
    p.add_argument("--fps", type=float,
                   help="GIF and video frame rate (turntable.fps; default "
                        f"{config.DEFAULT_TURNTABLE_FPS:g})")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="frame files: png (sRGB) or exr (linear)")
    p.add_argument("--video", choices=tuple(VIDEO_FILES),
                   help="also write turntable.mp4 (H.264) or turntable.webm (VP9) of the frames, "
                        "at --fps")
    p.add_argument("--resume", action="store_true",
                   help="skip frames already written in the output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    add_cluster_flags(p)
    add_image_flags(p)
    add_output_flags(p)
    p.set_defaults(func=cmd_turntable)


def cmd_turntable(args) -> int:
    scene = scene_with_overrides(args)
    for flag, value in (("frames", args.frames), ("fps", args.fps)):
        if value is not None and value <= 0:
            raise InputError(f"--{flag} must be positive", args.scene, f"{SECTION}.{flag}")
    if args.degrees == 0.0:
        raise InputError("--degrees must not be zero", args.scene, f"{SECTION}.degrees")
    settings = settings_from_scene(scene, frames=args.frames, degrees=args.degrees,
                                   start_angle=args.start_angle, light_follows=args.light_follows,
                                   fps=args.fps)
    progress = not args.quiet and sys.stderr.isatty()
    output, options = output_settings(args), render_options(args)
    from ..distributed.cluster import connect

    try:
        with connect(args.scheduler, args.workers) as client:   # None: render here
            run_frames = None
            if client is not None:
                from ..distributed.runner import cluster_frames

                run_frames = cluster_frames(client, scene, settings, options=options, output=output,
                                            gather=args.gather)
            run = write_turntable(scene, args.output, settings, fmt=args.format, resume=args.resume,
                                  options=options, progress=progress, output=output,
                                  run_frames=run_frames, video=args.video)
    except TurntableInterrupted as stop:
        done = len(stop.rendered) + len(stop.skipped)
        print(f"raytrace: interrupted: {done} of {stop.frames} frames are complete in "
              f"{args.output}; run again with --resume to finish", file=sys.stderr)
        return 130
    if run.empty:
        first = orbit_scene(scene, settings.angle(run.empty[0]), settings.light_follows).camera
        log.warning("%s: nothing in view in %d of the %d frames rendered: no ray of the camera hit "
                    "an object (frame %d: %s)", args.scene, len(run.empty), len(run.rendered),
                    run.empty[0], describe_camera(first))
    if not args.quiet:
        per = run.render_seconds / len(run.rendered) if run.rendered else 0.0
        print(f"turntable: {len(run.rendered)} frames rendered, {len(run.skipped)} already there "
              f"(of {settings.frames}) in {args.output}; set-up {run.setup_seconds:.2f} s, "
              f"{per:.3f} s per frame, sheet and GIF{' and video' if args.video else ''} "
              f"{run.preview_seconds:.2f} s")
    return 0
