"""Dated reports under docs/benchmarks/: what a measuring tool printed, with where it ran.

    from raytrace.testing import benchmarks

    with benchmarks.recording("thresholds", "Comparison thresholds", args.report) as report:
        ...                                   # everything printed here goes into the report
        report.add_section("Summary", markdown_table)

The report ``docs/benchmarks/YYYY-MM-DD-<name>.md`` (UTC date) states the commit the tool ran at
(with "+ uncommitted changes" when the work tree differed from it outside docs/benchmarks/), the
command line, the machine (cores, CPU model) and the load average before and after, then the
sections the tool added and its printed output verbatim. It is written atomically, only when the
block completes (a run that fails or is interrupted leaves the previous report alone). A second
run on the same day replaces that day's report of the same name. docs pages link to reports;
figures are never copied into prose by hand.
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

from ..io.atomic import write_text
from .suite import CHECKOUT as ROOT

REPORTS = ROOT / "docs" / "benchmarks"


def add_report_option(parser, name: str) -> None:
    """``--report PATH`` (default: today's docs/benchmarks/ report) and ``--no-report``."""
    parser.add_argument("--report", metavar="PATH", default=None,
                        help="where to write the dated report (default "
                             f"docs/benchmarks/<date>-{name}.md)")
    parser.add_argument("--no-report", action="store_true", help="print only; write no report")


def report_path(name: str, when: float | None = None) -> Path:
    return REPORTS / f"{time.strftime('%Y-%m-%d', time.gmtime(when))}-{name}.md"


def commit() -> str:
    """The short commit of ROOT, and whether the work tree has changes outside docs/benchmarks/."""
    def git(*args):
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              check=False).stdout.strip()
    head = git("rev-parse", "--short=12", "HEAD") or "unknown (not a git checkout)"
    dirty = [line for line in git("status", "--porcelain", "--untracked-files=no").splitlines()
             if "docs/benchmarks/" not in line]
    return head + (" + uncommitted changes" if dirty else "")


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("" where there is none)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return ""


def machine() -> str:
    model = cpu_model()
    return f"{os.cpu_count()} cores, {model or platform.processor() or platform.machine()}, " \
           f"Python {platform.python_version()}"


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class _Tee(io.TextIOBase):
    def __init__(self, stream):
        self.stream, self.buffer_ = stream, io.StringIO()

    def write(self, s):
        self.buffer_.write(s)
        return self.stream.write(s)

    def flush(self):
        self.stream.flush()


class Report:
    def __init__(self, name: str, title: str):
        self.name, self.title = name, title
        self.sections: list[tuple[str, str]] = []
        self.started = time.time()
        self.load_before = _load()
        self.commit = commit()
        self.command = "python " + " ".join(shlex.quote(a) for a in
                                            [os.path.relpath(sys.argv[0], ROOT), *sys.argv[1:]])

    def add_section(self, heading: str, markdown: str) -> None:
        """A section of the tool's own (a summary table, say) placed before the printed output."""
        self.sections.append((heading, markdown.rstrip() + "\n"))

    def text(self, output: str) -> str:
        seconds = time.time() - self.started
        head = (f"# {self.title}, {time.strftime('%Y-%m-%d', time.gmtime(self.started))}\n\n"
                "Written by the tool itself (raytrace/testing/benchmarks.py); nothing here is "
                f"edited by hand.\n\n- commit: `{self.commit}`\n"
                f"- command: `{self.command}`\n"
                f"- started: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(self.started))}, "
                f"took {seconds:.0f} s\n"
                f"- machine: {machine()}\n"
                f"- load average (1, 5, 15 min): {self.load_before} before, {_load()} after\n")
        body = "".join(f"\n## {h}\n\n{m}" for h, m in self.sections)
        return head + body + f"\n## Output\n\n```\n{output.rstrip()}\n```\n"


@contextlib.contextmanager
def recording(name: str, title: str, path: str | Path | None = None, *, enabled: bool = True):
    """Tee stdout into a Report; write it to ``path`` (default: today's docs/benchmarks/ report)
    when the block completes. ``enabled=False``: just run the block (a Report is still yielded)."""
    report = Report(name, title)
    if not enabled:
        yield report
        return
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        yield report
    out = Path(path) if path else report_path(name, report.started)
    write_text(out, report.text(tee.buffer_.getvalue()))
    print(f"report: {os.path.relpath(out)}")
