"""Drawing runs, estimates and particle sets with matplotlib.

Every function takes the :class:`~matplotlib.axes.Axes` to draw on as its first
argument and returns the list of artists it added, so that lessons, slides and
animations can restyle or update them. Nothing here creates figures or calls
``plt.show()``, except :func:`new_figure`, the one helper that does.

Colours come from :data:`PALETTE` (colour-blind safe, Okabe & Ito), so that
truth, dead reckoning, estimate, landmarks and particles look the same in every
lesson and slide::

    fig, ax = new_figure()
    plot_estimate(ax, log, poses, mu, Sigma, dead_reckoning=log.dead_reckoning())
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from matplotlib import cbook
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from numpy.typing import ArrayLike, NDArray

from sim.geometry import point_from_range_bearing, to_world
from sim.log import HIT_STRUCTURE, Log

__all__ = [
    "Palette",
    "PALETTE",
    "new_figure",
    "plot_world",
    "plot_trajectory",
    "plot_robot",
    "plot_observations",
    "plot_scan",
    "plot_scan_fan",
    "plot_landmarks",
    "plot_particles",
    "plot_estimate",
    "plot_nees",
    "plot_errors_over_time",
    "plot_n_eff",
    "legend_outside",
    "covariance_ellipse",
    "confidence_to_n_sigma",
    "robot_outline",
    "observation_segments",
]


class Palette(NamedTuple):
    """The kit's colours (an immutable tuple with named fields)."""

    truth: str = "#000000"
    dead_reckoning: str = "#E69F00"
    estimate: str = "#0072B2"
    landmarks: str = "#D55E00"  # estimated map
    true_landmarks: str = "#009E73"
    particles: str = "#56B4E9"
    observations: str = "#CC79A7"
    structure: str = "#595959"  # walls and box outlines
    structure_fill: str = "#D9D9D9"
    scan_landmark: str = "#009E73"
    scan_structure: str = "#595959"
    scan_other: str = "#CC79A7"


#: The one palette used by every plot of the kit.
PALETTE = Palette()


# ------------------------------------------------------------------ helpers
def new_figure(
    nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float] = (6.0, 6.0), **subplots_kw: Any
) -> tuple[Any, Any]:
    """Create a pyplot figure and axes (the only function here that creates a figure).

    A thin wrapper of :func:`matplotlib.pyplot.subplots` with the kit's
    default size and a constrained layout; in a notebook the figure shows
    inline. Close it with ``plt.close(fig)`` in scripts that make many.

    Returns
    -------
    fig : Figure
    ax : Axes or ndarray of Axes
    """
    import matplotlib.pyplot as plt  # only here: the rest of the module never touches pyplot

    subplots_kw.setdefault("layout", "constrained")
    return plt.subplots(nrows, ncols, figsize=figsize, **subplots_kw)


def _as_2d(name: str, a: ArrayLike, cols: tuple[int, ...]) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=float)
    if arr.size == 0 and arr.ndim <= 2:
        arr = arr.reshape(0, cols[-1])
    if arr.ndim != 2 or arr.shape[1] not in cols:
        want = " or ".join(f"(N, {c})" for c in cols)
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


def _pose(name: str, pose: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(pose, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"{name} must be one pose of shape (3,) [m, m, rad], got {p.shape}")
    return p


def _style(style: Mapping[str, Any], cls: type[Artist], **defaults: Any) -> dict[str, Any]:
    """``style`` with aliases normalised (``lw`` -> ``linewidth``) over ``defaults``."""
    user = cbook.normalize_kwargs(dict(style), cls)
    base = cbook.normalize_kwargs(defaults, cls)
    if "color" in user:  # a user colour replaces default face/edge colours
        for k in ("facecolor", "edgecolor"):
            base.pop(k, None)
    return {**base, **user}


def confidence_to_n_sigma(confidence: float, n_dof: int = 2) -> float:
    """The Mahalanobis radius that holds probability ``confidence`` of a Gaussian.

    The square root of the chi-square quantile: 0.95 in 2D gives 2.45 sigma.
    """
    from sim.metrics.consistency import chi2_quantile

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return float(np.sqrt(chi2_quantile(confidence, n_dof)))


def covariance_ellipse(
    mean: ArrayLike, cov: ArrayLike, n_sigma: float = 2.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Full axis lengths and orientation of the ``n_sigma`` ellipse of a 2D Gaussian.

    From the eigen-decomposition ``cov = V diag(l) V^T``: the ellipse
    ``(p - mean)^T cov^-1 (p - mean) = n_sigma^2`` has full axes
    ``2 n_sigma sqrt(l)`` along the eigenvectors.

    Parameters
    ----------
    mean : (..., 2) array_like, [m]
        Centre(s); only checked to broadcast against ``cov`` (the ellipse
        shape does not depend on it; it is the caller's centre to draw at).
    cov : (..., 2, 2) array_like, [m^2]
        Symmetric positive semi-definite.
    n_sigma : float
        Mahalanobis radius (use :func:`confidence_to_n_sigma` for a probability).

    Returns
    -------
    width : (...,) ndarray, [m]
        Full length of the major axis.
    height : (...,) ndarray, [m]
        Full length of the minor axis.
    angle : (...,) ndarray, [deg]
        Direction of the major axis, counter-clockwise from +x, in degrees as
        :class:`matplotlib.patches.Ellipse` expects.
    """
    m = np.asarray(mean, dtype=float)
    c = np.asarray(cov, dtype=float)
    if c.ndim < 2 or c.shape[-2:] != (2, 2):
        raise ValueError(f"cov must have shape (..., 2, 2), got {c.shape}")
    if m.ndim < 1 or m.shape[-1] != 2:
        raise ValueError(f"mean must have shape (..., 2), got {m.shape}")
    try:
        lead = np.broadcast_shapes(m.shape[:-1], c.shape[:-2])
    except ValueError:
        raise ValueError(f"mean {m.shape} and cov {c.shape} do not broadcast") from None
    if not n_sigma > 0:
        raise ValueError(f"n_sigma must be positive, got {n_sigma}")
    c = np.broadcast_to(c, lead + (2, 2))
    if not np.isfinite(c).all():
        raise ValueError("cov holds nan or inf values")
    scale = np.abs(c).max(axis=(-2, -1), initial=0.0)
    if not np.all(np.abs(c[..., 0, 1] - c[..., 1, 0]) <= 1e-9 * scale + 1e-15):
        raise ValueError("cov must be symmetric")
    vals, vecs = np.linalg.eigh(0.5 * (c + np.swapaxes(c, -1, -2)))
    if np.any(vals[..., 0] < -1e-9 * scale - 1e-15):
        raise ValueError("cov must be positive semi-definite")
    vals = np.clip(vals, 0.0, None)
    width = 2.0 * n_sigma * np.sqrt(vals[..., 1])
    height = 2.0 * n_sigma * np.sqrt(vals[..., 0])
    angle = np.degrees(np.arctan2(vecs[..., 1, 1], vecs[..., 0, 1]))
    return width, height, angle


def robot_outline(pose: ArrayLike, size: float = 0.3) -> NDArray[np.float64]:
    """Vertices ``(3, 2)`` [m] of the robot triangle at ``pose``, nose ahead.

    ``size`` [m] is the nose-to-tail length.
    """
    p = _pose("pose", pose)
    local = np.array([[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]]) * float(size)
    return to_world(p, local)


def observation_segments(pose: ArrayLike, z: ArrayLike) -> NDArray[np.float64]:
    """Line segments ``(K, 2, 2)`` [m] from ``pose`` to the points observed at ``z (K, 2)``."""
    p = _pose("pose", pose)
    zz = _as_2d("z", z, (2,))
    end = point_from_range_bearing(p, zz)
    start = np.broadcast_to(p[:2], end.shape)
    return np.stack([start, end], axis=1)


def _scan(pose: ArrayLike, angles: ArrayLike, ranges: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    """A scan's pose ``(3,)``, beam angles ``(B,)`` and ranges ``(B,)`` as float arrays, checked."""
    p = _pose("pose", pose)
    a = np.asarray(angles, dtype=float).reshape(-1)
    r = np.asarray(ranges, dtype=float).reshape(-1)
    if a.shape != r.shape:
        raise ValueError(f"angles and ranges must have the same length, got {a.shape} and {r.shape}")
    return p, a, r


def _landmark_radius(log: Log) -> NDArray[np.float64] | None:
    r = log.world.get("landmark_radius")
    if r is None:
        return None
    r = np.asarray(r, dtype=float)
    N = log.landmark_xy.shape[0]
    if r.ndim == 0:
        r = np.full(N, float(r))
    if r.shape != (N,):
        raise ValueError(f"log.world['landmark_radius'] must be one value or {N} values, got shape {r.shape}")
    if not (np.isfinite(r).all() and np.all(r > 0)):
        raise ValueError("log.world['landmark_radius'] must be positive")
    return r


def legend_outside(ax: Axes, side: str = "right", **kwargs: Any) -> Any:
    """The legend of ``ax`` beside the axes (``side``: ``"right"`` or ``"below"``), never over the data.

    With a constrained layout (:func:`new_figure`) or ``tight_layout`` the
    axes shrink to make room. ``kwargs`` go to :meth:`Axes.legend`.
    """
    if side == "right":
        kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}
    elif side == "below":
        # below the tick labels and the x label: about three lines of text under the axes
        kw = {"loc": "upper center", "bbox_to_anchor": (0.5, 0.0), "ncol": 3, "borderaxespad": 4.2}
    else:
        raise ValueError(f"side must be 'right' or 'below', got {side!r}")
    return ax.legend(**{"fontsize": "small", **kw, **kwargs})


# --------------------------------------------------------------- the world
def plot_world(ax: Axes, log: Log, *, show_landmarks: bool = True) -> list[Artist]:
    """The static world of a run: walls, boxes and the true landmarks; equal aspect.

    Parameters
    ----------
    ax : Axes
    log : Log
        Uses ``log.world["walls"]`` (``[x0, y0, x1, y1]`` [m] each),
        ``log.world["boxes"]`` (``[cx, cy, sx, sy, yaw]``: centre [m], full side
        lengths [m], yaw [rad]), ``log.landmark_xy`` and
        ``log.world.get("landmark_radius")`` (one radius [m] or one per
        landmark: landmarks are drawn as circles of that size, else as markers).
    show_landmarks : bool
        Draw the true landmarks.

    Returns
    -------
    list of Artist
    """
    artists: list[Artist] = []
    walls = np.asarray(log.world.get("walls", []), dtype=float)
    if walls.size:
        if walls.ndim != 2 or walls.shape[1] != 4:
            raise ValueError(f"log.world['walls'] must be a list of [x0, y0, x1, y1], got shape {walls.shape}")
        lc = LineCollection(walls.reshape(-1, 2, 2), colors=PALETTE.structure, linewidths=2.0, zorder=1)
        artists.append(ax.add_collection(lc))
    boxes = np.asarray(log.world.get("boxes", []), dtype=float)
    if boxes.size:
        if boxes.ndim != 2 or boxes.shape[1] != 5:
            raise ValueError(f"log.world['boxes'] must be a list of [cx, cy, sx, sy, yaw], got shape {boxes.shape}")
        corners = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])
        polys = [to_world([cx, cy, yaw], corners * [sx, sy]) for cx, cy, sx, sy, yaw in boxes]
        pc = PolyCollection(polys, facecolors=PALETTE.structure_fill, edgecolors=PALETTE.structure, linewidths=1.0, zorder=1)
        artists.append(ax.add_collection(pc))
    xy = log.landmark_xy
    if show_landmarks and xy.shape[0]:
        radius = _landmark_radius(log)
        if radius is not None:
            ec = EllipseCollection(
                2 * radius, 2 * radius, np.zeros_like(radius), units="xy", offsets=xy,
                offset_transform=ax.transData, facecolors=PALETTE.true_landmarks, edgecolors=PALETTE.true_landmarks,
                alpha=0.35, zorder=2,
            )
            artists.append(ax.add_collection(ec))
            # Translucent centre marks with an outline: in a legend they differ from scan points of the same colour.
            artists.append(ax.scatter(xy[:, 0], xy[:, 1], s=14, facecolors=to_rgba(PALETTE.true_landmarks, 0.35),
                                      edgecolors=PALETTE.true_landmarks, linewidths=0.8, zorder=2, label="landmarks (true)"))
        else:
            artists.append(
                ax.scatter(xy[:, 0], xy[:, 1], s=30, marker="o", facecolors="none", edgecolors=PALETTE.true_landmarks,
                           zorder=2, label="landmarks (true)")
            )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.autoscale_view()
    return artists


def plot_trajectory(ax: Axes, poses: ArrayLike, label: str | None = None, *, points: bool | None = None, **style: Any) -> list[Artist]:
    """A trajectory as a line, broken where it is ``nan``.

    Parameters
    ----------
    ax : Axes
    poses : (T, 3) or (T, 2) array_like, [m, m(, rad)]
        Rows with a ``nan`` position are gaps. Isolated known positions
        (with gaps on both sides) are drawn as dots so they do not vanish.
    label : str or None
        Legend label.
    points : bool or None
        Draw markers only instead of a line; default (``None``): markers for
        position-only data (no column of headings, or all headings ``nan``,
        as for GPS truth), a line otherwise.
    **style
        Passed to :meth:`Axes.plot` (``color``, ``lw``, ``ls``, ...).

    Returns
    -------
    list of Artist
    """
    p = _as_2d("poses", poses, (2, 3))
    if points is None:
        points = p.shape[1] == 2 or not np.isfinite(p[:, 2]).any()
    if points:
        kw = _style(style, Line2D, marker=".", linestyle="none", markersize=3)
    else:
        kw = _style(style, Line2D, linewidth=1.5)
    (line,) = ax.plot(p[:, 0], p[:, 1], label=label, **kw)
    artists: list[Artist] = [line]
    if not points and p.shape[0]:
        ok = np.isfinite(p[:, :2]).all(axis=1)
        prev = np.concatenate([[False], ok[:-1]])
        nxt = np.concatenate([ok[1:], [False]])
        lonely = ok & ~prev & ~nxt
        if lonely.any():
            (dots,) = ax.plot(p[lonely, 0], p[lonely, 1], linestyle="none", marker=".", color=line.get_color(),
                              markersize=max(2.0, 2.0 * line.get_linewidth()), zorder=line.get_zorder())
            artists.append(dots)
    return artists


def plot_robot(ax: Axes, pose: ArrayLike, size: float = 0.3, **style: Any) -> list[Artist]:
    """The robot as a triangle pointing along its heading.

    Parameters
    ----------
    ax : Axes
    pose : (3,) array_like, [m, m, rad]
    size : float, [m]
        Nose-to-tail length.
    **style
        Passed to :class:`matplotlib.patches.Polygon` (default: outline in the
        truth colour).

    Returns
    -------
    list of Artist
    """
    kw = _style(style, Patch, facecolor="none", edgecolor=PALETTE.truth, linewidth=1.5, zorder=5)
    poly = Polygon(robot_outline(pose, size), closed=True, **kw)
    return [ax.add_patch(poly)]


def plot_observations(ax: Axes, pose: ArrayLike, z: ArrayLike, **style: Any) -> list[Artist]:
    """Rays from ``pose`` to the points observed at range-bearing ``z``.

    Parameters
    ----------
    ax : Axes
    pose : (3,) array_like, [m, m, rad]
    z : (K, 2) array_like, ``(range [m], bearing [rad])``; may be empty
    **style
        Passed to :class:`~matplotlib.collections.LineCollection`.

    Returns
    -------
    list of Artist
        One :class:`LineCollection` (empty if ``K == 0``).
    """
    kw = _style(style, LineCollection, color=PALETTE.observations, linewidth=0.8, alpha=0.8, zorder=3)
    lc = LineCollection(observation_segments(pose, z), **kw)
    return [ax.add_collection(lc)]


def plot_scan(
    ax: Axes,
    pose: ArrayLike,
    angles: ArrayLike,
    ranges: ArrayLike,
    hit_id: ArrayLike | None = None,
    *,
    s: float = 4.0,
    **style: Any,
) -> list[Artist]:
    """The end points of a lidar scan in the world frame.

    Parameters
    ----------
    ax : Axes
    pose : (3,) array_like, [m, m, rad]
        Pose of the scan (the lidar is at the robot's origin).
    angles : (B,) array_like, [rad]
        Beam angles in the robot frame.
    ranges : (B,) array_like, [m]
        ``inf`` / ``nan`` (no return) beams are skipped.
    hit_id : (B,) array_like of int or None
        What each beam hit (see :class:`sim.log.LidarScans`): ``>= 0`` a
        landmark, :data:`sim.log.HIT_STRUCTURE` a wall or box, else something
        else; each class is one labelled scatter in its :data:`PALETTE` colour.
        ``None``: one scatter.
    s : float
        Marker size [pt^2].
    **style
        Passed to :meth:`Axes.scatter`.

    Returns
    -------
    list of Artist
    """
    p, a, r = _scan(pose, angles, ranges)
    ok = np.isfinite(r)
    pts = point_from_range_bearing(p, np.stack([np.where(ok, r, 0.0), a], axis=-1))
    artists: list[Artist] = []
    if hit_id is None:
        kw = {"color": PALETTE.scan_other, "label": "scan", **style}
        artists.append(ax.scatter(pts[ok, 0], pts[ok, 1], s=s, linewidths=0, zorder=3, **kw))
        return artists
    h = np.asarray(hit_id).reshape(-1)
    if h.shape != r.shape:
        raise ValueError(f"hit_id must have the same length as ranges, got {h.shape} and {r.shape}")
    classes = [
        (h >= 0, PALETTE.scan_landmark, "scan: landmark"),
        (h == HIT_STRUCTURE, PALETTE.scan_structure, "scan: structure"),
        ((h < 0) & (h != HIT_STRUCTURE), PALETTE.scan_other, "scan: other"),
    ]
    for mask, color, label in classes:
        m = ok & mask
        if m.any():
            kw = {"color": color, "label": label, **style}
            artists.append(ax.scatter(pts[m, 0], pts[m, 1], s=s, linewidths=0, zorder=3, **kw))
    return artists


def plot_scan_fan(
    ax: Axes, pose: ArrayLike, angles: ArrayLike, ranges: ArrayLike, max_range: float, **style: Any
) -> list[Artist]:
    """The beam fan of a lidar scan: the area its beams crossed, as one translucent polygon.

    The polygon runs from the sensor through every beam's end point in angle
    order; a beam without a return (``inf`` / ``nan``) ends at ``max_range``.

    Parameters
    ----------
    ax : Axes
    pose : (3,) array_like, [m, m, rad]
    angles : (B,) array_like, [rad]
        Beam angles in the robot frame.
    ranges : (B,) array_like, [m]
    max_range : float, [m]
    **style
        Passed to :class:`matplotlib.patches.Polygon`.

    Returns
    -------
    list of Artist
    """
    p, a, r = _scan(pose, angles, ranges)
    if not max_range > 0:
        raise ValueError(f"max_range must be positive, got {max_range}")
    r = np.where(np.isfinite(r), np.minimum(r, max_range), max_range)
    order = np.argsort(a)
    ends = point_from_range_bearing(p, np.stack([r[order], a[order]], axis=-1))
    kw = _style(style, Patch, facecolor=PALETTE.observations, edgecolor="none", alpha=0.18, zorder=0.5,
                label="area the beams crossed")
    return [ax.add_patch(Polygon(np.vstack([p[None, :2], ends]), closed=True, **kw))]


def plot_landmarks(
    ax: Axes,
    mu: ArrayLike,
    Sigma: ArrayLike | None = None,
    n_sigma: float = 2.0,
    *,
    confidence: float | None = None,
    color: str = PALETTE.landmarks,
    label: str | None = "landmarks (estimate)",
    **style: Any,
) -> list[Artist]:
    """Estimated landmarks as markers with covariance ellipses.

    All ellipses form one :class:`~matplotlib.collections.EllipseCollection`
    (in data units), so thousands of landmarks draw fast.

    Parameters
    ----------
    ax : Axes
    mu : (N, 2) array_like, [m]
    Sigma : (N, 2, 2) array_like or None, [m^2]
        ``None``: markers only.
    n_sigma : float
        Mahalanobis radius of the ellipses.
    confidence : float or None
        Alternatively, the probability the ellipse holds (e.g. 0.95); overrides
        ``n_sigma`` (see :func:`confidence_to_n_sigma`).
    color : str
    label : str or None
    **style
        Passed to :meth:`Axes.scatter` for the markers.

    Returns
    -------
    list of Artist
        The marker scatter, then the ellipses (if ``Sigma`` is given).
    """
    m = _as_2d("mu", mu, (2,))
    if confidence is not None:
        n_sigma = confidence_to_n_sigma(confidence)
    kw = {"marker": "+", "s": 40, "linewidths": 1.2, "zorder": 4, **style}
    artists: list[Artist] = [ax.scatter(m[:, 0], m[:, 1], color=color, label=label, **kw)]
    if Sigma is not None:
        S = np.asarray(Sigma, dtype=float)
        if S.size == 0 and m.shape[0] == 0:
            S = S.reshape(0, 2, 2)
        if S.shape != (m.shape[0], 2, 2):
            raise ValueError(f"Sigma must have shape ({m.shape[0]}, 2, 2) to match mu, got {S.shape}")
        w, h, ang = covariance_ellipse(m, S, n_sigma)
        ec = EllipseCollection(w, h, ang, units="xy", offsets=m, offset_transform=ax.transData,
                               facecolors="none", edgecolors=color, linewidths=1.0, zorder=4)
        artists.append(ax.add_collection(ec))
    return artists


def plot_particles(
    ax: Axes,
    pose: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    s: float = 8.0,
    size_by_weight: bool = True,
    color_by_weight: bool = False,
    headings: bool = False,
    arrow_length: float = 0.3,
    label: str | None = "particles",
    **style: Any,
) -> list[Artist]:
    """A particle set as a scatter, optionally with heading arrows.

    Parameters
    ----------
    ax : Axes
    pose : (M, 3) array_like, [m, m, rad]
    weights : (M,) array_like or None
        Non-negative (linear, not log) weights, normalised here. With
        ``size_by_weight`` a particle of average weight has size ``s``.
    s : float
        Marker size [pt^2].
    size_by_weight, color_by_weight : bool
        Scale the markers' area / colour (viridis) by weight.
    headings : bool
        Draw an arrow of ``arrow_length`` [m] along each heading.
    arrow_length : float, [m]
    label : str or None
    **style
        Passed to :meth:`Axes.scatter`.

    Returns
    -------
    list of Artist
    """
    p = _as_2d("pose", pose, (3,))
    M = p.shape[0]
    sizes: float | NDArray[np.float64] = s
    kw: dict[str, Any] = {"color": PALETTE.particles, "linewidths": 0, "zorder": 3, **style}
    if weights is not None:
        w = np.asarray(weights, dtype=float).reshape(-1)
        if w.shape != (M,):
            raise ValueError(f"weights must have shape ({M},), got {w.shape}")
        if not np.isfinite(w).all() or np.any(w < 0) or (M and w.sum() <= 0):
            raise ValueError("weights must be finite, non-negative and not all zero (pass linear weights, not log)")
        w = w / w.sum() if M else w
        if size_by_weight:
            sizes = np.clip(s * M * w, 0.2 * s, 20.0 * s)
        if color_by_weight:
            kw.pop("color", None)
            kw.setdefault("cmap", "viridis")
            kw["c"] = w
    artists: list[Artist] = [ax.scatter(p[:, 0], p[:, 1], s=sizes, label=label, **kw)]
    if headings and M:
        q = ax.quiver(p[:, 0], p[:, 1], arrow_length * np.cos(p[:, 2]), arrow_length * np.sin(p[:, 2]),
                      angles="xy", scale_units="xy", scale=1.0, width=0.003,
                      color=style.get("color", PALETTE.particles), zorder=3)
        artists.append(q)
    return artists


# ------------------------------------------------------------------ summaries
def plot_estimate(
    ax: Axes,
    log: Log,
    estimate_poses: ArrayLike,
    landmark_mu: ArrayLike,
    landmark_Sigma: ArrayLike | None,
    dead_reckoning: ArrayLike | None = None,
    *,
    n_sigma: float = 2.0,
    robot_size: float | None = None,
    legend: bool = True,
    title: str | None = None,
) -> list[Artist]:
    """The summary figure of a run: world, truth, dead reckoning, estimate and map.

    Parameters
    ----------
    ax : Axes
    log : Log
        The run (world, true landmarks, ground truth if known).
    estimate_poses : (T, 3) array_like, [m, m, rad]
    landmark_mu : (N, 2) array_like, [m]
        The estimated map (e.g. of the best particle).
    landmark_Sigma : (N, 2, 2) array_like or None, [m^2]
    dead_reckoning : (T, 3) array_like or None
        Drawn when given (e.g. ``log.dead_reckoning()``).
    n_sigma : float
        Ellipse size.
    robot_size : float or None, [m]
        Size of the robot triangles; default 3 % of the larger data extent.
    legend : bool
    title : str or None

    Returns
    -------
    list of Artist
    """
    est = _as_2d("estimate_poses", estimate_poses, (3,))
    artists = plot_world(ax, log)
    if log.has_truth:
        artists += plot_trajectory(ax, log.truth, label="truth", color=PALETTE.truth, linewidth=1.2)
    if dead_reckoning is not None:
        artists += plot_trajectory(ax, dead_reckoning, label="dead reckoning", color=PALETTE.dead_reckoning,
                                   linestyle="--", linewidth=1.2)
    artists += plot_trajectory(ax, est, label="estimate", color=PALETTE.estimate, linewidth=1.5)
    artists += plot_landmarks(ax, landmark_mu, landmark_Sigma, n_sigma=n_sigma)
    if robot_size is None:
        pts = [est[:, :2], log.landmark_xy]
        if log.has_truth:
            pts.append(log.truth[:, :2])
        allp = np.concatenate(pts)
        allp = allp[np.isfinite(allp).all(axis=1)]
        extent = float(np.ptp(allp, axis=0).max()) if allp.shape[0] else 1.0
        robot_size = max(0.03 * extent, 0.05)
    if est.shape[0] and np.isfinite(est[-1]).all():
        artists += plot_robot(ax, est[-1], robot_size, edgecolor=PALETTE.estimate)
    finite_truth = np.flatnonzero(np.isfinite(log.truth).all(axis=1))
    if finite_truth.size:
        artists += plot_robot(ax, log.truth[finite_truth[-1]], robot_size, edgecolor=PALETTE.truth)
    ax.autoscale_view()
    if title is not None:
        artists.append(ax.set_title(title))
    if legend:
        artists.append(legend_outside(ax))
    return artists


def _nanmean_rows(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean over axis 0 ignoring nan, ``nan`` where a column has none (no warnings)."""
    ok = np.isfinite(a)
    count = ok.sum(axis=0)
    total = np.where(ok, a, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def plot_nees(
    ax: Axes,
    nees: ArrayLike,
    bounds: tuple[float, float],
    *,
    t: ArrayLike | None = None,
    n_dof: int | None = None,
    label: str = "NEES",
    **style: Any,
) -> list[Artist]:
    """NEES over time with its chi-square acceptance band.

    Parameters
    ----------
    ax : Axes
    nees : (T,) or (R, T) array_like
        NEES per step, or per run and step (the average over runs is drawn).
        ``nan`` steps are gaps.
    bounds : (lower, upper)
        Acceptance interval, e.g. :func:`sim.metrics.nees_bounds` (for the
        average over ``R`` runs, or over the ``T`` steps).
    t : (T,) array_like or None, [s]
        Time axis (default: step numbers).
    n_dof : int or None
        If given, the expected value ``n_dof`` is drawn as a dashed line.
    label : str
    **style
        Passed to :meth:`Axes.plot` for the NEES curve.

    Returns
    -------
    list of Artist
    """
    v = np.asarray(nees, dtype=float)
    if v.ndim == 2:
        v = _nanmean_rows(v)
        label = f"{label} (mean over runs)"
    if v.ndim != 1:
        raise ValueError(f"nees must have shape (T,) or (R, T), got {np.shape(nees)}")
    x = np.arange(v.shape[0]) if t is None else np.asarray(t, dtype=float)
    if x.shape != v.shape:
        raise ValueError(f"t must have shape {v.shape}, got {x.shape}")
    lo, hi = (float(b) for b in bounds)
    if not lo <= hi:
        raise ValueError(f"bounds must be (lower, upper) with lower <= upper, got {bounds}")
    artists: list[Artist] = []
    artists.append(ax.axhspan(lo, hi, color=PALETTE.estimate, alpha=0.15, lw=0, label=f"acceptance [{lo:.2f}, {hi:.2f}]"))
    (line,) = ax.plot(x, v, label=label, **_style(style, Line2D, color=PALETTE.estimate, linewidth=1.0))
    artists.append(line)
    ok = np.isfinite(v)
    if ok.any():
        mean = float(v[ok].mean())
        artists.append(ax.axhline(mean, color=PALETTE.estimate, linestyle=":", linewidth=1.2, label=f"average {mean:.2f}"))
    if n_dof is not None:
        artists.append(ax.axhline(n_dof, color=PALETTE.truth, linestyle="--", linewidth=0.8, label=f"expected {n_dof}"))
    ax.set_xlabel("step" if t is None else "t [s]")
    ax.set_ylabel("NEES")
    return artists


def plot_errors_over_time(
    ax: Axes,
    t: ArrayLike,
    errors: Mapping[str, ArrayLike],
    *,
    ylabel: str = "error",
    colors: Mapping[str, str] | None = None,
    legend: bool = True,
    **style: Any,
) -> list[Artist]:
    """One error curve per entry of ``errors``, e.g. ``{"estimate": e1, "dead reckoning": e2}``.

    Parameters
    ----------
    ax : Axes
    t : (T,) array_like, [s] or steps
    errors : dict of label -> (T,) array_like
        ``nan`` values are gaps.
    ylabel : str
        Y axis label including the unit, e.g. ``"position error [m]"``.
    colors : dict of label -> colour or None
        Colours per label; labels not in it take the kit's colour for
        ``"truth"``, ``"dead reckoning"`` and ``"estimate"``, else the axes'
        colour cycle.
    legend : bool
    **style
        Passed to every :meth:`Axes.plot`.

    Returns
    -------
    list of Artist
    """
    x = np.asarray(t, dtype=float).reshape(-1)
    named = {"truth": PALETTE.truth, "dead reckoning": PALETTE.dead_reckoning, "estimate": PALETTE.estimate}
    colors = {**named, **(colors or {})}
    artists: list[Artist] = []
    for name, e in errors.items():
        y = np.asarray(e, dtype=float)
        if y.shape != x.shape:
            raise ValueError(f"errors[{name!r}] must have shape {x.shape} like t, got {y.shape}")
        kw = _style(style, Line2D, linewidth=1.2)
        if name in colors and "color" not in kw:
            kw["color"] = colors[name]
        (line,) = ax.plot(x, y, label=name, **kw)
        artists.append(line)
    ax.set_ylabel(ylabel)
    if legend and artists:
        artists.append(ax.legend(loc="best", fontsize="small"))
    return artists


def plot_n_eff(
    ax: Axes,
    t: ArrayLike,
    n_eff: ArrayLike,
    n_particles: int,
    *,
    threshold: float | None = 0.5,
    resampled: ArrayLike | None = None,
    window: int | None = None,
    legend: bool = True,
) -> list[Artist]:
    """The effective sample size over time: each step faintly, its running mean, the resampling steps.

    N_eff jumps every step (it falls with each weight update and returns to
    ``M`` after resampling), so the raw trace is drawn thin and light and
    its running mean on top; the steps that resampled are ticks along the
    bottom.

    Parameters
    ----------
    ax : Axes
    t : (T,) array_like, [s]
    n_eff : (T,) array_like
        Effective sample size after each step's weight update.
    n_particles : int
        ``M`` (the y axis ends just above it).
    threshold : float or None
        Resampling threshold as a fraction of ``M`` (dashed line), ``None``: none.
    resampled : (T,) array_like of bool or None
        Steps that resampled; default ``n_eff < threshold * M``.
    window : int or None
        Steps in the running mean; default about 2 % of the run, at least 5.
    legend : bool
        Draw the legend beside the axes.

    Returns
    -------
    list of Artist
    """
    x = np.asarray(t, dtype=float).reshape(-1)
    v = np.asarray(n_eff, dtype=float).reshape(-1)
    if v.shape != x.shape:
        raise ValueError(f"n_eff must have shape {x.shape} like t, got {v.shape}")
    M = int(n_particles)
    if M < 1:
        raise ValueError(f"n_particles must be positive, got {n_particles}")
    if resampled is None:
        res = v < threshold * M if threshold is not None else np.zeros(v.shape, bool)
    else:
        res = np.asarray(resampled, dtype=bool).reshape(-1)
        if res.shape != v.shape:
            raise ValueError(f"resampled must have shape {v.shape}, got {res.shape}")
    T = v.shape[0]
    if window is None:
        window = max(5, T // 50)
    artists: list[Artist] = []
    (raw,) = ax.plot(x, v, color=PALETTE.particles, linewidth=0.5, alpha=0.6, label="N_eff, every step")
    artists.append(raw)
    if T:
        kernel = np.ones(min(window, T)) / min(window, T)
        smooth = np.convolve(v, kernel, mode="same") / np.convolve(np.ones(T), kernel, mode="same")
        (line,) = ax.plot(x, smooth, color=PALETTE.estimate, linewidth=1.8, label=f"running mean ({window} steps)")
        artists.append(line)
    if threshold is not None:
        artists.append(ax.axhline(threshold * M, color=PALETTE.truth, linestyle="--", linewidth=0.9,
                                  label=f"resampling threshold {threshold:g} M"))
    if res.any():
        (ticks,) = ax.plot(x[res], np.full(int(res.sum()), 0.03 * M), linestyle="none", marker="|", markersize=6,
                           color=PALETTE.landmarks, label=f"resampled ({int(res.sum())} of {T} steps)")
        artists.append(ticks)
    ax.set_ylim(0.0, 1.12 * M)
    if T:
        ax.set_xlim(float(x[0]), float(x[-1]))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("N_eff")
    if legend:
        artists.append(legend_outside(ax, "below", ncol=2))
    return artists
