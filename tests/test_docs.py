"""The documentation's links resolve and the README's Quick start is what CI runs.

Every relative link and image in README.md and docs/**/*.md must name a file or folder of the
repository, and a ``#fragment`` a heading of the target page (GitHub's anchor rule: lower case,
punctuation but ``-`` and ``_`` dropped, spaces to ``-``). The Quick start block must be exactly
the two commands .ci/run runs after making its venv (then the linter, ``ruff check .``, which the
README names), so the README's promise is tested by CI.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]

# [text](target) and ![alt](target), not inside code; the target ends at whitespace or ")"
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINT = "ruff check ."                 # what .ci/run runs after the Quick start's commands


def prose(text: str) -> str:
    return INLINE_CODE.sub("", FENCE.sub("", text))


def anchors(page: Path) -> set[str]:
    """GitHub's anchors of the page's headings (duplicates get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub("", page.read_text(encoding="utf-8")).splitlines():
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def links(page: Path) -> list[str]:
    return [m.group(1) for m in LINK.finditer(prose(page.read_text(encoding="utf-8")))]


def test_the_pages_exist():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    for page in ("scene-format", "command-line", "python-api", "shading-model", "turntables",
                 "regression-testing", "batches", "guarantees", "architecture", "performance",
                 "index"):
        assert f"docs/{page}.md" in names


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_relative_links_and_images_resolve(page):
    broken = []
    found = links(page)
    for target in found:
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):      # http:, https:, mailto:
            continue
        path, _, fragment = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target} (no such file)")
        elif not dest.is_relative_to(ROOT):
            broken.append(f"{target} (outside the repository)")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            broken.append(f"{target} (no heading #{fragment} in {dest.name})")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: " + "; ".join(broken)


def test_the_link_checker_sees_links_and_catches_broken_ones(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# A title, here\n[ok](p.md#a-title-here) ![img](x.png) `[code](no.md)`\n"
                    "```\n[fenced](no.md)\n```\n[web](https://example.org)\n", encoding="utf-8")
    assert links(page) == ["p.md#a-title-here", "x.png", "https://example.org"]
    assert anchors(page) == {"a-title-here"}


def test_readme_quick_start_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"^## Quick start\n.*?^```sh\n(.*?)^```", readme, re.S | re.M)
    assert m, "README.md has no Quick start section with a ```sh block"
    quick = [line for line in m.group(1).splitlines() if line.strip()]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    after_venv = [line for line in ci if line.strip() and not line.startswith("#")]
    # .ci/run: set -e, cd, make and activate the venv, upgrade pip, the README's two commands,
    # then the linter
    start = next(i for i, line in enumerate(after_venv)
                 if line.startswith("python -m pip install --upgrade pip"))
    assert after_venv[start + 1:] == quick + [LINT], (
        f"README Quick start {quick} and then {LINT!r} differ from the commands .ci/run runs "
        f"{after_venv[start + 1:]}")
    assert len(quick) == 2
    assert f"`{LINT}`" in readme           # the README says what else CI runs


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 150, (f"README.md has {len(lines)} lines (at most 150: move the rest into "
                               "docs/)")


def test_shading_terms_figure_adds_up_and_stays_small():
    """The figure of docs/shading-model.md (tools/shading_terms.py, its scenes from
    raytrace.testing.scenes): the renderer's sum panel is its ambient, Lambert and Blinn-Phong
    panels added (the model is linear in its terms), the two-sided panel lights what Lambert
    leaves dark, and the committed PNG is small."""
    from raytrace.framing import scene_from_dict
    from raytrace.pipeline.render import render
    from raytrace.testing.scenes import shading_term_scenes

    by = {label: render(scene_from_dict(d)) for label, _, d in shading_term_scenes(48, 36, 1)}
    assert (np.abs(by["sum"] - (by["ambient"] + by["Lambert"] + by["Blinn-Phong highlight"])).max()
            <= 1e-6)
    dark = (by["ambient"].max(axis=2) > 0) & (by["Lambert"].max(axis=2) == 0)     # teapot, unlit
    assert dark.sum() > 50 and (by["two-sided"].max(axis=2)[dark] > 0).mean() > 0.5   # lit from -l
    # same p: narrower
    assert (by["Phong highlight"] > 0).sum() < (by["Blinn-Phong highlight"] > 0).sum()
    assert (ROOT / "docs" / "shading-terms.png").stat().st_size < 400_000


def _block(text: str, heading: str, lang: str) -> str:
    m = re.search(rf"^## {re.escape(heading)}\n.*?^```{lang}\n(.*?)^```", text, re.S | re.M)
    assert m, f"README.md has no ```{lang} block under ## {heading}"
    return m.group(1)


def test_readme_examples_run(tmp_path, monkeypatch):
    """The README's scene loads and renders (its mesh path is relative to scenes/), and its
    Python example runs and writes the PNG it says."""
    import yaml

    import raytrace
    from raytrace.framing import scene_from_dict

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    scene = scene_from_dict(yaml.safe_load(_block(readme, "A scene", "yaml")), file="README.md",
                            base_dir=ROOT / "scenes")
    image = raytrace.render(scene.with_image(width=32, height=24, samples=1), threads=1)
    assert image.shape == (24, 32, 3) and image.max() > 0.1      # the bunny is lit and in view
    code = _block(readme, "From Python", "python").replace('"scenes/',
                                                           f'"{ROOT.as_posix()}/scenes/')
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    from raytrace.io.images import read_image

    assert read_image(tmp_path / "small.png").shape == (240, 320, 3)


def test_python_api_examples_run(tmp_path, monkeypatch):
    """Every ```python block of docs/python-api.md, in order, in one namespace (later blocks use
    earlier names), with the repository's scene paths made absolute and files written to tmp."""
    page = (ROOT / "docs" / "python-api.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```python\n(.*?)^```", page, re.S | re.M)
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, code in enumerate(blocks):
        code = code.replace('"scenes/', f'"{ROOT.as_posix()}/scenes/')
        exec(compile(code, f"docs/python-api.md block {i + 1}", "exec"), namespace)
    assert (tmp_path / "out.png").is_file() and (tmp_path / "out.exr").is_file()


def test_every_benchmark_report_is_linked_from_a_page():
    """A dated report nobody links to is a figure no reader finds: each is linked from a docs
    page (or the README) other than the reports themselves."""
    reports = sorted((ROOT / "docs" / "benchmarks").glob("*.md"))
    pages = [p for p in PAGES if p.parent != ROOT / "docs" / "benchmarks"]
    linked = {(page.parent / t.partition("#")[0]).resolve() for page in pages for t in links(page)}
    unlinked = [r.name for r in reports if r.resolve() not in linked]
    assert not unlinked, f"reports linked from no page: {', '.join(unlinked)}"
