"""Animating a filter run: particles, map and trajectory step by step.

A filter (the student's or the reference) records a :class:`Frame` at the
steps to show; :func:`animate_run` turns the log and the frames into a GIF
(Pillow writer, no ffmpeg needed) or an HTML/JavaScript player for notebooks::

    frames = [make_frame(k, pose, log_w, mu, Sigma, exists) for ...]
    animate_run(log, frames, out="run.gif")           # writes the file
    html = animate_run(log, frames)                    # in a notebook:
    IPython.display.HTML(html)

The figure is a :class:`matplotlib.figure.Figure` on the Agg canvas, never a
pyplot figure: nothing here changes the global backend or shows a window.
Artists are created once and updated in place every frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from matplotlib import rc_context
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from sim.log import Log
from sim.metrics import particle_mean_cov
from sim.plotting import (
    PALETTE,
    covariance_ellipse,
    observation_segments,
    plot_world,
    robot_outline,
)

__all__ = ["Frame", "make_frame", "animate_run"]


def _ro(a: ArrayLike | None, shape: tuple[int | None, ...], name: str) -> NDArray[np.float64] | None:
    if a is None:
        return None
    arr = np.array(a, dtype=float)
    if arr.size == 0 and len(shape) > 1:
        arr = arr.reshape((0,) + tuple(s for s in shape[1:]))  # type: ignore[arg-type]
    ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"Frame.{name} must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"Frame.{name} holds nan or inf values")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Frame:
    """A snapshot of a filter at one log step, for :func:`animate_run`.

    The arrays are copied and made read-only on construction, so a filter can
    keep updating its own arrays in place after recording a frame.

    Attributes
    ----------
    step : int
        The log step (index into ``log.t``) the snapshot belongs to.
    particles : (M, 3) float, [m, m, rad]
        Particle poses (``M`` may be 0).
    weights : (M,) float or None
        Non-negative linear weights (any scale; drawn as marker areas), or
        ``None`` for equal weights.
    landmark_mu : (N, 2) float, [m]
        The map shown (e.g. of the best particle); ``N`` may change between frames.
    landmark_Sigma : (N, 2, 2) float or None, [m^2]
        Its covariances, drawn as ellipses.
    estimate : (3,) float, [m, m, rad]
        The pose estimate (e.g. the weighted particle mean).
    """

    step: int
    particles: NDArray[np.float64]
    weights: NDArray[np.float64] | None
    landmark_mu: NDArray[np.float64]
    landmark_Sigma: NDArray[np.float64] | None
    estimate: NDArray[np.float64]

    def __post_init__(self) -> None:
        if isinstance(self.step, bool) or not isinstance(self.step, (int, np.integer)) or self.step < 0:
            raise ValueError(f"Frame.step must be a non-negative integer, got {self.step!r}")
        set_ = object.__setattr__
        set_(self, "step", int(self.step))
        particles = _ro(self.particles, (None, 3), "particles")
        M = particles.shape[0]
        set_(self, "particles", particles)
        weights = _ro(self.weights, (M,), "weights")
        if weights is not None and (np.any(weights < 0) or (M and weights.sum() <= 0)):
            raise ValueError("Frame.weights must be non-negative and not all zero (linear weights, not log)")
        set_(self, "weights", weights)
        mu = _ro(self.landmark_mu, (None, 2), "landmark_mu")
        set_(self, "landmark_mu", mu)
        set_(self, "landmark_Sigma", _ro(self.landmark_Sigma, (mu.shape[0], 2, 2), "landmark_Sigma"))
        set_(self, "estimate", _ro(self.estimate, (3,), "estimate"))


def make_frame(
    step: int,
    pose: ArrayLike,
    log_w: ArrayLike | None = None,
    landmark_mu: ArrayLike | None = None,
    landmark_Sigma: ArrayLike | None = None,
    exists: ArrayLike | None = None,
) -> Frame:
    """A :class:`Frame` from a particle set in the kit's array layout.

    The estimate is the weighted mean pose (:func:`sim.metrics.particle_mean_cov`);
    the map shown is that of the particle with the largest weight.

    Parameters
    ----------
    step : int
    pose : (M, 3) array_like, [m, m, rad]
    log_w : (M,) array_like or None
        Unnormalised log weights (``None``: equal weights).
    landmark_mu : (M, N, 2) array_like or None, [m]
        Every particle's landmark means (``None``: no map).
    landmark_Sigma : (M, N, 2, 2) array_like or None, [m^2]
    exists : (M, N) array_like of bool or None
        Which slots hold a landmark (``None``: all of them).
    """
    p = np.asarray(pose, dtype=float)
    mean, _ = particle_mean_cov(p, log_w)
    if log_w is None:
        w = np.full(p.shape[0], 1.0 / max(p.shape[0], 1))
    else:
        lw = np.asarray(log_w, dtype=float)
        w = np.exp(lw - lw.max())
        w /= w.sum()
    best = int(np.argmax(w))
    mu = np.zeros((0, 2))
    Sigma = None
    if landmark_mu is not None:
        mu_all = np.asarray(landmark_mu, dtype=float)
        if mu_all.ndim != 3 or mu_all.shape[0] != p.shape[0] or mu_all.shape[2] != 2:
            raise ValueError(f"landmark_mu must have shape ({p.shape[0]}, N, 2), got {mu_all.shape}")
        keep = np.ones(mu_all.shape[1], dtype=bool) if exists is None else np.asarray(exists, dtype=bool)[best]
        if keep.shape != (mu_all.shape[1],):
            raise ValueError(f"exists must have shape ({p.shape[0]}, {mu_all.shape[1]}), got {np.shape(exists)}")
        mu = mu_all[best, keep]
        if landmark_Sigma is not None:
            S_all = np.asarray(landmark_Sigma, dtype=float)
            if S_all.shape != mu_all.shape + (2,):
                raise ValueError(f"landmark_Sigma must have shape {mu_all.shape + (2,)}, got {S_all.shape}")
            Sigma = S_all[best, keep]
    return Frame(step=step, particles=p, weights=w, landmark_mu=mu, landmark_Sigma=Sigma, estimate=mean)


class _GifWriter(PillowWriter):
    """Pillow GIF writer that quantises each frame with the fast octree method.

    Pillow's default (median cut) quantisation dominates the run time of long
    GIFs; the kit's plots have few colours, so the octree palette is as good.
    """

    def grab_frame(self, **savefig_kwargs: Any) -> None:
        buf = BytesIO()
        self.fig.savefig(buf, **{**savefig_kwargs, "format": "rgba", "dpi": self.dpi})
        im = Image.frombuffer("RGBA", self.frame_size, buf.getbuffer(), "raw", "RGBA", 0, 1)
        self._frames.append(im.convert("RGB").quantize(colors=255, method=Image.Quantize.FASTOCTREE))


class _Pixels(Artist):
    """An RGBA image drawn 1:1 over the whole figure (a cached layer of static artists)."""

    def __init__(self, rgba: NDArray[np.uint8], zorder: float) -> None:
        super().__init__()
        self._rgba = np.ascontiguousarray(rgba)
        self.set_zorder(zorder)

    def draw(self, renderer: Any) -> None:
        if not self.get_visible():
            return
        if (renderer.height, renderer.width) != self._rgba.shape[:2]:
            raise RuntimeError("animation frames must be rendered at the figure's own dpi")
        gc = renderer.new_gc()
        renderer.draw_image(gc, 0, 0, self._rgba[::-1])
        gc.restore()
        self.stale = False


def _cache_background(fig: Figure, ax: Any, animated: Sequence[Artist]) -> None:
    """Render the static part of the figure once and replace it by its pixels.

    Blitting by hand: the world, axes, ticks and title are drawn once into an
    image behind the animated artists, and the legend into a transparent image
    in front of them; the original static artists are then hidden, so each
    frame only draws two images and the animated artists. The axes limits are
    fixed, so the data transform of the animated artists does not change.
    """
    canvas = fig.canvas
    legend = ax.get_legend()
    keep = set(map(id, animated))
    static = [c for c in ax.get_children() if id(c) not in keep and c is not legend]
    static += [c for c in fig.get_children() if c is not ax and c is not fig.patch]
    for a in animated:
        a.set_visible(False)
    if legend is not None:
        legend.set_visible(False)
    canvas.draw()
    background = np.asarray(canvas.buffer_rgba()).copy()
    for a in static:
        a.set_visible(False)  # the axes patch stays as the clip path of the animated artists
    if legend is not None:
        legend.set_visible(True)
        fig.patch.set_visible(False)
        canvas.draw()  # only the legend, on a transparent canvas
        overlay = np.asarray(canvas.buffer_rgba()).copy()
        fig.patch.set_visible(True)
        legend.set_visible(False)
        fig.add_artist(_Pixels(overlay, zorder=10))
    fig.add_artist(_Pixels(background, zorder=-10))
    for a in animated:
        a.set_visible(True)


def _limits(log: Log, frames: Sequence[Frame], margin: float = 0.05) -> tuple[float, float, float, float]:
    """Fixed axis limits covering the world, the truth and everything in the frames."""
    pts = [log.landmark_xy, log.truth[:, :2]]
    walls = np.asarray(log.world.get("walls", []), dtype=float)
    if walls.size:
        pts.append(walls.reshape(-1, 2))
    boxes = np.asarray(log.world.get("boxes", []), dtype=float)
    if boxes.size:
        half = 0.5 * np.hypot(boxes[:, 2], boxes[:, 3])[:, None]
        pts += [boxes[:, :2] - half, boxes[:, :2] + half]
    for f in frames:
        pts += [f.particles[:, :2], f.landmark_mu, f.estimate[None, :2]]
    allp = np.concatenate([p.reshape(-1, 2) for p in pts])
    allp = allp[np.isfinite(allp).all(axis=1)]
    if allp.shape[0] == 0:
        return -1.0, 1.0, -1.0, 1.0
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = margin * max(float((hi - lo).max()), 1.0)
    return lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad


def animate_run(
    log: Log,
    frames: Sequence[Frame],
    *,
    interval_ms: float = 100.0,
    every: int = 1,
    out: str | Path | None = None,
    fmt: Literal["gif", "html"] | None = None,
    figsize: tuple[float, float] = (6.0, 6.0),
    dpi: float = 80.0,
    n_sigma: float = 2.0,
    robot_size: float | None = None,
    rays_from: Literal["estimate", "truth"] = "estimate",
    title: str | None = None,
) -> Path | str:
    """Animate a filter run: truth and estimate so far, particles, map, robot, observations.

    Parameters
    ----------
    log : Log
        The run the frames belong to.
    frames : sequence of Frame
        Snapshots with increasing ``step``; at least one.
    interval_ms : float, [ms]
        Time between displayed frames (the GIF's frame duration).
    every : int
        Show only every ``every``-th frame (the last one is always shown);
        the estimated trajectory still uses all frames.
    out : str, Path or None
        File to write; ``None`` returns the HTML player as a string.
    fmt : {"gif", "html"} or None
        Output format; by default from the suffix of ``out`` (``.gif`` or
        ``.html``/``.htm``), or ``"html"`` without ``out``. ``"gif"`` needs ``out``.
    figsize : (float, float), [in]
    dpi : float
        Resolution of the frames (``figsize * dpi`` pixels).
    n_sigma : float
        Size of the landmark ellipses.
    robot_size : float or None, [m]
        Size of the robot triangles; default 3 % of the view.
    rays_from : {"estimate", "truth"}
        Draw the current observations from the estimated or the true pose.
    title : str or None

    Returns
    -------
    Path or str
        The path written when ``out`` is given, else the HTML string (show it
        with ``IPython.display.HTML``).

    Notes
    -----
    The animation is a :class:`~matplotlib.animation.FuncAnimation` with
    ``blit=True`` whose artists are updated in place (``set_data``,
    ``set_offsets``, ...). When saving, matplotlib redraws the whole figure
    for every frame instead of blitting, so the static layers (world, axes,
    ticks, title; the legend in front) are rendered once and cached as
    pixels: a frame then costs only its animated artists.
    """
    frames = list(frames)
    if not frames:
        raise ValueError("animate_run needs at least one frame")
    for f in frames:
        if not isinstance(f, Frame):
            raise ValueError(f"frames must be Frame instances, got {type(f).__name__}")
        if f.step >= log.n_steps:
            raise ValueError(f"frame step {f.step} is beyond the log's {log.n_steps} steps")
    steps = np.array([f.step for f in frames])
    if np.any(np.diff(steps) < 0):
        raise ValueError("frames must be in order of increasing step")
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    if not interval_ms > 0:
        raise ValueError(f"interval_ms must be positive, got {interval_ms}")
    if rays_from not in ("estimate", "truth"):
        raise ValueError(f"rays_from must be 'estimate' or 'truth', got {rays_from!r}")
    if fmt is None:
        if out is None:
            fmt = "html"
        else:
            suffix = Path(out).suffix.lower()
            if suffix not in (".gif", ".html", ".htm"):
                raise ValueError(f"cannot tell the format from {out!s}; use a .gif or .html name or pass fmt")
            fmt = "gif" if suffix == ".gif" else "html"
    if fmt not in ("gif", "html"):
        raise ValueError(f"fmt must be 'gif' or 'html', got {fmt!r}")
    if fmt == "gif" and out is None:
        raise ValueError("fmt='gif' needs a file name `out` (use fmt='html' for a string)")

    shown = list(range(0, len(frames), int(every)))
    if shown[-1] != len(frames) - 1:
        shown.append(len(frames) - 1)
    est_xy = np.stack([f.estimate[:2] for f in frames])
    truth = log.truth
    position_only = not np.isfinite(truth[:, 2]).any()

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)  # the Agg canvas, explicitly: no GUI backend, no pyplot
    ax = fig.add_subplot()
    x0, x1, y0, y1 = _limits(log, frames)
    if robot_size is None:
        robot_size = 0.03 * max(x1 - x0, y1 - y0)

    plot_world(ax, log)  # static background
    if position_only:
        (truth_line,) = ax.plot([], [], linestyle="none", marker=".", markersize=3, color=PALETTE.truth, label="truth")
    else:
        (truth_line,) = ax.plot([], [], color=PALETTE.truth, linewidth=1.2, label="truth")
    (est_line,) = ax.plot([], [], color=PALETTE.estimate, linewidth=1.5, label="estimate")
    parts = ax.scatter(np.zeros(0), np.zeros(0), s=8, color=PALETTE.particles, linewidths=0, zorder=3, label="particles")
    lm = ax.scatter(np.zeros(0), np.zeros(0), marker="+", s=40, linewidths=1.2, color=PALETTE.landmarks, zorder=4,
                    label="landmarks (estimate)")
    ell = EllipseCollection([], [], [], units="xy", offsets=np.zeros((0, 2)), offset_transform=ax.transData,
                            facecolors="none", edgecolors=PALETTE.landmarks, linewidths=1.0, zorder=4)
    ax.add_collection(ell, autolim=False)
    rays = LineCollection([], colors=PALETTE.observations, linewidths=0.8, alpha=0.8, zorder=3)
    ax.add_collection(rays, autolim=False)
    robot_true = ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, facecolor="none", edgecolor=PALETTE.truth,
                                      linewidth=1.5, zorder=5, visible=False))
    robot_est = ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, facecolor="none", edgecolor=PALETTE.estimate,
                                     linewidth=1.5, zorder=5))
    text = ax.text(0.02, 0.02, "", transform=ax.transAxes, va="bottom", ha="left", fontsize="x-small", zorder=6,
                   bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    # Proxy handles: legend entries of the (still empty) animated artists would be blank.
    handles = [
        Line2D([], [], color=PALETTE.truth, linewidth=1.2, label="truth"),
        Line2D([], [], color=PALETTE.estimate, linewidth=1.5, label="estimate"),
        Line2D([], [], color=PALETTE.particles, linestyle="none", marker="o", markersize=3, label="particles"),
        Line2D([], [], color=PALETTE.landmarks, linestyle="none", marker="+", markersize=7, label="landmarks (estimate)"),
    ]
    if log.landmark_xy.shape[0]:
        handles.append(Line2D([], [], color=PALETTE.true_landmarks, linestyle="none", marker="o", markersize=4,
                              label="landmarks (true)"))
    ax.legend(handles=handles, loc="upper right", fontsize="x-small", framealpha=0.8)
    if title is not None:
        ax.set_title(title)
    # Fixed margins, no layout engine: a layout engine would re-lay out every saved frame.
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.08, top=0.93 if title is not None else 0.97)
    animated: tuple[Artist, ...] = (truth_line, est_line, parts, lm, ell, rays, robot_true, robot_est, text)
    _cache_background(fig, ax, animated)

    def init() -> tuple[Artist, ...]:
        return animated

    def update(i: int) -> tuple[Artist, ...]:
        k = shown[i]
        f = frames[k]
        truth_line.set_data(truth[: f.step + 1, 0], truth[: f.step + 1, 1])
        est_line.set_data(est_xy[: k + 1, 0], est_xy[: k + 1, 1])
        parts.set_offsets(f.particles[:, :2])
        M = f.particles.shape[0]
        if f.weights is not None and M:
            w = f.weights / f.weights.sum()
            parts.set_sizes(np.clip(8.0 * M * w, 1.6, 160.0))
        else:
            parts.set_sizes([8.0])
        lm.set_offsets(f.landmark_mu)
        ell.set_offsets(f.landmark_mu)
        if f.landmark_Sigma is not None and f.landmark_mu.shape[0]:
            wd, ht, ang = covariance_ellipse(f.landmark_mu, f.landmark_Sigma, n_sigma)
        else:
            wd = ht = ang = np.zeros(0)
            ell.set_offsets(np.zeros((0, 2)))
        ell.set_widths(wd)
        ell.set_heights(ht)
        ell.set_angles(ang)
        true_pose = truth[f.step]
        has_true_pose = bool(np.isfinite(true_pose).all())
        robot_true.set_visible(has_true_pose)
        if has_true_pose:
            robot_true.set_xy(robot_outline(true_pose, robot_size))
        robot_est.set_xy(robot_outline(f.estimate, robot_size))
        z, _ = log.observations(f.step)
        origin = true_pose if (rays_from == "truth" and has_true_pose) else f.estimate
        rays.set_segments(observation_segments(origin, z))
        text.set_text(f"step {f.step}   t = {log.t[f.step]:.1f} s   N = {f.landmark_mu.shape[0]}")
        return animated

    anim = FuncAnimation(fig, update, frames=len(shown), init_func=init, interval=interval_ms, blit=True, repeat=False)
    # The cached layers are pixels of the whole figure at its dpi: save every frame
    # like that, whatever the user's rcParams say about savefig dpi and cropping.
    with rc_context({"savefig.dpi": fig.dpi, "savefig.bbox": "standard"}):
        if fmt == "gif":
            path = Path(out)  # type: ignore[arg-type]
            path.parent.mkdir(parents=True, exist_ok=True)
            anim.save(path, writer=_GifWriter(fps=1000.0 / interval_ms), dpi=fig.dpi)
            return path
        html = anim.to_jshtml(fps=1000.0 / interval_ms, default_mode="once")
    if out is not None:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(html, encoding="utf-8")
        return path
    return html
