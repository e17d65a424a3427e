"""Animating a filter run: particles, map and trajectory step by step.

A filter (the student's or the reference) records a :class:`Frame` at the
steps to show; :func:`animate_run` turns the log and the frames into a GIF
(Pillow, no ffmpeg needed) or a self-contained HTML player for notebooks::

    frames = [make_frame(k, pose, log_w, mu, Sigma, exists) for ...]
    animate_run(log, frames, out="run.gif")           # writes the file
    html = animate_run(log, frames)                    # in a notebook:
    IPython.display.HTML(html)

Each frame has three panels: the whole map (truth and estimate so far, the
estimated landmarks, a box marking the close-up), a close-up that follows the
robot, where the particle cloud and the landmark ellipses are large enough to
see, and the effective sample size over time with the resampling steps. The
legend sits below the panels, outside the data.

The figure is a :class:`matplotlib.figure.Figure` on the Agg canvas, never a
pyplot figure: nothing here changes the global backend or shows a window.
Artists are created once and updated in place every frame. The HTML player
is the kit's own (inline script, unicode button labels): it loads nothing
from the network, so an exported notebook plays offline.
"""

from __future__ import annotations

import base64
import hashlib
import html as html_lib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib import rc_context
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon, Rectangle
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

__all__ = ["Frame", "make_frame", "animate_run", "player_html"]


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


#: Text size of the animation [pt]: 10 px at the default 80 dpi.
FONT_SIZE = 9.0
#: Fixed margins of the layout [in]: left (tick labels and y label), right, gap between the columns,
#: x label and tick labels, top (titles), one legend row.
_LEFT, _RIGHT, _GAP, _XLABEL, _TOP, _LEGEND_ROW = 0.6, 0.15, 0.6, 0.45, 0.35, 0.28
#: Height of the map panel when the figure size is chosen here [in].
_MAP_HEIGHT = 4.2
_LEGEND_STYLE = {"handlelength": 1.6, "columnspacing": 1.2}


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


def _cache_background(fig: Figure, animated: Sequence[Artist], live: Sequence[Axes]) -> None:
    """Render the static part of the figure once and replace it by its pixels.

    Blitting by hand: the axes with fixed limits (their world, ticks, labels,
    titles) and the figure's legend are drawn once into an image behind the
    animated artists and then hidden, so each frame draws one image, the
    animated artists and the ``live`` axes (the close-up, whose limits move
    with the robot and are redrawn whole).
    """
    keep = set(map(id, animated)) | set(map(id, live))
    static: list[Artist] = []
    for ax in fig.axes:
        if id(ax) not in keep:
            static += [c for c in ax.get_children() if id(c) not in keep]
    static += [c for c in fig.get_children() if id(c) not in keep and c is not fig.patch and c not in fig.axes]
    hidden = [*animated, *live]
    for a in hidden:
        a.set_visible(False)
    fig.canvas.draw()
    background = np.asarray(fig.canvas.buffer_rgba()).copy()
    for a in static:
        a.set_visible(False)  # a hidden axes patch still clips the animated artists
    for a in hidden:
        a.set_visible(True)
    fig.add_artist(_Pixels(background, zorder=-10))


def _limits(log: Log, frames: Sequence[Frame], margin: float = 0.03) -> tuple[float, float, float, float]:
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


def _fit_box(limits: tuple[float, float, float, float], box_w: float, box_h: float) -> tuple[float, float, float, float]:
    """Widen the shorter side of ``limits`` (centred) so that, at equal aspect, they fill a ``box_w x box_h`` box."""
    x0, x1, y0, y1 = limits
    w, h = x1 - x0, y1 - y0
    if w / h < box_w / box_h:
        grow = 0.5 * (h * box_w / box_h - w)
        return x0 - grow, x1 + grow, y0, y1
    grow = 0.5 * (w * box_h / box_w - h)
    return x0, x1, y0 - grow, y1 + grow


def _frame_n_eff(frames: Sequence[Frame]) -> NDArray[np.float64]:
    """The effective sample size ``1 / sum(w^2)`` of each frame's normalised weights (``M`` for equal weights)."""
    out = np.empty(len(frames))
    for i, f in enumerate(frames):
        M = f.particles.shape[0]
        if f.weights is None or not M:
            out[i] = M
        else:
            w = f.weights / f.weights.sum()
            out[i] = 1.0 / float(np.sum(w * w))
    return out


def _series(name: str, a: ArrayLike | None, T: int, dtype: type) -> NDArray[Any] | None:
    if a is None:
        return None
    arr = np.asarray(a, dtype=dtype)
    if arr.shape != (T,):
        raise ValueError(f"{name} must have one value per log step, shape ({T},), got {arr.shape}")
    if dtype is float and not np.isfinite(arr).all():
        raise ValueError(f"{name} holds nan or inf values")
    return arr


_ICONS = {  # 16 x 16 inline SVG paths of the player's buttons
    "first": "M2 2h2v12H2zM14 2v12L5 8z",
    "prev": "M3 2h2v12H3zM14 2v12L6 8z",
    "play": "M4 2v12l10-6z",
    "pause": "M3 2h4v12H3zM9 2h4v12H9z",
    "next": "M11 2h2v12h-2zM2 2v12l8-6z",
    "last": "M12 2h2v12h-2zM2 2v12l9-6z",
}


def _icon(name: str) -> str:
    return f'<svg viewBox="0 0 16 16" width="14" height="14" aria-hidden="true"><path d="{_ICONS[name]}" fill="currentColor"/></svg>'


def player_html(frames_png: Sequence[bytes], interval_ms: float, size: tuple[int, int]) -> str:
    """A self-contained HTML/JavaScript player of PNG frames (no network, no external script or font).

    Buttons (first, previous, play/pause, next, last, drawn as inline SVG) and
    a slider; the frames are inline ``data:`` URIs, each stored once. The
    element's id is derived from the frames, so two players on one page do
    not collide and the same frames give the same page. When its script has
    run, the player's root element carries ``data-ready="1"``.

    Parameters
    ----------
    frames_png : sequence of bytes
        The frames as PNG files; at least one.
    interval_ms : float, [ms]
        Time between frames while playing.
    size : (int, int), [px]
        Width and height of the frames.
    """
    if not frames_png:
        raise ValueError("player_html needs at least one frame")
    digest = hashlib.sha256()
    for png in frames_png:
        digest.update(png)
    uid = "fs-anim-" + digest.hexdigest()[:12]
    uris = ["data:image/png;base64," + base64.b64encode(png).decode("ascii") for png in frames_png]
    width, height = size
    buttons = "".join(
        f'<button type="button" data-act="{act}" title="{html_lib.escape(tip)}" style="padding:2px 6px;margin:0 1px;'
        f'line-height:0;cursor:pointer">{_icon(act)}</button>'
        for act, tip in (("first", "first frame"), ("prev", "previous frame"), ("play", "play / pause"),
                         ("next", "next frame"), ("last", "last frame"))
    )
    rest = ",".join(f'"{u}"' for u in uris[1:])
    return f"""<div id="{uid}" class="fs-anim" style="display:inline-block;max-width:100%">
<img src="{uris[0]}" width="{width}" height="{height}" alt="animation frame" style="max-width:100%;height:auto;display:block">
<div style="display:flex;align-items:center;gap:6px;margin-top:4px;font:13px sans-serif">{buttons}
<input type="range" min="0" max="{len(uris) - 1}" value="0" step="1" aria-label="frame" style="flex:1">
<span class="fs-anim-label">1 / {len(uris)}</span></div>
<script>
(function () {{
  var root = document.getElementById("{uid}");
  if (!root || root.getAttribute("data-ready")) return;
  var img = root.querySelector("img"), slider = root.querySelector("input"), label = root.querySelector(".fs-anim-label");
  var play = root.querySelector('[data-act="play"]');
  var frames = [img.src].concat([{rest}]), i = 0, timer = null;
  var icons = {{play: '{_icon("play")}', pause: '{_icon("pause")}'}};
  function show(k) {{
    i = Math.max(0, Math.min(frames.length - 1, k));
    img.src = frames[i]; slider.value = i; label.textContent = (i + 1) + " / " + frames.length;
  }}
  function stop() {{ if (timer !== null) {{ clearInterval(timer); timer = null; }} play.innerHTML = icons.play; }}
  function start() {{
    if (i >= frames.length - 1) show(0);
    play.innerHTML = icons.pause;
    timer = setInterval(function () {{ if (i >= frames.length - 1) {{ stop(); }} else {{ show(i + 1); }} }}, {float(interval_ms):g});
  }}
  var acts = {{first: function () {{ stop(); show(0); }}, prev: function () {{ stop(); show(i - 1); }},
              next: function () {{ stop(); show(i + 1); }}, last: function () {{ stop(); show(frames.length - 1); }},
              play: function () {{ if (timer === null) start(); else stop(); }}}};
  root.querySelectorAll("button").forEach(function (b) {{ b.addEventListener("click", acts[b.getAttribute("data-act")]); }});
  slider.addEventListener("input", function () {{ stop(); show(parseInt(slider.value, 10)); }});
  root.setAttribute("data-ready", "1");
}})();
</script></div>"""


def animate_run(
    log: Log,
    frames: Sequence[Frame],
    *,
    interval_ms: float = 100.0,
    every: int = 1,
    out: str | Path | None = None,
    fmt: Literal["gif", "html"] | None = None,
    figsize: tuple[float, float] | None = None,
    dpi: float = 80.0,
    n_sigma: float = 2.0,
    robot_size: float | None = None,
    rays_from: Literal["estimate", "truth"] = "estimate",
    title: str | None = None,
    local_radius: float | None = None,
    n_eff: ArrayLike | None = None,
    resampled: ArrayLike | None = None,
) -> Path | str:
    """Animate a filter run: the map, a close-up of the robot and the effective sample size.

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
    figsize : (float, float) or None, [in]
        Default: the map panel is 4.2 in high and as wide as the world's
        aspect needs, beside a close-up column.
    dpi : float
        Resolution of the frames (``figsize * dpi`` pixels).
    n_sigma : float
        Size of the landmark ellipses.
    robot_size : float or None, [m]
        Size of the robot triangles on the map; default 3 % of the view.
    rays_from : {"estimate", "truth"}
        Draw the current observations from the estimated or the true pose.
    title : str or None
        Title of the map panel.
    local_radius : float or None, [m]
        Half width of the close-up around the estimated pose; default ten
        times the median spread of the particle clouds, at least 1.5 m and at
        most a quarter of the map.
    n_eff : (T,) array_like or None
        Effective sample size at every log step (e.g. ``FastSLAMResult.n_eff``);
        default: computed from the frames' weights at the frames' steps.
    resampled : (T,) array_like of bool or None
        The steps that resampled, marked on the time panel.

    Returns
    -------
    Path or str
        The path written when ``out`` is given, else the HTML string (show it
        with ``IPython.display.HTML``; see :func:`player_html`).

    Notes
    -----
    Artists are updated in place (``set_data``, ``set_offsets``, ...) and the
    static layers (the map's world, axes, ticks, titles, the legend) are
    rendered once and cached as pixels, so a frame costs only its animated
    artists and the close-up, whose limits move.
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
    if local_radius is not None and not (np.isfinite(local_radius) and local_radius > 0):
        raise ValueError(f"local_radius must be a positive length [m], got {local_radius}")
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
    T = log.n_steps
    n_eff_steps = _series("n_eff", n_eff, T, float)
    resampled_steps = _series("resampled", resampled, T, bool)

    with rc_context({"font.size": FONT_SIZE, "savefig.dpi": dpi, "savefig.bbox": "standard"}):
        fig, draw, n_shown = _build(log, frames, every=int(every), figsize=figsize, dpi=dpi, n_sigma=n_sigma,
                           robot_size=robot_size, rays_from=rays_from, title=title, local_radius=local_radius,
                           n_eff=n_eff_steps, resampled=resampled_steps)
        images: list[Image.Image] = []
        for i in range(n_shown):
            draw(i)
            fig.canvas.draw()
            rgba = np.asarray(fig.canvas.buffer_rgba())
            im = Image.fromarray(rgba[..., :3].copy(), "RGB")
            if not images:
                # The kit's plots have few colours, all of them in the legend of the first frame: its fast
                # octree palette serves every frame, so unchanged pixels keep their index from frame to frame
                # (the GIF stores only what changed) and the later frames are only mapped, not quantised.
                images.append(im.quantize(colors=255, method=Image.Quantize.FASTOCTREE))
            else:
                images.append(im.quantize(palette=images[0], dither=Image.Dither.NONE))
    path = None if out is None else Path(out)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "gif":
        images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=int(round(interval_ms)),
                       loop=0)
        return path  # type: ignore[return-value]
    pngs = []
    for im in images:
        buf = BytesIO()
        im.save(buf, format="PNG")
        pngs.append(buf.getvalue())
    page = player_html(pngs, interval_ms, images[0].size)
    if path is not None:
        path.write_text(page, encoding="utf-8")
        return path
    return page


def _build(
    log: Log,
    frames: list[Frame],
    *,
    every: int,
    figsize: tuple[float, float] | None,
    dpi: float,
    n_sigma: float,
    robot_size: float | None,
    rays_from: str,
    title: str | None,
    local_radius: float | None,
    n_eff: NDArray[np.float64] | None,
    resampled: NDArray[np.bool_] | None,
) -> tuple[Figure, Callable[[int], None], int]:
    """The figure of :func:`animate_run` with its static layer cached, the function that sets it to the
    ``i``-th shown frame, and the number of frames shown."""
    shown = list(range(0, len(frames), every))
    if shown[-1] != len(frames) - 1:
        shown.append(len(frames) - 1)
    est_xy = np.stack([f.estimate[:2] for f in frames])
    truth = log.truth
    position_only = not np.isfinite(truth[:, 2]).any()
    t = log.t - log.t[0]
    frame_steps = np.array([f.step for f in frames])

    # ---- layout, in inches: the map on the left; on the right the two close-ups over the time panel
    limits = _limits(log, frames)
    aspect = (limits[1] - limits[0]) / (limits[3] - limits[2])
    handles = _legend_handles(log, position_only, n_sigma, resampled is not None)
    if figsize is None:
        map_h = _MAP_HEIGHT
        map_w = float(np.clip(map_h * aspect, 2.5, 7.5))
        col_w = 0.95 * map_h
        W = _LEFT + map_w + _GAP + col_w + _RIGHT
    else:
        W = float(figsize[0])
    ncol = _legend_columns(handles, W - 0.2, dpi)
    legend_h = _LEGEND_ROW * -(-len(handles) // ncol) + 0.1
    if figsize is None:
        H = legend_h + _XLABEL + map_h + _TOP
    else:
        H = float(figsize[1])
        map_h = H - legend_h - _XLABEL - _TOP
        col_w = min(0.95 * map_h, 0.4 * W)
        map_w = W - _LEFT - _GAP - col_w - _RIGHT
    side = 0.5 * (col_w - 0.15)  # the two square close-ups
    neff_h = map_h - side - _TOP
    if min(map_w, map_h, side, neff_h) < 0.2:
        raise ValueError(f"figsize {W:g} x {H:g} in is too small for the map, the close-ups and the time panel")
    bottom = legend_h + _XLABEL
    x0, x1, y0, y1 = _fit_box(limits, map_w, map_h)
    extent = max(x1 - x0, y1 - y0)
    if robot_size is None:
        robot_size = 0.03 * extent
    if local_radius is None:
        local_radius = float(np.clip(0.06 * extent, 1.5, 5.0))
    local_robot = min(robot_size, 0.4 * local_radius)
    # The particle close-up: wide enough for nearly every cloud (and the true pose beside it).
    offsets = [np.quantile(np.abs(f.particles[:, :2] - f.estimate[:2]).max(axis=1), 0.9) if f.particles.shape[0] else 0.0
               for f in frames]
    cloud_radius = max(1.5 * float(np.quantile(offsets, 0.9)), 0.02)
    left_col = W - _RIGHT - col_w

    fig = Figure(figsize=(W, H), dpi=dpi)
    FigureCanvasAgg(fig)  # the Agg canvas, explicitly: no GUI backend, no pyplot
    ax = fig.add_axes((_LEFT / W, bottom / H, map_w / W, map_h / H))
    loc = fig.add_axes((left_col / W, (bottom + map_h - side) / H, side / W, side / H))
    cax = fig.add_axes(((W - _RIGHT - side) / W, (bottom + map_h - side) / H, side / W, side / H))
    tax = fig.add_axes((left_col / W, bottom / H, col_w / W, neff_h / H))

    def paths(a: Axes, lw: float) -> tuple[Line2D, Line2D]:
        if position_only:
            (tl,) = a.plot([], [], linestyle="none", marker=".", markersize=3, color=PALETTE.truth)
        else:
            (tl,) = a.plot([], [], color=PALETTE.truth, linewidth=lw)
        (el,) = a.plot([], [], color=PALETTE.estimate, linewidth=lw + 0.3)
        return tl, el

    def landmarks(a: Axes) -> tuple[Any, EllipseCollection]:
        marks = a.scatter(np.zeros(0), np.zeros(0), marker="+", s=40, linewidths=1.2, color=PALETTE.landmarks, zorder=4)
        ell = EllipseCollection([], [], [], units="xy", offsets=np.zeros((0, 2)), offset_transform=a.transData,
                                facecolors="none", edgecolors=PALETTE.landmarks, linewidths=1.0, zorder=4)
        a.add_collection(ell, autolim=False)
        return marks, ell

    def robots(a: Axes) -> tuple[Polygon, Polygon]:
        rt = a.add_patch(Polygon(np.zeros((3, 2)), closed=True, facecolor="none", edgecolor=PALETTE.truth,
                                 linewidth=1.5, zorder=5, visible=False))
        re = a.add_patch(Polygon(np.zeros((3, 2)), closed=True, facecolor="none", edgecolor=PALETTE.estimate,
                                 linewidth=1.5, zorder=5))
        return rt, re

    def rays_of(a: Axes, lw: float) -> LineCollection:
        rc = LineCollection([], colors=PALETTE.observations, linewidths=lw, alpha=0.8, zorder=3)
        a.add_collection(rc, autolim=False)
        return rc

    def close_up(a: Axes, what: str) -> None:
        a.set_xlabel("")
        a.set_ylabel("")
        a.set_xticks([])
        a.set_yticks([])
        a.set_aspect("equal", adjustable="box")
        # A figure text, not the axes' title: it is cached with the static layer instead of drawn every frame.
        box = a.get_position(original=True)  # the square it was given (its limits change every frame)
        fig.text(0.5 * (box.x0 + box.x1), box.y1 + 0.06 / H, what, ha="center", va="bottom", fontsize="large")

    # ---- the map: static world; animated paths, map, robot, rays and the close-up's box
    plot_world(ax, log)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    if title is not None:
        ax.set_title(title, loc="left")
    truth_line, est_line = paths(ax, 1.2)
    lm, ell = landmarks(ax)
    rays = rays_of(ax, 0.8)
    robot_true, robot_est = robots(ax)
    box = ax.add_patch(Rectangle((0, 0), 2 * local_radius, 2 * local_radius, facecolor="none", edgecolor="0.35",
                                 linewidth=0.8, linestyle="--", zorder=6))

    # ---- the close-ups: redrawn whole every frame (their limits follow the robot)
    plot_world(loc, log)
    close_up(loc, f"around the robot, {_length(2 * local_radius)} wide")
    l_truth, l_est = paths(loc, 1.0)
    l_lm, l_ell = landmarks(loc)
    l_rays = rays_of(loc, 1.0)
    l_robot_true, l_robot_est = robots(loc)
    close_up(cax, f"particles, {_length(2 * cloud_radius)} wide")
    parts = cax.scatter(np.zeros(0), np.zeros(0), s=10, color=PALETTE.particles, edgecolors="none", zorder=3, alpha=0.8)
    (c_est,) = cax.plot([], [], linestyle="none", marker="+", markersize=12, markeredgewidth=2.0, color=PALETTE.estimate, zorder=5)
    (c_true,) = cax.plot([], [], linestyle="none", marker="x", markersize=9, markeredgewidth=2.0, color=PALETTE.truth, zorder=5)

    # ---- the time panel: the last seconds of N_eff, scrolling (resampling resets it to M: a saw tooth)
    f_neff = _frame_n_eff(frames)
    M_max = max(1, max(f.particles.shape[0] for f in frames))
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 1.0
    window = max(120 * dt, 1e-9)
    tax.set_xlim(-window, 0.0)
    tax.set_ylim(0.0, 1.1 * M_max)
    tax.set_xlabel("time before now [s]")
    tax.set_ylabel("N_eff")
    tax.set_title("effective sample size")
    (neff_line,) = tax.plot([], [], color=PALETTE.estimate, linewidth=1.0)
    (res_marks,) = tax.plot([], [], linestyle="none", marker="v", markersize=4, color=PALETTE.landmarks)
    res_steps = np.flatnonzero(resampled) if resampled is not None else np.zeros(0, dtype=int)
    status = fig.text((_LEFT + map_w) / W, (bottom + map_h + 0.08) / H, "", ha="right", va="bottom")

    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=ncol, frameon=False, **_LEGEND_STYLE)
    animated: tuple[Artist, ...] = (truth_line, est_line, lm, ell, rays, robot_true, robot_est, box, status,
                                    neff_line, res_marks)
    _cache_background(fig, animated, (loc, cax))

    def update(i: int) -> None:
        k = shown[i]
        f = frames[k]
        c = f.estimate[:2]
        true_pose = truth[f.step]
        has_true_pose = bool(np.isfinite(true_pose).all())
        z, _ = log.observations(f.step)
        origin = true_pose if (rays_from == "truth" and has_true_pose) else f.estimate
        segments = observation_segments(origin, z)
        if f.landmark_Sigma is not None and f.landmark_mu.shape[0]:
            wd, ht, ang = covariance_ellipse(f.landmark_mu, f.landmark_Sigma, n_sigma)
            centres = f.landmark_mu
        else:
            wd = ht = ang = np.zeros(0)
            centres = np.zeros((0, 2))
        for tl, el, marks, e, rc, rt, re, size in ((truth_line, est_line, lm, ell, rays, robot_true, robot_est, robot_size),
                                                   (l_truth, l_est, l_lm, l_ell, l_rays, l_robot_true, l_robot_est, local_robot)):
            tl.set_data(truth[: f.step + 1, 0], truth[: f.step + 1, 1])
            el.set_data(est_xy[: k + 1, 0], est_xy[: k + 1, 1])
            marks.set_offsets(f.landmark_mu)
            e.set_offsets(centres)
            e.set_widths(wd)
            e.set_heights(ht)
            e.set_angles(ang)
            rc.set_segments(segments)
            rt.set_visible(has_true_pose)
            if has_true_pose:
                rt.set_xy(robot_outline(true_pose, size))
            re.set_xy(robot_outline(f.estimate, size))
        box.set_xy((c[0] - local_radius, c[1] - local_radius))
        loc.set_xlim(c[0] - local_radius, c[0] + local_radius)
        loc.set_ylim(c[1] - local_radius, c[1] + local_radius)
        cax.set_xlim(c[0] - cloud_radius, c[0] + cloud_radius)
        cax.set_ylim(c[1] - cloud_radius, c[1] + cloud_radius)
        parts.set_offsets(f.particles[:, :2])
        M = f.particles.shape[0]
        if f.weights is not None and M:
            w = f.weights / f.weights.sum()
            parts.set_sizes(np.clip(10.0 * M * w, 3.0, 120.0))
        else:
            parts.set_sizes([10.0])
        c_est.set_data([c[0]], [c[1]])
        c_true.set_data([true_pose[0]] if has_true_pose else [], [true_pose[1]] if has_true_pose else [])
        now = t[f.step]
        if n_eff is not None:
            lo = int(np.searchsorted(t, now - window))
            neff_line.set_data(t[lo: f.step + 1] - now, n_eff[lo: f.step + 1])
            done = res_steps[(res_steps >= lo) & (res_steps <= f.step)]
            res_marks.set_data(t[done] - now, n_eff[done])
            value = n_eff[f.step]
        else:
            neff_line.set_data(t[frame_steps[: k + 1]] - now, f_neff[: k + 1])
            value = f_neff[k]
            done = res_steps[res_steps <= f.step]
            res_marks.set_data(t[done] - now, np.full(done.shape, 0.05 * M_max))
        status.set_text(f"step {f.step}   t = {now:.1f} s   {f.landmark_mu.shape[0]} landmarks   "
                        f"N_eff = {value:.0f} of {M}")

    return fig, update, len(shown)


def _legend_columns(handles: Sequence[Artist], width: float, dpi: float) -> int:
    """The most columns of the figure legend of ``handles`` that fit in ``width`` [in], measured by drawing it."""
    probe = Figure(figsize=(max(width, 1.0), 1.0), dpi=dpi)
    renderer = FigureCanvasAgg(probe).get_renderer()
    for ncol in range(len(handles), 1, -1):
        legend = probe.legend(handles=handles, ncol=ncol, frameon=False, **_LEGEND_STYLE)
        fits = legend.get_window_extent(renderer).width <= width * dpi
        legend.remove()
        if fits:
            return ncol
    return 1


def _length(metres: float) -> str:
    """A length for a panel title: centimetres below one metre."""
    return f"{100 * metres:.2g} cm" if metres < 1.0 else f"{metres:.2g} m"


def _legend_handles(log: Log, position_only: bool, n_sigma: float, resampled: bool) -> list[Artist]:
    """Proxy artists of the figure legend (the animated artists are still empty when it is drawn)."""
    handles: list[Artist] = [
        Line2D([], [], color=PALETTE.truth, linewidth=1.2, label="truth",
               **({"linestyle": "none", "marker": "."} if position_only else {})),
        Line2D([], [], color=PALETTE.estimate, linewidth=1.5, label="estimate"),
        Line2D([], [], color=PALETTE.particles, linestyle="none", marker="o", markersize=4, label="particles"),
        Line2D([], [], color=PALETTE.estimate, linestyle="none", marker="+", markersize=8, markeredgewidth=2.0,
               label="pose estimate"),
        Line2D([], [], color=PALETTE.truth, linestyle="none", marker="x", markersize=6, markeredgewidth=2.0,
               label="true pose"),
        Line2D([], [], color=PALETTE.landmarks, linestyle="none", marker="+", markersize=7, label="landmarks (estimate)"),
        Patch(facecolor="none", edgecolor=PALETTE.landmarks, label=f"{n_sigma:g}-sigma ellipses"),
    ]
    if log.landmark_xy.shape[0]:
        handles.append(Line2D([], [], color=PALETTE.true_landmarks, linestyle="none", marker="o", markersize=4,
                              label="landmarks (true)"))
    handles.append(Line2D([], [], color=PALETTE.observations, linewidth=1.0, label="observations"))
    if resampled:
        handles.append(Line2D([], [], color=PALETTE.landmarks, linestyle="none", marker="v", markersize=4, label="resampling"))
    return handles
