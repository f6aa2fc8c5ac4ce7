"""``raytrace batch JOBS -o FOLDER``: many scenes and turntables, here or on Dask (distributed/)."""

from __future__ import annotations

import sys

from ..distributed.cluster import connect
from ..distributed.jobs import FORMATS, IMAGE_KEYS, load_jobs
from ..distributed.runner import run_batch
from ..errors import InputError
from ..io.previews import check_video
from .common import (
    add_cluster_flags,
    add_image_flags,
    add_output_flags,
    output_settings,
    render_options,
)


def add_command(subparsers) -> None:
    p = subparsers.add_parser("batch", help="render a list of scenes and turntables, "
                              "in-process or on a Dask cluster")
    p.add_argument("jobs", help="the YAML job file (jobs: [{scene: a.yaml}, ...])")
    p.add_argument("-o", "--output", required=True, help="output folder (one sub-folder per job)")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="image files of jobs without their own format: png (sRGB) or exr (linear)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.add_argument("--video", choices=("mp4", "webm"),
                   help="turntable jobs also write turntable.mp4 (H.264) or .webm (VP9) (a job's "
                        "turntable.video overrides it)")
    add_cluster_flags(p)
    add_image_flags(p)
    add_output_flags(p)
    p.set_defaults(func=cmd_batch)


def cmd_batch(args) -> int:
    jobs = load_jobs(args.jobs)
    image = {}
    for flag in IMAGE_KEYS:
        value = getattr(args, flag)
        if value is not None:
            if value <= 0:
                raise InputError(f"--{flag} must be positive", args.jobs)
            image[flag] = value
    for flag in ("adaptive", "alpha"):
        if getattr(args, flag, False):
            image[flag] = True
    if getattr(args, "aov", None):
        raise InputError("--aov is not supported by batches yet (render the scene on its own)",
                         args.jobs)
    written = output_settings(args)
    if args.video:
        check_video(args.video)
    if args.threads is not None and args.threads <= 0:
        raise InputError("--threads must be positive", args.jobs)
    options = render_options(args)   # threads None: every core here, one per frame on a cluster
    progress = not args.quiet and sys.stderr.isatty()
    with connect(args.scheduler, args.workers) as client:
        result = run_batch(jobs, args.output, client=client, fmt=args.format, image=image,
                           options=options, output=written, gather=args.gather, progress=progress,
                           video=args.video)
    for job in result.failed:
        print(f"raytrace: error: {jobs[job.index].key} failed: {job.error}", file=sys.stderr)
    if not args.quiet:
        n_ok = len(result.jobs) - len(result.failed)
        rate = result.frames / result.seconds if result.seconds > 0 else 0.0
        print(f"batch: {n_ok} of {len(result.jobs)} jobs done, {result.frames} frames in "
              f"{args.output} in {result.seconds:.2f} s ({rate:.2f} frames/s)")
    return 1 if result.failed else 0
