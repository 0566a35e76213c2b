"""The documentation site builds without warnings and has no broken links.

Builds the site of mkdocs.yml with ``mkdocs build --strict`` into a temporary
folder (what ``make docs`` does into site/), then follows every relative link
and resource reference (``href``, ``src``) of every built HTML page (the
site-root links of 404.html too): the file must exist and, for ``page.html#anchor`` or ``#anchor``, the anchor must be an
``id`` (or ``name``) on that page. Skipped when MkDocs or mkdocstrings is not
installed (``pip install -e '.[docs]'``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: pages the site must have; every other docs/*.md must be built too (mkdocs.yml warns on pages left out of nav)
NAV_PAGES = ["index", "method", "problem", "scripting", "tutorial", "metrics", "bench", "export", "viewer", "cli",
             "reproduction"]
API_MODULES = ["stsopt", "problem", "model", "manifold", "nlp", "solver", "analysis", "report", "bench", "export",
               "sim", "view", "errors"]


class _Links(HTMLParser):
    """Collects link targets and anchor ids of one HTML page."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        for key in ("id", "name") if tag == "a" else ("id",):
            if attrs.get(key):
                self.ids.add(attrs[key])
        for key in ("href", "src"):
            if attrs.get(key):
                self.links.append(attrs[key])


def _parse(path: Path) -> _Links:
    parser = _Links()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    pytest.importorskip("mkdocs", reason="MkDocs is not installed: pip install -e '.[docs]'")
    pytest.importorskip("mkdocstrings", reason="mkdocstrings is not installed: pip install -e '.[docs]'")
    pytest.importorskip("mkdocstrings_handlers.python",
                        reason="mkdocstrings-python is not installed: pip install -e '.[docs]'")
    out = tmp_path_factory.mktemp("site")
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                             str(ROOT / "mkdocs.yml"), "--site-dir", str(out)],
                            cwd=ROOT, capture_output=True, text=True, timeout=300,
                            env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    return out, result


def test_site_builds_strict_without_warnings(site):
    out, result = site
    log = result.stdout + result.stderr
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{log}"
    warnings = [line for line in log.splitlines() if "WARNING" in line or "ERROR" in line]
    assert not warnings, "\n".join(warnings)
    for page in sorted(set(NAV_PAGES) | {p.stem for p in (ROOT / "docs").glob("*.md")}):
        assert (out / f"{page}.html").exists(), f"docs/{page}.md is not in the built site"
    for module in API_MODULES:
        assert (out / "api" / f"{module}.html").exists(), f"no API reference page for {module}"


def test_api_reference_is_generated_from_the_docstrings(site):
    out, result = site
    assert result.returncode == 0
    text = (out / "api" / "solver.html").read_text(encoding="utf-8")
    assert "solve_problem" in text and "Build and solve" in text  # the docstring of stsopt.solver.solve.solve_problem
    text = (out / "api" / "manifold.html").read_text(encoding="utf-8")
    assert "s_of_force" in text and "clamped to [0, 1]" in text


def test_every_relative_link_resolves(site):
    out, result = site
    assert result.returncode == 0
    pages = {p: _parse(p) for p in sorted(out.rglob("*.html"))}
    assert len(pages) >= len(NAV_PAGES) + len(API_MODULES)
    broken = []
    for page, parsed in pages.items():
        for link in parsed.links:
            parts = urlsplit(link)
            if parts.scheme or parts.netloc or link.startswith(("mailto:", "javascript:", "data:")):
                continue  # external: not checked (no network)
            if parts.path.startswith("/"):  # 404.html links from the site root (no site_url set)
                target = (out / unquote(parts.path).lstrip("/")).resolve()
            elif parts.path:
                target = (page.parent / unquote(parts.path)).resolve()
            else:
                target = page.resolve()
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                broken.append((page.relative_to(out), link, "no such file"))
                continue
            if parts.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if unquote(parts.fragment) not in ids:
                    broken.append((page.relative_to(out), link, "no such anchor"))
    assert not broken, "broken links:\n" + "\n".join(f"{p}: {link} ({why})" for p, link, why in broken)


def _theme_files() -> set[str]:
    """Every file of the site's theme, relative to its folders (what a docs/ file of the same path replaces)."""
    import yaml
    from mkdocs.theme import Theme

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    theme = Theme(name=config["theme"]["name"])
    return {p.relative_to(folder).as_posix() for folder in map(Path, theme.dirs) for p in folder.rglob("*")
            if p.is_file()}


def test_no_docs_file_replaces_a_theme_file(site):
    """A docs/ file with a theme file's path replaces it in the site (docs/img/grid.png did: the
    success-grid figure became the background tiled behind every page of the mkdocs theme)."""
    pytest.importorskip("mkdocs")
    clashes = sorted({p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*") if p.is_file()}
                     & _theme_files())
    assert not clashes, f"docs/ files that replace files of the theme: {clashes}"


def figure_pixels(png: bytes) -> int:
    """Pixels of the simulation figures' success green (#43a047; the theme has no such green, and its grey
    text shares the figures' failure grey): 97224 of 960000 in the page with the tiled figure, 0 without."""
    import io

    import numpy as np
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    green = (np.abs(image - [0x43, 0xA0, 0x47]).max(axis=2) < 12)
    return int(green.sum())


def test_the_built_site_in_a_browser(site):
    """Headless Chromium (as the viewer's browser test) opens the built home page: it has the theme's
    search box and no image behind the text (the page has no figure, so none of the grid figure's
    colours may show). STSOPT_SITE_SHOTS=DIR keeps the screenshot."""
    from cdp import Browser, find_browser

    browser_path = find_browser()
    if browser_path is None:
        pytest.skip("no Chromium found (chromium, chromium-browser, google-chrome): install Debian's chromium")
    out, result = site
    assert result.returncode == 0
    browser = Browser(browser_path, 1400, 900)
    try:
        browser.open((out / "index.html").as_uri())
        backgrounds = browser.evaluate("[...document.querySelectorAll('*')].map(e => getComputedStyle(e)"
                                       ".backgroundImage).filter(b => b.includes('.png') || b.includes('.jpg'))")
        assert backgrounds == [], backgrounds
        assert browser.evaluate("document.querySelector('input[type=search], .md-search__input') !== null")
        assert "stsopt documentation" in (browser.evaluate("document.body.innerText") or "")
        png = browser.screenshot()
    finally:
        browser.close()
    if os.environ.get("STSOPT_SITE_SHOTS"):
        Path(os.environ["STSOPT_SITE_SHOTS"]).mkdir(parents=True, exist_ok=True)
        (Path(os.environ["STSOPT_SITE_SHOTS"]) / "site_index.png").write_bytes(png)
    assert figure_pixels(png) < 200, figure_pixels(png)
