"""``raytrace compare REFERENCE TEST``: exit 0 pass, 1 fail, 2 bad input (io/compare.py)."""

from __future__ import annotations

from .. import config
from ..errors import InputError


def add_command(subparsers) -> None:
    p = subparsers.add_parser(
        "compare", help="compare an image with a reference (exit 0 pass, 1 fail, 2 bad input)",
        description="Compare TEST with REFERENCE (EXR, PNG or any format OpenImageIO reads) and "
                    "print mean/RMS/max error, PSNR, the pixels over the thresholds and the FLIP "
                    "score. "
                    "Exit status: 0 pass, 1 fail, 2 bad input.")
    p.add_argument("reference", help="the reference image")
    p.add_argument("test", help="the image to check")
    p.add_argument("--fail", type=float, default=config.COMPARE_FAIL,
                   help="a pixel fails when a channel differs by more than this (default "
                        f"{config.COMPARE_FAIL})")
    p.add_argument("--failpercent", type=float, default=config.COMPARE_FAIL_PERCENT,
                   help=f"the comparison fails when more than this %% of pixels fail "
                        f"(default {config.COMPARE_FAIL_PERCENT})")
    p.add_argument("--warn", type=float, default=config.COMPARE_WARN,
                   help="a pixel warns when a channel differs by more than this (default "
                        f"{config.COMPARE_WARN})")
    p.add_argument("--warnpercent", type=float, default=config.COMPARE_WARN_PERCENT,
                   help="warn when more than this %% of pixels warn (default "
                        f"{config.COMPARE_WARN_PERCENT})")
    p.add_argument("--neighbourhood", type=float, default=config.COMPARE_NEIGHBOURHOOD,
                   help="fail when the mean error over some 3x3 pixels exceeds this (OSPRay's "
                        "test; "
                        f"default {config.COMPARE_NEIGHBOURHOOD}, inf: not used)")
    p.add_argument("--linear", action="store_true",
                   help="compare linear values (default: clamped, sRGB-encoded display values)")
    p.add_argument("--diff", metavar="IMAGE",
                   help="write a heat map of the differences (.png or .exr)")
    p.add_argument("--report", metavar="HTML",
                   help="write a page with reference, test and heat map side by side, the figures "
                        "and a "
                        "wipe between the images (one self-contained .html file)")
    p.set_defaults(func=cmd_compare, exit_now=True)   # main._exit_now


def _compare_module():
    """raytrace.io.compare, imported when the command runs (``raytrace --help`` lists compare
    without loading NumPy; cli/main.py has NumPy's OpenBLAS on one thread)."""
    from ..io import compare

    return compare


def cmd_compare(args) -> int:
    compare = _compare_module()
    try:
        tolerance = compare.Tolerance(args.fail, args.failpercent, args.warn,
                                      args.warnpercent, "linear" if args.linear else "display",
                                      args.neighbourhood)
    except ValueError as exc:
        raise InputError(str(exc), "", "compare") from None
    if args.diff and not args.diff.lower().endswith((".png", ".exr", ".tif", ".tiff")):
        raise InputError("the heat map must end in .png or .exr (or .tif)", args.diff)
    if args.report and not args.report.lower().endswith((".html", ".htm")):
        raise InputError("the report must end in .html", args.report)
    stored = compare.read_pair_stored(args.reference, args.test)
    result = compare.compare_stored(*stored, tolerance)
    print(f"reference: {args.reference}\ntest:      {args.test}")
    print(result.report())
    if args.diff or args.report:
        ref, tst = (image.linear() for image in stored)
    if args.diff:
        compare.write_heat_map(args.diff, ref, tst, tolerance)
        print(f"heat map:  {args.diff}")
    if args.report:
        from ..io.report import pair_report

        pair_report(args.report, args.reference, args.test, result, ref, tst)
        print(f"report:    {args.report}")
    return 0 if result.passed else 1
