"""The lecture slides: both decks build offline, every asset is local, and a real browser renders them.

The build runs once per module (``python -m slides.build`` in a subprocess,
as a lecturer would run it). The browser checks use Debian's ``chromium``
headless and skip, with the reason, where it is not installed
(``apt-get install chromium``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DECKS = sorted((ROOT / "slides" / "decks").glob("*.md"))
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install chromium)")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("slides")
    proc = subprocess.run(
        [sys.executable, "-m", "slides.build", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, f"slides.build failed:\n{proc.stdout}\n{proc.stderr}"
    manifest = json.loads((out / "build.json").read_text())
    return out, manifest


def _source_slides(deck: Path) -> int:
    """Slides in a source: chunks between '---' lines (outside code blocks) that hold text."""
    n, chunk, in_code, started = 0, [], False, False
    for ln in deck.read_text().splitlines() + ["---"]:
        if ln.startswith("```"):
            in_code = not in_code
        if ln == "---" and not in_code:
            if started and any(x.strip() for x in chunk):
                n += 1
            chunk, started = [], True
        else:
            chunk.append(ln)
    return n


class _Refs(HTMLParser):
    """Every URL an HTML page refers to, and its sections."""

    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.sections: list[dict[str, str | None]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        for key in ("src", "href", "data", "poster", "srcset", "action"):
            if a.get(key):
                self.refs.append(a[key])
        if a.get("style"):
            self.refs += re.findall(r"url\(\s*['\"]?([^'\")]+)", a["style"])
        if tag == "section":
            self.sections.append(a)


def test_decks_exist() -> None:
    names = [d.stem for d in DECKS]
    assert "00-introduction" in names and "01-basic-filter" in names and "02-tree-maps" in names
    assert "03-data-association" in names
    assert "04-landmark-detection" in names


def test_build_has_every_slide(built: tuple[Path, dict]) -> None:
    out, manifest = built
    assert {d["name"] for d in manifest["decks"]} == {d.stem for d in DECKS}
    for deck in DECKS:
        page = out / f"{deck.stem}.html"
        assert page.is_file()
        p = _Refs()
        p.feed(page.read_text(encoding="utf-8"))
        n = _source_slides(deck)
        assert n >= 10, f"{deck.name} has only {n} slides"
        assert len(p.sections) == n, f"{page.name}: {len(p.sections)} sections for {n} slides in the source"
        assert [s["data-n"] for s in p.sections] == [str(i) for i in range(1, n + 1)]
        entry = next(d for d in manifest["decks"] if d["name"] == deck.stem)
        assert entry["slides"] == n and all(entry["titles"]), "every slide has a title"
        html = page.read_text(encoding="utf-8")
        assert html.count('<svg class="math') > 10, "equations are typeset to inline SVG"
        assert "$$" not in html, "an unrendered display equation"


def test_every_asset_is_local(built: tuple[Path, dict]) -> None:
    out, _ = built
    web = re.compile(r"\b(?:https?|ftp)://|(?:src|href)=\"//", re.I)
    for f in sorted(out.rglob("*")):
        if f.suffix in (".html", ".css", ".js", ".json"):
            text = f.read_text(encoding="utf-8")
            m = web.search(text)
            assert m is None, f"{f.relative_to(out)} refers to the network: ...{text[max(0, m.start() - 60):m.end() + 60]}..."
    css = (out / "assets" / "slides.css").read_text(encoding="utf-8")
    for ref in re.findall(r"url\(\s*['\"]?([^'\")]+)", css):
        assert (out / "assets" / ref).is_file(), f"slides.css: missing {ref}"
    for page in sorted(out.glob("*.html")):
        p = _Refs()
        p.feed(page.read_text(encoding="utf-8"))
        assert p.refs, f"{page.name} refers to nothing"
        for ref in p.refs:
            path = ref.split("#")[0].split("?")[0]
            if not path:
                continue
            assert ":" not in path and not path.startswith("/"), f"{page.name}: not a relative local path: {ref}"
            assert (out / path).is_file(), f"{page.name}: missing asset {ref}"


def test_figures_are_images(built: tuple[Path, dict]) -> None:
    from PIL import Image

    out, manifest = built
    assert manifest["figures"], "no figure was made"
    for name in manifest["figures"]:
        with Image.open(out / "figures" / f"{name}.png") as im:
            assert im.width >= 600 and im.height >= 300, f"{name}: {im.size}"
            a = np.asarray(im.convert("L"), dtype=float)
            assert a.std() > 5, f"figure {name} looks blank"


def _chromium(*args: str, tmp: Path) -> subprocess.CompletedProcess:
    profile = tmp / f"profile-{len(list(tmp.glob('profile-*')))}"
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--hide-scrollbars", f"--user-data-dir={profile}", "--window-size=1280,720", *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@needs_chromium
@pytest.mark.parametrize("deck", [d.stem for d in DECKS])
def test_browser_loads_deck(built: tuple[Path, dict], deck: str, tmp_path: Path) -> None:
    out, manifest = built
    n = next(d["slides"] for d in manifest["decks"] if d["name"] == deck)
    url = (out / f"{deck}.html").as_uri() + "#2"  # the address selects the slide
    proc = _chromium("--virtual-time-budget=15000", "--dump-dom", url, tmp=tmp_path)
    m = re.search(r"<body([^>]*)>", proc.stdout)
    assert m, f"chromium printed no DOM (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', m.group(1)))
    assert attrs.get("data-ready") == "1", f"the page's script did not finish: {attrs}"
    assert attrs.get("data-slides") == str(n)
    assert attrs.get("data-current") == "2"
    assert attrs.get("data-images") == "ok", f"images that did not load: {attrs.get('data-images')}"
    assert attrs.get("data-overflow") == "", f"slides whose content overflows: {attrs.get('data-overflow')}"
    assert attrs.get("data-small-figures") == "", f"figures squeezed too small: {attrs.get('data-small-figures')}"
    assert int(attrs.get("data-math", "0")) > 10


@needs_chromium
@pytest.mark.parametrize("deck", [d.stem for d in DECKS])
def test_browser_screenshot(built: tuple[Path, dict], deck: str, tmp_path: Path) -> None:
    from PIL import Image

    out, _ = built
    page = out / f"{deck}.html"
    # The title slide, and the first slide that shows a figure.
    html = page.read_text(encoding="utf-8")
    fig_slide = next(int(s) for s, body in re.findall(r'data-n="(\d+)">(.*?)</section>', html, re.S) if "<img" in body)
    for k in (1, fig_slide):
        shot = tmp_path / f"{deck}-{k}.png"
        proc = _chromium("--virtual-time-budget=10000", f"--screenshot={shot}", f"{page.as_uri()}#{k}", tmp=tmp_path)
        assert shot.is_file(), f"no screenshot (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
        with Image.open(shot) as im:
            assert im.size == (1280, 720)
            rgb = np.asarray(im.convert("RGB"), dtype=float)
        assert rgb.std() > 10, f"slide {k} of {deck} looks blank"
        colours = len(np.unique(rgb.reshape(-1, 3)[::7].astype(np.uint8), axis=0))
        assert colours > 30, f"slide {k} of {deck} has only {colours} colours"
