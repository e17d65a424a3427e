"""LaTeX equations to inline SVG, offline, with matplotlib's mathtext.

No MathJax or KaTeX: every equation is typeset when the page is built, by
matplotlib's mathtext (Computer Modern glyphs), and written as SVG paths, so
the slides and the feedback pages need no fonts, scripts or network to show
it. The glyphs are filled with ``currentColor`` and sized in ``em``, so an
equation takes the colour and size of the text around it.

mathtext covers most of what the lessons and slides write (sub/superscripts,
``\\frac``, ``\\sqrt``, ``\\sum``, ``\\prod``, Greek, accents, ``\\mathcal``,
``\\text``); on top of it this module

- rewrites the commands mathtext lacks into ones it has: ``\\tfrac`` and
  ``\\dfrac`` (``\\frac``), ``\\frac12`` (``\\frac{1}{2}``), ``\\mathcal N``
  (braces added), ``\\ge``, ``\\le``, ``\\ne``, ``\\lVert``, ``\\rVert``,
  ``\\big(`` and the other delimiter sizes (dropped), ``\\mathrel{+}`` and its
  kin (the braces dropped), ``\\operatorname*``;
- lays out what mathtext cannot: matrices (``bmatrix``, ``pmatrix``,
  ``matrix``) and ``cases``, cells in mathtext; ``\\underbrace{x}_{label}``;
  several lines: ``\\\\`` at the top level starts a new line, and a top-level
  ``&`` in every line aligns the lines there (like ``aligned``).

What mathtext still cannot typeset raises :class:`MathError`, whatever
mathtext itself raised (its parser fails in several ways on unusual input).

Example::

    svg = latex_to_svg(r"\\mu' = \\mu + K (z - \\hat z)", display=True)
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from matplotlib.font_manager import FontProperties
from matplotlib.path import Path
from matplotlib.textpath import TextPath

__all__ = ["latex_to_svg", "equation_html", "html_page_head", "MathError", "MAX_TEX"]

#: Font size of the layout, in SVG user units; one em of the page is SIZE units.
SIZE = 20.0
#: mathtext's Computer Modern looks small next to sans-serif body text.
SCALE = 1.12
#: Longest equation typeset [characters] (an equation is a sentence, not a page).
MAX_TEX = 2000
#: Size of an underbrace's label relative to the text.
LABEL = 0.7

_ENV = re.compile(r"\\begin\{(bmatrix|pmatrix|matrix|cases)\}(.*?)\\end\{\1\}", re.S)
_UNDERBRACE = re.compile(r"\\underbrace(?![A-Za-z])")
#: mathtext's spaces: an equation piece made only of these has no glyph to measure. Widths in em.
_SPACES = {r"\,": 3 / 18, r"\:": 4 / 18, r"\;": 5 / 18, r"\!": -3 / 18, "\\ ": 1 / 3, r"\quad": 1.0, r"\qquad": 2.0}
_SPACE = re.compile(r"\\(?:qquad|quad)(?![A-Za-z])|\\[,:;! ]|\s")


class MathError(ValueError):
    """An equation that mathtext cannot typeset; the message quotes it."""


# --------------------------------------------------------------- rewriting
_ALIASES = {"ge": r"\geq", "le": r"\leq", "ne": r"\neq", "lVert": r"\Vert", "rVert": r"\Vert", "lvert": "|", "rvert": "|",
            "tfrac": r"\frac", "dfrac": r"\frac", "operatorname*": r"\operatorname"}
_ALIAS = re.compile(r"\\(operatorname\*|" + "|".join(k for k in _ALIASES if k != "operatorname*") + r")(?![A-Za-z])")
_SIZED = re.compile(r"\\(?:big|Big|bigg|Bigg)[lrm]?(?![A-Za-z])\s*")
_CLASS = re.compile(r"\\math(?:rel|bin|ord|op|punct|open|close|inner)\s*\{([^{}]*)\}")
_COMMAND = re.compile(r"\\(?:[A-Za-z]+|.)")
_FONT_ARG = re.compile(r"\\(mathcal|mathbf|mathrm|mathit|mathbb|mathsf|mathtt|mathfrak|boldsymbol)\s*([A-Za-z0-9])")


def _argument(s: str, i: int) -> tuple[str, int]:
    """The macro argument of ``s`` at ``i`` (after spaces): a braced group, a command or one character; and its end."""
    while i < len(s) and s[i] == " ":
        i += 1
    if i >= len(s):
        raise MathError(f"a command lacks its argument in ${s}$")
    if s[i] == "{":
        depth = 0
        for j in range(i, len(s)):
            depth += {"{": 1, "}": -1}.get(s[j], 0)
            if depth == 0:
                return s[i + 1 : j], j + 1
        raise MathError(f"unbalanced braces in ${s}$")
    if s[i] == "\\":
        m = _COMMAND.match(s, i)
        return m.group(0), m.end()
    return s[i], i + 1


def _braced_fracs(s: str) -> str:
    r"""``\frac12`` and ``\frac a b`` with braces: mathtext wants ``\frac{1}{2}``."""
    out, pos = [], 0
    for m in re.finditer(r"\\frac(?![A-Za-z])", s):
        if m.start() < pos:
            continue
        num, j = _argument(s, m.end())
        den, j = _argument(s, j)
        out.append(s[pos : m.start()] + r"\frac{" + _braced_fracs(num) + "}{" + _braced_fracs(den) + "}")
        pos = j
    return "".join(out) + s[pos:]


def _normalise(tex: str) -> str:
    """``tex`` in the dialect mathtext reads (see the module docstring); spaces and newlines made one space."""
    s = re.sub(r"\s+", " ", tex).strip()
    s = _ALIAS.sub(lambda m: _ALIASES[m.group(1)], s)
    s = _SIZED.sub("", s)
    s = _CLASS.sub(r"\1", s)
    s = _FONT_ARG.sub(r"\\\1{\2}", s)
    return _braced_fracs(s)


# ------------------------------------------------------------------ layout
@dataclass
class _Box:
    """Vector glyphs with their metrics: width, height above and depth below the baseline."""

    width: float
    ascent: float
    descent: float
    paths: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (vertices, codes) at baseline 0

    def shifted(self, dx: float, dy: float) -> list[tuple[np.ndarray, np.ndarray]]:
        return [(v + (dx, dy), c) for v, c in self.paths]

    def scaled(self, k: float) -> _Box:
        return _Box(k * self.width, k * self.ascent, k * self.descent, [(k * v, c) for v, c in self.paths])


def _space_width(spaces: str) -> float:
    """Width of a run of mathtext space commands (ordinary spaces count nothing in math)."""
    return SIZE * sum(_SPACES.get(m.group(0), 0.0) for m in _SPACE.finditer(spaces))


def _text_box(tex: str) -> _Box:
    """A run of mathtext, with the width of explicit spaces at its ends (mathtext measures only ink)."""
    tex = tex.strip()
    lead = re.match(f"(?:{_SPACE.pattern})*", tex).group(0)
    if len(lead) == len(tex):  # only spaces: mathtext has nothing to measure (and fails on some)
        return _Box(_space_width(tex), 0.0, 0.0)
    trail = re.search(f"(?:{_SPACE.pattern})*$", tex).group(0)
    box = _ink_box(tex)
    dx = _space_width(lead)
    return _Box(dx + box.width + _space_width(trail), box.ascent, box.descent, box.shifted(dx, 0.0))


def _ink_box(tex: str) -> _Box:
    prop = FontProperties(size=SIZE, math_fontfamily="cm")
    try:
        tp = TextPath((0, 0), f"${tex}$", prop=prop)
    except Exception as e:  # noqa: BLE001: mathtext's parser raises ValueError, but also others on odd input
        raise MathError(f"cannot typeset ${tex}$: {str(e).strip()}") from None
    if len(tp.vertices) == 0:
        return _Box(0.0, 0.0, 0.0)
    # The bounds of the outline's points (fonts put a point at every extremum of a glyph): as exact as
    # Path.get_extents, which solves for the curves' extrema, at a fraction of its cost.
    x1, y1 = tp.vertices.max(axis=0)
    y0 = tp.vertices[:, 1].min()
    return _Box(max(float(x1), 0.0) + 0.05 * SIZE, max(float(y1), 0.0), max(-float(y0), 0.0), [(tp.vertices.copy(), tp.codes.copy())])


def _rect(x0: float, y0: float, x1: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=float)
    c = np.array([Path.MOVETO, Path.LINETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY], dtype=np.uint8)
    return v, c


def _split_top(s: str, sep: str) -> list[str]:
    """Split ``s`` at ``sep`` outside braces."""
    out, depth, start, i = [], 0, 0, 0
    while i < len(s):
        ch = s[i]
        if ch == "\\" and not s.startswith(sep, i):
            i += 2
            continue
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif depth == 0 and s.startswith(sep, i):
            out.append(s[start:i])
            i += len(sep)
            start = i
            continue
        i += 1
    out.append(s[start:])
    return out


def _matrix_box(kind: str, body: str) -> _Box:
    """A matrix (cells centred, between brackets or parentheses) or ``cases`` (cells left-aligned, a left brace)."""
    rows = [r for r in _split_top(body.strip(), r"\\") if r.strip()]
    cells = [[_line_box(c) for c in _split_top(r, "&")] for r in rows]
    ncol = max(len(r) for r in cells)
    col_w = [max((r[j].width for r in cells if j < len(r)), default=0.0) for j in range(ncol)]
    row_a = [max(max((c.ascent for c in r), default=0.0), 0.72 * SIZE) for r in cells]
    row_d = [max(max((c.descent for c in r), default=0.0), 0.22 * SIZE) for r in cells]
    gap_x, gap_y = (1.2 if kind == "cases" else 0.9) * SIZE, 0.4 * SIZE
    total_h = sum(row_a) + sum(row_d) + gap_y * (len(cells) - 1)
    axis = 0.25 * SIZE  # the math axis: fraction bars and matrices centre on it
    top = axis + total_h / 2.0
    bracket = {"matrix": 0.0, "cases": 0.7 * SIZE}.get(kind, 0.55 * SIZE)
    inner_w = sum(col_w) + gap_x * (ncol - 1)
    pad = 0.2 * SIZE
    paths: list[tuple[np.ndarray, np.ndarray]] = []
    y = top
    for r, a, d in zip(cells, row_a, row_d):
        base = y - a
        x = bracket + pad
        for j, c in enumerate(r):
            dx = 0.0 if kind == "cases" else (col_w[j] - c.width) / 2.0
            paths += c.shifted(x + dx, base)
            x += col_w[j] + gap_x
        y = base - d - gap_y
    bottom = top - total_h
    width = inner_w + 2 * pad + (bracket if kind == "cases" else 2 * bracket)
    lo, hi = bottom - 0.1 * SIZE, top + 0.1 * SIZE
    t = 0.05 * SIZE  # stroke
    if kind == "bmatrix":
        arm = 0.3 * SIZE
        for x0, sgn in ((0.15 * SIZE, 1), (width - 0.15 * SIZE, -1)):
            xs = sorted([x0, x0 + sgn * t])
            paths.append(_rect(xs[0], lo, xs[1], hi))
            for yy in (lo, hi - t):
                xa = sorted([x0, x0 + sgn * arm])
                paths.append(_rect(xa[0], yy, xa[1], yy + t))
    elif kind == "pmatrix":
        for x0, sgn in ((0.15 * SIZE, 1), (width - 0.15 * SIZE, -1)):
            paths.append(_paren(x0, lo, hi, sgn, t))
    elif kind == "cases":
        paths.append(_brace(lo, hi, 0.1 * SIZE, 0.5 * SIZE, vertical=True))
    return _Box(width, hi, -lo, paths)


def _paren(x0: float, lo: float, hi: float, sgn: int, t: float) -> tuple[np.ndarray, np.ndarray]:
    """A parenthesis as a filled crescent between two quadratic curves."""
    mid = 0.5 * (lo + hi)
    bulge = 0.12 * (hi - lo) + 0.15 * SIZE
    xe = x0 + sgn * 0.8 * bulge  # ends
    v = np.array(
        [[xe, hi], [x0 - sgn * 0.2 * bulge, mid], [xe, lo], [xe + sgn * t, lo], [x0 - sgn * 0.2 * bulge + sgn * 2.4 * t, mid], [xe + sgn * t, hi], [xe, hi]],
        dtype=float,
    )
    c = np.array([Path.MOVETO, Path.CURVE3, Path.CURVE3, Path.LINETO, Path.CURVE3, Path.CURVE3, Path.CLOSEPOLY], dtype=np.uint8)
    return v, c


def _brace(a: float, b: float, c0: float, depth: float, *, vertical: bool) -> tuple[np.ndarray, np.ndarray]:
    """A curly brace from ``a`` to ``b`` along its length, its tip ``depth`` from ``c0`` across it.

    ``vertical``: a left brace ``{`` spanning ``a..b`` in y with its tip at
    ``x = c0``; otherwise an underbrace spanning ``a..b`` in x with its tip at
    ``y = c0`` (pointing down). The stroke is thickest along the brace and
    thin at its ends and tip.
    """
    h = 0.5 * depth  # the straight parts run half way between the ends and the tip
    r = min(0.25 * (b - a), h)  # radius of the turns
    mid = 0.5 * (a + b)
    # Centre line in (along, across) coordinates: across = 0 at the tip, `depth` at the ends.
    q = [(a, depth), (a, h), (a + r, h), (mid - r, h), (mid, h), (mid, 0.0),
         (mid, h), (mid + r, h), (b - r, h), (b, h), (b, depth)]
    codes = [Path.MOVETO, Path.CURVE3, Path.CURVE3, Path.LINETO, Path.CURVE3, Path.CURVE3, Path.CURVE3, Path.CURVE3,
             Path.LINETO, Path.CURVE3, Path.CURVE3]
    t = 0.06 * SIZE
    back = [(s, w - t) for s, w in reversed(q)]  # the other edge of the stroke, towards the tip
    pts = q + back + [q[0]]
    # The return path: reversed curve segments keep their control points between their ends.
    back_codes = [Path.LINETO] + list(reversed(codes[1:]))
    all_codes = codes + back_codes + [Path.CLOSEPOLY]
    v = np.array(pts, dtype=float)
    if vertical:  # along = y, across = x (the tip on the left)
        v = np.column_stack([c0 + v[:, 1], v[:, 0]])
    else:  # along = x, across = y (the tip below)
        v = np.column_stack([v[:, 0], c0 + v[:, 1]])
    return v, np.array(all_codes, dtype=np.uint8)


def _underbrace_box(body: str, label: str | None) -> _Box:
    """``\\underbrace{body}_{label}``: the body, a brace under it, the label (smaller) under the brace."""
    top = _line_box(body)
    gap, depth = 0.15 * SIZE, 0.35 * SIZE
    brace_top = -top.descent - gap
    paths = list(top.paths)
    paths.append(_brace(0.0, max(top.width, 0.5 * SIZE), brace_top - depth, depth, vertical=False))
    width, low = top.width, brace_top - depth
    if label is not None:
        lab = _line_box(label).scaled(LABEL)
        dx = (top.width - lab.width) / 2.0
        base = low - gap - lab.ascent
        if dx < 0:  # the label is wider: centre the body and brace over it
            paths = [(v + (-dx, 0.0), c) for v, c in paths]
            dx, width = 0.0, lab.width
        paths += lab.shifted(dx, base)
        low = base - lab.descent
    return _Box(width, top.ascent, -low, paths)


def _constructs(tex: str) -> list[tuple[int, int, _Box]]:
    """The pieces of one line that mathtext cannot lay out: ``(start, end, box)``, in order."""
    out, pos = [], 0
    while True:
        env, brace = _ENV.search(tex, pos), _UNDERBRACE.search(tex, pos)
        if env is None and brace is None:
            return out
        if brace is None or (env is not None and env.start() < brace.start()):
            out.append((env.start(), env.end(), _matrix_box(env.group(1), env.group(2))))
            pos = env.end()
            continue
        body, j = _argument(tex, brace.end())
        label = None
        k = j
        while k < len(tex) and tex[k] == " ":
            k += 1
        if k < len(tex) and tex[k] == "_":
            label, j = _argument(tex, k + 1)
        out.append((brace.start(), j, _underbrace_box(body, label)))
        pos = j


def _line_box(tex: str) -> _Box:
    """One line: mathtext runs with matrices, cases and underbraces laid out between them."""
    boxes: list[_Box] = []
    pos = 0
    for start, end, box in _constructs(tex):
        boxes.append(_text_box(tex[pos:start]))
        boxes.append(box)
        pos = end
    boxes.append(_text_box(tex[pos:]))
    boxes = [b for b in boxes if b.width > 0]
    if not boxes:
        return _Box(0.0, 0.0, 0.0)
    x, paths = 0.0, []
    gap = 0.18 * SIZE
    for b in boxes:
        paths += b.shifted(x, 0.0)
        x += b.width + gap
    return _Box(x - gap, max(b.ascent for b in boxes), max(b.descent for b in boxes), paths)


def _layout(tex: str) -> _Box:
    lines = [ln for ln in _split_top(_protect_envs(tex), r"\\")]
    lines = [_restore_envs(ln, tex) for ln in lines]
    lines = [ln for ln in lines if ln.strip()]
    if len(lines) <= 1:
        return _line_box(lines[0] if lines else "")
    parts = [_split_top(ln, "&") for ln in lines]
    aligned = all(len(p) == 2 for p in parts)
    if aligned:
        lefts = [_line_box(p[0]) for p in parts]
        rights = [_line_box(p[1]) for p in parts]
        col = max(b.width for b in lefts)
        rows = []
        for lb, rb in zip(lefts, rights):
            gap = 0.1 * SIZE if lb.width else 0.0
            paths = lb.shifted(col - lb.width, 0.0) + rb.shifted(col + gap, 0.0)
            rows.append(_Box(col + gap + rb.width, max(lb.ascent, rb.ascent), max(lb.descent, rb.descent), paths))
        offsets = [0.0] * len(rows)
    else:
        rows = [_line_box(ln.replace("&", "")) for ln in lines]
        width = max(b.width for b in rows)
        offsets = [(width - b.width) / 2.0 for b in rows]
    gap = 0.45 * SIZE
    y, paths = 0.0, []
    for i, (b, dx) in enumerate(zip(rows, offsets)):
        if i:
            y -= rows[i - 1].descent + gap + b.ascent
        paths += b.shifted(dx, y)
    width = max(b.width + dx for b, dx in zip(rows, offsets))
    return _Box(width, rows[0].ascent, -(y - rows[-1].descent), paths)


_PLACEHOLDER = "\x00ENV{}\x00"


def _protect_envs(tex: str) -> str:
    """Hide matrix bodies (their ``\\\\`` and ``&``) from the line splitter."""
    n = iter(range(10**6))
    return _ENV.sub(lambda m: _PLACEHOLDER.format(next(n)), tex)


def _restore_envs(line: str, tex: str) -> str:
    envs = [m.group(0) for m in _ENV.finditer(tex)]
    return re.sub("\x00ENV(\\d+)\x00", lambda m: envs[int(m.group(1))], line)


def _number(tenths: int) -> str:
    """A coordinate in tenths of a unit, as few characters as SVG reads it: 12, 1.5, .5, -.5."""
    text = str(tenths // 10) if tenths % 10 == 0 else f"{tenths / 10:.1f}"
    return text.replace("0.", ".", 1) if text.startswith(("0.", "-0.")) else text


def _path_data(paths: list[tuple[np.ndarray, np.ndarray]], height: float) -> str:
    """SVG path data (y down, ``height`` above the baseline at the top) to 0.1 unit.

    Each outline starts with an absolute ``M``; the rest is relative (``l``,
    ``q``, ``c``), measured from the previous point rounded as written, so
    rounding never accumulates.
    """
    out: list[str] = []
    pen = start = (0, 0)

    def rel(v: np.ndarray) -> str:
        p = (round(10 * v[0]), round(10 * (height - v[1])))
        text = "".join(n if n.startswith("-") else " " + n for n in (_number(p[0] - pen[0]), _number(p[1] - pen[1])))
        return text, p

    for verts, codes in paths:
        i = 0
        while i < len(codes):
            c = codes[i]
            if c == Path.MOVETO:
                pen = start = (round(10 * verts[i][0]), round(10 * (height - verts[i][1])))
                out.append(f"M{_number(pen[0])} {_number(pen[1])}")
                i += 1
            elif c in (Path.LINETO, Path.CURVE3, Path.CURVE4):
                n = {Path.LINETO: 1, Path.CURVE3: 2, Path.CURVE4: 3}[c]
                texts = []
                for k in range(n):  # every point of a segment is relative to the segment's start
                    t, p = rel(verts[i + k])
                    texts.append(t)
                pen = p
                out.append({1: "l", 2: "q", 3: "c"}[n] + "".join(texts).lstrip(" "))
                i += n
            elif c == Path.CLOSEPOLY:
                out.append("z")
                pen = start
                i += 1
            else:  # STOP
                i += 1
    return "".join(out)


@lru_cache(maxsize=1024)
def latex_to_svg(tex: str, display: bool = False) -> str:
    """Typeset ``tex`` (LaTeX math, without dollars) as an inline ``<svg>`` element.

    Parameters
    ----------
    tex : str
        The equation, e.g. ``r"w = \\mathcal{N}(z; \\hat z, S)"``; at most
        :data:`MAX_TEX` characters.
    display : bool
        A display equation (class ``math display``) rather than inline math
        (class ``math``, aligned on the text baseline).

    Returns
    -------
    str
        ``<svg>`` markup sized in ``em`` and filled with ``currentColor``: one
        ``<title>`` (the TeX source, escaped) and one ``<path>``.

    Raises
    ------
    MathError
        If the equation is too long or mathtext cannot typeset it.
    """
    if len(tex) > MAX_TEX:
        raise MathError(f"an equation of {len(tex)} characters is longer than {MAX_TEX}")
    try:
        box = _layout(_normalise(tex))
    except RecursionError:
        raise MathError(f"cannot typeset ${tex[:80]}...$: it is nested too deeply") from None
    pad = 0.08 * SIZE
    w = box.width + 2 * pad
    h = box.ascent + box.descent + 2 * pad
    d = _path_data([(v + (pad, 0.0), c) for v, c in box.paths], box.ascent + pad)
    em = SIZE / SCALE
    style = f"width:{w / em:.3f}em;height:{h / em:.3f}em"
    if not display:
        style += f";vertical-align:{-(box.descent + pad) / em:.3f}em"
    label = html.escape(re.sub(r"\s+", " ", tex).strip(), quote=True)
    cls = "math display" if display else "math"
    return (
        f'<svg class="{cls}" viewBox="0 0 {w:.1f} {h:.1f}" style="{style}" '
        f'role="img" aria-label="{label}"><title>{label}</title><path fill="currentColor" d="{d}"/></svg>'
    )


def equation_html(tex: str, display: bool = False) -> str:
    """One equation as HTML: its inline SVG, a display equation in a ``<span class="eq">`` block.

    Raises :class:`MathError` where :func:`latex_to_svg` does (the caller shows the TeX instead).
    """
    svg = latex_to_svg(tex, display=display)
    return f'<span class="eq">{svg}</span>' if display else svg


def html_page_head(title: str, css: str) -> str:
    """The start of an offline page with typeset math (feedback pages, exported notebooks): up to ``<body>``."""
    import html

    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{html.escape(title)}</title><style>{css}</style></head>")
