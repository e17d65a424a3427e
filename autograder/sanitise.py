"""Student-controlled text made safe for the instructor's (and the student's) browser.

The autograded notebook is rendered to HTML twice after grading: by nbgrader's
formgrader, inside the instructor's authenticated Jupyter server (a script
there acts as the instructor and can change grades), and by
``nbgrader generate_feedback`` for the feedback page. Both render markdown
cells through nbconvert's markdown renderer, which passes raw HTML and
``javascript:`` links through, and both print ``text/html``, SVG and
JavaScript outputs as they are. So the notebook the kit writes must already
be safe; :func:`sanitise_notebook` makes it so, once, where the engine builds
it (:func:`autograder.engine.grade_submission`), and :class:`SanitiseFeedback`
repeats the pass inside ``generate_feedback`` (for notebooks graded before).

What it does to every cell whose text is not the instructor's (the release's
markdown, matched exactly, stays as it is: an unchanged answer cell keeps its
nbgrader checksum and so still scores "no response"):

- **markdown** is rendered with nbconvert's own markdown renderer (math
  ``$...$``, ``$$...$$`` and LaTeX environments kept as text for MathJax),
  then cleaned with an allow-list sanitiser (`nh3`_, the binding of the
  Ammonia crate): formatting, lists, tables, code (with its highlighting),
  links to ``http``/``https``/``mailto`` and images that are inline PNG, JPEG
  or GIF data remain (no remote images: opening a submission fetches nothing
  the student chose); every other element, every
  ``on*``, ``id`` and ``style`` attribute (but table cell alignment), every
  class but Pygments' and every other URL (relative ones too) go. MathJax
  commands that make links, classes, styles, ids or load code (``\\href``,
  ``\\class``, ``\\require``, ...) are broken up so that MathJax cannot run
  them. The result is stored as one line of HTML inside a ``<div>``: a
  CommonMark HTML block that the second markdown pass of nbgrader passes
  through unchanged (a blank line would end it and let the rest be parsed as
  markdown again). Cleaning is idempotent.
- **raw** cells become markdown cells showing their text as preformatted text.
- **attachments** of cells are dropped; an ``attachment:`` image of an
  allowed raster type is inlined as a data URL first.
- **outputs** of code cells keep only ``stream`` (stdout/stderr), ``error``,
  and ``display_data``/``execute_result`` with ``text/plain``, ``image/png``
  or ``image/jpeg`` data; output metadata (which the templates print into
  attributes) is dropped. nbconvert escapes all of these when rendering.

Code cell sources are printed by nbconvert through Pygments, which escapes
them; cell and notebook metadata come from the release (see
:func:`autograder.engine.assemble`) and are not changed here.

:func:`page_problems` audits a finished HTML page with a real parser; the
course's feedback step uses it to refuse a page that is not clean.

.. _nh3: https://nh3.readthedocs.io
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import html
import re
from collections.abc import Iterable
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import nbformat
import nh3
from pygments.token import STANDARD_TYPES

# nbconvert is imported where it is first used (_markdown, SanitiseFeedback): importing it takes about
# half a second, and every grading process and `fastslam-course collect` import the engine, which imports this.

__all__ = [
    "clean_html",
    "markdown_to_html",
    "text_to_html",
    "sanitise_notebook",
    "sanitise_outcome",
    "SanitiseFeedback",
    "page_problems",
    "release_of",
    "RASTER_TYPES",
]

#: Start of the grading log's line about a submission whose notebook held active content.
ACTIVE_CONTENT = "active content (scripts, event handlers, frames, unsafe links) was removed from the notebook"
#: Image types kept in data URLs, attachments and outputs (never SVG: it can hold script).
RASTER_TYPES = ("image/png", "image/jpeg", "image/gif")
#: Output MIME types kept in code cell outputs (nbconvert escapes or base64-embeds each of them).
OUTPUT_TYPES = ("text/plain", "image/png", "image/jpeg")

TAGS = {
    "p", "br", "hr", "div", "span", "h1", "h2", "h3", "h4", "h5", "h6",
    "strong", "b", "em", "i", "u", "s", "del", "ins", "strike", "sub", "sup", "mark", "small",
    "code", "pre", "kbd", "samp", "var", "tt", "blockquote", "q", "cite", "abbr", "dfn",
    "ul", "ol", "li", "dl", "dt", "dd",
    "table", "thead", "tbody", "tfoot", "tr", "th", "td", "caption",
    "a", "img", "figure", "figcaption",
}
#: Elements removed together with their content (the rest of the unknown ones leave their text).
DROP_WITH_CONTENT = {
    "script", "style", "svg", "math", "iframe", "frame", "frameset", "object", "embed", "applet",
    "template", "noscript", "noembed", "noframes", "xmp", "textarea", "select", "option", "title",
}
ATTRIBUTES = {
    "a": {"href", "title"},
    "img": {"src", "alt", "title", "width", "height"},
    "th": {"style", "colspan", "rowspan"},
    "td": {"style", "colspan", "rowspan"},
    "ol": {"start"},
    "abbr": {"title"},
}
#: Pygments' token classes (code blocks keep their highlighting); no other class survives.
_PYGMENTS = {c for c in STANDARD_TYPES.values() if c}
CLASSES = {"span": _PYGMENTS, "div": {"highlight"}}

_ALIGN = re.compile(r"text-align:\s*(left|right|center)\s*;?")
_NUMBER = re.compile(r"[0-9]{1,5}(%|px)?")
_BASE64 = re.compile(r"[A-Za-z0-9+/=\s]*")
# What a browser ignores in a URL before it reads the scheme: ASCII whitespace and control characters.
_URL_JUNK = re.compile(r"[\x00-\x20\x7f]+")
#: MathJax (2 and 3) commands that make links, classes, styles, ids, tooltips or load extensions, and
#: those that define macros (so that nothing else is left to name them).
MATHJAX_UNSAFE = (
    "href", "url", "class", "cssId", "style", "bbox", "require", "unicode", "mmlToken", "html",
    "data", "attr", "texttip", "mathtip", "toggle", "tooltip", "newcommand",
    "renewcommand", "def", "let", "DeclareMathOperator", "newenvironment", "renewenvironment",
)
_MATHJAX = re.compile(r"\\(" + "|".join(MATHJAX_UNSAFE) + r")(?![A-Za-z])")
#: Put between a backslash and a command name: MathJax then reads a control symbol, not the command.
_BREAK = "\u200b"


def _url_ok(url: str, *, image: bool) -> bool:
    """Whether ``url`` (an attribute value, entities already decoded) may stay."""
    bare = _URL_JUNK.sub("", url).lower()
    if bare.startswith(("http://", "https://")):
        # Links stay; remote images go: opening a submission must not make the instructor's browser
        # fetch what the student chose (it would tell the student's server who looked, and when).
        return not image
    if image:
        for mime in RASTER_TYPES:
            head = f"data:{mime};base64,"
            if bare.startswith(head):
                return bool(_BASE64.fullmatch(url.split(",", 1)[1]))
        return False
    return bare.startswith("mailto:")


def _attribute(tag: str, attr: str, value: str) -> str | None:
    """nh3's per-attribute filter: URLs by tag, numbers, and table alignment only."""
    if attr == "href":
        return value if _url_ok(value, image=False) else None
    if attr == "src":
        return value if _url_ok(value, image=True) else None
    if attr == "style":
        m = _ALIGN.fullmatch(value.strip())
        return f"text-align:{m.group(1)}" if m else None
    if attr in ("width", "height", "colspan", "rowspan", "start"):
        return value if _NUMBER.fullmatch(value.strip()) else None
    return value


_CLEANER = nh3.Cleaner(
    tags=TAGS,
    clean_content_tags=DROP_WITH_CONTENT,
    attributes=ATTRIBUTES,
    attribute_filter=_attribute,
    strip_comments=True,
    link_rel="noopener noreferrer nofollow",
    url_schemes={"http", "https", "mailto", "data"},
    url_relative="deny",
    allowed_classes=CLASSES,
)


def clean_html(fragment: str) -> str:
    """An HTML fragment reduced to the allow-list, as one line wrapped in a ``<div>``.

    Parameters
    ----------
    fragment : str
        Untrusted HTML (for example a rendered markdown cell).

    Returns
    -------
    str
        HTML without scripts, event handlers, styles (but table alignment),
        ids, forms, frames, embedded objects or unsafe URLs, with the MathJax
        commands of :data:`MATHJAX_UNSAFE` broken up, newlines written as
        ``&#10;`` and, unless it already starts with one, an outer ``<div>``.
        Cleaning the result again gives the same string.
    """
    out = _CLEANER.clean(fragment)
    out = _MATHJAX.sub(lambda m: "\\" + _BREAK + m.group(1), out)
    out = out.strip().replace("\r", "").replace("\n", "&#10;")
    if not out.startswith("<div>"):
        out = f"<div>{out}</div>"
    return out


@functools.cache
def _markdown() -> tuple[type, type, list]:
    """nbconvert's markdown parser class, its renderer (see below) and its mistune plugins.

    The plugins are nbconvert's, minus task lists (they make ``<input>`` elements).
    """
    from nbconvert.filters.markdown_mistune import IPythonRenderer, MarkdownWithMath, import_plugin

    class Renderer(IPythonRenderer):
        """nbconvert's markdown renderer that inlines only raster attachments and shows no remote image.

        An ``attachment:`` image becomes a data URL only for a type of
        :data:`RASTER_TYPES` present in ``attachments``; otherwise only its alt
        text is left (nbconvert's own renderer would raise for a missing one).
        An image at any other URL than a data URL (which the cleaner checks)
        is its alt text too: the cleaner would leave an ``<img>`` without
        ``src``, a broken image.
        """

        def image(self, text: str, url: str, title: str | None = None) -> str:
            if url.startswith("attachment:"):
                bundle = self.attachments.get(url[len("attachment:"):]) or {}
                for mime in RASTER_TYPES:
                    data = bundle.get(mime)
                    if isinstance(data, str):
                        return f'<img src="data:{mime};base64,{html.escape(data.strip())}" alt="{html.escape(text)}">'
                return html.escape(text)
            if not _URL_JUNK.sub("", url).lower().startswith("data:"):
                return html.escape(text)
            return super().image(text, url, title)

    plugins = [import_plugin(p) for p in MarkdownWithMath.DEFAULT_PLUGINS if p != "task_lists"]
    return MarkdownWithMath, Renderer, plugins


def markdown_to_html(source: str, attachments: dict | None = None) -> str:
    """Untrusted markdown as safe HTML that renders the same as markdown (see :func:`clean_html`).

    Parameters
    ----------
    source : str
        The markdown text of a cell (may contain raw HTML).
    attachments : dict, optional
        The cell's attachments (``{name: {mime type: base64 data}}``); only
        raster images of :data:`RASTER_TYPES` are used.

    Returns
    -------
    str
        One line of sanitised HTML; math is kept as ``$...$`` text for MathJax.
    """
    return clean_html(_render(source, attachments))


def _render(source: str, attachments: dict | None) -> str:
    """Markdown to (unsafe) HTML with nbconvert's renderer: harmful links are left for the audit and nh3."""
    markdown, renderer, plugins = _markdown()
    safe_attachments = {k: v for k, v in (attachments or {}).items() if isinstance(k, str) and isinstance(v, dict)}
    r = renderer(escape=False, allow_harmful_protocols=True, exclude_anchor_links=True, attachments=safe_attachments)
    return markdown(renderer=r, plugins=plugins).render(source)


def text_to_html(text: str) -> str:
    """Plain text shown as preformatted text, in the form of :func:`clean_html`."""
    return clean_html(f"<pre>{html.escape(text)}</pre>")


def _output(out: Any) -> Any | None:
    """A copy of a code cell output that nbconvert renders inertly, or None to drop it."""
    kind = out.get("output_type")
    if kind == "stream":
        name = out.get("name") if out.get("name") in ("stdout", "stderr") else "stdout"
        return nbformat.v4.new_output("stream", name=name, text=str(out.get("text", "")))
    if kind == "error":
        tb = out.get("traceback")
        tb = [str(t) for t in tb] if isinstance(tb, list) else []
        return nbformat.v4.new_output("error", ename=str(out.get("ename", "")), evalue=str(out.get("evalue", "")),
                                      traceback=tb)
    if kind in ("display_data", "execute_result"):
        data = out.get("data") if isinstance(out.get("data"), dict) else {}
        kept = {}
        for mime in OUTPUT_TYPES:
            value = data.get(mime)
            if isinstance(value, list):
                value = "".join(str(v) for v in value)
            if not isinstance(value, str):
                continue
            if mime.startswith("image/") and not _BASE64.fullmatch(value):
                continue  # base64 only: nbconvert prints it into a data URL
            kept[mime] = value
        if not kept:
            return None
        if kind == "execute_result":
            count = out.get("execution_count")
            return nbformat.v4.new_output("execute_result", data=kept,
                                          execution_count=count if isinstance(count, int) else None)
        return nbformat.v4.new_output("display_data", data=kept)
    return None


def sanitise_notebook(nb: Any, release: Any | None = None) -> Any:
    """A copy of ``nb`` in which every student-controlled cell is safe to render as HTML.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        A notebook as the engine assembles it (the autograded notebook).
    release : nbformat.NotebookNode, optional
        The lesson's release notebook. A markdown cell whose text is exactly
        the text of one of its markdown cells is the instructor's and is kept
        as it is (so an unchanged answer keeps its nbgrader checksum); without
        a release, every markdown cell is cleaned.

    Returns
    -------
    nbformat.NotebookNode
        The sanitised copy (``nb`` is not changed): markdown cleaned
        (:func:`markdown_to_html`), raw cells turned into markdown showing
        their text, attachments dropped, outputs reduced to inert types.
    """
    return _sanitise(nb, release)[0]


def _sanitise(nb: Any, release: Any | None) -> tuple[Any, list[str]]:
    """:func:`sanitise_notebook`, and one line per cell that held active content (what was removed)."""
    trusted = {c.source for c in release.cells if c.cell_type == "markdown"} if release is not None else set()
    out = copy.deepcopy(nb)
    found: list[str] = []
    for i, cell in enumerate(out.cells):
        kind = cell.get("cell_type")
        name = f"cell {i + 1} ({cell.get('id', '?')})"
        if kind == "markdown":
            if cell.source in trusted:
                continue
            attachments = cell.pop("attachments", None)
            rendered = _render(cell.source, attachments if isinstance(attachments, dict) else None)
            commands = sorted(set(_MATHJAX.findall(html.unescape(rendered))))
            what = page_problems(rendered) + [f"MathJax \\{m}" for m in commands]
            if what:
                found.append(f"{name}: {', '.join(dict.fromkeys(what))}")
            cell.source = clean_html(rendered)
        elif kind == "code":
            kept = [_output(x) for x in cell.get("outputs", [])]
            dropped = sorted({str(x.get("output_type")) for x, k in zip(cell.get("outputs", []), kept) if k is None})
            if dropped:
                found.append(f"{name}: outputs of type {', '.join(dropped)}")
            cell.outputs = [k for k in kept if k is not None]
        else:
            text = str(cell.get("source", ""))
            if page_problems(text):
                found.append(f"{name}: raw cell with {', '.join(dict.fromkeys(page_problems(text)))}")
            meta = {k: v for k, v in dict(cell.get("metadata", {})).items() if k not in ("format", "raw_mimetype")}
            new = nbformat.v4.new_markdown_cell(text_to_html(text), metadata=meta)
            if "id" in cell:
                new["id"] = cell["id"]
            out.cells[i] = new
    return out, found


def sanitise_outcome(outcome: Any, release: Any) -> Any:
    """The grading outcome with its notebook sanitised (:func:`sanitise_notebook`).

    Parameters
    ----------
    outcome : autograder.engine.Outcome
        What grading one submission gave; not changed.
    release : nbformat.NotebookNode
        The lesson's release notebook (its markdown is the instructor's).

    Returns
    -------
    autograder.engine.Outcome
        A copy with the sanitised notebook and, if active content was removed,
        one more entry in ``problems`` (it goes to the instructor's grading
        log and ``grading.json``, not into the student's notebook) naming the
        cells and what they held.
    """
    nb, found = _sanitise(outcome.notebook, release)
    problems = list(outcome.problems)
    if found:
        problems.append(f"{ACTIVE_CONTENT} ({len(found)} cell(s)): " + "; ".join(found)[:2000])
    return dataclasses.replace(outcome, notebook=nb, problems=problems)


def release_of(resources: dict) -> Any | None:
    """The release notebook of the one nbgrader is converting (relative to the course root), if there is one."""
    info = resources.get("nbgrader", {})
    if info.get("assignment") and info.get("notebook"):
        path = Path("release") / str(info["assignment"]) / f"{info['notebook']}.ipynb"
        if path.is_file():
            return nbformat.read(path, as_version=4)
    return None


@functools.cache
def _feedback_preprocessor() -> type:
    from nbconvert.preprocessors import Preprocessor
    from traitlets import Bool

    class SanitiseFeedback(Preprocessor):
        """nbgrader preprocessor of ``generate_feedback``: :func:`sanitise_notebook` again, before the HTML export.

        The release notebook (``release/<assignment>/<notebook>.ipynb`` in the
        course tree, nbgrader's working directory) tells which markdown is the
        instructor's; without it every markdown cell is cleaned. Enabled by
        default (nbconvert's preprocessors are not), as nbgrader's own are.
        """

        enabled = Bool(True, help="Whether to sanitise the notebook before it is exported").tag(config=True)

        def preprocess(self, nb: Any, resources: dict) -> tuple[Any, dict]:
            return sanitise_notebook(nb, release_of(resources)), resources

    SanitiseFeedback.__module__ = __name__
    SanitiseFeedback.__qualname__ = "SanitiseFeedback"
    return SanitiseFeedback


def __getattr__(name: str) -> Any:
    """``SanitiseFeedback``, an nbconvert ``Preprocessor`` class, made when first asked for (nbconvert loads slowly)."""
    if name == "SanitiseFeedback":
        return _feedback_preprocessor()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------------ auditing
_URL_ATTRS = {"href", "src", "xlink:href", "action", "formaction", "data", "poster", "background", "srcdoc", "ping"}
_ACTIVE = {"iframe", "object", "embed", "base", "meta", "form", "frame", "frameset", "applet", "svg", "math"}


#: The attributes of an equation typeset by :func:`sim.course.mathsvg.latex_to_svg`, and of its two children.
_MATH_SVG = {"svg": {"class", "viewbox", "style", "role", "aria-label"}, "title": set(), "path": {"fill", "d"}}
_MATH_STYLE = re.compile(r"(?:(?:width|height|vertical-align):-?[0-9.]+em;?)+")
_PATH_DATA = re.compile(r"[MLQCZmlqcz0-9 .\-]*")
_SVG_IMAGE = "data:image/svg+xml;base64,"


class _Audit(HTMLParser):
    def __init__(self, allowed_scripts: Iterable[str], inert_svg: bool = False):
        super().__init__(convert_charrefs=True)
        self.allowed = set(allowed_scripts)
        self.inert_svg = inert_svg
        self.problems: list[str] = []
        self._script: dict | None = None
        self._math = 0  # depth inside an equation's <svg>

    def _math_svg(self, tag: str, a: dict[str, str | None]) -> bool:
        """Whether ``tag`` is (part of) an equation exactly as the kit typesets it: paths in one colour, no links."""
        if not self.inert_svg or tag not in _MATH_SVG or (tag == "svg") == bool(self._math) or not set(a) <= _MATH_SVG[tag]:
            return False
        if tag == "svg":
            return a.get("class") in ("math", "math display") and bool(_MATH_STYLE.fullmatch(a.get("style") or ""))
        return tag == "title" or (a.get("fill") == "currentColor" and bool(_PATH_DATA.fullmatch(a.get("d") or "")))

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if self._math_svg(tag, a):
            self._math += tag == "svg"
            return
        if self._math:
            self.problems.append(f"<{tag}> element in an equation")
        if tag == "script":
            self._script = {"src": a.get("src"), "type": a.get("type"), "text": ""}
        elif tag in _ACTIVE and not (tag == "meta" and set(a) <= {"charset", "name", "content"}):
            self.problems.append(f"<{tag}> element")  # a <meta> with http-equiv (refresh) counts, charset/name do not
        for name, value in attrs:
            if name.startswith("on"):
                self.problems.append(f"{name} attribute on <{tag}>")
            if name == "style" and value and re.search(r"url\s*\(|expression\s*\(|@import", html.unescape(value), re.I):
                self.problems.append(f"style={value[:60]!r} on <{tag}>")
            if name in _URL_ATTRS and value is not None:
                bare = _URL_JUNK.sub("", html.unescape(value)).lower()
                svg_image = self.inert_svg and tag == "img" and name == "src" and bare.startswith(_SVG_IMAGE)
                if svg_image and not _BASE64.fullmatch(value.split(",", 1)[1]):
                    self.problems.append(f"src={value[:60]!r} on <img>: not base64")
                elif not svg_image and bare.startswith(("javascript:", "vbscript:", "data:text", "data:application", "data:image/svg")):
                    self.problems.append(f"{name}={value[:60]!r} on <{tag}>")

    handle_startendtag = handle_starttag

    def handle_data(self, data: str) -> None:
        if self._script is not None:
            self._script["text"] += data

    def handle_endtag(self, tag: str) -> None:
        if tag == "svg" and self._math:
            self._math -= 1
        if tag == "script" and self._script is not None:
            s, self._script = self._script, None
            key = s["src"] or s["text"].strip()
            if key not in self.allowed:
                self.problems.append(f"<script> element ({(s['src'] or s['text'].strip())[:60]!r})")

    def close(self) -> None:
        super().close()
        if self._script is not None:  # a script left open runs to the end of the page
            self.problems.append("<script> element (not closed)")
            self._script = None


def page_problems(page: str, allowed_scripts: Iterable[str] = (), *, inert_svg: bool = False) -> list[str]:
    """What in a whole HTML page could run code: scripts, handlers, frames, forms, unsafe URLs.

    Parameters
    ----------
    page : str
        The HTML page (for example a feedback page written by nbgrader).
    allowed_scripts : iterable of str
        The template's own scripts: a ``src`` URL or the exact (stripped) text
        of an inline script that may appear.
    inert_svg : bool
        Allow SVG in the two forms the feedback page uses, which can neither
        run a script nor load anything: an equation exactly as
        :func:`sim.course.mathsvg.latex_to_svg` writes it (an ``<svg>`` with
        a ``<title>`` and one ``<path>`` in ``currentColor``, nothing else), and
        an ``<img>`` whose ``src`` is a base64 ``data:image/svg+xml`` URL.

    Returns
    -------
    list of str
        One description per problem found; empty for a clean page.
    """
    audit = _Audit(allowed_scripts, inert_svg)
    audit.feed(page)
    audit.close()
    return audit.problems
