"""The feedback page teaches (issue 19): tests by name, a summary per task, failures highlighted, the student's figures, math typeset.

Two levels. The fast tests render a page from a small hand-made graded
notebook (:func:`autograder.feedback.feedback_page`, no grading). The slow
ones grade two lesson 1 submissions (one with a task left undone, both with
figures in the notebook they hand in) in a copy of the built course tree, run
``fastslam-course feedback`` and look at the pages, also in a real browser
(Debian's ``chromium`` headless; skipped, with the reason, where it is not
installed): nothing wider than the window, every image decoded, every
equation drawn, the failures shown in red.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import re
import shutil
import subprocess
import time
from html.parser import HTMLParser
from pathlib import Path

import nbformat
import numpy as np
import pytest

from _course_fixtures import course_copy, run_cli
from autograder.feedback import Grade, feedback_page, math_html, submitted_figures
from autograder.sanitise import page_problems
from sim.course.mathsvg import latex_to_svg

LESSON, NOTEBOOK = "lesson1", "lesson1_basic_filter"
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install chromium)")
LONG = ("f_edge: at x = 1e308 your f returned inf; " + "the value must stay finite for every input in [-1e308, 1e308] " * 4
        + "/a/very/long/path/without/any/space/" * 6).strip()


def _png(title: str = "my figure") -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 2.5))
    ax.plot([0, 1, 2], [0, 1, 0])
    ax.set_title(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _svg() -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 2.5))
    ax.plot([0, 1, 2], [1, 0, 1])
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    return buf.getvalue()


class _Page(HTMLParser):
    """Elements of a page with their attributes and the text inside each element with an id or a class."""

    def __init__(self, page: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self.feed(page)
        self.close()

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, {k: v or "" for k, v in attrs}))

    def handle_data(self, data):
        self.text.append(data)

    def with_class(self, tag: str, cls: str) -> list[dict]:
        return [a for t, a in self.tags if t == tag and cls in a.get("class", "").split()]


class _Prose(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.depth, self.text = 0, []

    def handle_starttag(self, tag, attrs):
        self.depth += tag in ("code", "pre", "style", "title")

    def handle_endtag(self, tag):
        self.depth -= tag in ("code", "pre", "style", "title")

    def handle_data(self, data):
        if not self.depth:
            self.text.append(data)


def _prose(fragment: str) -> str:
    """The text of a page outside code, style and titles (an equation's title is its TeX)."""
    p = _Prose()
    p.feed(fragment)
    p.close()
    return "".join(p.text)


def _refs(page: str) -> list[str]:
    """Every URL the page would load (not links it shows)."""
    p = _Page(page)
    out = [a[k] for t, a in p.tags for k in ("src", "srcset", "poster", "data", "background") if a.get(k)]
    out += [a["href"] for t, a in p.tags if t == "link" and a.get("href")]
    out += re.findall(r"url\(\s*['\"]?([^'\")]+)", page) + re.findall(r"@import\s+['\"]?([^'\";]+)", page)
    return out


# ------------------------------------------------------------ a small notebook
def _cell(kind: str, source: str, gid: str | None = None, **meta):
    c = nbformat.v4.new_code_cell(source) if kind == "code" else nbformat.v4.new_markdown_cell(source)
    if gid is not None:
        c.metadata["nbgrader"] = {"grade_id": gid, **meta}
        c["id"] = gid
    return c


def _release():
    return nbformat.v4.new_notebook(cells=[
        _cell("markdown", "# Lesson 9\n\nThe update $\\mu' = \\mu + K \\nu$ and\n\n$$ S = H \\Sigma H^T + Q $$\n\n"
                          "Call `f($x$)`; it costs \\$5."),
        _cell("code", "import numpy as np", "setup", locked=True, grade=False, solution=False),
        _cell("code", "def f(x):\n    raise NotImplementedError()", "f", grade=False, solution=True),
        _cell("code", "checks.run(check_f, f)", "selfcheck_01", locked=True, grade=False, solution=False),
        _cell("code", "fig, ax = new_figure()\nax.plot(f(np.arange(3)))\nplt.show()"),
        _cell("code", "# Graded: f on random `x` (1 point).", "f_values", grade=True, solution=False, locked=True, points=1),
        _cell("code", "# Graded: f at the edges (2 points).", "f_edge", grade=True, solution=False, locked=True, points=2),
        _cell("code", "# Graded: g on random inputs (1 point).", "g_values", grade=True, solution=False, locked=True, points=1),
        _cell("markdown", "**Q1.** Why?"),
        _cell("markdown", "YOUR ANSWER HERE", "q1", grade=True, solution=True, points=1),
        _cell("markdown", "YOUR ANSWER HERE", "q2", grade=True, solution=True, points=1),
    ])


def _graded(release):
    """The notebook as the engine returns it: the student's code, the tests' verdicts, one test cell deleted."""
    nb = nbformat.from_dict(json.loads(json.dumps(release)))
    cells = {c.get("id"): c for c in nb.cells}
    cells["f"].source = "def f(x):\n    return np.exp(x)"
    cells["selfcheck_01"].outputs = [nbformat.v4.new_output("stream", text="[grading] self-checks are not run while grading\n")]
    cells["f_values"].outputs = [nbformat.v4.new_output("stream", text="passed\n")]
    cells["f_edge"].outputs = [nbformat.v4.new_output("error", ename="CheckFailed", evalue=LONG, traceback=[f"CheckFailed: {LONG}"])]
    nb.cells.remove(cells["g_values"])
    cells["q1"].source = "<div><p>Because $x^2 &gt; 0$, see <a href=\"https://example.org\">this</a>.</p></div>"
    mine = nbformat.v4.new_markdown_cell("<div><p>My note: $$\\sqrt{2}$$ and $\\href{javascript:alert(1)}{x}$</p></div>")
    nb.cells.insert(5, mine)
    note = nbformat.v4.new_markdown_cell("**Notes from grading this notebook:**\n\n- 1 test cell(s) were deleted and score zero: g_values")
    note["id"] = "grading-notes"
    nb.cells.insert(0, note)
    return nb


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A rendered page of the small notebook, and what went into it."""
    release = _release()
    nb = _graded(release)
    submitted = nbformat.from_dict(json.loads(json.dumps(release)))
    demo = submitted.cells[4]
    demo.outputs = [nbformat.v4.new_output("display_data", data={"image/png": _png(), "text/plain": "<Figure>"}),
                    nbformat.v4.new_output("display_data", data={"image/svg+xml": _svg()}),
                    nbformat.v4.new_output("display_data", data={"image/png": "not base64 at all!"}),
                    nbformat.v4.new_output("display_data", data={"image/png": base64.b64encode(b"GIF89a fake").decode()})]
    submitted.cells[3].outputs = [nbformat.v4.new_output("execute_result", data={"text/plain": "True"}, execution_count=1)]
    path = tmp_path_factory.mktemp("small") / "submitted.ipynb"
    nbformat.write(submitted, path)
    figures = submitted_figures(path)
    grades = {"f_values": Grade(1, 1), "f_edge": Grade(0, 2), "g_values": Grade(0, 1), "q1": Grade(0, 1, waiting=True),
              "q2": Grade(0, 1)}
    tasks = {"f": ["f_values", "f_edge"], "g": ["g_values"]}
    page = feedback_page(nb, title="lesson9: Small", student="alice", grades=grades, tasks=tasks, release=release, figures=figures)
    return page, figures


@pytest.mark.fast
def test_the_summary_has_a_row_per_task_with_points_and_the_failed_tests_messages(small):
    page, _ = small
    summary = page[page.index('<table class="summary">'):page.index("</table>", page.index('<table class="summary">'))]
    rows = re.findall(r'<tr class="(\w+)">(.*?)</tr>', summary)
    assert [(cls, re.search(r"<code>(\w+)</code>", r).group(1) if "<code>" in r else "written") for cls, r in rows] == [
        ("fail", "f"), ("fail", "g"), ("wait", "written")]
    assert "1 / 3" in rows[0][1] and "0 / 1" in rows[1][1] and "&ndash; / 2" in rows[2][1]
    assert re.findall(r'<li><a href="#test-(\w+)">', rows[0][1]) == ["f_edge"]  # only the failed test, with its message
    assert "the value must stay finite" in rows[0][1]
    assert "the test cell is missing from your notebook" in rows[1][1]
    assert "1 not answered, 1 still to be graded by hand" in rows[2][1]
    assert "Score <strong>1 / 6</strong>" in page


@pytest.mark.fast
def test_the_index_names_every_test_its_task_and_what_it_checks(small):
    page, _ = small
    index = page[page.index('<table class="index">'):]
    index = index[:index.index("</table>")]
    names = re.findall(r'href="#test-(\w+)"><code>(\w+)</code>', index)
    assert [n for _, n in names] == ["f_values", "f_edge", "g_values"]  # the release's order, the deleted one too
    assert "f on random <code>x</code>" in index and "(1 point)" not in index and "Graded:" not in index
    assert "Test cell" not in page
    for gid in ("f_values", "f_edge", "g_values"):
        assert page.count(f'href="#test-{gid}"') >= 1
    assert 'id="test-f_values"' in page and 'id="test-f_edge"' in page  # the links lead to the test cells


@pytest.mark.fast
def test_failures_are_highlighted_and_their_message_is_wrapped_whole(small):
    page, _ = small
    p = _Page(page)
    failed = [a["id"] for a in p.with_class("section", "fail")]
    passed = [a["id"] for a in p.with_class("section", "pass")]
    assert failed == ["test-f_edge"] and passed == ["test-f_values"]
    block = page[page.index('id="test-f_edge"'):]
    block = block[:block.index("</section>")]
    assert f'<div class="msg">{LONG}</div>' in block  # the whole message, in a box that wraps (.msg: pre-wrap, anywhere)
    css = page[page.index("<style>"):page.index("</style>")]
    assert re.search(r"\.msg \{[^}]*white-space: pre-wrap;[^}]*overflow-wrap: anywhere", css)
    assert re.search(r"tr\.fail td \{ background: var\(--fail-bg\)", css)


@pytest.mark.fast
def test_the_figures_of_the_submitted_notebook_are_shown_checked(small):
    page, figures = small
    assert list(figures) == ["fig, ax = new_figure()\nax.plot(f(np.arange(3)))\nplt.show()"]
    [[png, svg]] = figures["fig, ax = new_figure()\nax.plot(f(np.arange(3)))\nplt.show()"]  # bad base64, a GIF called PNG: dropped
    assert png.mime == "image/png" and svg.mime == "image/svg+xml"
    imgs = [a["src"] for t, a in _Page(page).tags if t == "img"]
    assert imgs == [png.url, svg.url]
    demo = page[page.index("code (3 lines)"):]
    assert demo.index(png.url) < demo.index('id="test-f_values"')  # under the cell that drew it
    assert "figure from the notebook you submitted" in page


@pytest.mark.fast
def test_self_checks_show_their_call_never_a_return_value(small):
    page, _ = small
    text = "".join(_Page(page[page.index('<section id="notebook">'):]).text)
    assert "Self-check checks.run(check_f, f): not run while grading" in text
    assert "True" not in text and "Out" not in text


@pytest.mark.fast
def test_math_is_typeset_and_no_dollar_is_left(small):
    page, _ = small
    body = page[page.index("<body"):]
    assert "$$" not in body and _prose(body).replace("$5", "").count("$") == 0
    assert "<code>f($x$)</code>" in body  # code keeps its dollars
    assert "it costs $5" in _prose(body)  # an escaped dollar is a dollar
    assert body.count('<svg class="math') >= 4
    assert latex_to_svg(r" S = H \Sigma H^T + Q ", display=True) in body
    assert latex_to_svg("x^2 > 0") in body  # in the student's answer too
    text = "".join(_Page(body).text)
    # MathJax's link command (broken up by the sanitiser) is not typeset: it stays text, in code.
    assert '<code class="tex">' in body and "javascript" in text and "href=\"javascript" not in body


@pytest.mark.fast
def test_the_page_loads_nothing_and_holds_no_active_content(small):
    page, _ = small
    assert page_problems(page, inert_svg=True) == []
    assert "<script" not in page and "<link" not in page and "<iframe" not in page
    assert all(r.startswith(("data:image/png;base64,", "data:image/svg+xml;base64,")) for r in _refs(page)), _refs(page)
    assert 'href="https://example.org"' in page  # the student's link stays a link (never loaded)


@pytest.mark.fast
def test_math_html_typesets_text_only():
    out = math_html('<div><p title="$a$">one $x_1$, <code>$y$</code>, <em>$$z$$</em> &lt;b&gt;</p></div>')
    assert out.startswith('<div><p title="$a$">one <svg class="math"')
    assert "<code>$y$</code>" in out and '<em><span class="eq"><svg class="math display"' in out
    assert out.endswith(" &lt;b&gt;</p></div>")
    assert math_html(r"<p>\begin{align} a &amp;= b \\ c &amp;= d \end{align}</p>").count("<svg") == 1
    assert math_html(r"<p>$\notacommand{x}$</p>") == r'<p><code class="tex">\notacommand{x}</code></p>'


@pytest.mark.fast
def test_math_in_a_hostile_notebook_costs_a_bounded_time():
    from autograder.feedback import MAX_PAGE_TEX, MIN_TEX_COST, Equations

    budget = 3000
    assert MAX_PAGE_TEX // MIN_TEX_COST >= 300  # a lesson page has about 100 equations
    many = "".join(f"${{x_{{{i}}}}}$ " for i in range(200))  # distinct equations: the page's budget stops them
    unclosed = r"\begin{pmatrix} " * 5000 + r"\( x " * 20000  # openings without an end: text, found in one pass
    t0 = time.perf_counter()
    equations = Equations(budget)
    out = math_html(f"<div><p>{many}</p><p>{unclosed}</p></div>", equations)
    assert time.perf_counter() - t0 < 30
    assert out.count("<svg") == budget // MIN_TEX_COST and equations.left < 0
    assert out.count('<code class="tex">') == 200 - budget // MIN_TEX_COST
    assert r"\begin{pmatrix} \begin{pmatrix}" in out and r"\( x \( x" in out


@pytest.mark.fast
def test_the_audit_allows_only_the_kits_own_svg():
    ok = latex_to_svg(r"\frac{1}{2}", display=True)
    assert page_problems(ok, inert_svg=True) == [] and page_problems(ok) != []
    img = f'<img src="data:image/svg+xml;base64,{base64.b64encode(b"<svg/>").decode()}">'
    assert page_problems(img, inert_svg=True) == [] and page_problems(img) != []
    for bad in (
        ok.replace("<title>", "<script>alert(1)</script><title>"),
        ok.replace('<path fill="currentColor"', '<a href="javascript:alert(1)"><path fill="currentColor"').replace("</svg>", "</a></svg>"),
        ok.replace('<path fill="currentColor"', '<path fill="url(https://evil.example/x)"'),
        ok.replace("<title>", '<foreignObject><iframe src="https://evil.example"></iframe></foreignObject><title>'),
        ok.replace('role="img"', 'role="img" onload="alert(1)"'),
        ok.replace('class="math display"', 'class="other"'),
        '<svg class="math" style="width:1em"><image href="https://evil.example/x.png"/></svg>',
        '<img src="data:image/svg+xml,<svg onload=alert(1)>">',
        '<a href="data:image/svg+xml;base64,PHN2Zy8+">x</a>',
    ):
        assert page_problems(bad, inert_svg=True), bad


@pytest.mark.fast
def test_every_equation_of_the_lessons_is_typeset():
    """Every formula the lesson sources write (as the page finds them in their rendered text) becomes SVG."""
    import jupytext

    from autograder.sanitise import markdown_to_html

    root = Path(__file__).resolve().parents[1]
    for src in sorted((root / "lessons").glob("lesson*.py")):
        for cell in jupytext.read(src).cells:
            if cell.cell_type == "markdown" and "$" in cell.source:
                out = math_html(markdown_to_html(cell.source))
                assert '<code class="tex">' not in out, f"{src.name}: cannot typeset {re.findall(r'<code class=.tex.>(.*?)</code>', out)}"
                assert "$" not in _prose(out), f"{src.name}: math left in {cell.source[:80]!r}"


# ------------------------------------------------------------------ graded
def _submissions(root: Path, dest: Path) -> dict[str, str]:
    """Two students: every solution filled in, and the first task left undone; both hand in figures."""
    source = nbformat.read(root / "source" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    release = nbformat.read(root / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    solutions = {c.metadata["nbgrader"]["grade_id"]: c.source for c in source.cells if c.metadata.get("nbgrader", {}).get("solution")}
    demos = [i for i, c in enumerate(release.cells)
             if c.cell_type == "code" and not c.metadata.get("nbgrader") and "plt.show()" in c.source]
    checks = [i for i, c in enumerate(release.cells) if c.metadata.get("nbgrader", {}).get("grade_id", "").startswith("selfcheck_")]
    first_solution = next(c.metadata["nbgrader"]["grade_id"] for c in release.cells
                          if c.cell_type == "code" and c.metadata.get("nbgrader", {}).get("solution"))
    made = {}
    for student, undone, image in (("fb-good", None, {"image/png": _png("good")}), ("fb-wrong", first_solution, {"image/svg+xml": _svg()})):
        nb = nbformat.from_dict(json.loads(json.dumps(release)))
        for c in nb.cells:
            gid = c.metadata.get("nbgrader", {}).get("grade_id")
            if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code" and gid != undone:
                c.source = solutions[gid]
        nb.cells[demos[0]].outputs = [nbformat.v4.new_output("display_data", data={**image, "text/plain": "<Figure>"})]
        nb.cells[checks[0]].outputs = [nbformat.v4.new_output("execute_result", data={"text/plain": "True"}, execution_count=1)]
        mine = nbformat.v4.new_markdown_cell("My own note: $$\\hat z = h(x, \\mu)$$ ![remote](https://tracker.example/p.png)")
        nb.cells.insert(demos[0], mine)
        (dest / student).mkdir(parents=True)
        nbformat.write(nb, dest / student / f"{NOTEBOOK}.ipynb")
        made[student] = undone
    return made


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = course_copy(tmp_path_factory, tmp_path_factory.mktemp("feedback") / "course")
    subs = root.parent / "submissions"
    made = _submissions(root, subs)
    steps = {"collect": run_cli("collect", str(subs), "--lesson", LESSON, "--course", str(root))}
    steps["autograde"] = run_cli("autograde", LESSON, "--course", str(root), "--jobs", "2", "--timeout", "30", timeout=900)
    steps["feedback"] = run_cli("feedback", LESSON, "--course", str(root))
    for name, proc in steps.items():
        assert proc.returncode == 0, f"{name}: {proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    pages = {s: (root / "feedback" / s / LESSON / f"{NOTEBOOK}.html").read_text(encoding="utf-8") for s in made}
    return root, made, pages


def _tasks() -> dict[str, list[str]]:
    from autograder.checks.lesson1 import TASKS

    return TASKS


@pytest.mark.slow
def test_graded_pages_name_every_task_and_test_with_the_gradebooks_points(graded):
    from autograder.course import cell_scores

    root, made, pages = graded
    scores = cell_scores(root, LESSON)
    for student, page in pages.items():
        summary = page[page.index('<table class="summary">'):page.index('<table class="index">')]
        for task, ids in _tasks().items():
            row = re.search(rf'<tr class="(\w+)"><td><a href="#test-{ids[0]}"><code>{task}</code></a></td><td class="pts">([^<]*)</td>', summary)
            assert row, (student, task)
            got, possible = sum(scores[student][i]["score"] for i in ids), sum(scores[student][i]["max_score"] for i in ids)
            assert row.group(2) == f"{got:g} / {possible:g}", (student, task, row.group(2))
            assert row.group(1) == ("pass" if got == possible else "fail")
            for gid in ids:
                assert f'<code>{gid}</code></a></td><td class="task"><code>{task}</code></td>' in page  # the index row of the test
        assert "Test cell" not in page and "written answers" in summary


@pytest.mark.slow
def test_the_wrong_submissions_failures_are_highlighted_with_their_messages(graded):
    root, made, pages = graded
    record = json.loads((root / "autograded" / "fb-wrong" / LESSON / "grading.json").read_text())
    failed = [gid for gid, t in record["tests"].items() if not t["passed"]]
    assert failed, "leaving a task undone fails its tests"
    page = pages["fb-wrong"]
    sections = {a["id"] for a in _Page(page).with_class("section", "fail")}
    assert sections == {f"test-{gid}" for gid in failed}
    for gid in failed:
        assert html.escape(record["tests"][gid]["message"]) in page
    assert not _Page(pages["fb-good"]).with_class("section", "fail")


@pytest.mark.slow
def test_graded_pages_show_the_students_figures_typeset_math_and_load_nothing(graded):
    root, made, pages = graded
    for student, page in pages.items():
        imgs = [a["src"] for t, a in _Page(page).tags if t == "img"]
        kind = "image/png" if student == "fb-good" else "image/svg+xml"
        assert len(imgs) == 1 and imgs[0].startswith(f"data:{kind};base64,"), (student, [i[:40] for i in imgs])
        body = page[page.index("<body"):]
        assert "$$" not in body and body.count('<svg class="math') > 30
        assert latex_to_svg(r"\hat z = h(x, \mu)", display=True) in body  # the student's own equation
        assert _refs(page) == imgs  # nothing remote: not the student's tracker image either
        assert page_problems(page, inert_svg=True) == []
        assert "HIDDEN TESTS" not in page and "autograder.checks" not in page
        text = "".join(_Page(body).text)
        assert "not run while grading" in text and "Out[" not in text
    assert not list((root / "feedback").rglob("grading.json"))  # the grading record stays with the instructor


def _chromium(*args: str, tmp: Path, width: int = 1280, height: int = 720) -> subprocess.CompletedProcess:
    profile = tmp / f"profile-{len(list(tmp.glob('profile-*')))}"
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--hide-scrollbars", f"--user-data-dir={profile}", f"--window-size={width},{height}", *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


#: Added to a copy of a page (the page itself has no script): what a reader would see, as attributes of <body>.
PROBE = """<script>
window.addEventListener("load", () => {
  const b = document.body, d = document.documentElement;
  const wide = [...document.querySelectorAll("body *")].filter(e => e.getBoundingClientRect().right > d.clientWidth + 1
      && !e.closest("pre, .eq, .md table"));
  const msgs = [...document.querySelectorAll(".msg")].filter(e => e.scrollWidth > e.clientWidth + 1);
  const imgs = [...document.images];
  const math = [...document.querySelectorAll("svg.math")];
  b.dataset.overflow = String(d.scrollWidth - d.clientWidth);
  b.dataset.wide = wide.slice(0, 5).map(e => e.tagName + "." + e.className).join(" ");
  b.dataset.msgs = String(msgs.length);
  b.dataset.images = String(imgs.length);
  b.dataset.decoded = String(imgs.filter(i => i.complete && i.naturalWidth > 0 && i.getBoundingClientRect().width > 0).length);
  b.dataset.math = String(math.length);
  b.dataset.drawn = String(math.filter(s => s.getBoundingClientRect().width > 0 && s.querySelector("path").getBBox().width > 0).length);
  b.dataset.failed = String(document.querySelectorAll("section.test.fail").length);
  b.dataset.ready = "1";
});
</script>"""


@needs_chromium
@pytest.mark.slow
@pytest.mark.parametrize("width", [1280, 480])
def test_a_browser_shows_the_page_without_overflow_with_images_and_math(graded, tmp_path, width):
    _, _, pages = graded
    page = pages["fb-wrong"]
    probe = tmp_path / "probed.html"
    probe.write_text(page.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    proc = _chromium("--virtual-time-budget=15000", "--dump-dom", probe.as_uri(), tmp=tmp_path, width=width)
    m = re.search(r"<body([^>]*)>", proc.stdout)
    assert m, f"chromium printed no DOM (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
    attrs = dict(re.findall(r'data-([\w-]+)="([^"]*)"', m.group(1)))
    assert attrs.get("ready") == "1", attrs
    assert attrs["overflow"] == "0" and attrs["wide"] == "", f"wider than the window at {width} px: {attrs}"
    assert attrs["msgs"] == "0", "a message that does not wrap"
    assert attrs["images"] == "1" and attrs["decoded"] == "1", attrs
    assert int(attrs["math"]) > 30 and attrs["drawn"] == attrs["math"], attrs
    assert int(attrs["failed"]) >= 1


@needs_chromium
@pytest.mark.slow
def test_the_screenshot_shows_the_summary_with_the_failure_in_red(graded, tmp_path):
    from PIL import Image

    _, _, pages = graded
    page = tmp_path / "page.html"
    page.write_text(pages["fb-wrong"], encoding="utf-8")
    shot = tmp_path / "top.png"
    proc = _chromium("--virtual-time-budget=10000", f"--screenshot={shot}", page.as_uri(), tmp=tmp_path)
    assert shot.is_file(), f"no screenshot (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
    with Image.open(shot) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=int)
    assert rgb.std() > 10, "the page looks blank"
    fail_bg = (rgb == (0xFD, 0xEC, 0xEB)).all(axis=2).sum()
    assert fail_bg > 2000, f"no failed task highlighted in the first screen ({fail_bg} pixels of its colour)"
