"""The numerical-stability sweep (issue 4): every case, its measured figure, and whether it passes.

    python tools/stress.py             # the full sweep (a few minutes on 2 cores)
    python tools/stress.py --quick     # the sizes tests/test_stability.py uses
    python tools/stress.py --only acne --only terminator

A full run writes the dated report docs/benchmarks/<date>-stress.md (--quick:
<date>-stress-quick.md;
--no-report: don't), which docs/guarantees.md links to. The cases are raytrace/testing/stress.py.
"""

from __future__ import annotations

import argparse
import sys

from raytrace.testing import benchmarks, stress


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the small sizes the tests use")
    ap.add_argument("--only", action="append", default=[],
                    help="run only cases whose group contains this")
    benchmarks.add_report_option(ap, "stress")
    args = ap.parse_args(argv)
    name = "stress-quick" if args.quick else "stress"
    with benchmarks.recording(name, "Stress suite" + (" (quick sizes)" if args.quick else ""),
                              # a partial run is no report
                              args.report, enabled=not (args.no_report or args.only)) as report:
        code, rows = stress.sweep(args.quick, args.only)
        report.add_section("Cases", stress.table(rows))
    return code


if __name__ == "__main__":
    sys.exit(main())
