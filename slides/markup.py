"""The deck source format and its HTML rendering.

A deck is one text file (Markdown-like; the full syntax is in slides/README.md):

- the lines before the first ``---`` line are the deck header, ``key: value``
  lines (``title``, ``subtitle``, ``short``, ``author``, ``date``);
- a line holding only ``---`` separates slides;
- ``<!-- class: title -->`` gives a slide CSS classes, ``<!-- cols: 60 40 -->``
  the relative widths of its columns;
- ``# Title`` is the slide's heading (``##``, ``###`` smaller headings);
- paragraphs, ``-``/``*`` bullets (nested by two spaces), ``1.`` numbered
  lists, ``> `` a highlighted box, pipe tables, fenced code blocks;
- ``$$ ... $$`` a display equation (one line or several), ``$...$`` inline math;
- ``![caption](fig:name){width=60%}`` a figure made by code (see
  :mod:`slides.figures`), ``![caption](images/x.png)`` an image file under
  ``slides/``;
- ``|||`` alone on a line starts the next column;
- ``Notes:`` alone on a line starts the speaker notes (to the slide's end).

Inline: ``**bold**``, ``*italic*``, ```code```, ``$math$``, ``\\$`` for a
dollar sign. There are no links to the web on purpose: the slides are offline.
"""

from __future__ import annotations

import html
import keyword
import re
from dataclasses import dataclass, field
from pathlib import Path

from sim.course.mathsvg import latex_to_svg

__all__ = ["Deck", "Slide", "Image", "parse_deck", "render_slide", "DeckError"]

SEPARATOR = "---"
COLUMN_BREAK = "|||"
NOTES = "Notes:"


class DeckError(ValueError):
    """A deck source that the builder cannot read; the message names file and line."""


@dataclass(frozen=True)
class Image:
    """An image a slide shows: ``fig:name`` (made by code) or a file under ``slides/``."""

    target: str
    caption: str
    width: str | None = None

    @property
    def is_figure(self) -> bool:
        return self.target.startswith("fig:")

    @property
    def name(self) -> str:
        return self.target[4:] if self.is_figure else self.target


@dataclass
class Slide:
    """One slide: its source lines (body and notes), classes and column widths."""

    number: int
    line: int  # first source line, for error messages
    body: list[str]
    notes: list[str]
    classes: list[str] = field(default_factory=list)
    cols: list[float] | None = None

    @property
    def title(self) -> str:
        for ln in self.body:
            if ln.startswith("# "):
                return ln[2:].strip()
        return ""

    def images(self) -> list[Image]:
        return [_image(m) for ln in self.body for m in _IMAGE.finditer(ln)]


@dataclass
class Deck:
    """A parsed deck: header fields and slides."""

    path: Path
    meta: dict[str, str]
    slides: list[Slide]

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def title(self) -> str:
        return self.meta.get("title", self.name)

    def images(self) -> list[Image]:
        return [im for s in self.slides for im in s.images()]


_DIRECTIVE = re.compile(r"^<!--\s*(class|cols)\s*:\s*(.*?)\s*-->\s*$")
_IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)(?:\{width=([0-9.]+(?:%|px|em))\})?")
_WEB = re.compile(r"\b(?:https?|ftp)://", re.I)


def _image(m: re.Match) -> Image:
    return Image(target=m.group(2), caption=m.group(1), width=m.group(3))


def parse_deck(path: str | Path) -> Deck:
    """Read a deck source file into a :class:`Deck`.

    Raises
    ------
    DeckError
        On a malformed header, a web URL (the slides must work offline), or an
        unknown directive.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    for i, ln in enumerate(lines, 1):
        if _WEB.search(ln):
            raise DeckError(f"{path}:{i}: web URLs are not allowed, the slides must work offline: {ln.strip()!r}")
    try:
        first = lines.index(SEPARATOR)
    except ValueError:
        raise DeckError(f"{path}: no '---' line; the header must be followed by '---' and the slides") from None
    meta: dict[str, str] = {}
    for i, ln in enumerate(lines[:first], 1):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        key, sep, value = ln.partition(":")
        if not sep or not key.strip().isidentifier():
            raise DeckError(f"{path}:{i}: header lines are 'key: value', got {ln!r}")
        meta[key.strip()] = value.strip()
    slides: list[Slide] = []
    chunk: list[str] = []
    start = first + 2
    in_code = False
    for i, ln in enumerate(lines[first + 1 :] + [SEPARATOR], first + 2):
        if ln.startswith("```"):
            in_code = not in_code
        if ln == SEPARATOR and not in_code:
            if any(x.strip() for x in chunk):
                slides.append(_make_slide(path, len(slides) + 1, start, chunk))
            chunk, start = [], i + 1
        else:
            chunk.append(ln)
    if not slides:
        raise DeckError(f"{path}: the deck has no slides")
    return Deck(path=path, meta=meta, slides=slides)


def _make_slide(path: Path, number: int, line: int, chunk: list[str]) -> Slide:
    body: list[str] = []
    notes: list[str] = []
    classes: list[str] = []
    cols: list[float] | None = None
    target = body
    in_code = False
    for k, ln in enumerate(chunk):
        if ln.startswith("```"):
            in_code = not in_code
        m = None if in_code else _DIRECTIVE.match(ln.strip())
        if m:
            if m.group(1) == "class":
                classes += m.group(2).split()
            else:
                try:
                    cols = [float(x) for x in m.group(2).split()]
                except ValueError:
                    raise DeckError(f"{path}:{line + k}: cols wants numbers, got {m.group(2)!r}") from None
            continue
        if not in_code and ln.strip() == NOTES:
            target = notes
            continue
        target.append(ln)
    if in_code:
        raise DeckError(f"{path}:{line}: slide {number} has an unclosed ``` code block")
    return Slide(number=number, line=line, body=body, notes=notes, classes=classes, cols=cols)


# ------------------------------------------------------------------ inline
_CODE_SPAN = re.compile(r"`([^`]+)`")
_MATH_SPAN = re.compile(r"(?<![\\$])\$(?!\$)(.+?)(?<!\\)\$")
_BOLD = re.compile(r"\*\*(.+?)\*\*")
_ITALIC = re.compile(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])")


def inline(text: str) -> str:
    """Render one line of inline markup to HTML."""
    held: list[str] = []

    def hold(s: str) -> str:
        held.append(s)
        return f"\x00{len(held) - 1}\x00"

    text = _CODE_SPAN.sub(lambda m: hold(f"<code>{html.escape(m.group(1))}</code>"), text)
    text = _MATH_SPAN.sub(lambda m: hold(latex_to_svg(m.group(1))), text)
    if _IMAGE.search(text):
        raise DeckError(f"an image must stand on a line of its own: {text.strip()!r}")
    text = html.escape(text.replace("\\$", "$"), quote=False)
    text = _BOLD.sub(r"<strong>\1</strong>", text)
    text = _ITALIC.sub(r"<em>\1</em>", text)
    text = text.replace(" -- ", " &ndash; ").replace("--&gt;", "&rarr;").replace("-&gt;", "&rarr;")
    return re.sub("\x00(\\d+)\x00", lambda m: held[int(m.group(1))], text)


def _img_html(im: Image, src: str) -> str:
    style = f' style="max-width:{im.width}"' if im.width else ""
    cap = f"<figcaption>{inline(im.caption)}</figcaption>" if im.caption else ""
    return f'<figure class="fig"{style}><img src="{html.escape(src)}" alt="{html.escape(im.caption)}">{cap}</figure>'


# ------------------------------------------------------------------- blocks
_BULLET = re.compile(r"^(\s*)([-*]|\d+\.)\s+(.*)$")
_HEADING = re.compile(r"^(#{1,3})\s+(.*)$")


def _highlight_python(code: str) -> str:
    """A tiny Python highlighter: keywords, builtins, strings, comments, numbers."""
    token = re.compile(
        r"(?P<comment>#[^\n]*)|(?P<string>\"\"\"[\s\S]*?\"\"\"|'''[\s\S]*?'''|\"[^\"\n]*\"|'[^'\n]*')"
        r"|(?P<number>\b\d+(?:\.\d*)?(?:e[-+]?\d+)?\b)|(?P<name>\b[A-Za-z_]\w*\b)"
    )
    builtins = {"range", "len", "print", "float", "int", "np", "self", "True", "False", "None"}
    out, pos = [], 0
    for m in token.finditer(code):
        out.append(html.escape(code[pos : m.start()]))
        s, kind = m.group(0), m.lastgroup
        if kind == "name":
            if keyword.iskeyword(s) and s not in ("True", "False", "None"):
                kind = "kw"
            elif s in builtins:
                kind = "bi"
            else:
                kind = None
        out.append(f'<span class="tok-{kind}">{html.escape(s)}</span>' if kind else html.escape(s))
        pos = m.end()
    out.append(html.escape(code[pos:]))
    return "".join(out)


def _render_list(items: list[tuple[int, str, str]]) -> str:
    """Nested lists from ``(indent, marker, text)`` items."""
    out: list[str] = []
    stack: list[tuple[int, str]] = []
    for indent, marker, text in items:
        tag = "ol" if marker[0].isdigit() else "ul"
        while stack and indent < stack[-1][0]:
            out.append(f"</li></{stack.pop()[1]}>")
        if stack and indent == stack[-1][0]:
            out.append("</li>")
        if not stack or indent > stack[-1][0]:
            start = int(marker[:-1]) if tag == "ol" else 1
            out.append(f'<ol start="{start}">' if start != 1 else f"<{tag}>")
            stack.append((indent, tag))
        out.append(f"<li>{inline(text)}")
    while stack:
        out.append(f"</li></{stack.pop()[1]}>")
    return "".join(out)


def _render_table(rows: list[str]) -> str:
    cells = [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows]
    head, body = cells[0], cells[1:]
    if body and all(re.fullmatch(r":?-{3,}:?", c) for c in body[0]):
        body = body[1:]
    else:
        head, body = None, cells
    out = ["<table>"]
    if head:
        out.append("<thead><tr>" + "".join(f"<th>{inline(c)}</th>" for c in head) + "</tr></thead>")
    out.append("<tbody>" + "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in body) + "</tbody>")
    out.append("</table>")
    return "".join(out)


def render_blocks(lines: list[str], image_src: dict[str, str]) -> str:
    """Render block markup (no column breaks) to HTML; ``image_src`` maps image targets to URLs."""
    out: list[str] = []
    i = 0
    n = len(lines)
    while i < n:
        ln = lines[i]
        s = ln.strip()
        if not s:
            i += 1
            continue
        if s.startswith("```"):
            lang = s[3:].strip()
            j = i + 1
            while j < n and not lines[j].startswith("```"):
                j += 1
            code = "\n".join(lines[i + 1 : j])
            body = _highlight_python(code) if lang in ("python", "py") else html.escape(code)
            out.append(f'<pre class="code"><code class="lang-{html.escape(lang or "text")}">{body}</code></pre>')
            i = j + 1
            continue
        if s.startswith("$$"):
            rest = s[2:]
            if rest.rstrip().endswith("$$") and len(rest.rstrip()) >= 2:
                tex = rest.rstrip()[:-2]
                i += 1
            else:
                buf = [rest]
                j = i + 1
                while j < n and not lines[j].strip().endswith("$$"):
                    buf.append(lines[j])
                    j += 1
                if j == n:
                    raise DeckError(f"unclosed $$ display equation starting {s!r}")
                buf.append(lines[j].strip()[:-2])
                tex = " ".join(buf)
                i = j + 1
            out.append(f'<div class="eq">{latex_to_svg(tex, display=True)}</div>')
            continue
        m = _HEADING.match(s)
        if m:
            level = len(m.group(1))
            out.append(f"<h{level}>{inline(m.group(2))}</h{level}>")
            i += 1
            continue
        m_img = _IMAGE.fullmatch(s)
        if m_img:
            im = _image(m_img)
            if im.target not in image_src:
                raise DeckError(f"no file for the image {im.target!r}")
            out.append(_img_html(im, image_src[im.target]))
            i += 1
            continue
        if s.startswith(">"):
            buf = []
            while i < n and lines[i].strip().startswith(">"):
                buf.append(lines[i].strip()[1:].strip())
                i += 1
            out.append(f'<div class="box">{render_blocks(buf, image_src)}</div>')
            continue
        if s.startswith("|"):
            buf = []
            while i < n and lines[i].strip().startswith("|"):
                buf.append(lines[i])
                i += 1
            out.append(_render_table(buf))
            continue
        if _BULLET.match(ln):
            items = []
            while i < n and (_BULLET.match(lines[i]) or (lines[i].startswith("  ") and lines[i].strip() and items)):
                mb = _BULLET.match(lines[i])
                if mb:
                    items.append((len(mb.group(1)), mb.group(2), mb.group(3)))
                else:  # continuation line of the previous item
                    ind, mk, tx = items[-1]
                    items[-1] = (ind, mk, tx + " " + lines[i].strip())
                i += 1
            out.append(_render_list(items))
            continue
        buf = []
        while i < n and lines[i].strip() and not _is_block_start(lines[i]):
            buf.append(lines[i].strip())
            i += 1
        out.append(f"<p>{inline(' '.join(buf))}</p>")
    return "".join(out)


def _is_block_start(ln: str) -> bool:
    s = ln.strip()
    return bool(
        s.startswith(("```", "$$", ">", "|", "#")) or _BULLET.match(ln) or _IMAGE.fullmatch(s)
    )


def render_slide(slide: Slide, image_src: dict[str, str], footer: str, total: int) -> str:
    """One ``<section class="slide">`` with its heading, content (columns) and notes."""
    body = list(slide.body)
    heading = ""
    for k, ln in enumerate(body):
        if ln.strip():
            if ln.startswith("# "):
                heading = f"<h1>{inline(ln[2:].strip())}</h1>"
                body = body[k + 1 :]
            break
    chunks: list[list[str]] = [[]]
    in_code = False
    for ln in body:
        if ln.startswith("```"):
            in_code = not in_code
        if ln.strip() == COLUMN_BREAK and not in_code:
            chunks.append([])
        else:
            chunks[-1].append(ln)
    try:
        if len(chunks) == 1:
            content = render_blocks(chunks[0], image_src)
        else:
            widths = slide.cols or [1.0] * len(chunks)
            if len(widths) != len(chunks):
                raise DeckError(f"cols gives {len(widths)} widths for {len(chunks)} columns")
            content = '<div class="columns">' + "".join(
                f'<div class="col" style="flex:{w:g} 1 0">{render_blocks(c, image_src)}</div>' for w, c in zip(widths, chunks)
            ) + "</div>"
        notes = render_blocks(slide.notes, image_src) if any(x.strip() for x in slide.notes) else ""
    except (DeckError, ValueError) as e:
        raise DeckError(f"slide {slide.number} (line {slide.line}): {e}") from None
    classes = " ".join(["slide"] + slide.classes)
    notes_html = f'<aside class="notes">{notes}</aside>' if notes else ""
    return (
        f'<section class="{classes}" id="s{slide.number}" data-n="{slide.number}">'
        f'<div class="frame">{heading}<div class="content">{content}</div></div>'
        f'<footer><span class="foot-title">{html.escape(footer)}</span>'
        f'<span class="num">{slide.number} / {total}</span></footer>{notes_html}</section>'
    )
