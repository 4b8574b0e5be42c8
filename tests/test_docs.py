"""The documentation site builds with warnings as errors, and its links and figures resolve.

One quick build (``UAVUGV_DOCS_QUICK=1``: the notebooks' small budgets, a short GIF, a
shortened paper run unless ``runs/demo`` holds one) into a temporary folder, then the HTML
is parsed: every relative ``<img src>``, ``<a href>``, stylesheet and script resolves to a
file, every ``#fragment`` to an element of the target page, every image decodes, and the
pages that must show figures (the env page, the paper page, the tutorials' plots) do.
"""

from __future__ import annotations

import ast
import os
import struct
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

# page -> the least number of images it must show (the tutorials: one per plot cell)
FIGURES = {
    "index.html": 1,
    "envs/uavugv.html": 2,
    "paper.html": 3,
    "benchmarks/learning.html": 2,
    "tutorials/01_quickstart.html": 2,
    "tutorials/02_paper_reproduction.html": 2,
    "tutorials/03_identityless.html": 1,
    "tutorials/04_learning.html": 1,
}
ENV_SECTIONS = (
    "agents",
    "action-space",
    "observation-space",
    "rewards",
    "starting-state",
    "episode-end",
    "arguments",
    "version-history",
)


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids: set[str] = set()
        self.refs: list[tuple[str, str]] = []  # (tag, url)
        self.images: list[str] = []
        self.tables = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("id", "name"):
            if a.get(key):
                self.ids.add(a[key])
        if tag == "img" and a.get("src"):
            self.images.append(a["src"])
            self.refs.append((tag, a["src"]))
        elif tag in ("a", "link") and a.get("href"):
            self.refs.append((tag, a["href"]))
        elif tag == "script" and a.get("src"):
            self.refs.append((tag, a["src"]))
        elif tag == "table":
            self.tables += 1


def parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG, GIF, JPEG or SVG file; raises ValueError otherwise."""
    data = path.read_bytes()
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return struct.unpack(">II", data[16:24])
    if data[:6] in (b"GIF87a", b"GIF89a"):
        return struct.unpack("<HH", data[6:10])
    if data[:2] == b"\xff\xd8":
        from PIL import Image

        with Image.open(path) as im:
            return im.size
    if b"<svg" in data[:2000]:
        return (1, 1)
    raise ValueError(f"{path} is not a PNG, GIF, JPEG or SVG image")


def check_site(html: Path) -> tuple[dict[str, _Page], list[str]]:
    """Parse every page; return the pages and the list of broken references."""
    pages = {p.relative_to(html).as_posix(): parse(p) for p in sorted(html.rglob("*.html"))}
    broken = []
    for name, page in pages.items():
        here = (html / name).parent
        for tag, url in page.refs:
            parts = urlsplit(url)
            if parts.scheme or parts.netloc or url.startswith(("mailto:", "javascript:")):
                continue  # external
            if parts.path:
                target = (here / unquote(parts.path)).resolve()
                if target.is_dir():
                    target = target / "index.html"
                if not target.is_file():
                    broken.append(f"{name}: <{tag}> {url} -> missing {target}")
                    continue
            else:
                target = (html / name).resolve()
            if parts.fragment and target.suffix == ".html" and tag == "a":
                key = target.relative_to(html.resolve()).as_posix()
                if unquote(parts.fragment) not in pages[key].ids:
                    broken.append(f"{name}: <a> {url} -> no id {parts.fragment!r} in {key}")
            if tag == "img":
                try:
                    w, h = image_size(target)
                except ValueError as exc:
                    broken.append(f"{name}: <img> {url}: {exc}")
                    continue
                if w <= 0 or h <= 0:
                    broken.append(f"{name}: <img> {url} has size {w}x{h}")
    return pages, broken


def exported(source: Path) -> list[str]:
    """The ``__all__`` of a module's source, read without importing it (torch is slow)."""
    for node in ast.parse(source.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return list(ast.literal_eval(node.value))
    raise AssertionError(f"{source} has no __all__")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("sphinx")
    pytest.importorskip("furo")
    pytest.importorskip("myst_nb")
    out = tmp_path_factory.mktemp("docs") / "html"
    env = dict(os.environ, UAVUGV_DOCS_QUICK="1", SDL_VIDEODRIVER="dummy")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    # -j 2: the notebooks execute two at a time (pytest itself uses one core)
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-j", "2", "-b", "html"]
    cmd += ["-d", str(out.parent / "doctrees"), str(DOCS), str(out)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, (
        f"sphinx-build failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    )
    return out


@pytest.fixture(scope="module")
def checked(site):
    return check_site(site)


@pytest.mark.slow
def test_every_link_and_image_resolves(checked):
    pages, broken = checked
    assert "index.html" in pages and len(pages) >= 20
    assert not broken, "\n".join(broken)


@pytest.mark.slow
def test_pages_show_their_figures(checked):
    pages, _ = checked
    for name, least in FIGURES.items():
        images = [src for src in pages[name].images if not src.startswith("data:")]
        assert len(images) >= least, f"{name} shows {len(images)} images, expected >= {least}"
    # the tutorials' figures are the notebooks' executed outputs, not files of the repo
    for name in FIGURES:
        if name.startswith("tutorials/"):
            assert any("_images/" in s for s in pages[name].images), name


@pytest.mark.slow
def test_env_page_is_the_docstring_specification(site, checked):
    pages, _ = checked
    env = pages["envs/uavugv.html"]
    missing = [s for s in ENV_SECTIONS if s not in env.ids]
    assert not missing, f"env page lacks the sections {missing}"
    assert env.tables >= 3  # action table, observation table per mode, summary table
    text = (site / "envs/uavugv.html").read_text(encoding="utf-8")
    assert "r = w_a" in text and "gym.make" in text
    assert any(src.endswith(".gif") for src in env.images)


@pytest.mark.slow
def test_api_reference_documents_every_exported_name(site):
    missing = []
    for pkg in ("sim", "control", "localization", "envs", "policies", "rl"):
        ids = parse(site / "api" / f"{pkg}.html").ids
        source = ROOT / "uavugv_env" / pkg / "__init__.py"
        if not source.exists():
            source = source.parent.with_suffix(".py")
        missing += [
            f"uavugv_env.{pkg}.{n}" for n in exported(source) if f"uavugv_env.{pkg}.{n}" not in ids
        ]
    assert not missing, f"not in the API reference: {missing}"


@pytest.mark.slow
def test_paper_page_has_the_criteria_table(site):
    text = (site / "paper.html").read_text(encoding="utf-8")
    for criterion in ("centroid_under_3px_within_20s", "ids_right_by_t0"):
        assert criterion in text
    assert "PASS" in text


def test_checker_finds_a_broken_link_and_a_bad_image(tmp_path):
    (tmp_path / "_images").mkdir()
    png = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + struct.pack(">II", 4, 3) + b"\x00" * 8
    (tmp_path / "_images" / "ok.png").write_bytes(png)
    (tmp_path / "_images" / "bad.png").write_bytes(b"not an image")
    (tmp_path / "index.html").write_text(
        '<html><body><h2 id="top">t</h2><a href="#top">self</a>'
        '<a href="other.html#nowhere">frag</a><a href="gone.html">gone</a>'
        '<a href="https://example.org/x">ext</a><img src="_images/ok.png">'
        '<img src="_images/bad.png"><img src="_images/none.png"></body></html>'
    )
    (tmp_path / "other.html").write_text('<html><body><p id="here">x</p></body></html>')
    pages, broken = check_site(tmp_path)
    assert set(pages) == {"index.html", "other.html"}
    assert len(broken) == 4, broken
    joined = "\n".join(broken)
    assert "gone.html" in joined and "nowhere" in joined and "bad.png" in joined
    assert "none.png" in joined and "ok.png" not in joined and "example.org" not in joined
