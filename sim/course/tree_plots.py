"""Pictures of lesson 2's tree maps: which nodes the particles' trees share.

:func:`plot_shared_trees` draws several particles' trees in one picture. A
node that several trees share is drawn once, with an edge from every parent
that points to it, and coloured by how many particles' maps contain it. The
other functions draw the lesson's park and its measurements of cost. Like
:mod:`sim.plotting`, each takes the ``ax`` to draw on and returns its artists;
its docstring says what the figure must show, and ``tests/test_figures.py``
checks that on the drawn artists.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike

from sim.course.association_plots import crop_limits, landmark_radii
from sim.log import Log
from sim.plotting import legend_outside, plot_trajectory, plot_world

__all__ = [
    "plot_shared_trees",
    "tree_layout",
    "plot_park_run",
    "plot_copy_cost",
    "plot_tree_depth",
    "plot_node_counts",
    "plot_scaling",
]


def tree_layout(child: ArrayLike, roots: ArrayLike, depth: int) -> tuple[dict, list]:
    """Positions of the distinct nodes of the trees ``roots`` (for small trees: it walks them in Python).

    Returns
    -------
    nodes : dict
        ``(level, index) -> (x, y, particles)`` for every distinct non-empty
        node (``level == depth``: a leaf), ``particles`` the set of trees that
        contain it. ``x`` is in slot units (slot ``s`` is at ``s + 0.5``), ``y = -level``.
    edges : list of ((level, parent), (level + 1, child))
    """
    child = np.asarray(child, dtype=np.int64)
    where: dict[tuple[int, int], int] = {}
    owners: dict[tuple[int, int], set] = {}
    edges: set = set()
    for m, r in enumerate(np.asarray(roots, dtype=np.int64).reshape(-1)):
        frontier = [(int(r), 0)]
        for level in range(depth + 1):
            nxt = []
            for node, prefix in frontier:
                if node == 0:
                    continue
                key = (level, node)
                where.setdefault(key, prefix)
                owners.setdefault(key, set()).add(m)
                if level < depth:
                    for bit in (0, 1):
                        c = int(child[node, bit])
                        if c != 0:
                            edges.add((key, (level + 1, c)))
                        nxt.append((c, 2 * prefix + bit))
            frontier = nxt
    groups: dict[tuple[int, int], list[int]] = {}
    for (level, node), prefix in where.items():
        groups.setdefault((level, prefix), []).append(node)
    nodes = {}
    for (level, prefix), members in groups.items():
        width = 2.0 ** (depth - level)
        for j, node in enumerate(sorted(members)):
            x = (prefix + (j + 0.5) / len(members)) * width
            nodes[(level, node)] = (x, -float(level), owners[(level, node)])
    return nodes, sorted(edges)


def plot_shared_trees(
    ax: Axes,
    child: ArrayLike,
    roots: ArrayLike,
    depth: int,
    *,
    labels: list[str] | None = None,
    highlight: set[int] | None = None,
    node_size: float = 260.0,
    cmap: str = "YlGnBu",
) -> list[Artist]:
    """The trees of several particles in one picture, each shared node drawn once.

    Internal nodes are circles labelled with their index, leaves are squares
    labelled with their leaf index, at the slot they hold. The colour says how
    many of the trees contain the node: the more particles share it, the darker.

    Parameters
    ----------
    ax : Axes
    child : (P, 2) int
        Children of every internal node (node 0: the empty subtree, not drawn).
    roots : (M,) int
        Root of each particle's tree.
    depth : int
    labels : list of str or None
        A name for each tree, written above its root (default ``"particle m"``).
    highlight : set of int or None
        Internal nodes to outline in red (e.g. the ones an update just created).
    node_size : float
        Marker area [pt^2].
    cmap : str
        Colour map of the share count.

    Returns
    -------
    list of Artist
    """
    roots = np.asarray(roots, dtype=np.int64).reshape(-1)
    M = len(roots)
    labels = labels if labels is not None else [f"particle {m}" for m in range(M)]
    nodes, edges = tree_layout(child, roots, depth)
    colours = colormaps[cmap]
    artists: list[Artist] = []
    segs = [[nodes[a][:2], nodes[b][:2]] for a, b in edges]
    artists.append(ax.add_collection(LineCollection(segs, colors="0.45", linewidths=1.2, zorder=1)))
    highlight = highlight or set()
    for (level, node), (x, y, owners) in nodes.items():
        share = len(owners) / max(M, 1)
        leaf = level == depth
        edge = "#D55E00" if (not leaf and node in highlight) else "0.2"
        artists.append(ax.scatter([x], [y], s=node_size, marker="s" if leaf else "o", color=colours(0.15 + 0.75 * share),
                                  edgecolors=edge, linewidths=2.2 if edge != "0.2" else 0.8, zorder=2))
        artists.append(ax.text(x, y, str(node), ha="center", va="center", fontsize=8,
                               color="white" if share > 0.6 else "black", zorder=3))
    for m, r in enumerate(roots):
        if (0, int(r)) in nodes:
            x, y, owners = nodes[(0, int(r))]
            if m == min(owners):
                names = ", ".join(labels[i] for i in sorted(owners))
                artists.append(ax.text(x, y + 0.45, names, ha="center", va="bottom", fontsize=9))
    for s in range(2**depth):
        artists.append(ax.text(s + 0.5, -depth - 0.6, f"slot {s}", ha="center", va="top", fontsize=7, color="0.4"))
    ax.set_xlim(0, 2**depth)
    ax.set_ylim(-depth - 1.0, 1.0)
    ax.set_axis_off()
    handles = [Line2D([], [], marker="o", ls="", color=colours(0.15 + 0.75 * k / M), markeredgecolor="0.2",
                      label=f"in {k} of {M} maps") for k in sorted({len(o) for *_, o in nodes.values()})]
    if handles:
        artists.append(legend_outside(ax, handles=handles, frameon=False))
    return artists


def plot_park_run(ax: Axes, log: Log, *, estimate: ArrayLike | None = None, dead_reckoning: ArrayLike | None = None,
                  mapped: ArrayLike | None = None, margin: float | None = None) -> list[Artist]:
    """The park and the robot's true path, with a run's estimate and map if given.

    Shows: the true path (black) over the trunks, the dead-reckoning and the
    estimated paths in their own colours and line styles, the best
    particle's map as crosses on the trunks it mapped; the legend below the
    map. With ``margin``, a close-up of the part of the park the robot saw:
    its path with ``margin`` metres around it, grown so that no trunk circle
    is cut (:func:`~sim.course.association_plots.crop_limits`).

    Parameters
    ----------
    ax : Axes
    log : Log
    estimate, dead_reckoning : (T, 3) array_like or None, [m, m, rad]
    mapped : (K, 2) array_like or None, [m], the best particle's landmarks
    margin : float or None, [m]
    """
    artists = plot_world(ax, log)
    artists += plot_trajectory(ax, log.truth, label="truth", color="k")
    if dead_reckoning is not None:
        artists += plot_trajectory(ax, dead_reckoning, label="dead reckoning", color="#E69F00", linestyle="--")
    if estimate is not None:
        artists += plot_trajectory(ax, estimate, label="estimate (trees)", color="#0072B2")
    if mapped is not None:
        m = np.asarray(mapped, dtype=float).reshape(-1, 2)
        artists += ax.plot(m[:, 0], m[:, 1], "+", color="#D55E00", ms=5, label="best particle's map")
    if margin is not None:
        paths = [np.asarray(p, dtype=float)[:, :2] for p in (log.truth, estimate, dead_reckoning) if p is not None]
        xy = np.concatenate(paths)
        xlim, ylim = crop_limits(np.nanmin(xy, axis=0) - margin, np.nanmax(xy, axis=0) + margin, log.landmark_xy,
                                 landmark_radii(log))
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    artists.append(legend_outside(ax, "below", ncol=4))
    return artists


def _loglog_labels(ax: Axes, ylabel: str) -> None:
    ax.set_xlabel("landmarks N")
    ax.set_ylabel(ylabel)
    legend_outside(ax, "below", ncol=1)


def plot_copy_cost(ax: Axes, n_landmarks: ArrayLike, seconds: ArrayLike, n_particles: int) -> list[Artist]:
    """The time to copy dense maps in resampling against the map size, on log axes.

    Shows: the measured times and a dotted line proportional to ``N``
    through the largest map: the points follow the line (copying is linear
    in ``N``).

    Parameters
    ----------
    ax : Axes
    n_landmarks : (K,) array_like, the map sizes N
    seconds : (K,) array_like, [s], the time of one resampling for each
    n_particles : int, M (for the label)
    """
    N, t = np.asarray(n_landmarks, dtype=float), 1e3 * np.asarray(seconds, dtype=float)
    artists = ax.loglog(N, t, "o-", label=f"gather mu[idx], Sigma[idx] (M = {n_particles})")
    artists += ax.loglog(N, t[-1] * N / N[-1], "k:", lw=1, label="proportional to N")
    _loglog_labels(ax, "time per resampling [ms]")
    return artists


def plot_tree_depth(ax: Axes, depths: ArrayLike) -> list[Artist]:
    """The depth of a tree after inserting 1, 2, ... landmarks, against ``log2(N)``.

    Shows: a staircase that steps up by one each time ``N`` passes a power of
    two, on or just above the dotted ``log2(N)`` curve.

    Parameters
    ----------
    ax : Axes
    depths : (K,) array_like of int, the depth after inserting landmark 1..K
    """
    d = np.asarray(depths)
    n = np.arange(1, len(d) + 1)
    artists = [ax.step(n, d, where="post", label="your tree's depth")[0]]
    artists += ax.plot(n, np.log2(n), "k:", label="log2(N)")
    ax.set_xlabel("landmarks inserted")
    ax.set_ylabel("depth")
    artists.append(legend_outside(ax))
    return artists


def plot_node_counts(ax: Axes, stored: ArrayLike, live: ArrayLike) -> list[Artist]:
    """Nodes stored without compaction against nodes still reachable, per step.

    Shows: the stored count climbing without bound, the reachable count
    (after ``compact``) staying low: two curves of their own colour and style.

    Parameters
    ----------
    ax : Axes
    stored, live : (K,) array_like of int
    """
    artists = ax.plot(stored, "-", label="nodes stored (no compaction)")
    artists += ax.plot(live, "--", label="nodes reachable (after compact)")
    ax.set_xlabel("step")
    ax.set_ylabel("internal nodes")
    artists.append(legend_outside(ax, "below", ncol=1))
    return artists


def plot_scaling(axes: Sequence[Axes], n_landmarks: ArrayLike, results: ArrayLike, *, title: str) -> list[Artist]:
    """Time per step (left) and map memory (right) of dense maps and trees against the number of landmarks.

    Shows: on log axes, the dense curves climbing in proportion to ``N`` and
    the tree curves rising far less steeply, dense and tree drawn in
    different colours and markers in both panels.

    Parameters
    ----------
    axes : two Axes
    n_landmarks : (K,) array_like
    results : (K, 4) array_like, per N: dense and tree seconds per step, dense and tree map bytes
    title : str, the left panel's title (the setting)
    """
    N, r = np.asarray(n_landmarks, dtype=float), np.asarray(results, dtype=float)
    left, right = axes
    artists = left.loglog(N, 1e3 * r[:, 0], "o-", label="dense maps (lesson 1)")
    artists += left.loglog(N, 1e3 * r[:, 1], "s-", label="trees (lesson 2)")
    _loglog_labels(left, "time per step [ms]")
    left.set_title(title)
    artists += right.loglog(N, r[:, 2] / 1e6, "o-", label="dense maps")
    artists += right.loglog(N, r[:, 3] / 1e6, "s-", label="trees (after compaction)")
    _loglog_labels(right, "map memory [MB]")
    return artists
