"""The documentation site (docs/site/, built by scripts/docs.sh) builds with every warning an
error and every cross-reference resolved, has no broken internal link or anchor, and renders in
a headless browser (Debian's chromium): the index, the API page of Simulator and a notebook
page, with their figures."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

from .conftest import ROOT

# a build runs the seven notebooks (minutes) unless their cached outputs match the sources
pytestmark = pytest.mark.slow
BUILD_TIMEOUT = 3600  # s: a guard against a hung build, not a timing test


class _Page(HTMLParser):
    """The ids (anchors) of a page, its links (href, src) and its images."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.ids: set[str] = set()
        self.links: list[tuple[str, str]] = []  # (tag, url)
        self.images: list[str] = []
        self.headings: list[str] = []
        self.title = ""
        self._heading: list[str] | None = None
        self._in_title = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("id", "name") if tag == "a" else ("id",):
            if a.get(key):
                self.ids.add(a[key])
        for key in ("href", "src"):
            if a.get(key) is not None and tag in ("a", "link", "img", "script", "source", "iframe"):
                self.links.append((tag, a[key]))
        if tag == "img" and a.get("src") is not None:
            self.images.append(a["src"])
        if tag in ("h1", "h2"):
            self._heading = []
        self._in_title = tag == "title" and not self.title  # the page's, not an icon's (svg <title>)

    def handle_data(self, data):
        if self._heading is not None:
            self._heading.append(data)
        if self._in_title:
            self.title += data

    def handle_endtag(self, tag):
        if tag == "title":
            self._in_title = False
        if tag in ("h1", "h2") and self._heading is not None:
            self.headings.append(" ".join("".join(self._heading).split()).rstrip("#¶ "))
            self._heading = None


def parse(text: str) -> _Page:
    page = _Page()
    page.feed(text)
    return page


def _local_target(page: Path, url: str) -> tuple[Path, str] | None:
    """(file, fragment) of a relative url on page, or None for an external one."""
    parts = urlsplit(url)
    if parts.scheme or parts.netloc or url.startswith("//"):
        return None
    target = page if not parts.path else (page.parent / unquote(parts.path))
    if target.is_dir():
        target = target / "index.html"
    return target, unquote(parts.fragment)


def broken_links(root: Path) -> list[str]:
    """Every relative href/src of every built page that does not resolve: a missing file, a
    file outside the site, or a #fragment its target page lacks."""
    root = root.resolve()
    pages = {p.resolve(): parse(p.read_text(encoding="utf-8")) for p in root.rglob("*.html")}
    out = []
    for path, page in sorted(pages.items()):
        for tag, url in page.links:
            local = _local_target(path, url)
            if local is None:
                continue
            target, fragment = local
            target = Path(os.path.normpath(target))
            where = f"{path.relative_to(root)}: <{tag}> {url!r}"
            if root not in target.parents:
                out.append(f"{where} points outside the site")
            elif not target.is_file():
                out.append(f"{where}: no file {target.relative_to(root)}")
            elif fragment and target.suffix == ".html" and fragment not in pages[target].ids:
                out.append(f"{where}: {target.relative_to(root)} has no anchor #{fragment}")
    return out


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_nb")
    out = tmp_path_factory.mktemp("docs") / "html"
    started = time.perf_counter()
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "docs.sh"), str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=BUILD_TIMEOUT)
    assert proc.returncode == 0, f"scripts/docs.sh failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    print(f"site built in {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return out


def test_site_builds_with_the_version_and_every_page(site):
    import tomllib

    import wmrgen
    index = parse((site / "index.html").read_text(encoding="utf-8"))
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert wmrgen.__version__ == version, "wmrgen.__version__ and pyproject.toml disagree"
    assert f"wmrgen {version}" in index.title, index.title
    for page in ("getting_started", "model_file", "paper", "reproduction", "benchmarks", "changelog",
                 "api/simulation", "guides/robot", "guides/embedded", "guides/optimal_control", "guides/sweeps",
                 "guides/estimation", *(f"notebooks/{p.stem}" for p in sorted((ROOT / "notebooks").glob("*.ipynb")))):
        assert (site / f"{page}.html").is_file(), f"{page}.html was not built"


def test_the_api_reference_has_every_public_name(site):
    import wmrgen
    ids = set().union(*(parse(p.read_text(encoding="utf-8")).ids for p in (site / "api").glob("*.html")))
    missing = [n for n in wmrgen.__all__
               if f"wmrgen.{n}" not in ids and not any(i.startswith("wmrgen.") and i.endswith(f".{n}") for i in ids)]
    assert not missing, f"not in the API reference: {missing}"
    assert "wmrgen.Simulator.run" in ids and "wmrgen.sweep.Sweep" in ids


def test_no_broken_internal_link(site):
    problems = broken_links(site)
    assert not problems, f"{len(problems)} broken internal links:\n" + "\n".join(problems[:40])


def test_the_link_check_finds_a_broken_link_and_anchor(site, tmp_path):
    copy = tmp_path / "html"
    shutil.copytree(site, copy)
    assert broken_links(copy) == []
    index = copy / "index.html"
    text = index.read_text(encoding="utf-8")
    assert 'href="getting_started.html"' in text
    text = text.replace('href="getting_started.html"', 'href="getting_startd.html"', 1)
    text = text.replace('href="api/index.html"', 'href="api/index.html#no-such-anchor"', 1)
    index.write_text(text, encoding="utf-8")
    problems = broken_links(copy)
    assert any("getting_startd.html" in p and "no file" in p for p in problems), problems
    assert any("#no-such-anchor" in p for p in problems), problems


def _dump_dom(url: str, profile: Path) -> str:
    proc = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}",
                           "--virtual-time-budget=5000", "--dump-dom", url],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0 and "<html" in proc.stdout, f"chromium failed on {url}: {proc.stderr[-2000:]}"
    return proc.stdout


@pytest.mark.browser
@pytest.mark.parametrize("page, heading, text, min_figures, math", [
    ("index.html", "wmrgen", "Getting started", 0, False),
    ("api/simulation.html", "Simulation", "wmrgen.Simulator", 0, False),
    ("notebooks/02_paper_cases.html", "02 — The paper's simulation cases I–III, and the variants that switch",
     "Case III", 1, True),
])
def test_pages_render_in_a_browser(site, tmp_path, page, heading, text, min_figures, math):
    path = site / page
    raw = _dump_dom(path.as_uri(), tmp_path / "profile")
    dom = parse(raw)
    assert heading in dom.headings, f"{page}: headings {dom.headings[:10]}"
    assert text in raw, f"{page}: {text!r} is not in the rendered page"
    if math:  # typeset by the MathJax the site carries (no network)
        assert "mjx-container" in raw, f"{page}: its math was not typeset"
    figures = [s for s in dom.images if _local_target(path, s) is not None]
    assert len(figures) >= min_figures, f"{page}: {len(figures)} figures"
    for src in figures:
        target, _ = _local_target(path, src)
        assert target.is_file() and target.stat().st_size > 0, f"{page}: figure {src} is missing or empty"
