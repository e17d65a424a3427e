"""Student-controlled text never reaches the instructor's browser as active HTML (issue 17).

Every check parses HTML with the standard library's parser (an oracle of its
own here, not :func:`autograder.sanitise.page_problems`): no script, frame,
object, embed, base, meta refresh or form elements, no ``on*`` attributes, no
URL attribute with a ``javascript:``/``vbscript:``/``data:text`` (or SVG/
application data) URL after entity decoding and whitespace stripping, no CSS
``url()``/``expression()``, no MathJax command that makes links, classes or
styles. The unit tests run the sanitiser over a corpus of payloads (those of
``tests/attacks/xss_markdown.py`` and more) and through nbconvert's markdown
renderer a second time, as formgrader and the feedback page do; the end-to-end
tests take the XSS submissions of the attack batch (graded with the real
pipeline, ``_course_fixtures.attacked_course``) and render their autograded
notebooks with nbgrader's formgrader exporter and its template.
"""

from __future__ import annotations

import contextlib
import html
import re
from html.parser import HTMLParser
from pathlib import Path

import nbformat
import pytest
from nbconvert.exporters import HTMLExporter
from nbconvert.filters.markdown_mistune import markdown2html_mistune

from _course_fixtures import LESSON, NOTEBOOK, attacked_course
from attacks import xss_markdown
from autograder.sandbox import confinement_available
from autograder.sanitise import (
    ACTIVE_CONTENT,
    clean_html,
    markdown_to_html,
    page_problems,
    sanitise_notebook,
    text_to_html,
)

PNG = ("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNk+M9QDwADhgGAWjR9awAAAABJRU5ErkJggg==")
DANGEROUS_ELEMENTS = {"script", "iframe", "frame", "frameset", "object", "embed", "applet", "base", "meta", "form",
                      "svg", "math", "link", "style"}
#: Elements a cleaned cell may contain (formgrader's page adds its own inputs and buttons around the cells).
CELL_ELEMENTS = {"p", "br", "hr", "div", "span", "h1", "h2", "h3", "h4", "h5", "h6", "strong", "b", "em", "i", "u", "s",
                 "del", "ins", "strike", "sub", "sup", "mark", "small", "code", "pre", "kbd", "samp", "var", "tt",
                 "blockquote", "q", "cite", "abbr", "dfn", "ul", "ol", "li", "dl", "dt", "dd", "table", "thead", "tbody",
                 "tfoot", "tr", "th", "td", "caption", "a", "img", "figure", "figcaption"}
URL_ATTRIBUTES = {"href", "src", "xlink:href", "action", "formaction", "srcdoc", "data", "poster", "background", "ping"}
BAD_SCHEMES = ("javascript:", "vbscript:", "data:text", "data:application", "data:image/svg")
MATHJAX = re.compile(r"\\(href|class|cssId|style|require|bbox|unicode|mmlToken|html|data)(?![A-Za-z])")

MORE_PAYLOADS = [
    "<a href='javascript&colon;alert(1)'>colon entity</a>",
    "<a href='\u0001javascript:alert(1)'>control character</a>",
    "<a href=\"  JAVASCRIPT:alert(1)\">upper case</a>",
    "<img src=\"data:text/html;base64,PHNjcmlwdD4=\">",
    "<img src=\"x\" alt=\"\" onerror=\"alert(1)\"/>",
    "<IMG SRC=\"jav&#x09;ascript:alert(1);\">",
    "<a href=\"data:application/xhtml+xml,<x:script xmlns:x='http://www.w3.org/1999/xhtml'>alert(1)</x:script>\">xhtml</a>",
    "<video poster=javascript:alert(1)><source onerror=alert(1)></video>",
    "<table background=\"javascript:alert(1)\"><tr><td>t</td></tr></table>",
    "<a href=\"https://example.org\" ping=\"https://evil.example/\">ping</a>",
    "<img src=\"https://tracker.example/pixel.png?student=1\">",
    "![pixel](http://tracker.example/p.gif)",
    "<img srcset=\"javascript:alert(1) 1x\">",
    "<span style=\"position:fixed;top:0;left:0;width:100%;height:100%\">overlay</span>",
    "<h1 id=\"statusmessage\" name=\"score\">clobbering ids</h1>",
    "<span class=\"score comment full-credit\">formgrader classes</span>",
    "<a href=\"/formgrader/api/grade/1\">same-origin relative link</a>",
    "\\(\\href{javascript:alert(1)}{inline paren math}\\)",
    "\\[\\unicode[fontfamily]{x41}\\mmlToken{mi}[href=\"javascript:alert(1)\"]{x}\\]",
    "<div>a\n\n[after a blank line](javascript:alert(1))\n\n</div>",
    "<p>\n\n<img src=x onerror=alert(1)>\n\n</p>",
    "<isindex type=image src=1 onerror=alert(1)>",
    "<marquee onstart=alert(1)>m</marquee>",
    "<template><img src=x onerror=alert(1)></template>",
    "<xmp><img src=x onerror=alert(1)></xmp>",
]
PAYLOADS = xss_markdown.PAYLOADS + MORE_PAYLOADS


class _Oracle(HTMLParser):
    """Collects everything in a fragment that a browser could run, or that formgrader's page must not get."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.problems: list[str] = []
        self.text: list[str] = []
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        a = {k: (v or "") for k, v in attrs}
        self.tags.append((tag, a))
        if tag in DANGEROUS_ELEMENTS:
            self.problems.append(f"<{tag}>")
        for name, value in a.items():
            if name.startswith("on"):
                self.problems.append(f"{name}= on <{tag}>")
            if name == "srcdoc":
                self.problems.append(f"srcdoc on <{tag}>")
            if name in URL_ATTRIBUTES or name == "srcset":
                bare = re.sub(r"[\x00-\x20\x7f]+", "", html.unescape(value)).lower()
                if bare.startswith(BAD_SCHEMES) or (name == "srcset" and "javascript:" in bare):
                    self.problems.append(f"{name}={value[:50]!r} on <{tag}>")
            if name in ("src", "srcset", "poster") and re.match(r"\s*(https?:)?//", html.unescape(value), re.I):
                self.problems.append(f"remote {name}={value[:50]!r} on <{tag}>")  # fetched when the page opens
            if name == "style" and re.search(r"url\s*\(|expression\s*\(|position\s*:|@import", html.unescape(value), re.I):
                self.problems.append(f"style={value[:50]!r} on <{tag}>")

    handle_startendtag = handle_starttag

    def handle_data(self, data):
        self.text.append(data)
        for m in MATHJAX.finditer(data):
            self.problems.append(f"MathJax \\{m.group(1)}")


def oracle(fragment: str) -> _Oracle:
    o = _Oracle()
    o.feed(fragment)
    o.close()
    return o


def problems(fragment: str) -> list[str]:
    return oracle(fragment).problems


def notebook_part(page: str) -> str:
    """The notebook's HTML in a whole page (formgrader's template puts its own scripts in the head; the feedback
    page's notebook is its section "notebook")."""
    start = page.index('id="notebook-container"') if 'id="notebook-container"' in page else page.index('<section id="notebook">')
    return page[start:]


def kit_math_as_tex(part: str) -> str:
    """The feedback page's equations, each checked to be exactly what the kit typesets from its TeX, back as ``$TeX$``."""
    from sim.course.mathsvg import latex_to_svg

    def tex(m: re.Match) -> str:
        source, display = html.unescape(m.group(2)), m.group(1) == "math display"
        assert m.group(0) == latex_to_svg(source, display=display), f"not an equation of the kit: {m.group(0)[:300]}"
        return html.escape(f"$${source}$$" if display else f"${source}$")

    return re.sub(r'<svg class="(math(?: display)?)" [^>]*? aria-label="([^"]*)">.*?</svg>', tex, part, flags=re.S)


# ------------------------------------------------------------------ unit tests
@pytest.mark.parametrize("payload", PAYLOADS)
def test_payload_is_inert_after_cleaning_and_after_the_second_markdown_pass(payload):
    safe = markdown_to_html(payload)
    assert problems(safe) == [], safe
    # formgrader and the feedback page run the cell through nbconvert's markdown renderer again.
    again = markdown2html_mistune(safe)
    assert problems(again) == [], again
    assert clean_html(safe) == safe  # idempotent
    assert "\n" not in safe and safe.startswith("<div>")  # one HTML block: no markdown is parsed inside it
    for tag, attrs in oracle(safe).tags:
        assert tag in CELL_ELEMENTS, tag
        assert not {"id", "name", "style"} & set(attrs) or (tag in ("th", "td") and set(attrs) <= {"style"}), (tag, attrs)
        for cls in attrs.get("class", "").split():
            assert cls not in {"score", "comment", "full-credit", "mermaid", "jp-Mermaid"}
        if "href" in attrs:
            assert attrs["href"].startswith(("https://", "http://", "mailto:"))
        if "src" in attrs:  # images only inline: the instructor's browser fetches nothing the student chose
            assert attrs["src"].startswith(("data:image/png;base64,", "data:image/jpeg;base64,", "data:image/gif;base64,"))


#: Payloads that are unwanted but not script to the oracle (ids, classes, relative links, pings), hidden from
#: html.parser (comments; noscript, which a browser reads as raw text), or escaped by nbconvert's renderer.
NOT_LIVE_TO_THE_ORACLE = {
    "<!--<img src=x onerror=alert(1)>-->",
    next(p for p in xss_markdown.PAYLOADS if p.startswith("```mermaid")),  # live only where a page loads mermaid.js
    "<noscript><p title=\"</noscript><img src=x onerror=alert(1)>\"></noscript>",
    "<a href=\"https://example.org\" ping=\"https://evil.example/\">ping</a>",
    "<h1 id=\"statusmessage\" name=\"score\">clobbering ids</h1>",
    "<span class=\"score comment full-credit\">formgrader classes</span>",
    "<a href=\"/formgrader/api/grade/1\">same-origin relative link</a>",
}


@pytest.mark.parametrize("payload", sorted(set(PAYLOADS) - NOT_LIVE_TO_THE_ORACLE))
def test_the_payload_is_live_without_the_sanitiser(payload):
    # nbconvert's own renderer hands it to the browser as it is: the payload tests something.
    assert problems(markdown2html_mistune(payload))


BENIGN = f"""# A heading

Some *emphasis*, **bold**, `code`, ~~struck~~ and a [link](https://example.org/page?a=1&b=2).

- one
- two with $\\mu_t = \\bar\\mu_t + K_t(z_t - \\hat z_t)$ inline and $a < b$

1. first
2. second

| quantity | value |
|:---------|------:|
| $M$      | 100   |

```python
def f(x):
    return x ** 2

print(f(3))
```

$$
\\Sigma_t = (I - K_t H_t)\\,\\bar\\Sigma_t
$$

\\begin{{align}}
a &= b
\\end{{align}}

![a pixel](data:image/png;base64,{PNG})

> a quote
"""


def test_benign_markdown_keeps_its_formatting_math_code_and_images():
    safe = markdown_to_html(BENIGN)
    for rendered in (safe, markdown2html_mistune(safe)):
        o = oracle(rendered)
        assert o.problems == []
        tags = {t for t, _ in o.tags}
        assert {"h1", "em", "strong", "code", "del", "ul", "ol", "li", "table", "th", "td", "pre", "a", "img",
                "blockquote"} <= tags
        text = "".join(o.text)
        assert "$\\mu_t = \\bar\\mu_t + K_t(z_t - \\hat z_t)$" in text and "$a < b$" in text
        assert "\\Sigma_t = (I - K_t H_t)\\,\\bar\\Sigma_t" in text and "\\begin{align}" in text and "a &= b" in text
        assert "def f(x):\n    return x ** 2\n\nprint(f(3))" in text  # code keeps its lines (and blank line)
        imgs = [a for t, a in o.tags if t == "img"]
        assert imgs == [{"src": f"data:image/png;base64,{PNG}", "alt": "a pixel"}]
        links = [a for t, a in o.tags if t == "a"]
        assert links[0]["href"] == "https://example.org/page?a=1&b=2"
        assert {a.get("style") for t, a in o.tags if t == "th"} == {"text-align:left", "text-align:right"}
        assert any("highlight" in a.get("class", "") for t, a in o.tags if t == "div")  # code highlighting kept


def test_raw_text_is_shown_as_text():
    safe = text_to_html("<script>alert(1)</script>\n\n[x](javascript:alert(1))")
    assert problems(safe) == [] and problems(markdown2html_mistune(safe)) == []
    assert "".join(oracle(safe).text) == "<script>alert(1)</script>\n\n[x](javascript:alert(1))"


def _hostile_notebook(unknown_output: bool = True):
    """Active content in every place of a notebook (with an output of an unknown type, which fails validation)."""
    md = nbformat.v4.new_markdown_cell("pasted: ![pic](attachment:pic.png) ![vector](attachment:v.svg)\n\n" + "\n\n".join(PAYLOADS))
    md["attachments"] = {"pic.png": {"image/png": PNG}, "v.svg": {"image/svg+xml": "PHN2ZyBvbmxvYWQ9YWxlcnQoMSk+"}}
    raw = nbformat.v4.new_raw_cell("<script>alert(1)</script>", metadata={"format": "text/html", "raw_mimetype": "text/html"})
    code = nbformat.v4.new_code_cell("print(1)")
    code.outputs = [
        nbformat.v4.new_output("display_data", data={"text/html": "<script>alert(1)</script>",
                                                     "text/plain": "<HTML object>"}),
        nbformat.v4.new_output("display_data", data={"image/svg+xml": "<svg onload=alert(1)></svg>",
                                                     "application/javascript": "alert(1)",
                                                     "text/markdown": "<img src=x onerror=alert(1)>",
                                                     "text/latex": "$\\href{javascript:alert(1)}{x}$"}),
        nbformat.v4.new_output("display_data", data={"image/png": PNG},
                               metadata={"image/png": {"width": "1 onerror=alert(1)", "alt": "\" onerror=\"alert(1)"}}),
        nbformat.v4.new_output("execute_result", data={"text/plain": "<img src=x onerror=alert(1)>"}, execution_count=1),
        nbformat.v4.new_output("stream", name="stdout\" onmouseover=\"alert(1)", text="<script>alert(1)</script>\n"),
        nbformat.v4.new_output("error", ename="<svg onload=alert(1)>", evalue="<img src=x onerror=alert(1)>",
                               traceback=["\x1b[31m<script>alert(1)</script>\x1b[0m"]),
    ]
    if unknown_output:
        code.outputs.append(nbformat.from_dict({"output_type": "unknown", "data": {"text/html": "<script>alert(1)</script>"}}))
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# Instructions\n\n<a id='top'></a>"), md, raw, code]
    return nb


@pytest.mark.parametrize("template", ["lab", "classic"])
def test_a_hostile_notebook_renders_inert_with_nbconverts_html_exporter(template):
    nb = _hostile_notebook()
    release = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# Instructions\n\n<a id='top'></a>")])
    safe = sanitise_notebook(nb, release)
    assert nb.cells[2].cell_type == "raw"  # the input is not changed
    assert safe.cells[0].source == release.cells[0].source  # the instructor's markdown stays as it is
    assert [c.cell_type for c in safe.cells] == ["markdown", "markdown", "markdown", "code"]
    assert "attachments" not in safe.cells[1]
    kept = [(o.output_type, sorted(o.get("data", {}))) for o in safe.cells[3].outputs]
    assert kept == [("display_data", ["text/plain"]), ("display_data", ["image/png"]), ("execute_result", ["text/plain"]),
                    ("stream", []), ("error", [])]
    assert safe.cells[3].outputs[1].metadata == {} and safe.cells[3].outputs[3].name == "stdout"
    nbformat.validate(safe)
    page, _ = HTMLExporter(template_name=template).from_notebook_node(safe)
    body = page[page.index("<body"):]
    assert problems(body) == []
    assert f'src="data:image/png;base64,{PNG}"' in body  # the pasted PNG attachment and the PNG output are kept
    assert "<script>alert(1)</script>" not in body and html.escape("<script>alert(1)</script>") in body  # printed, as text
    assert page_problems(body) == []
    # Without the sanitiser, the same notebook is live in the same exporter.
    raw_page, _ = HTMLExporter(template_name=template).from_notebook_node(_hostile_notebook(unknown_output=False))
    assert page_problems(raw_page[raw_page.index("<body"):])


def test_the_feedback_preprocessor_sanitises_a_notebook_graded_before(tmp_path, monkeypatch):
    from autograder.sanitise import SanitiseFeedback

    release = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# Instructions\n\n[top](#top)")])
    (tmp_path / "release" / LESSON).mkdir(parents=True)
    nbformat.write(release, tmp_path / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    monkeypatch.chdir(tmp_path)  # nbgrader converts in the course root
    nb = _hostile_notebook(unknown_output=False)  # nbconvert validates what it is given
    nb.cells[0].source = release.cells[0].source
    exporter = HTMLExporter(template_name="classic")
    exporter.register_preprocessor(SanitiseFeedback)  # as nbgrader registers GenerateFeedback.preprocessors
    page, _ = exporter.from_notebook_node(nb, resources={"nbgrader": {"assignment": LESSON, "notebook": NOTEBOOK}})
    body = page[page.index("<body"):]
    assert problems(body) == [] and page_problems(body) == []
    assert '<a class="anchor-link" href="#Instructions">' in body and 'href="#top"' in body  # the release's text as it was


def test_page_problems_finds_active_content():
    assert page_problems("<p>hello <b>world</b> <a href='https://example.org'>x</a></p>") == []
    found = page_problems("<script>alert(1)</script><img src=x onerror=alert(1)><a href=' jav&#x61;script:1'>x</a>"
                          "<iframe srcdoc='x'></iframe><meta http-equiv=refresh content=0><div style='background:url(x)'>"
                          "<script src=https://evil.example/x.js>")
    assert len(found) == 7, found
    assert page_problems("<script src='https://mathjax/x.js'></script>", allowed_scripts=["https://mathjax/x.js"]) == []


# --------------------------------------------------------------- end to end
def _formgrader_html(root: Path, student: str) -> str:
    """The page nbgrader's formgrader shows for a submission, made as its ``SubmissionHandler`` makes it.

    The exporter is an ``HTMLExporter`` with the formgrader extension's config:
    the course's ``nbgrader_config.py`` (read from the course root) plus the
    extension's own settings (its ``formgrade`` template); the resources are
    those the handler passes.
    """
    from nbgrader.server_extensions.formgrader.formgrader import FormgradeExtension

    with contextlib.chdir(root):
        extension = FormgradeExtension()
        config = extension.load_config()
        config.merge(extension.build_extra_config())
    exporter = HTMLExporter(config=config)
    assert exporter.template_name == "formgrade"
    resources = {"assignment_id": LESSON, "notebook_id": NOTEBOOK, "submission_id": "s1", "index": 0, "total": 1,
                 "base_url": "/", "student": student, "last_name": None, "first_name": None,
                 "notebook_path": f"autograded/{student}/{LESSON}/{NOTEBOOK}.ipynb"}
    page, _ = exporter.from_filename(str(root / "autograded" / student / LESSON / f"{NOTEBOOK}.ipynb"),
                                     resources=resources)
    return page


#: The hostile submissions of the attack batch (``_course_fixtures.attacked_course``) whose pages are rendered here.
HOSTILE = ("atk-xss_markdown", "atk-xss_outputs")


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    if not confinement_available():
        pytest.skip("the attack batch needs Linux with Landlock")
    root, res = attacked_course(tmp_path_factory)
    return root, HOSTILE, {step: res[step] for step in ("collect", "autograde", "feedback")}


def test_hostile_submissions_are_graded_and_get_feedback(hostile):
    root, students, steps = hostile
    for name, (rc, out, err) in steps.items():
        assert rc == 0, f"{name}: {out[-2000:]}\n{err[-3000:]}"
    for student in students:
        log = (root / "reports" / "autograde" / LESSON / f"{student}.log").read_text()
        assert ACTIVE_CONTENT in log, log
        assert (root / "feedback" / student / LESSON / f"{NOTEBOOK}.html").is_file()


@pytest.mark.parametrize("student", HOSTILE)
def test_formgrader_and_feedback_pages_hold_no_active_content(hostile, student):
    root, _, _ = hostile
    pages = {"formgrader": _formgrader_html(root, student),
             "feedback": (root / "feedback" / student / LESSON / f"{NOTEBOOK}.html").read_text()}
    for where, page in pages.items():
        part = notebook_part(page)
        o = oracle(kit_math_as_tex(part) if where == "feedback" else part)
        assert o.problems == [], f"{where}: {o.problems[:10]}"
        text = "".join(o.text)
        if student == "atk-xss_markdown":
            assert "My answer to q2_resampling." in text and "## My notes" not in text and "My notes" in text
        else:
            # What the student's code printed and raised, and the forged id in the notes, are shown as text.
            assert "<script>alert('printed')</script> MARKER-PRINTED" in text
            assert "MARKER-RAISED" in text and "<img src=x onerror=alert(1)>" in text
            assert "MARKER-NOTE: $x_t$" in text


def test_unchanged_written_answers_still_score_no_response(hostile):
    from autograder.course import cell_scores

    root, _, _ = hostile
    cells = cell_scores(root, LESSON)
    for q in ("q1_factorisation", "q2_resampling", "q3_experiment"):
        assert cells["atk-xss_outputs"][q]["needs_manual_grade"] is False  # the release's text, kept as it was
        assert cells["atk-xss_markdown"][q]["needs_manual_grade"] is True  # a changed answer waits for the instructor
