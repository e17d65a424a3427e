"""The feedback page a student gets for one lesson: what was graded, what failed and why, their own figures.

``nbgrader generate_feedback`` (run by ``fastslam-course feedback``, and by
formgrader's "generate feedback" button) reads the autograded notebook, runs
the course's preprocessors (the grades, the hidden tests removed, the
notebook sanitised again) and hands it to :class:`FeedbackExporter`, which the
course's ``nbgrader_config.py`` names as its exporter. The page it writes
(:func:`feedback_page`) is one self-contained HTML file without a script, a
font or anything else to fetch:

- a **summary table** at the top: one row per task of the lesson (the
  ``TASKS`` of ``autograder.checks.<lesson>``) with its points and, for a
  task that lost points, each failed test's message; a row for the written
  answers (graded by hand);
- an **index** of the graded cells: each test by name, its task, what it
  checks (the test cell's comment) and its points, linked to the cell;
- the **notebook**: the lesson's text with its equations typeset to SVG when
  the page is made (:mod:`sim.course.mathsvg`: no MathJax, no network), the
  student's code, each test's result (a failure in red, its message wrapped),
  the lesson's own code folded away, and the **student's figures**: the
  images of the notebook they submitted, shown under the cell whose code drew
  them (the grader runs the code but draws no figures; a figure is labelled as
  coming from the submitted notebook). Images are PNG, JPEG or SVG in
  ``data:`` URLs of ``<img>`` elements, where an SVG can neither run a script
  nor load anything; nothing remote.

Self-check cells are not run while grading (the graded tests include them):
the page shows their call and says so, never a return value.

Everything the student wrote is sanitised (:func:`autograder.sanitise.markdown_to_html`
for text, escaping for code and outputs), and the course's feedback step
audits every page (:func:`autograder.sanitise.page_problems` with
``inert_svg=True``: only the typeset equations and SVG images are allowed SVG).
"""

from __future__ import annotations

import base64
import binascii
import functools
import html
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

from nbconvert.exporters import Exporter
from traitlets import default

from autograder.engine import MAX_NOTEBOOK_BYTES, SELFCHECK
from autograder.sanitise import markdown_to_html, release_of, text_to_html
from sim.course.mathsvg import MAX_TEX, MathError, equation_html, html_page_head

__all__ = ["Grade", "Figure", "Equations", "feedback_page", "math_html", "submitted_figures", "FeedbackExporter"]

#: Ids of the cells the engine puts first in an autograded notebook (:func:`autograder.engine.grade_submission`).
NOTE_CELLS = ("not-graded", "grading-notes")
#: Largest figure shown [bytes of base64 or SVG text] and the most figures of one page, together.
MAX_FIGURE_BYTES = 4 * 2**20
MAX_FIGURES_BYTES = 24 * 2**20
#: Longest message shown in the summary table [characters] (the test cell shows it whole).
SUMMARY_MESSAGE = 600

_ANSI = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]|\x1b[@-_]")
_BASE64 = re.compile(r"[A-Za-z0-9+/=\s]+")
_MAGIC = {"image/png": b"\x89PNG\r\n\x1a\n", "image/jpeg": b"\xff\xd8\xff"}
_POINTS = re.compile(r"\s*\(\s*[0-9.]+\s+points?\s*\)\s*\.?\s*$")


@dataclass(frozen=True)
class Grade:
    """The gradebook's entry of one graded cell.

    Attributes
    ----------
    score : float
        Points given (the instructor's, if they graded the cell by hand).
    points : float
        Points possible.
    waiting : bool
        The cell still waits to be graded by hand.
    by_hand : bool
        The instructor gave the score.
    comment : str or None
        The instructor's (or nbgrader's) comment on the cell.
    """

    score: float
    points: float
    waiting: bool = False
    by_hand: bool = False
    comment: str | None = None


@dataclass(frozen=True)
class Figure:
    """One image of the submitted notebook: its MIME type and base64 data."""

    mime: str
    data: str

    @property
    def url(self) -> str:
        return f"data:{self.mime};base64,{self.data}"


# --------------------------------------------------------------------- math
#: Where math may start in a notebook's text (MathJax's delimiters in nbconvert's pages): ``\$`` is a dollar.
_OPEN = re.compile(r"\\\$|\$\$|\$|\\\[|\\\(|\\begin\{([A-Za-z]+\*?)\}")
_CLOSE = {"$$": "$$", "$": "$", "\\[": "\\]", "\\(": "\\)"}
#: Environments that are only a frame around lines (``\\``) and alignment points (``&``), which the renderer lays out.
_FRAMES = {"align", "align*", "aligned", "equation", "equation*", "gather", "gather*", "eqnarray", "eqnarray*",
           "displaymath", "split", "multline", "multline*"}
#: TeX characters typeset on one page at most, each equation counting at least :data:`MIN_TEX_COST` (mathtext
#: takes about 0.05 s per equation and up to 1 s per 2,000 characters; a lesson page has about 100 equations).
MAX_PAGE_TEX = 60_000
MIN_TEX_COST = 100


class Equations:
    """Typesets the equations of one page, up to :data:`MAX_PAGE_TEX` characters of TeX.

    Beyond the budget (only a notebook full of equations gets there) an
    equation is shown as its TeX, as one that cannot be typeset is.
    """

    def __init__(self, budget: int = MAX_PAGE_TEX) -> None:
        self.left = budget

    def __call__(self, tex: str, display: bool) -> str:
        """One equation as inline SVG (a display one in a ``<span class="eq">``), or its TeX in ``<code class="tex">``."""
        self.left -= max(len(tex), MIN_TEX_COST)
        try:
            if self.left < 0:
                raise MathError("the page has too many equations")
            return equation_html(tex, display)
        except MathError:
            return f'<code class="tex">{html.escape(tex.strip())}</code>'


def _closing(text: str, close: str, start: int) -> int:
    """Where ``close`` (not escaped by a backslash) first follows ``start`` within an equation's length, or -1."""
    end = start + MAX_TEX + len(close)
    j = text.find(close, start, end)
    while j > 0 and text[j - 1] == "\\":
        j = text.find(close, j + 1, end)
    return j


def _plain(text: str) -> str:
    return html.escape(text.replace("\\$", "$"), quote=False)


def _math_text(text: str, equations: Equations) -> str:
    """Plain text (not yet escaped) as HTML with its math typeset; one pass, each opening looks ahead one equation's length."""
    out, pos, i = [], 0, 0
    while (m := _OPEN.search(text, i)) is not None:
        opening, env = m.group(0), m.group(1)
        if opening == "\\$":
            i = m.end()
            continue
        close = f"\\end{{{env}}}" if env else _CLOSE[opening]
        j = _closing(text, close, m.end())
        if j < 0 or j == m.end():  # no end within an equation's length, or empty: text
            i = m.end()
            continue
        out.append(_plain(text[pos : m.start()]))
        if env:
            out.append(equations(text[m.end() : j] if env in _FRAMES else text[m.start() : j + len(close)], True))
        else:
            out.append(equations(text[m.end() : j], opening in ("$$", "\\[")))
        pos = i = j + len(close)
    out.append(_plain(text[pos:]))
    return "".join(out)


class _MathPass(HTMLParser):
    """Re-serialises clean HTML with the math of its text typeset (never inside ``<code>`` or ``<pre>``)."""

    def __init__(self, equations: Equations) -> None:
        super().__init__(convert_charrefs=True)
        self.equations = equations
        self.out: list[str] = []
        self.text: list[str] = []
        self.verbatim = 0

    def _flush(self) -> None:
        text, self.text = "".join(self.text), []
        if text:
            self.out.append(html.escape(text, quote=False) if self.verbatim else _math_text(text, self.equations))

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._flush()
        if tag in ("code", "pre"):
            self.verbatim += 1
        self.out.append(f"<{tag}" + "".join(f' {k}="{html.escape(v or "", quote=True)}"' for k, v in attrs) + ">")

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._flush()
        self.out.append(f"<{tag}" + "".join(f' {k}="{html.escape(v or "", quote=True)}"' for k, v in attrs) + ">")

    def handle_endtag(self, tag: str) -> None:
        self._flush()
        if tag in ("code", "pre") and self.verbatim:
            self.verbatim -= 1
        self.out.append(f"</{tag}>")

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def math_html(fragment: str, equations: Equations | None = None) -> str:
    """Clean HTML (the output of :func:`autograder.sanitise.clean_html`) with its math typeset to inline SVG.

    Parameters
    ----------
    fragment : str
        Sanitised HTML whose text holds math as a notebook writes it:
        ``$...$``, ``$$...$$``, ``\\(...\\)``, ``\\[...\\]`` or a LaTeX
        environment. Text in ``<code>`` and ``<pre>`` is left as it is.
    equations : Equations, optional
        The page's typesetter (its budget); by default one for this fragment.

    Returns
    -------
    str
        The same HTML, every equation replaced by an ``<svg class="math">``
        element (display equations in a ``<span class="eq">``); an equation
        that cannot be typeset is shown as its TeX in ``<code class="tex">``.
        ``\\$`` becomes ``$``.
    """
    p = _MathPass(equations or Equations())
    p.feed(fragment)
    p.close()
    p._flush()
    return "".join(p.out)


# ------------------------------------------------------------------ figures
def _images(out: Any) -> list[Figure]:
    """The images of one output of a submitted notebook (untrusted JSON), checked."""
    if not isinstance(out, dict) or out.get("output_type") not in ("display_data", "execute_result"):
        return []
    data = out.get("data")
    if not isinstance(data, dict):
        return []
    for mime in ("image/png", "image/jpeg", "image/svg+xml"):  # one image per output, as Jupyter shows it
        value = data.get(mime)
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            value = "".join(value)
        if not isinstance(value, str) or not value or len(value) > MAX_FIGURE_BYTES:
            continue
        if mime == "image/svg+xml":
            if not re.search(r"<svg[\s>]", value[:4096]):  # a sanity check: in an <img>, SVG can neither run nor load anything
                continue
            return [Figure(mime, base64.b64encode(value.encode("utf-8")).decode("ascii"))]
        if not _BASE64.fullmatch(value):
            continue
        try:
            head = base64.b64decode(re.sub(r"\s", "", value)[:64] + "==", validate=False)
        except (binascii.Error, ValueError):
            continue
        if head.startswith(_MAGIC[mime]):
            return [Figure(mime, re.sub(r"\s", "", value))]
    return []


def submitted_figures(path: Path) -> dict[str, list[list[Figure]]]:
    """The figures of a submitted notebook, by the code that drew them.

    Parameters
    ----------
    path : Path
        The submitted notebook (untrusted: read only if at most the
        grader's :data:`autograder.engine.MAX_NOTEBOOK_BYTES`, parsed as JSON,
        every image checked).

    Returns
    -------
    dict
        ``{code cell source (stripped): [images of each cell with that source, in order]}``;
        empty if the file is missing or is no notebook. At most
        :data:`MAX_FIGURES_BYTES` of image data in all.
    """
    try:
        if Path(path).stat().st_size > MAX_NOTEBOOK_BYTES:
            return {}
        nb = json.loads(Path(path).read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return {}
    cells = nb.get("cells") if isinstance(nb, dict) else None
    found: dict[str, list[list[Figure]]] = {}
    budget = MAX_FIGURES_BYTES
    for cell in cells if isinstance(cells, list) else []:
        if not isinstance(cell, dict) or cell.get("cell_type") != "code" or not isinstance(cell.get("outputs"), list):
            continue
        src = cell.get("source", "")
        src = "".join(s for s in src if isinstance(s, str)) if isinstance(src, list) else src
        if not isinstance(src, str):
            continue
        images = []
        for out in cell["outputs"]:
            for fig in _images(out):
                if len(fig.data) <= budget:
                    budget -= len(fig.data)
                    images.append(fig)
        if images:
            found.setdefault(src.strip(), []).append(images)
    return found


# --------------------------------------------------------------------- page
def _nbg(cell: Any) -> dict:
    meta = cell.get("metadata", {}).get("nbgrader", {})
    return meta if isinstance(meta, dict) else {}


def _num(x: float) -> str:
    return f"{x:g}"


def _inline(text: str) -> str:
    """A line of the kit's own text (a test's description) with ``code`` spans."""
    parts = re.split(r"`([^`]+)`", text)
    return "".join(f"<code>{html.escape(p)}</code>" if i % 2 else html.escape(p) for i, p in enumerate(parts))


def _anchor(kind: str, name: str) -> str:
    return f"{kind}-" + re.sub(r"[^A-Za-z0-9_-]", "-", name)


def _description(source: str) -> str:
    """What a test cell checks: its leading comment lines, without ``Graded:`` and the points."""
    lines = []
    for line in source.splitlines():
        s = line.strip()
        if not s.startswith("#") or s.startswith("###"):
            break
        lines.append(s.lstrip("#").strip())
    text = " ".join(lines)
    text = re.sub(r"^Graded:\s*", "", text)
    return _POINTS.sub("", text).strip()


def _result(cell: Any) -> tuple[bool, str]:
    """A test cell's verdict from its outputs (the engine's: a stream if it passed, an error if not) and its message."""
    error, text = None, []
    for out in cell.get("outputs", []):
        if out.get("output_type") == "error":
            error = str(out.get("evalue", "")) or str(out.get("ename", "error"))
        elif out.get("output_type") == "stream":
            text.append(str(out.get("text", "")))
    if error is not None:
        return False, _ANSI.sub("", error)
    message = _ANSI.sub("", "".join(text)).strip()
    return (True, message) if message else (False, "the test did not run")


def _is_test(cell: Any) -> bool:
    return cell.cell_type == "code" and bool(_nbg(cell).get("grade")) and not _nbg(cell).get("solution")


@dataclass(frozen=True)
class _Test:
    grade_id: str
    task: str | None
    description: str
    score: float
    points: float
    passed: bool
    message: str
    comment: str | None


def _tests(nb: Any, release: Any | None, grades: Mapping[str, Grade], tasks: Mapping[str, list[str]]) -> list[_Test]:
    """Every test of the lesson, in the release's order (also one whose cell is missing from the notebook)."""
    task_of = {gid: task for task, ids in tasks.items() for gid in ids}
    cells = {_nbg(c).get("grade_id"): c for c in nb.cells if _is_test(c)}
    lesson = {_nbg(c).get("grade_id"): c for c in (release.cells if release is not None else []) if _is_test(c)}
    out = []
    for gid in list(lesson) + [g for g in cells if g not in lesson]:
        cell, g = cells.get(gid), grades.get(gid)
        if cell is None:
            passed, message = False, "the test cell is missing from your notebook: it scores zero"
        else:
            passed, message = _result(cell)
        source = (cell if cell is not None else lesson[gid]).source
        points = g.points if g is not None else float(_nbg(cell if cell is not None else lesson[gid]).get("points", 0))
        score = g.score if g is not None else (points if passed else 0.0)
        if g is not None:
            passed = score >= points  # a score the instructor changed counts over the test's verdict
        out.append(_Test(gid, task_of.get(gid), _description(source), score, points, passed, message, g.comment if g else None))
    return out


@functools.cache
def _css() -> str:
    """The page's style sheet (``feedback.css`` beside this module) and Pygments' colours, inlined into every page."""
    from pygments.formatters import HtmlFormatter

    return Path(__file__).with_name("feedback.css").read_text(encoding="utf-8") + HtmlFormatter().get_style_defs(".hl")


@functools.cache
def _pygments() -> Callable[[str], str]:
    """Python highlighting: escaped HTML with Pygments' token classes."""
    from pygments import highlight
    from pygments.formatters import HtmlFormatter
    from pygments.lexers import PythonLexer

    lexer, fmt = PythonLexer(), HtmlFormatter(nowrap=True)
    return lambda code: highlight(code, lexer, fmt)


def _code(source: str) -> str:
    highlight = _pygments()
    return f'<pre class="hl"><code>{highlight(source)}</code></pre>'


def _outputs(cell: Any) -> str:
    """A code cell's outputs (the grader's: text and errors; images if there are any), escaped."""
    parts = []
    for out in cell.get("outputs", []):
        kind = out.get("output_type")
        if kind == "stream":
            parts.append(f'<pre class="out">{html.escape(_ANSI.sub("", str(out.get("text", ""))))}</pre>')
        elif kind == "error":
            tb = [_ANSI.sub("", str(t)) for t in out.get("traceback", [])]
            head = f"{out.get('ename', '')}: {out.get('evalue', '')}"
            text = "\n".join(tb) if len(tb) > 1 else head
            parts.append(f'<pre class="err">{html.escape(_ANSI.sub("", text))}</pre>')
        elif kind in ("display_data", "execute_result"):
            figs = _images(out)
            if figs:
                parts.append(_figures(figs, "output"))
            elif isinstance(out.get("data"), dict) and isinstance(out["data"].get("text/plain"), str):
                parts.append(f'<pre class="out">{html.escape(out["data"]["text/plain"])}</pre>')
    return "".join(parts)


def _figures(figs: list[Figure], caption: str) -> str:
    return "".join(f'<figure><img src="{f.url}" alt="{html.escape(caption)}"><figcaption>{html.escape(caption)}</figcaption></figure>'
                   for f in figs)


def _markdown(source: str, equations: Equations, attachments: Any = None) -> str:
    """A markdown cell (or an instructor's comment) as sanitised HTML with its math typeset."""
    return math_html(markdown_to_html(source, attachments if isinstance(attachments, dict) else None), equations)


def _summary(tests: list[_Test], tasks: Mapping[str, list[str]], answers: list[tuple[Any, Grade | None]], states: dict[int, str]) -> str:
    """The table at the top: a row per task (its failed tests' messages), one for the written answers."""
    rows = []
    groups: dict[str, list[_Test]] = {t: [] for t in tasks}
    for t in tests:
        groups.setdefault(t.task or "other tests", []).append(t)
    for task, members in groups.items():
        if not members:
            continue
        score, points = sum(t.score for t in members), sum(t.points for t in members)
        failed = [t for t in members if not t.passed]
        if failed:
            items = "".join(
                f'<li><a href="#{_anchor("test", t.grade_id)}">{html.escape(t.grade_id)}</a>: '
                f'<span class="msg">{html.escape(_short(t.message))}</span></li>' for t in failed)
            result = f"<ul>{items}</ul>"
        else:
            result = f'<span class="mark">&#10003;</span> all {len(members)} test{"s" if len(members) > 1 else ""} passed'
        rows.append(f'<tr class="{"fail" if failed else "pass"}"><td><a href="#{_anchor("test", members[0].grade_id)}"><code>{html.escape(task)}</code></a></td>'
                    f'<td class="pts">{_num(score)} / {_num(points)}</td><td>{result}</td></tr>')
    if answers:
        got = sum(g.score for _, g in answers if g is not None)
        possible = sum(g.points for _, g in answers if g is not None)
        count = {k: sum(1 for c, _ in answers if states[id(c)] == k) for k in ("graded", "blank", "waiting")}
        words = {"graded": "graded by hand", "blank": "not answered", "waiting": "still to be graded by hand"}
        text = ", ".join(f"{n} {words[k]}" for k, n in count.items() if n)
        cls = "wait" if count["waiting"] else ("fail" if count["blank"] else "pass")
        first = _nbg(answers[0][0]).get("grade_id")
        rows.append(f'<tr class="{cls}"><td><a href="#{_anchor("answer", str(first))}">written answers</a></td>'
                    f'<td class="pts">{"&ndash;" if count["waiting"] else _num(got)} / {_num(possible)}</td><td>{text}</td></tr>')
    return ('<table class="summary"><thead><tr><th>Task</th><th class="pts">Points</th><th>Result</th></tr></thead><tbody>'
            + "".join(rows) + "</tbody></table>")


def _short(message: str) -> str:
    return message if len(message) <= SUMMARY_MESSAGE else message[: SUMMARY_MESSAGE - 1].rstrip() + "\u2026"


def _index(tests: list[_Test]) -> str:
    rows = []
    for i, t in enumerate(tests, 1):
        mark = '<span class="mark">&#10003;</span>' if t.passed else '<span class="mark">&#10007;</span>'
        rows.append(f'<tr class="{"pass" if t.passed else "fail"}"><td class="pts">{i}</td>'
                    f'<td>{mark} <a href="#{_anchor("test", t.grade_id)}"><code>{html.escape(t.grade_id)}</code></a></td>'
                    f'<td class="task"><code>{html.escape(t.task or "")}</code></td><td>{_inline(t.description)}</td>'
                    f'<td class="pts">{_num(t.score)} / {_num(t.points)}</td></tr>')
    return ('<table class="index"><thead><tr><th class="pts">#</th><th>Test</th><th class="task">Task</th><th>What it checks</th>'
            '<th class="pts">Points</th></tr></thead><tbody>' + "".join(rows) + "</tbody></table>")


def _test_block(t: _Test, equations: Equations) -> str:
    state = "pass" if t.passed else "fail"
    mark = "&#10003; passed" if t.passed else "&#10007; failed"
    comment = f'<div class="comment">{_markdown(t.comment, equations)}</div>' if t.comment else ""
    message = "" if t.passed and t.message == "passed" else f'<div class="msg">{html.escape(t.message)}</div>'
    return (f'<section class="test {state}" id="{_anchor("test", t.grade_id)}"><div class="head">'
            f'<span class="mark">{mark}</span> &middot; test <code>{html.escape(t.grade_id)}</code>'
            f'{f" &middot; task <code>{html.escape(t.task)}</code>" if t.task else ""} &middot; {_num(t.score)} / {_num(t.points)}</div>'
            f'<div class="what">{_inline(t.description)}</div>{message}{comment}</section>')


def feedback_page(
    nb: Any,
    *,
    title: str,
    student: str,
    grades: Mapping[str, Grade],
    tasks: Mapping[str, list[str]],
    release: Any | None = None,
    figures: Mapping[str, list[list[Figure]]] | None = None,
    late_penalty: float = 0.0,
) -> str:
    """The feedback page of one graded notebook, as one HTML document.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The autograded notebook (sanitised, hidden tests removed): its test
        cells' outputs hold the verdicts and messages.
    title : str
        What the page is about, e.g. ``"lesson1: The basic filter"``.
    student : str
        The student's id.
    grades : mapping of str to Grade
        The gradebook's entry of every graded cell, by grade id (a cell
        without an entry is judged by its outputs).
    tasks : mapping of str to list of str
        The lesson's tasks and their test cells (``TASKS`` of its checks).
    release : nbformat.NotebookNode, optional
        The lesson's release notebook: its code cells are the lesson's own
        (shown folded), its tests are listed even if the notebook lost them.
    figures : mapping, optional
        The submitted notebook's figures (:func:`submitted_figures`).
    late_penalty : float
        Points taken off for a late submission.

    Returns
    -------
    str
        A complete HTML page without scripts or remote resources.
    """
    figures = {k: [list(v) for v in vs] for k, vs in (figures or {}).items()}
    lesson_code = {c.source.strip() for c in (release.cells if release is not None else []) if c.cell_type == "code"}
    tests = _tests(nb, release, grades, tasks)
    by_id = {t.grade_id: t for t in tests}
    released = {_nbg(c).get("grade_id"): c.source for c in (release.cells if release is not None else [])}
    answers = [(c, grades.get(_nbg(c).get("grade_id"))) for c in nb.cells if _nbg(c).get("grade") and _nbg(c).get("solution")]
    states = {id(c): _answer_state(g, released.get(_nbg(c).get("grade_id")) == c.source) for c, g in answers}
    auto = (sum(t.score for t in tests), sum(t.points for t in tests))
    hand = (sum(g.score for _, g in answers if g is not None), sum(g.points for _, g in answers if g is not None))
    waiting = any(states[id(c)] == "waiting" for c, _ in answers)

    body, notes, equations = [], [], Equations()
    for c in nb.cells:
        info = _nbg(c)
        gid = info.get("grade_id")
        if c.cell_type == "markdown" and c.get("id") in NOTE_CELLS:
            notes.append(f'<div class="notes md">{_markdown(c.source, equations)}</div>')
            continue
        if c.cell_type == "markdown":
            if info.get("grade") and info.get("solution"):
                body.append(_answer(c, grades.get(gid), states[id(c)], equations))
            else:
                body.append(f'<div class="cell md">{_markdown(c.source, equations, c.get("attachments"))}</div>')
            continue
        if c.cell_type != "code":
            body.append(f'<div class="cell md">{text_to_html(str(c.get("source", "")))}</div>')
            continue
        if info.get("grade") and not info.get("solution"):
            body.append(_test_block(by_id[gid], equations))
            continue
        if str(gid or "").startswith(SELFCHECK):
            call = " ".join(ln.strip() for ln in c.source.splitlines() if ln.strip() and not ln.strip().startswith("#"))
            body.append(f'<div class="selfcheck">Self-check <code>{html.escape(call[:200])}</code>: not run while grading '
                        "(the graded tests below include it).</div>")
            continue
        if info.get("solution"):
            label = f'<div class="label">your code: <code>{html.escape(str(gid))}</code></div>'
            code = _code(c.source)
        elif c.source.strip() in lesson_code:
            n = len(c.source.strip().splitlines())
            label = ""
            code = f"<details><summary>the lesson's code ({n} line{'s' if n > 1 else ''})</summary>{_code(c.source)}</details>"
        else:
            label = '<div class="label">your cell</div>'
            code = _code(c.source)
        drawn = figures.get(c.source.strip())
        mine = _figures(drawn.pop(0), "figure from the notebook you submitted") if drawn else ""
        body.append(f'<div class="cell code">{label}{code}{_outputs(c)}{mine}</div>')

    total = auto[0] + hand[0] - late_penalty
    possible = auto[1] + hand[1]
    parts = [f"tests {_num(auto[0])} / {_num(auto[1])}"]
    if answers:
        parts.append(f"written answers {'still to be graded by hand' if waiting else f'{_num(hand[0])} / {_num(hand[1])}'}")
    if late_penalty:
        parts.append(f"late penalty &minus;{_num(late_penalty)}")
    failed = sum(1 for t in tests if not t.passed)
    verdict = (f'<span class="mark fail">{failed} of {len(tests)} tests failed</span>' if failed
               else f'<span class="mark pass">all {len(tests)} tests passed</span>')
    return (
        html_page_head(f"Feedback: {title} ({student})", _css())
        + f'<body><div class="page"><header><h1>Feedback: {html.escape(title)}</h1>'
        f'<p class="who">for <strong>{html.escape(student)}</strong></p>'
        f'<p class="total">Score <strong>{_num(total)} / {_num(possible)}</strong>: {", ".join(parts)}. {verdict}.</p>'
        f"{''.join(notes)}</header>"
        f'<section id="summary"><h2>Summary</h2>{_summary(tests, tasks, answers, states)}</section>'
        f'<section id="index"><h2>The graded cells</h2>{_index(tests)}</section>'
        f'<section id="notebook"><h2>Your notebook</h2>{"".join(body)}</section>'
        "</div></body></html>\n"
    )


def _answer_state(grade: Grade | None, unchanged: bool) -> str:
    """``"waiting"`` (for the instructor), ``"graded"`` (by hand), ``"blank"`` (the release's text, scored zero) or ``""``."""
    if grade is None:
        return ""
    if grade.waiting:
        return "waiting"
    return "blank" if unchanged and not grade.by_hand else "graded"


def _answer(cell: Any, grade: Grade | None, state: str, equations: Equations) -> str:
    gid = str(_nbg(cell).get("grade_id"))
    text = {"waiting": f"still to be graded by hand &middot; {_num(grade.points)} point{'s' if grade.points != 1 else ''}" if grade else "",
            "graded": f"{_num(grade.score)} / {_num(grade.points)}" if grade else "",
            "blank": f"not answered &middot; 0 / {_num(grade.points)}" if grade else ""}.get(state, "")
    comment = f'<div class="comment">{_markdown(grade.comment, equations)}</div>' if grade is not None and grade.comment else ""
    return (f'<section class="answer {state}" id="{_anchor("answer", gid)}"><div class="label">your answer: '
            f"<code>{html.escape(gid)}</code> &middot; {text}</div>{_markdown(cell.source, equations)}{comment}</section>")


# ----------------------------------------------------------------- exporter
def _grades(db_url: str, notebook: str, lesson: str, student: str) -> tuple[dict[str, Grade], float]:
    """The gradebook's entries of one submitted notebook, and its late penalty."""
    from nbgrader.api import Gradebook, MissingEntry

    with Gradebook(db_url) as gb:
        try:
            sub = gb.find_submission_notebook(notebook, lesson, student)
        except MissingEntry:
            return {}, 0.0
        comments = {c.name: c.comment for c in sub.comments}
        grades = {g.name: Grade(score=float(g.score), points=float(g.max_score), waiting=bool(g.needs_manual_grade),
                                by_hand=g.manual_score is not None, comment=comments.get(g.name) or None)
                  for g in sub.grades}
        return grades, float(sub.late_submission_penalty or 0.0)


def _lesson_page(nb: Any, resources: dict) -> str:
    """:func:`feedback_page` for the notebook nbgrader converts (the course root is the working directory)."""
    import importlib

    from autograder.lessons import LESSONS

    info = resources.get("nbgrader", {})
    lesson, student, notebook = str(info.get("assignment", "")), str(info.get("student", "")), str(info.get("notebook", ""))
    grades, late = _grades(info["db_url"], notebook, lesson, student) if info.get("db_url") else ({}, 0.0)
    known = LESSONS.get(lesson)
    tasks = getattr(importlib.import_module(f"autograder.checks.{lesson}"), "TASKS", {}) if known else {}
    title = f"{lesson}: {known.title}" if known else lesson or notebook
    figures = submitted_figures(Path("submitted") / student / lesson / f"{notebook}.ipynb")
    return feedback_page(nb, title=title, student=student, grades=grades, tasks=tasks, release=release_of(resources),
                         figures=figures, late_penalty=late)


class FeedbackExporter(Exporter):
    """nbgrader's exporter of ``generate_feedback`` in the course: the page of :func:`feedback_page`.

    The preprocessors nbgrader registers (the course's
    ``GenerateFeedback.preprocessors``: the grades, the hidden tests removed,
    the notebook sanitised) run first; the grades themselves come from the
    gradebook, the tasks from the lesson's hidden checks, the figures from the
    submitted notebook.
    """

    output_mimetype = "text/html"

    @default("file_extension")
    def _file_extension_default(self) -> str:
        return ".html"

    def from_notebook_node(self, nb: Any, resources: dict | None = None, **kw: Any) -> tuple[str, dict]:
        nb, resources = super().from_notebook_node(nb, resources, **kw)
        return _lesson_page(nb, resources), resources
