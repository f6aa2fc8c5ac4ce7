"""Regenerate the regression suite's reference images, tests/references/<scene>.exr.

    python tools/update_references.py                   # every scene in scenes/
    python tools/update_references.py scenes/sphere.yaml # just these

Each scene is rendered the way tests/test_regression.py renders it (raytrace.testing:
``config.REFERENCE_WIDTH`` wide, at most ``config.REFERENCE_MAX_SAMPLES`` samples per pixel) and
written as half-float EXR; a reference the new render matches to within one half-float step is
left as it is (--force rewrites it). Where a reference existed, the line printed says how far the
new one
moved from it (``raytrace compare``'s figures), so an unintended change shows before it is
committed. ``python -m pytest tests/test_regression.py --update-references`` does the same.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from raytrace.errors import SceneError
from raytrace.framing import load_scene
from raytrace.io.compare import compare_images
from raytrace.io.images import read_image, write_image
from raytrace.testing import reference_scene, render_reference, within_half_float

ROOT = Path(__file__).resolve().parent.parent

REFERENCES = ROOT / "tests" / "references"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", help="scene files (default: every scenes/*.yaml)")
    parser.add_argument("--out", type=Path, default=REFERENCES,
                        help="folder of the references (default: tests/references)")
    parser.add_argument("--force", action="store_true",
                        help="rewrite references even where the render is within half-float "
                             "rounding of them")
    args = parser.parse_args(argv)
    scenes = [Path(s) for s in args.scenes] or sorted((ROOT / "scenes").glob("*.yaml"))
    try:
        for path in scenes:
            scene = reference_scene(load_scene(path))
            image = render_reference(scene)
            out = args.out / f"{path.stem}.exr"
            change = "new"
            if out.is_file():
                old = read_image(out)
                if not args.force and within_half_float(old, image):
                    # within one half-float step: rewriting would only churn the file in git
                    print(f"{_shown(out)}: unchanged (within half-float rounding)")
                    continue
                change = (compare_images(old, image).summary() if old.shape[:2] == image.shape[:2]
                          else f"size changed from {old.shape[1]}x{old.shape[0]}")
            write_image(out, image)
            print(f"{_shown(out)} ({scene.image.width}x{scene.image.height}, "
                  f"{scene.image.samples} spp): {change}")
    except SceneError as exc:
        print(f"update_references: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _shown(path: Path) -> str:
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


if __name__ == "__main__":
    sys.exit(main())
