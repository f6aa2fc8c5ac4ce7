"""``raytrace info SCENE``: describe a scene without rendering (pipeline/info.py)."""

from __future__ import annotations

import json

from ..pipeline.info import format_info, scene_info
from ..pipeline.prepare import prepare
from .common import add_image_flags, scene_with_overrides


def cmd_info(args) -> int:
    info = scene_info(prepare(scene_with_overrides(args)))
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def add_command(subparsers) -> None:
    p = subparsers.add_parser("info", help="describe a scene (objects, triangles, bounds, lights, "
                                           "materials, render plan) without rendering")
    p.add_argument("scene", help="the YAML scene file")
    add_image_flags(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_info, exit_now=True)   # main._exit_now
