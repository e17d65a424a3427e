"""Pictures of data association against the true landmark ids (lesson 3).

The labelling is the one of :func:`sim.metrics.association_metrics`: every
map slot a particle used is labelled with the true landmark that most of its
observations came from; the slot with the most observations of a landmark is
that landmark's *primary* slot. An observation of a real landmark is then

- ``CORRECT``: given to the primary slot of its landmark,
- ``FALSE_NEW``: given to another slot of its own landmark (a duplicate: a new
  landmark where the existing one should have been used),
- ``WRONG``: given to a slot of another landmark (or of clutter);

and a clutter observation (true id -1) is ``CLUTTER_NEW`` when it went to a
slot of clutter (the right decision: clutter is not a known landmark), or
``CLUTTER_ABSORBED`` when it was merged into a real landmark.

Functions take an ``ax`` and return the artists they drew; each one's
docstring says what its figure must show, and ``tests/test_figures.py``
checks that on the drawn artists. :func:`crop_limits` is the crop of a
close-up that cuts no landmark circle (lessons 2 to 4 use it, with
:func:`landmark_radii`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from numpy.typing import ArrayLike, NDArray

from sim.geometry import point_from_range_bearing
from sim.log import Log
from sim.plotting import legend_outside, plot_estimate, plot_landmarks, plot_trajectory, plot_world

__all__ = [
    "CORRECT",
    "FALSE_NEW",
    "WRONG",
    "CLUTTER_NEW",
    "CLUTTER_ABSORBED",
    "LABELS",
    "COLORS",
    "association_labels",
    "plot_association_map",
    "plot_association_history",
    "plot_confusion",
    "crop_limits",
    "landmark_radii",
    "plot_scan_overview",
    "plot_association_regions",
    "plot_new_landmark_regions",
    "plot_existence_history",
    "plot_association_run",
    "plot_association_panels",
]

CORRECT, FALSE_NEW, WRONG, CLUTTER_NEW, CLUTTER_ABSORBED = 0, 1, 2, 3, 4
LABELS = ("correct", "new landmark (duplicate)", "wrong landmark", "clutter kept apart", "clutter merged into a landmark")
#: Colour-blind safe (Okabe-Ito): green, orange, vermillion, grey, purple.
COLORS = ("#009E73", "#E69F00", "#D55E00", "#BBBBBB", "#CC79A7")
#: The two landmarks of the region pictures: blue, orange.
_PAIR = ("#56B4E9", "#E69F00")


def association_labels(true_id: ArrayLike, slot: ArrayLike) -> NDArray[np.int64]:
    """The label (``CORRECT`` ... ``CLUTTER_ABSORBED``) of every observation.

    Parameters
    ----------
    true_id : (K,) int, the true landmark id of every observation, -1 for clutter
    slot : (K,) int, the map slot a particle gave it (any integers; negative: none)

    Returns
    -------
    (K,) int ndarray
    """
    tid = np.asarray(true_id, dtype=np.int64).reshape(-1)
    sl = np.asarray(slot, dtype=np.int64).reshape(-1)
    if tid.shape != sl.shape:
        raise ValueError(f"true_id and slot must have the same length, got {tid.shape} and {sl.shape}")
    used = sl >= 0
    label: dict[int, int] = {}
    primary: dict[int, tuple[int, int]] = {}
    if used.any():
        pairs, counts = np.unique(np.stack([sl[used], tid[used]], axis=1), axis=0, return_counts=True)
        best: dict[int, int] = {}
        for (s, t), c in zip(pairs.tolist(), counts.tolist()):
            if c > best.get(s, -1):
                label[s], best[s] = t, c
        for (s, t), c in zip(pairs.tolist(), counts.tolist()):
            if t >= 0 and label[s] == t and c > primary.get(t, (-1, -1))[1]:
                primary[t] = (s, c)
    lab = np.array([label.get(s, -2) for s in sl.tolist()], dtype=np.int64)
    prim = np.array([primary.get(t, (-9, 0))[0] for t in tid.tolist()], dtype=np.int64)
    real = tid >= 0
    out = np.full(tid.shape, WRONG, dtype=np.int64)
    out[real & used & (sl == prim)] = CORRECT
    out[real & used & (lab == tid) & (sl != prim)] = FALSE_NEW
    out[~real] = np.where(lab[~real] >= 0, CLUTTER_ABSORBED, CLUTTER_NEW)
    return out


def plot_association_map(ax: Axes, log: Log, slot: ArrayLike, *, s: float = 6.0, clutter: bool = True) -> list[Artist]:
    """Every observation where it was made (seen from the true pose), coloured by its label.

    Parameters
    ----------
    ax : Axes
    log : Log, with ground truth and true ids
    slot : (K,) int, one particle's slot for every observation of the log
    s : float, marker size
    clutter : bool, also draw the clutter observations
    """
    labels = association_labels(log.obs_id, slot)
    xy = point_from_range_bearing(log.truth[log.obs_step()], log.obs_z)
    artists: list[Artist] = []
    order = (CLUTTER_NEW, CLUTTER_ABSORBED, CORRECT, FALSE_NEW, WRONG) if clutter else (CORRECT, FALSE_NEW, WRONG)
    for lab in order:
        sel = labels == lab
        if sel.any():
            n = int(sel.sum())
            artists.append(ax.scatter(xy[sel, 0], xy[sel, 1], s=s if lab != CORRECT else 0.6 * s, color=COLORS[lab],
                                      label=f"{LABELS[lab]} ({n})", zorder=3 if lab in (WRONG, FALSE_NEW) else 2,
                                      linewidths=0))
    if len(log.landmark_xy):
        artists.append(ax.scatter(log.landmark_xy[:, 0], log.landmark_xy[:, 1], marker="+", s=40, color="k",
                                  label="true landmarks", zorder=4))
    artists += ax.plot(log.truth[:, 0], log.truth[:, 1], color="k", lw=0.6, alpha=0.5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return artists


def plot_association_history(ax: Axes, log: Log, assoc: ArrayLike, log_w: ArrayLike | None = None,
                             *, max_particles: int = 40, t_min: float | None = None,
                             t_max: float | None = None) -> list[Artist]:
    """Which particle believed what: one row per particle, one column per observation of a real landmark.

    Each row is a particle's association history (its own and its ancestors',
    carried through resampling), labelled against its own map; rows are
    sorted by weight, the best particle on top. Where rows agree, the
    particles share an ancestor; a wrong decision that died out leaves no row.

    Parameters
    ----------
    ax : Axes
    log : Log
    assoc : (M, K) int, every particle's slot for every observation of the log
    log_w : (M,) float or None, the particles' final log-weights (sorts the rows)
    max_particles : int, at most this many rows (the heaviest)
    t_min, t_max : float or None, [s], only the observations made in this time window
    """
    assoc = np.asarray(assoc)
    order = np.argsort(-np.asarray(log_w)) if log_w is not None else np.arange(len(assoc))
    order = order[:max_particles]
    t_obs = log.t[log.obs_step()]
    real = (log.obs_id >= 0) & (t_obs >= (-np.inf if t_min is None else t_min)) & (t_obs <= (np.inf if t_max is None else t_max))
    img = np.stack([association_labels(log.obs_id, assoc[i])[real] for i in order])
    t = t_obs[real]
    cmap = ListedColormap(COLORS[:3])
    im = ax.imshow(img, aspect="auto", interpolation="nearest", cmap=cmap, vmin=-0.5, vmax=2.5,
                   extent=(t[0] if len(t) else 0.0, t[-1] if len(t) else 1.0, len(order) - 0.5, -0.5))
    ax.set_xlabel("time of the observation [s]")
    ax.set_ylabel("particle (heaviest on top)")
    ax.grid(False)
    handles = [ax.scatter([], [], color=COLORS[i], marker="s", label=LABELS[i]) for i in (CORRECT, FALSE_NEW, WRONG)]
    return [im, *handles]


def plot_confusion(ax: Axes, log: Log, slot: ArrayLike, *, max_slots: int | None = None) -> list[Artist]:
    """A matrix of true landmark (rows, clutter last) against map slot (columns): counts of observations.

    Columns are ordered by the landmark they are labelled with, so a perfect
    association is a diagonal; extra columns in a row are duplicates, extra
    entries in a column are merges.
    """
    tid = np.asarray(log.obs_id, dtype=np.int64)
    sl = np.asarray(slot, dtype=np.int64)
    used = sl >= 0
    ids = np.unique(tid[tid >= 0])
    rows = {int(t): i for i, t in enumerate(ids)}
    clutter_row = len(ids)
    slots, inv = np.unique(sl[used], return_inverse=True)
    counts = np.zeros((len(ids) + 1, len(slots)), dtype=np.int64)
    r = np.array([rows.get(int(t), clutter_row) for t in tid[used]], dtype=np.intp)
    np.add.at(counts, (r, inv), 1)
    # Order the columns by the row of their majority label.
    col_order = np.lexsort((-counts.max(axis=0), np.argmax(counts, axis=0)))
    counts = counts[:, col_order]
    if max_slots is not None:
        counts = counts[:, :max_slots]
    shown = np.where(counts > 0, np.log10(np.maximum(counts, 1)) + 0.2, np.nan)
    im = ax.imshow(shown, aspect="auto", interpolation="nearest", cmap="viridis")
    ax.set_ylabel("true landmark (last row: clutter)")
    ax.set_xlabel("map slot of the particle (ordered by its majority landmark)")
    ax.grid(False)
    return [im]


def _free_edge(lo: NDArray[np.float64], hi: NDArray[np.float64], x: float, step: int) -> float:
    """The first coordinate from ``x`` in direction ``step`` (+1 or -1) inside none of the open intervals ``(lo, hi)``."""
    while True:
        inside = (lo < x) & (x < hi)
        if not inside.any():
            return x
        x = float(hi[inside].max()) if step > 0 else float(lo[inside].min())


def crop_limits(lo: ArrayLike, hi: ArrayLike, centres: ArrayLike,
                radii: ArrayLike | float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The limits of a close-up on the box ``lo..hi`` grown so that no circle is cut by them.

    Each edge moves outwards until it crosses no circle: a circle is then
    either wholly inside the crop or wholly outside it in that direction.

    Parameters
    ----------
    lo, hi : (2,) array_like, [m]
        The box the close-up must show.
    centres : (N, 2) array_like, [m]
    radii : float or (N,) array_like, [m]

    Returns
    -------
    xlim, ylim : (float, float) each
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radii, dtype=float), (len(c),))
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    lims = []
    for d in (0, 1):
        a, b = c[:, d] - r, c[:, d] + r
        lims.append((_free_edge(a, b, float(lo[d]), -1), _free_edge(a, b, float(hi[d]), +1)))
    return lims[0], lims[1]


def landmark_radii(log: Log) -> NDArray[np.float64]:
    """The drawn radius [m] of every true landmark (0 where it is drawn as a marker)."""
    r = log.world.get("landmark_radius") if log.world else None
    return np.broadcast_to(np.asarray(0.0 if r is None else r, dtype=float), (len(log.landmark_xy),))


def plot_scan_overview(axes: Sequence[Axes], log: Log, k: int, *, half_width: float = 11.0) -> list[Artist]:
    """Every observation of the run (left) and one scan close up (right), clutter apart from landmarks.

    Shows: where the observations of landmarks fall (on the posts) and where
    the clutter falls (anywhere), in two colours; on the right, scan ``k``'s
    rays from the true pose, clutter rays in the clutter colour, every ray
    whole and no post circle cut by the crop (:func:`crop_limits`).

    Parameters
    ----------
    axes : two Axes
    log : Log, with ground truth and true ids
    k : int, the step of the scan shown on the right
    half_width : float, [m], the close-up holds at least this much around the robot
    """
    left, right = axes
    xy = point_from_range_bearing(log.truth[log.obs_step()], log.obs_z)
    clutter = log.obs_id < 0
    artists: list[Artist] = plot_world(left, log)
    artists.append(left.scatter(*xy[~clutter].T, s=2, color="#56B4E9", label="observations of landmarks"))
    artists.append(left.scatter(*xy[clutter].T, s=2, color="#D55E00", label="clutter"))
    artists += plot_trajectory(left, log.truth, label="truth", color="k")
    artists.append(legend_outside(left, "below", ncol=2, markerscale=3))
    z_k, id_k = log.observations(k)
    p = log.truth[k]
    artists += plot_world(right, log)
    ends = point_from_range_bearing(p, z_k).reshape(-1, 2)
    for q, i in zip(ends, id_k):
        artists += right.plot([p[0], q[0]], [p[1], q[1]], color="#D55E00" if i < 0 else "#56B4E9", lw=1)
    artists += right.plot(*p[:2], "k^", ms=8)
    lo = np.minimum(p[:2] - half_width, ends.min(axis=0, initial=np.inf) - 0.5)
    hi = np.maximum(p[:2] + half_width, ends.max(axis=0, initial=-np.inf) + 0.5)
    xlim, ylim = crop_limits(lo, hi, log.landmark_xy, landmark_radii(log))
    right.set_xlim(*xlim)
    right.set_ylim(*ylim)
    right.set_aspect("equal", adjustable="box")
    right.set_xlabel("x [m]")
    right.set_ylabel("y [m]")
    right.set_title(f"scan {k}: {len(z_k)} detections, {np.sum(id_k < 0)} of them clutter")
    return artists


def plot_association_regions(ax: Axes, gx: ArrayLike, gy: ArrayLike, pick: ArrayLike, mu: ArrayLike,
                             Sigma: ArrayLike) -> list[Artist]:
    """Which of two landmarks an observation at each place is given to (the most likely one).

    Shows: the region of each landmark in its own colour, with the landmarks'
    2-sigma ellipses and the Euclidean boundary (the straight line halfway)
    for comparison: the uncertain landmark wins the larger region, the
    boundary is not the Euclidean one; white where both gates reject.

    Parameters
    ----------
    ax : Axes
    gx, gy : (H, W) array_like, [m], the grid (``np.meshgrid``)
    pick : (H, W) array_like of int, the chosen landmark (0 or 1) at each grid point, -1: none
    mu : (2, 2) array_like, [m], the two landmarks (one above the other, at the same x)
    Sigma : (2, 2, 2) array_like, [m^2]
    """
    gx, gy, mu = np.asarray(gx, dtype=float), np.asarray(gy, dtype=float), np.asarray(mu, dtype=float)
    artists: list[Artist] = [ax.contourf(gx, gy, pick, levels=[-1.5, -0.5, 0.5, 1.5],
                                         colors=["white", *_PAIR], alpha=0.6)]
    artists += plot_landmarks(ax, mu, Sigma, label="landmarks (2 sigma)")
    mid = float(mu[:, 1].mean())
    artists += ax.plot([gx.min(), gx.max()], [mid, mid], "k:", lw=0.8, label="Euclidean boundary")
    ax.set_xlim(gx.min(), gx.max())
    ax.set_ylim(gy.min(), gy.max())
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    artists.append(legend_outside(ax, "below", ncol=2))
    ax.set_title("blue: the well-known landmark, orange: the uncertain one")
    return artists


def plot_new_landmark_regions(axes: Sequence[Axes], gx: ArrayLike, gy: ArrayLike, picks: Sequence[ArrayLike],
                              mu: ArrayLike, log_p0: Sequence[float]) -> list[Artist]:
    """Where an observation starts a new landmark (grey) instead of joining one of two, for several ``log p0``.

    Shows: one panel per new-landmark log-likelihood, the same colours as
    :func:`plot_association_regions`; the grey region (a new landmark) grows
    with ``log p0`` and the landmarks' regions shrink.

    Parameters
    ----------
    axes : Axes, one per value of ``log_p0``
    gx, gy : (H, W) array_like, [m]
    picks : sequence of (H, W) int, the decision at each grid point (-1: new landmark)
    mu : (2, 2) array_like, [m]
    log_p0 : sequence of float
    """
    mu = np.asarray(mu, dtype=float)
    artists: list[Artist] = []
    for ax, pick, lp0 in zip(axes, picks, log_p0):
        artists.append(ax.contourf(gx, gy, pick, levels=[-1.5, -0.5, 0.5, 1.5],
                                   colors=["0.85", *_PAIR]))
        artists += ax.plot(*mu.T, "k+", ms=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        share = float(np.mean(np.asarray(pick) < 0))
        ax.set_title(f"log p0 = {lp0:g}: {share:.0%} new")
    return artists


def plot_existence_history(ax: Axes, history: ArrayLike, remove_below: float, labels: Sequence[str]) -> list[Artist]:
    """The existence log-odds of landmarks over the scans, each one ending where it was removed.

    Shows: one curve per landmark in its own colour and marker (the real post
    climbs, the phantom falls), the removal threshold as a dashed line, the
    curves of removed landmarks stopping at it (``nan`` after removal).

    Parameters
    ----------
    ax : Axes
    history : (K, N) array_like, the log-odds after each of K scans, ``nan`` once removed
    remove_below : float, the removal threshold (log-odds)
    labels : N str
    """
    h = np.asarray(history, dtype=float)
    artists: list[Artist] = []
    for j, (label, marker) in enumerate(zip(labels, "os^v")):
        artists += ax.plot(h[:, j], marker + "-", ms=3, label=label)
    artists.append(ax.axhline(remove_below, color="k", lw=0.8, ls="--", label="removed below"))
    ax.set_xlabel("scan")
    ax.set_ylabel("existence log-odds")
    artists.append(legend_outside(ax))
    return artists


def plot_association_run(axes: Sequence[Axes], log: Log, estimate: ArrayLike, mu: ArrayLike, Sigma: ArrayLike,
                         slot: ArrayLike, *, title: str) -> list[Artist]:
    """A run with unknown association: its estimate and map (left), the best particle's decisions (right).

    Shows: the estimated path and map against the truth, and every
    observation of a real landmark where it was made, coloured by whether
    it was associated correctly (:func:`plot_association_map`), the legends
    beside the maps.

    Parameters
    ----------
    axes : two Axes
    log : Log
    estimate : (T, 3) array_like, [m, m, rad]
    mu, Sigma : (N, 2), (N, 2, 2) array_like, the best particle's map
    slot : (K,) int, the best particle's slot for every observation
    title : str, the left panel's title
    """
    left, right = axes
    artists = plot_estimate(left, log, estimate, mu, Sigma, dead_reckoning=log.dead_reckoning(), title=title)
    artists += plot_association_map(right, log, slot, clutter=False)
    artists.append(legend_outside(right, markerscale=2))
    right.set_title("the best particle's decisions, where they were made")
    return artists


def plot_association_panels(axes: Sequence[Axes], log: Log, assoc: ArrayLike, log_w: ArrayLike, best: int,
                            *, recent: float = 5.0) -> list[Artist]:
    """Which particle believed what, over the run and over its last seconds, and the best particle's confusion.

    Shows: top, every particle's association history over the whole run
    (the rows agree: one ancestor); middle, the last ``recent`` seconds,
    where the rows still differ; bottom, :func:`plot_confusion` of particle
    ``best``. The legend of the three labels sits above the top panel.

    Parameters
    ----------
    axes : three Axes
    log : Log
    assoc : (M, K) int, every particle's slot for every observation
    log_w : (M,) float, the final log-weights
    best : int, the particle of the confusion matrix
    recent : float, [s]
    """
    top, middle, bottom = axes
    arts = plot_association_history(top, log, assoc, log_w)
    artists = [*arts, top.legend(handles=arts[1:], loc="lower center", bbox_to_anchor=(0.5, 1.02), ncol=3,
                                 fontsize="small", borderaxespad=0.0)]
    top.set_title("the whole run", loc="left", fontsize="small")
    artists += plot_association_history(middle, log, assoc, log_w, t_min=log.t[-1] - recent)
    middle.set_title(f"the last {recent:g} s", loc="left", fontsize="small")
    artists += plot_confusion(bottom, log, np.asarray(assoc)[best])
    return artists
