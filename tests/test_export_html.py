"""The offline HTML export of a lesson: math pre-rendered, the animation's own player, no network.

The browser test reuses tests/test_slides.py's headless Chromium (it skips
where Chromium is not installed) on lesson 1's page with an animation in
its output, and checks what a reader sees: every equation drawn, the
player's buttons drawn and its script run.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.animation import Frame, animate_run, player_html
from sim.course.export import export_html, notebook_html, prerender_math
from sim.synthetic import SyntheticWorld, simulate
from test_slides import _chromium, needs_chromium

ROOT = Path(__file__).resolve().parents[1]
LESSON1 = ROOT / "lessons" / "lesson1_basic_filter.py"
WEB = re.compile(r"\b(?:https?|ftp)://|(?:src|href)=\"//", re.I)


def test_prerender_math_typesets_math_and_leaves_code():
    text, failed = prerender_math("Weights $w_i$ sum to one:\n$$ \\sum_i w_i = 1 $$\nbut `a $b$ c` and\n```\nx = '$y$'\n```\ncosts \\$5.")
    assert failed == []
    assert text.count('<svg class="math"') == 1 and text.count('<svg class="math display"') == 1
    assert "`a $b$ c`" in text and "x = '$y$'" in text and "\\$5" in text
    text, failed = prerender_math("bad $\\begin{array}x\\end{array}$ here")
    assert failed == ["\\begin{array}x\\end{array}"] and '<code class="tex">' in text


def test_player_is_self_contained():
    from PIL import Image
    from io import BytesIO

    pngs = []
    for v in (0, 128, 255):
        buf = BytesIO()
        Image.new("RGB", (8, 6), (v, v, v)).save(buf, format="PNG")
        pngs.append(buf.getvalue())
    page = player_html(pngs, 50, (8, 6))
    assert WEB.search(page) is None and "<link" not in page and "fa-" not in page
    assert page.count("data:image/png;base64,") == 3  # each frame once
    assert page.count("<button") == 5 and page.count("<svg") >= 5  # the icons are inline SVG
    assert player_html(pngs, 50, (8, 6)) == page  # deterministic: the same frames, the same page (and id)
    with pytest.raises(ValueError, match="at least one"):
        player_html([], 50, (8, 6))


def _lesson_with_animation():
    """Lesson 1's cells, with an animation (on a small synthetic run) as the output of its animation cell."""
    import jupytext
    import nbformat

    nb = jupytext.read(LESSON1)
    log = simulate(SyntheticWorld(n_landmarks=8, n_steps=30), rng=2)
    rng = np.random.default_rng(0)
    frames = [Frame(k, log.truth[k] + rng.normal(0, 0.05, (20, 3)), None, log.landmark_xy, None, log.truth[k])
              for k in range(0, 30, 10)]
    cell = next(c for c in nb.cells if c.cell_type == "code" and "animate_run(log, frames" in c.source)
    cell.outputs = [nbformat.v4.new_output("display_data", data={"text/html": animate_run(log, frames, dpi=40)})]
    return nb


@pytest.mark.slow
def test_exported_lesson_refers_to_no_network():
    page, failed = notebook_html(_lesson_with_animation(), "lesson 1")
    assert failed == []
    m = WEB.search(page)
    assert m is None, f"the page refers to the network: ...{page[max(0, m.start() - 80):m.end() + 80]}..."
    assert page.count('class="math') > 50 and "$$" not in page
    assert "<script" in page and page.count('class="fs-anim"') == 1


def test_export_command_refuses_and_replaces(tmp_path, capsys):
    import nbformat

    from sim.course.export import main

    nb = tmp_path / "small.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("$x$")]), nb)
    path, _ = export_html(nb, tmp_path / "page")
    assert path == tmp_path / "page.html" and "<svg" in path.read_text()
    (tmp_path / "other.html").write_text("not a page")
    (tmp_path / "broken.ipynb").write_text("{ not json")
    for args, message in (([str(nb), "--out", str(path)], "exists; pass --force"),
                          ([str(nb), "--out", str(tmp_path / "other.html"), "--force"], "is not an HTML page"),
                          ([str(tmp_path / "broken.ipynb"), "--out", str(tmp_path / "b.html")], "not a readable notebook"),
                          ([str(tmp_path / "missing.ipynb"), "--out", str(tmp_path / "c.html")], "no notebook at")):
        assert main(args) == 1
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
    assert not (tmp_path / "b.html").exists()
    assert main([str(nb), "--out", str(path), "--force"]) == 0 and f"wrote {path}" in capsys.readouterr().out


@pytest.mark.slow
def test_export_runs_as_the_fastslam_command_and_as_a_module(tmp_path):
    import nbformat

    nb = tmp_path / "small.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("$$ x^2 $$")]), nb)
    for i, cmd in enumerate(([sys.executable, "-m", "solutions.cli", "export-html"], [sys.executable, "-m", "sim.course.export"])):
        out = tmp_path / f"p{i}.html"
        proc = subprocess.run([*cmd, str(nb), "--out", str(out)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0 and "wrote" in proc.stdout and 'class="math display"' in out.read_text(), proc.stderr
    proc = subprocess.run([sys.executable, "-m", "solutions.cli", "export-html", str(tmp_path / "none.ipynb"), "--out",
                           str(tmp_path / "q.html")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr.startswith("fastslam export-html: ") and "Traceback" not in proc.stderr


#: Appended to the exported page by the browser test only: what the reader sees, as attributes of <body>.
_PROBE = """<script>
window.addEventListener("load", function () {
  var math = document.querySelectorAll("svg.math"), drawn = 0;
  math.forEach(function (s) { var r = s.getBoundingClientRect(); if (r.width > 2 && r.height > 2) drawn++; });
  var icons = 0;
  document.querySelectorAll(".fs-anim button svg").forEach(function (s) { if (s.getBoundingClientRect().width >= 10) icons++; });
  var player = document.querySelector(".fs-anim");
  document.body.setAttribute("data-math", math.length + "/" + drawn);
  document.body.setAttribute("data-icons", String(icons));
  document.body.setAttribute("data-player", player ? (player.getAttribute("data-ready") || "no") : "none");
  var img = player ? player.querySelector("img") : null;
  document.body.setAttribute("data-frame", img && img.complete && img.naturalWidth > 0 ? "ok" : "broken");
});
</script>"""


@pytest.mark.slow
@needs_chromium
def test_browser_renders_exported_lesson(tmp_path):
    page, _ = notebook_html(_lesson_with_animation(), "lesson 1")
    path = tmp_path / "lesson1.html"
    path.write_text(page.replace("</body>", _PROBE + "</body>"), encoding="utf-8")
    proc = _chromium("--virtual-time-budget=10000", "--dump-dom", path.as_uri(), tmp=tmp_path)
    m = re.search(r"<body([^>]*)>", proc.stdout)
    assert m, f"chromium printed no DOM (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', m.group(1)))
    total, drawn = (int(x) for x in attrs["data-math"].split("/"))
    assert total > 50 and drawn == total, f"equations drawn: {attrs['data-math']}"
    assert attrs["data-player"] == "1" and attrs["data-icons"] == "5" and attrs["data-frame"] == "ok", attrs
