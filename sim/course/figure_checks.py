"""Checks that a drawn figure makes its point: each returns the problems it finds, as sentences.

A lesson figure states what it should show (the ellipses grow with range,
two curves differ, ...); these functions look at the artists actually drawn
on a :class:`~matplotlib.figure.Figure` and report what would hide that: a
legend over the data, an ellipse cut off by the axes limits, unlabelled axes,
two curves that look the same, text too small to read, a panel mostly empty.
An empty list means no problem was found::

    fig, ax = new_figure()
    plot_initial_ellipses(ax, mu, Sigma)
    assert figure_problems(fig) == []

The checks work in display coordinates after a draw, so they see the figure
as it will be shown (its layout engine, aspect and limits applied).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection, EllipseCollection, LineCollection, PathCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text
from matplotlib.transforms import Bbox
from numpy.typing import NDArray

__all__ = [
    "figure_problems",
    "legend_overlaps",
    "outside_limits",
    "unlabelled_axes",
    "indistinguishable",
    "small_text",
    "empty_fraction",
    "ellipse_sizes_px",
]


def _drawn(fig: Figure) -> None:
    """Draw ``fig`` (on an Agg canvas if it has none that renders), so that every artist has its extent."""
    if not hasattr(fig.canvas, "get_renderer"):
        FigureCanvasAgg(fig)
    fig.canvas.draw()


def _name(ax: Axes) -> str:
    title = ax.get_title() or ax.get_title(loc="left")
    return f"axes '{title}'" if title else f"axes {ax.get_figure().axes.index(ax) + 1}"


def _data_points(ax: Axes) -> NDArray[np.float64]:
    """Every plotted data point of ``ax`` in display pixels, ``(K, 2)``: line vertices, markers,
    collection offsets and segments, patch outlines (the axes' own patch and spines excluded)."""
    pts: list[NDArray[np.float64]] = []
    for a in ax.get_children():
        if not a.get_visible() or isinstance(a, (Legend, Text)) or a is ax.patch or a in ax.spines.values():
            continue
        if isinstance(a, Line2D):
            xy = a.get_xydata()
            if len(xy):
                pts.append(a.get_transform().transform(xy))
        elif isinstance(a, LineCollection):
            segs = [s for s in a.get_segments() if len(s)]
            if segs:
                pts.append(a.get_transform().transform(np.concatenate(segs)))
        elif isinstance(a, Collection):
            off = np.asarray(a.get_offsets(), dtype=float).reshape(-1, 2)
            if len(off):
                pts.append(a.get_offset_transform().transform(off))
            elif not isinstance(a, (PathCollection, EllipseCollection)):
                for p in a.get_paths():
                    pts.append(a.get_transform().transform(p.vertices))
        elif isinstance(a, Patch):
            path = a.get_path()
            pts.append(a.get_transform().transform(path.vertices))
    if not pts:
        return np.zeros((0, 2))
    allp = np.concatenate(pts)
    return allp[np.isfinite(allp).all(axis=1)]


def _inside(box: Bbox, pts: NDArray[np.float64], pad: float = 0.0) -> NDArray[np.bool_]:
    """Which display points ``(K, 2)`` lie inside ``box`` grown by ``pad`` pixels."""
    return ((pts[:, 0] >= box.x0 - pad) & (pts[:, 0] <= box.x1 + pad) & (pts[:, 1] >= box.y0 - pad)
            & (pts[:, 1] <= box.y1 + pad))


def _plot_axes(fig: Figure) -> list[Axes]:
    """The figure's axes that show data (colour bars excluded)."""
    return [ax for ax in fig.axes if getattr(ax, "_colorbar", None) is None]


def _legends(fig: Figure) -> list[tuple[Legend, str]]:
    out = [(lg, "the figure legend") for lg in fig.legends]
    out += [(ax.get_legend(), f"the legend of {_name(ax)}") for ax in fig.axes if ax.get_legend() is not None]
    return [(lg, where) for lg, where in out if lg.get_visible()]


def legend_overlaps(fig: Figure, *, allowed: int = 0) -> list[str]:
    """Legends that cover plotted data of any axes (more than ``allowed`` data points under the legend's box)."""
    _drawn(fig)
    renderer = fig.canvas.get_renderer()
    problems = []
    for legend, where in _legends(fig):
        box = legend.get_window_extent(renderer)
        for ax in _plot_axes(fig):
            pts = _data_points(ax)
            under = int(np.count_nonzero(_inside(box, pts[_inside(ax.bbox, pts)])))
            if under > allowed:
                problems.append(f"{where} covers {under} plotted points of {_name(ax)}")
            labels = [ax.xaxis.label, ax.yaxis.label, ax.title, *ax.get_xticklabels(), *ax.get_yticklabels()]
            hit = [t.get_text() for t in labels if t.get_visible() and t.get_text().strip()
                   and box.overlaps(t.get_window_extent(renderer))]
            if hit:
                problems.append(f"{where} covers the text {hit[0]!r} of {_name(ax)}")
    return problems


def _ellipse_boxes(ec: EllipseCollection) -> NDArray[np.float64]:
    """Axis-aligned half extents ``(N, 2)`` [data units] of an ``EllipseCollection`` in ``xy`` units."""
    w = 0.5 * np.asarray(ec.get_widths(), dtype=float)
    h = 0.5 * np.asarray(ec.get_heights(), dtype=float)
    a = np.radians(np.asarray(ec.get_angles(), dtype=float))
    hx = np.hypot(w * np.cos(a), h * np.sin(a))
    hy = np.hypot(w * np.sin(a), h * np.cos(a))
    return np.stack([hx, hy], axis=-1)


def outside_limits(fig: Figure, *, points: bool = False) -> list[str]:
    """Ellipses cut off by their axes' limits (partly inside, partly outside).

    With ``points``, also plotted points (line vertices, markers) outside the
    limits: for figures meant to show all their data (not a close-up).
    """
    _drawn(fig)
    problems = []
    for ax in _plot_axes(fig):
        box = ax.bbox
        for a in ax.get_children():
            if not a.get_visible():
                continue
            if isinstance(a, EllipseCollection):
                off = np.asarray(a.get_offsets(), dtype=float).reshape(-1, 2)
                if not len(off):
                    continue
                half = _ellipse_boxes(a)
                lo = ax.transData.transform(off - half)
                hi = ax.transData.transform(off + half)
                lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)  # inverted axes
                seen = ((hi > [box.x0, box.y0]) & (lo < [box.x1, box.y1])).all(axis=1)
                whole = ((lo >= [box.x0 - 1, box.y0 - 1]) & (hi <= [box.x1 + 1, box.y1 + 1])).all(axis=1)
                cut = seen & ~whole
                if cut.any():
                    problems.append(f"{int(cut.sum())} of {len(off)} ellipses in {_name(ax)} are cut off by its limits")
        pts = _data_points(ax) if points else np.zeros((0, 2))
        if len(pts):
            out = ~_inside(box, pts, pad=1.0)
            if out.any():
                problems.append(f"{int(out.sum())} of {len(pts)} plotted points of {_name(ax)} lie outside its limits")
    return problems


def unlabelled_axes(fig: Figure) -> list[str]:
    """Axes with visible tick labels but no axis label (a picture of data must say what its axes are)."""
    _drawn(fig)
    problems = []
    for ax in _plot_axes(fig):
        if not ax.axison:
            continue
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            ticks = [t for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
            if ticks and not axis.get_label_text().strip():
                problems.append(f"the {name} axis of {_name(ax)} has no label")
    return problems


def _style(a: Artist) -> tuple:
    """What tells a legend entry apart: colour, line style, marker (and fill)."""
    if isinstance(a, Line2D):
        ls = a.get_linestyle() if a.get_linewidth() > 0 else "None"
        return (to_rgba(a.get_color()), ls, a.get_marker() or "None", to_rgba(a.get_markerfacecolor()))
    if isinstance(a, Collection):
        fc = a.get_facecolor()
        ec = a.get_edgecolor()
        face = tuple(np.round(fc[0], 3)) if len(fc) else None
        edge = tuple(np.round(ec[0], 3)) if len(ec) else None
        path = a.get_paths()[0].vertices.round(3).tobytes() if isinstance(a, PathCollection) and a.get_paths() else b""
        return (type(a).__name__, face, edge, path)
    if isinstance(a, Patch):
        return (type(a).__name__, to_rgba(a.get_facecolor()), to_rgba(a.get_edgecolor()), a.get_linestyle())
    return (id(a),)


def indistinguishable(fig: Figure) -> list[str]:
    """Legend entries of one legend that are drawn alike (same colour, line style and marker)."""
    problems = []
    for legend, where in _legends(fig):
        seen: dict[tuple, str] = {}
        for handle, text in zip(legend.legend_handles, legend.get_texts()):
            if handle is None:
                continue
            key = _style(handle)
            label = text.get_text()
            if key in seen:
                problems.append(f"in {where}, '{seen[key]}' and '{label}' look the same")
            else:
                seen[key] = label
    return problems


def small_text(fig: Figure, *, min_px: float = 9.0) -> list[str]:
    """Visible text (tick labels, axis labels, titles, legends) smaller than ``min_px`` pixels at the figure's dpi."""
    _drawn(fig)
    small: dict[str, float] = {}
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip():
            continue
        px = t.get_fontsize() * fig.dpi / 72.0
        if px < min_px:
            small[t.get_text()[:30]] = px
    if not small:
        return []
    worst = min(small.values())
    some = ", ".join(repr(k) for k in list(small)[:3])
    return [f"{len(small)} texts are smaller than {min_px:g} px (the smallest {worst:.1f} px), e.g. {some}"]


def empty_fraction(ax: Axes) -> float:
    """The fraction of the axes' area outside the bounding box of its plotted data (0: the data fill it)."""
    _drawn(ax.get_figure())
    pts = _data_points(ax)
    box = ax.bbox
    if not len(pts) or box.width <= 0 or box.height <= 0:
        return 1.0
    lo = np.maximum(pts.min(axis=0), [box.x0, box.y0])
    hi = np.minimum(pts.max(axis=0), [box.x1, box.y1])
    covered = max(hi[0] - lo[0], 0.0) * max(hi[1] - lo[1], 0.0)
    return float(1.0 - covered / (box.width * box.height))


def ellipse_sizes_px(ax: Axes) -> NDArray[np.float64]:
    """Major axis lengths [px] of every ellipse drawn on ``ax`` (``EllipseCollection`` in data units)."""
    _drawn(ax.get_figure())
    sizes = []
    sx, sy = ax.transData.get_matrix()[0, 0], ax.transData.get_matrix()[1, 1]
    for a in ax.get_children():
        if isinstance(a, EllipseCollection) and a.get_visible():
            scale = float(np.sqrt(abs(sx * sy)))
            sizes.append(np.asarray(a.get_widths(), dtype=float) * scale)
    return np.concatenate(sizes) if sizes else np.zeros(0)


def figure_problems(fig: Figure, *, min_text_px: float = 9.0, max_empty: float | None = None,
                    all_points: bool = False, skip: Iterable[str] = ()) -> list[str]:
    """Every problem the checks find on ``fig``.

    Parameters
    ----------
    fig : Figure
    min_text_px : float
        Smallest readable text [px] at the figure's dpi.
    max_empty : float or None
        If given, also report axes whose plotted data leave more than this
        fraction of their area empty (:func:`empty_fraction`).
    all_points : bool
        Also report plotted points outside the limits (see :func:`outside_limits`).
    skip : iterable of str
        Names of checks not to run: ``"legend"``, ``"limits"``, ``"labels"``,
        ``"styles"``, ``"text"``.
    """
    skip = set(skip)
    checks = {
        "legend": legend_overlaps,
        "limits": lambda f: outside_limits(f, points=all_points),
        "labels": unlabelled_axes,
        "styles": indistinguishable,
        "text": lambda f: small_text(f, min_px=min_text_px),
    }
    unknown = skip - set(checks)
    if unknown:
        raise ValueError(f"unknown checks to skip: {sorted(unknown)}; the checks are {sorted(checks)}")
    problems: list[str] = []
    for name, check in checks.items():
        if name not in skip:
            problems += check(fig)
    if max_empty is not None:
        for ax in _plot_axes(fig):
            e = empty_fraction(ax)
            if e > max_empty:
                problems.append(f"{_name(ax)} is {100 * e:.0f} % empty (at most {100 * max_empty:.0f} % allowed)")
    return problems
