"""Pictures of lesson 2's tree maps: which nodes the particles' trees share.

:func:`plot_shared_trees` draws several particles' trees in one picture. A
node that several trees share is drawn once, with an edge from every parent
that points to it, and coloured by how many particles' maps contain it. Like
:mod:`sim.plotting`, it takes the ``ax`` to draw on and returns its artists.
"""

from __future__ import annotations


import numpy as np
from matplotlib import colormaps
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike

__all__ = ["plot_shared_trees", "tree_layout"]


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
        artists.append(ax.legend(handles=handles, loc="upper left", fontsize="x-small", frameon=False))
    return artists
