"""Measure what the comparison thresholds must separate: for every scene in scenes/, at the
reference size, the differences between renders that must match (run to run, 1 vs 2 threads,
float32 vs the half-float reference file) and renders that must not (the perturbations of
raytrace.testing: key light turned 2 degrees, exponents x0.75, normal mode switched).

    python tools/measure_thresholds.py [scene.yaml ...]

Prints, per pair: the percentage of pixels whose largest channel difference exceeds each
candidate pixel threshold (display values: clamped, sRGB-encoded), the max and mean error,
OSPRay's worst 3x3 mean error, and FLIP. The choice in raytrace/config.py cites these figures.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from raytrace.compare import Tolerance, compare_images  # noqa: E402
from raytrace.image_io import read_image, write_image  # noqa: E402
from raytrace.scene import load_scene  # noqa: E402
from raytrace.testing import perturbations, reference_scene, render_reference  # noqa: E402

CANDIDATES = (0.002, 0.004, 0.008, 0.016, 0.032)


def row(label, ref, img, space="display"):
    c = compare_images(ref, img, Tolerance(space=space))
    d = np.abs(np.asarray(_disp(ref, space)) - np.asarray(_disp(img, space))).max(axis=2)
    pct = "  ".join(f"{100.0 * (d > t).mean():7.3f}" for t in CANDIDATES)
    print(f"  {label:<22} {pct}   max {c.max_error:8.5f}  mean {c.mean_error:9.2e}  "
          f"3x3 {c.neighbourhood_max:9.2e}  FLIP {c.flip:.5f}  {c.verdict}")
    return c


def _disp(img, space):
    from raytrace.compare import _in_space
    import OpenImageIO as oiio
    return _in_space(np.asarray(img, np.float32)[:, :, :3], space).get_pixels(oiio.FLOAT)


def main(argv):
    scenes = [Path(a) for a in argv] or sorted((ROOT / "scenes").glob("*.yaml"))
    header = "  ".join(f">{t:<6g}" for t in CANDIDATES)
    print(f"% of pixels over each threshold (display values)\n  {'pair':<22} {header}")
    for path in scenes:
        scene = reference_scene(load_scene(path))
        print(f"{path.name} ({scene.image.width}x{scene.image.height}, {scene.image.samples} spp)")
        a = render_reference(scene, threads=2)
        b = render_reference(scene, threads=2)
        c = render_reference(scene, threads=1)
        with tempfile.TemporaryDirectory() as tmp:
            write_image(Path(tmp) / "ref.exr", a)
            half = read_image(Path(tmp) / "ref.exr")
        print(f"  run-to-run bitwise equal: {np.array_equal(a, b)}; 1 vs 2 threads bitwise equal: "
              f"{np.array_equal(a, c)}")
        row("run to run", a, b)
        row("1 vs 2 threads", a, c)
        row("half reference", half, a)
        with tempfile.TemporaryDirectory() as tmp:
            for name, changed in perturbations(scene, tmp).items():
                if isinstance(changed, str):
                    print(f"  {name:<22} (not applicable: {changed})")
                    continue
                row(name, half, render_reference(changed, threads=2))


if __name__ == "__main__":
    main(sys.argv[1:])
