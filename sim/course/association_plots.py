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

Functions take an ``ax`` and return the artists they drew.
"""

from __future__ import annotations

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from numpy.typing import ArrayLike, NDArray

from sim.geometry import point_from_range_bearing
from sim.log import Log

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
]

CORRECT, FALSE_NEW, WRONG, CLUTTER_NEW, CLUTTER_ABSORBED = 0, 1, 2, 3, 4
LABELS = ("correct", "new landmark (duplicate)", "wrong landmark", "clutter kept apart", "clutter merged into a landmark")
#: Colour-blind safe (Okabe-Ito): green, orange, vermillion, grey, purple.
COLORS = ("#009E73", "#E69F00", "#D55E00", "#BBBBBB", "#CC79A7")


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
