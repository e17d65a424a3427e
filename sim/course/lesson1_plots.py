"""The figures of lesson 1 (the basic filter), as functions the notebook and the tests call alike.

Each function draws on the axes it is given and returns the artists it added;
its docstring says what the figure must show, and ``tests/test_figures.py``
checks that on the drawn artists (with :mod:`sim.course.figure_checks`).
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib
import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import EllipseCollection
from matplotlib.patches import Patch
from numpy.typing import ArrayLike, NDArray

from sim.plotting import PALETTE, covariance_ellipse, legend_outside, plot_particles, plot_robot, plot_trajectory

__all__ = ["plot_motion_cloud", "plot_initial_ellipses", "plot_ekf_history", "plot_measurement_weights"]


def _fit(ax: Axes, pts: NDArray[np.float64], margin: float = 0.08) -> None:
    """Equal-aspect limits that hold ``pts (K, 2)`` with a margin (ellipse collections do not autoscale)."""
    ax.update_datalim(pts)
    ax.margins(margin)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()


def _ellipse_extent(mu: NDArray[np.float64], Sigma: NDArray[np.float64], n_sigma: float) -> NDArray[np.float64]:
    """The corners ``(2 N, 2)`` of the axis-aligned boxes around the ``n_sigma`` ellipses."""
    half = n_sigma * np.sqrt(np.stack([Sigma[:, 0, 0], Sigma[:, 1, 1]], axis=-1))
    return np.concatenate([mu - half, mu + half])


def _ellipses(ax: Axes, mu: NDArray[np.float64], Sigma: NDArray[np.float64], n_sigma: float, color: object,
              **style: object) -> EllipseCollection:
    w, h, ang = covariance_ellipse(mu, Sigma, n_sigma)
    ec = EllipseCollection(w, h, ang, units="xy", offsets=mu, offset_transform=ax.transData, facecolors="none",
                           edgecolors=color, **{"linewidths": 1.5, "zorder": 4, **style})
    return ax.add_collection(ec, autolim=False)


def plot_motion_cloud(ax: Axes, truth: ArrayLike, clouds: Sequence[tuple[float, ArrayLike]]) -> list[Artist]:
    """The particle cloud of the motion model alone, at several times along the true path.

    Shows: the clouds grow with time, and spread sideways more than along
    the path. Each cloud has its own shade (light: early, dark: late).

    Parameters
    ----------
    ax : Axes
    truth : (T, 3) array_like, [m, m, rad]
    clouds : sequence of (t [s], (M, 3) poses)
    """
    artists = plot_trajectory(ax, truth, label="truth", color=PALETTE.truth, linewidth=1.2)
    cmap = matplotlib.colormaps["Blues"]
    pts = [np.asarray(truth, dtype=float)[:, :2]]
    for i, (t, cloud) in enumerate(clouds):
        c = np.asarray(cloud, dtype=float)
        shade = cmap(0.35 + 0.6 * i / max(len(clouds) - 1, 1))
        artists += plot_particles(ax, c, s=3, color=shade, label=f"particles at t = {t:g} s")
        pts.append(c[:, :2])
    _fit(ax, np.concatenate(pts), 0.04)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    artists.append(legend_outside(ax, markerscale=3))
    return artists


def plot_initial_ellipses(ax: Axes, pose: ArrayLike, mu: ArrayLike, Sigma: ArrayLike, *, n_sigma: float = 2.0) -> list[Artist]:
    """New landmark EKFs seen from one pose: each ``n_sigma`` ellipse, its line of sight and its range.

    Shows: the ellipses grow with range (every one whole inside the axes, each
    labelled with its range), stretched across the line of sight.

    Parameters
    ----------
    ax : Axes
    pose : (3,) array_like, [m, m, rad]
    mu : (N, 2) array_like, [m]
    Sigma : (N, 2, 2) array_like, [m^2]
    n_sigma : float
    """
    p = np.asarray(pose, dtype=float)
    m = np.asarray(mu, dtype=float)
    S = np.asarray(Sigma, dtype=float)
    rays = [ax.plot([p[0], q[0]], [p[1], q[1]], color="0.6", linewidth=0.8, zorder=1)[0] for q in m]
    marks = ax.scatter(m[:, 0], m[:, 1], marker="+", s=40, color=PALETTE.landmarks, zorder=5)
    ellipses = _ellipses(ax, m, S, n_sigma, PALETTE.landmarks)
    extent = np.vstack([_ellipse_extent(m, S, n_sigma), p[None, :2]])
    size = 0.04 * float(np.ptp(extent, axis=0).max())
    robot = plot_robot(ax, p, size, facecolor=PALETTE.truth, edgecolor=PALETTE.truth)
    widths, _, _ = covariance_ellipse(m, S, n_sigma)
    labels = []
    for q, w in zip(m, widths):
        d = q - p[:2]
        r = float(np.hypot(*d))
        at = q + d / max(r, 1e-9) * (0.5 * w + 0.3)  # beyond the ellipse, on the line of sight
        labels.append(ax.text(at[0], at[1], f"{r:.0f} m", fontsize="small", ha="left", va="center"))
    _fit(ax, extent, 0.1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    legend = legend_outside(ax, handles=[rays[0], marks, robot[0]],
                            labels=["line of sight", f"landmark, {n_sigma:g}-sigma ellipse", "robot"])
    return [*rays, marks, ellipses, *robot, *labels, legend]


def plot_ekf_history(
    axes: Sequence[Axes],
    poses: ArrayLike,
    landmark: ArrayLike,
    history: Sequence[tuple[ArrayLike, ArrayLike]],
    shown: Sequence[int],
    *,
    n_sigma: float = 2.0,
) -> list[Artist]:
    """One landmark EKF over repeated measurements: the scene, and a close-up of the ellipses.

    Shows: the ellipse after each shown number of measurements in its own
    colour (light to dark), each smaller than the one before and all around
    the true landmark; the left panel shows where the robot drove.

    Parameters
    ----------
    axes : (Axes, Axes)
        The scene and the close-up.
    poses : (K, 3) array_like, [m, m, rad]
        The (known) robot poses of the measurements.
    landmark : (2,) array_like, [m]
        The true landmark.
    history : sequence of (mu (2,), Sigma (2, 2))
        The estimate after each measurement.
    shown : sequence of int
        Indices into ``history`` to draw.
    """
    scene, zoom = axes
    P = np.asarray(poses, dtype=float)
    lm = np.asarray(landmark, dtype=float)
    mus = np.array([np.asarray(history[i][0], dtype=float) for i in shown])
    Sigmas = np.array([np.asarray(history[i][1], dtype=float) for i in shown])
    colours = matplotlib.colormaps["plasma"](np.linspace(0.0, 0.75, len(shown)))
    names = [f"after {i + 1} measurement{'s' if i else ''}" for i in shown]
    (path,) = scene.plot(P[:, 0], P[:, 1], ".-", color=PALETTE.truth)
    artists: list[Artist] = [path]
    for ax in (scene, zoom):
        artists += ax.plot(*lm, "*", color=PALETTE.true_landmarks, ms=14, zorder=6)
        artists += [_ellipses(ax, mus[j:j + 1], Sigmas[j:j + 1], n_sigma, c, linewidths=1.8) for j, c in enumerate(colours)]
    ext = _ellipse_extent(mus, Sigmas, n_sigma)
    _fit(scene, np.vstack([P[:, :2], ext, lm[None]]), 0.06)
    _fit(zoom, np.vstack([ext, lm[None]]), 0.1)
    zoom.set_title("close-up of the landmark")
    for ax in (scene, zoom):
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    proxies = [Patch(facecolor="none", edgecolor=c, linewidth=1.8) for c in colours]
    artists.append(legend_outside(zoom, handles=[path, artists[1], *proxies],
                                  labels=["robot (known poses)", "true landmark", *names]))
    return artists


def plot_measurement_weights(
    ax: Axes, particles: ArrayLike, weights: ArrayLike, landmark: ArrayLike, pose: ArrayLike, measured_range: float
) -> list[Artist]:
    """Particle weights after one measurement of a mapped landmark, coloured by weight.

    Shows: the particles that explain the measurement lie along an arc at the
    measured range around the landmark (a banana), heavy particles on top in
    dark colours; light ones fade out.

    Parameters
    ----------
    ax : Axes
    particles : (M, 3) array_like, [m, m, rad]
    weights : (M,) array_like
        Linear weights (any scale).
    landmark : (2,) array_like, [m]
    pose : (3,) array_like, [m, m, rad]
        The true pose.
    measured_range : float, [m]
        Drawn as a dashed arc around the landmark.
    """
    P = np.asarray(particles, dtype=float)
    w = np.asarray(weights, dtype=float)
    w = w / w.max()
    order = np.argsort(w)
    lm = np.asarray(landmark, dtype=float)
    artists: list[Artist] = []
    sc = ax.scatter(P[order, 0], P[order, 1], c=w[order], cmap="viridis_r", vmin=0.0, vmax=1.0, s=6 + 30 * w[order],
                    linewidths=0, zorder=3, label="particles (colour: weight)")
    artists.append(sc)
    cb = ax.get_figure().colorbar(sc, ax=ax, shrink=0.8)
    cb.set_label("weight / largest weight")
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    centre = np.asarray(pose, dtype=float)[:2]
    phi0 = np.arctan2(*(centre - lm)[::-1])
    phi = phi0 + np.linspace(-0.25, 0.25, 100)
    arc = lm + measured_range * np.column_stack([np.cos(phi), np.sin(phi)])
    inside = ((arc >= lo) & (arc <= hi)).all(axis=1)
    (a,) = ax.plot(arc[inside, 0], arc[inside, 1], "--", color=PALETTE.truth, linewidth=1.0,
                   label=f"measured range ({measured_range:.2f} m from the landmark)")
    artists.append(a)
    (tp,) = ax.plot(*centre, "^", color=PALETTE.truth, ms=9, label="true pose", zorder=5)
    artists.append(tp)
    _fit(ax, P[:, :2], 0.04)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"the landmark is at ({lm[0]:g}, {lm[1]:g}), off to the right", fontsize="small")
    artists.append(legend_outside(ax, "below", ncol=1))
    return artists
