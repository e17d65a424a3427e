"""LaTeX equations to inline SVG, offline, with matplotlib's mathtext.

No MathJax or KaTeX: every equation is typeset at build time by matplotlib's
mathtext (Computer Modern glyphs) and written as SVG paths, so the slides need
no fonts, scripts or network to show it. The glyphs are filled with
``currentColor`` and sized in ``em``, so an equation takes the colour and size
of the text around it.

mathtext covers what the slides need (sub/superscripts, ``\\frac``,
``\\sqrt``, ``\\sum``, ``\\prod``, Greek, accents, ``\\mathcal``); on top of it
this module lays out what mathtext lacks:

- matrices: ``\\begin{bmatrix} a & b \\\\ c & d \\end{bmatrix}`` (also
  ``pmatrix`` and ``matrix``), cells in mathtext;
- several lines: ``\\\\`` at the top level starts a new line; a top-level
  ``&`` in every line aligns the lines there (like ``aligned``).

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

__all__ = ["latex_to_svg", "MathError"]

#: Font size of the layout, in SVG user units; one em of the page is SIZE units.
SIZE = 20.0
#: mathtext's Computer Modern looks small next to sans-serif body text.
SCALE = 1.12

_ENV = re.compile(r"\\begin\{(bmatrix|pmatrix|matrix)\}(.*?)\\end\{\1\}", re.S)


class MathError(ValueError):
    """An equation that mathtext cannot typeset; the message quotes it."""


@dataclass
class _Box:
    """Vector glyphs with their metrics: width, height above and depth below the baseline."""

    width: float
    ascent: float
    descent: float
    paths: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (vertices, codes) at baseline 0

    def shifted(self, dx: float, dy: float) -> list[tuple[np.ndarray, np.ndarray]]:
        return [(v + (dx, dy), c) for v, c in self.paths]


def _text_box(tex: str) -> _Box:
    tex = tex.strip()
    if not tex:
        return _Box(0.0, 0.0, 0.0)
    prop = FontProperties(size=SIZE, math_fontfamily="cm")
    try:
        tp = TextPath((0, 0), f"${tex}$", prop=prop)
    except ValueError as e:
        raise MathError(f"cannot typeset ${tex}$: {str(e).strip()}") from None
    ext = tp.get_extents()
    if len(tp.vertices) == 0:
        return _Box(0.0, 0.0, 0.0)
    return _Box(max(ext.x1, 0.0) + 0.05 * SIZE, max(ext.y1, 0.0), max(-ext.y0, 0.0), [(tp.vertices.copy(), tp.codes.copy())])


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
    rows = [r for r in _split_top(body.strip(), r"\\") if r.strip()]
    cells = [[_text_box(c) for c in _split_top(r, "&")] for r in rows]
    ncol = max(len(r) for r in cells)
    col_w = [max((r[j].width for r in cells if j < len(r)), default=0.0) for j in range(ncol)]
    row_a = [max(max((c.ascent for c in r), default=0.0), 0.72 * SIZE) for r in cells]
    row_d = [max(max((c.descent for c in r), default=0.0), 0.22 * SIZE) for r in cells]
    gap_x, gap_y = 0.9 * SIZE, 0.4 * SIZE
    total_h = sum(row_a) + sum(row_d) + gap_y * (len(cells) - 1)
    axis = 0.25 * SIZE  # the math axis: fraction bars and matrices centre on it
    top = axis + total_h / 2.0
    bracket = 0.0 if kind == "matrix" else 0.55 * SIZE
    inner_w = sum(col_w) + gap_x * (ncol - 1)
    pad = 0.2 * SIZE
    paths: list[tuple[np.ndarray, np.ndarray]] = []
    y = top
    for r, a, d in zip(cells, row_a, row_d):
        base = y - a
        x = bracket + pad
        for j, c in enumerate(r):
            paths += c.shifted(x + (col_w[j] - c.width) / 2.0, base)
            x += col_w[j] + gap_x
        y = base - d - gap_y
    bottom = top - total_h
    width = inner_w + 2 * pad + 2 * bracket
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


def _line_box(tex: str) -> _Box:
    """One line: mathtext runs with matrices laid out between them."""
    boxes: list[_Box] = []
    pos = 0
    for m in _ENV.finditer(tex):
        boxes.append(_text_box(tex[pos : m.start()]))
        boxes.append(_matrix_box(m.group(1), m.group(2)))
        pos = m.end()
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


def _path_data(paths: list[tuple[np.ndarray, np.ndarray]], height: float) -> str:
    """SVG path data (y down, ``height`` above the baseline at the top), 1 decimal."""
    out: list[str] = []

    def pt(v: np.ndarray) -> str:
        return f"{v[0]:.1f} {height - v[1]:.1f}"

    for verts, codes in paths:
        i = 0
        while i < len(codes):
            c = codes[i]
            if c == Path.MOVETO:
                out.append("M" + pt(verts[i]))
                i += 1
            elif c == Path.LINETO:
                out.append("L" + pt(verts[i]))
                i += 1
            elif c == Path.CURVE3:
                out.append("Q" + pt(verts[i]) + " " + pt(verts[i + 1]))
                i += 2
            elif c == Path.CURVE4:
                out.append("C" + pt(verts[i]) + " " + pt(verts[i + 1]) + " " + pt(verts[i + 2]))
                i += 3
            elif c == Path.CLOSEPOLY:
                out.append("Z")
                i += 1
            else:  # STOP
                i += 1
    return "".join(out).replace(".0 ", " ").replace(".0L", "L")


@lru_cache(maxsize=1024)
def latex_to_svg(tex: str, display: bool = False) -> str:
    """Typeset ``tex`` (LaTeX math, without dollars) as an inline ``<svg>`` element.

    Parameters
    ----------
    tex : str
        The equation, e.g. ``r"w = \\mathcal{N}(z; \\hat z, S)"``.
    display : bool
        A display equation (class ``math display``) rather than inline math
        (class ``math``, aligned on the text baseline).

    Returns
    -------
    str
        ``<svg>`` markup sized in ``em`` and filled with ``currentColor``.

    Raises
    ------
    MathError
        If mathtext cannot parse the equation.
    """
    box = _layout(tex)
    pad = 0.08 * SIZE
    w = box.width + 2 * pad
    h = box.ascent + box.descent + 2 * pad
    d = _path_data([(v + (pad, 0.0), c) for v, c in box.paths], box.ascent + pad)
    em = SIZE / SCALE
    style = f"width:{w / em:.3f}em;height:{h / em:.3f}em"
    if not display:
        style += f";vertical-align:{-(box.descent + pad) / em:.3f}em"
    label = html.escape(tex.strip(), quote=True)
    cls = "math display" if display else "math"
    return (
        f'<svg class="{cls}" viewBox="0 0 {w:.1f} {h:.1f}" style="{style}" '
        f'role="img" aria-label="{label}"><title>{label}</title><path fill="currentColor" d="{d}"/></svg>'
    )
