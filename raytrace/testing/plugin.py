"""The pytest plugin: the ``assert_image_matches`` fixture, ``--update-references`` and the
failure page of a run.

Loaded by pytest through the ``pytest11`` entry point ``raytrace`` (pyproject.toml; ``-p
no:raytrace`` turns it off, ``pytest_plugins = ["raytrace.testing.plugin"]`` loads it without
the install). It adds

- the fixture ``assert_image_matches(render, reference, tolerance=None, name=None)``:
  raytrace.testing.reference.assert_image_matches with a relative ``reference`` taken relative
  to the test file's folder (as pytest-regressions' ``datadir``) and failure files named by the
  test id;
- ``--update-references``: (re)write the reference files from the renders instead of comparing;
- the ini option ``raytrace_failures`` (default ``tests/failures``, relative to the rootdir):
  where failed renders, heat maps and ``index.html`` (every failure of the run side by side,
  raytrace.report) go (keep it git-ignored).
"""

from __future__ import annotations

import shlex
from dataclasses import replace
from pathlib import Path

import pytest

from .reference import assert_image_matches, safe_file_name

FAILURES_INI = "raytrace_failures"
DEFAULT_FAILURES = "tests/failures"
REPORT_NAME = "index.html"


def pytest_addoption(parser):
    group = parser.getgroup("raytrace", "image regression (raytrace.testing)")
    group.addoption("--update-references", action="store_true", default=False,
                    help="write reference images from the current renders instead of comparing")
    parser.addini(FAILURES_INI, f"folder for failed renders, heat maps and {REPORT_NAME} "
                  f"(default {DEFAULT_FAILURES}, relative to the rootdir)",
                  default=DEFAULT_FAILURES)


def failures_folder(config_) -> Path:
    return Path(config_.rootpath) / config_.getini(FAILURES_INI)


def _failures_list(config_) -> list:
    """This run's image-test failures (raytrace.report.Failure), kept on the pytest config."""
    failures = getattr(config_, "_raytrace_failures", None)
    if failures is None:
        failures = config_._raytrace_failures = []
    return failures


def pytest_sessionstart(session):
    # a report left by an earlier run would describe failures this run may not have
    stale = failures_folder(session.config) / REPORT_NAME
    if stale.is_file():
        stale.unlink()


def pytest_sessionfinish(session):
    failures = _failures_list(session.config)
    if failures:
        from ..io.report import write_report

        write_report(failures_folder(session.config) / REPORT_NAME, failures,
                     title=f"{len(failures)} failed image "
                           f"comparison{'s' if len(failures) > 1 else ''}")


def pytest_terminal_summary(terminalreporter, config):
    updates = getattr(config, "_raytrace_updates", [])
    if updates:
        written = sorted({str(p) for p, w in updates if w})
        kept = len({str(p) for p, w in updates if not w} - set(written))
        terminalreporter.write_line(f"raytrace: --update-references wrote {len(written)} "
                                    "reference(s), "
                                    f"left {kept} as they were (they hold the render already)")
        for path in written:
            terminalreporter.write_line(f"  {path}")
    failures = _failures_list(config)
    if failures:
        terminalreporter.write_line(f"raytrace: {len(failures)} image comparison(s) failed; "
                                    "reference, render "
                                    "and heat map side by side: "
                                    f"{failures_folder(config) / REPORT_NAME}")


def update_command(test_id: str) -> str:
    return f"python -m pytest {shlex.quote(test_id)} --update-references"


@pytest.fixture(name="assert_image_matches")
def assert_image_matches_fixture(request):
    """``assert_image_matches(render, reference, tolerance=None, name=None)``: see
    raytrace.testing.assert_image_matches. A relative ``reference`` is relative to the test
    file's folder; failure files are named by the test id."""
    cfg = request.config
    failures = failures_folder(cfg)
    update = cfg.getoption("update_references")
    base = Path(request.node.path).parent
    test_id = request.node.nodeid
    used = getattr(cfg, "_raytrace_failure_names", None)
    if used is None:
        used = cfg._raytrace_failure_names = {}
    calls = [0]

    def check(render, reference, tolerance=None, *, name=None, create_hint=None):
        __tracebackhide__ = True
        reference = Path(reference)
        if not reference.is_absolute():
            reference = base / reference
        calls[0] += 1
        call_id = test_id if calls[0] == 1 else f"{test_id} (comparison {calls[0]})"
        stem = safe_file_name(test_id) + ("" if calls[0] == 1 else f".{calls[0]}")
        if used.setdefault(stem, call_id) != call_id:     # two ids, one safe name
            stem = f"{stem}.{len(used)}"
            used[stem] = call_id
        hint = create_hint or f"run {update_command(test_id)}"

        def record(failure):
            _failures_list(cfg).append(replace(failure, test_id=call_id))

        def updated(path, written):
            if not hasattr(cfg, "_raytrace_updates"):
                cfg._raytrace_updates = []
            cfg._raytrace_updates.append((path, written))
        return assert_image_matches(render, reference, tolerance, name=name, failures_dir=failures,
                                    update=update, create_hint=hint, failure_name=stem,
                                    on_failure=record, on_update=updated)
    return check
