"""Reference of lesson 2's tasks: the landmark map as a persistent balanced binary tree.

The teaching version of :mod:`solutions.tree`, on plain arrays, vectorised
over the particles (one slot at a time):

- ``child (P, 2)`` int: row ``n`` holds the left and the right child of
  internal node ``n``. Node 0 is the empty subtree (its row is ``[0, 0]``).
- a tree of depth ``D`` has ``2**D`` slots. From the root, slot ``s``'s path
  goes left (0) or right (1) by the bits of ``s``, the most significant first:
  at level ``l`` (0 = the root) the direction is ``(s >> (D - 1 - l)) & 1``.
- at the bottom level the child entries are *leaf* indices (rows of the leaf
  arrays ``leaf_mu (L, 2)``, ``leaf_Sigma (L, 2, 2)``); leaf 0 means "no
  landmark in this slot".
- the maps of all ``M`` particles are the roots ``roots (M,)`` and one depth.

Rows of ``child`` are never changed once written (persistence): an update
returns *new* rows for the caller to append. :class:`solutions.tree.TreeMap`
is the fast version of the same idea (all slots at once, compaction built in).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["tree_lookup", "path_copy", "tree_insert", "resample_roots", "compact"]


def tree_lookup(child: NDArray[np.int64], roots: ArrayLike, slots: ArrayLike, depth: int) -> NDArray[np.int64]:
    """The leaves stored at ``slots`` of the trees ``roots``.

    ``roots`` and ``slots`` broadcast against each other: ``roots[:, None]``
    and ``slots[None, :]`` look up K slots in each of M trees.

    Parameters
    ----------
    child : (P, 2) int
        Children of every internal node; node 0 is the empty subtree.
    roots : int array_like
        Root node of each tree.
    slots : int array_like
        Landmark slots, ``0 <= slot < 2**depth``.
    depth : int
        Number of levels of internal nodes.

    Returns
    -------
    leaves : int ndarray, the broadcast shape of ``roots`` and ``slots``
        The leaf index at each slot (0: the slot is empty).
    """
    node, slots = np.broadcast_arrays(np.asarray(roots, dtype=np.int64), np.asarray(slots, dtype=np.int64))
    for level in range(depth):
        bit = (slots >> (depth - 1 - level)) & 1  # the most significant bit first
        node = child[node, bit]
    return node


def path_copy(
    child: NDArray[np.int64], roots: ArrayLike, slot: int, leaves: ArrayLike, depth: int, n_nodes: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """New versions of the trees ``roots`` in which ``slot`` holds ``leaves`` (persistent update).

    Only the ``depth`` nodes on the path from each root to the slot are
    copied; every other subtree is shared with the old tree. ``child`` is not
    changed: every old tree stays valid.

    Parameters
    ----------
    child : (P, 2) int
    roots : (M,) int
        Roots of the old trees, one per particle.
    slot : int
        The slot to update (the same in every tree).
    leaves : (M,) int
        The leaf each new tree gets at ``slot``.
    depth : int
    n_nodes : int
        The index the first new node will get: the caller appends the new rows
        at ``n_nodes, n_nodes + 1, ...``.

    Returns
    -------
    new_roots : (M,) int
        Roots of the new trees.
    new_rows : (depth * M, 2) int
        The new internal nodes, level by level: the copy of particle ``m``'s
        node at level ``l`` is row ``l * M + m``, i.e. node ``n_nodes + l * M + m``.
    """
    roots = np.asarray(roots, dtype=np.int64)
    M = len(roots)
    leaves = np.broadcast_to(np.asarray(leaves, dtype=np.int64), (M,))
    new_rows = np.empty((depth, M, 2), dtype=np.int64)
    node = roots
    for level in range(depth):
        bit = (slot >> (depth - 1 - level)) & 1
        new_rows[level] = child[node]  # a copy of the node on the path ...
        if level < depth - 1:
            new_rows[level, :, bit] = n_nodes + (level + 1) * M + np.arange(M)  # ... pointing to the copy one level down
        else:
            new_rows[level, :, bit] = leaves  # ... or, at the bottom, to the new leaf
        node = child[node, bit]
    return n_nodes + np.arange(M), new_rows.reshape(depth * M, 2)


def tree_insert(
    child: NDArray[np.int64], roots: ArrayLike, slot: int, leaves: ArrayLike, depth: int, n_nodes: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], int]:
    """New versions of the trees with a new landmark at the empty ``slot``, growing the trees if needed.

    A tree of depth ``D`` holds slots ``0 .. 2**D - 1``. For a slot beyond,
    the trees first grow by one level at a time: a new root whose left child
    is the old root and whose right child is empty (node 0), so every old slot
    keeps its place and its leaf. Then the slot is set by :func:`path_copy`.

    Parameters
    ----------
    child, roots, slot, leaves, depth, n_nodes
        As :func:`path_copy`.

    Returns
    -------
    new_roots : (M,) int
    new_rows : (G * M + new_depth * M, 2) int
        The new nodes to append at ``n_nodes, ...``: the ``G`` levels of
        growth first (level by level, one node per particle), then the path.
    new_depth : int

    Raises
    ------
    ValueError
        If ``slot`` already holds a landmark in one of the trees (update it
        with :func:`path_copy` instead), or is negative.
    """
    roots = np.asarray(roots, dtype=np.int64)
    M = len(roots)
    if slot < 0:
        raise ValueError(f"slot must be non-negative, got {slot}")
    if slot < 2**depth and np.any(tree_lookup(child, roots, slot, depth) != 0):
        raise ValueError(f"slot {slot} already holds a landmark: update it with path_copy")
    grown = []
    n = n_nodes
    while slot >= 2**depth:  # one more level: the old tree becomes the left half
        grown.append(np.column_stack([roots, np.zeros_like(roots)]))
        roots = n + np.arange(M)
        n += M
        depth += 1
    if grown:
        child = np.concatenate([child[:n_nodes], *grown])
    new_roots, path = path_copy(child, roots, slot, leaves, depth, n)
    return new_roots, np.concatenate([*grown, path]), depth


def resample_roots(roots: ArrayLike, idx: ArrayLike) -> NDArray[np.int64]:
    """The maps of the resampled particles ``idx``: copies of root references only.

    Parameters
    ----------
    roots : (M,) int
        Root of every particle's map (not changed).
    idx : (M,) int
        Indices of the particles that survive resampling.

    Returns
    -------
    (M,) int
        A new array of roots: ``O(M)``, whatever the size of the maps. The
        trees themselves are shared, and since nodes never change, sharing
        them is safe.
    """
    roots = np.asarray(roots, dtype=np.int64)
    return roots[np.asarray(idx, dtype=np.intp)]  # a gather makes a new array


def compact(
    child: NDArray[np.int64],
    leaf_mu: NDArray[np.float64],
    leaf_Sigma: NDArray[np.float64],
    roots: ArrayLike,
    depth: int,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Reclaim memory: fresh arrays holding only the nodes and leaves the trees ``roots`` use.

    Walks the trees level by level from the roots; a node shared by several
    trees is kept once (the sharing stays), everything no tree reaches is
    dropped. Node 0 and leaf 0 stay the empty node and leaf.

    Parameters
    ----------
    child : (P, 2) int
    leaf_mu : (L, 2) float, leaf_Sigma : (L, 2, 2) float
    roots : (M,) int
    depth : int, at least 1

    Returns
    -------
    child : (P', 2) int
        ``P' = 1 +`` the number of distinct internal nodes reachable from the roots.
    leaf_mu : (L', 2) float, leaf_Sigma : (L', 2, 2) float
        ``L' = 1 +`` the number of distinct reachable leaves.
    roots : (M,) int
        The same trees in the new arrays.
    """
    roots = np.asarray(roots, dtype=np.int64)
    level = np.unique(roots[roots != 0])  # the distinct nodes of the top level
    new_roots = np.where(roots == 0, 0, 1 + np.searchsorted(level, roots))
    rows = [np.zeros((1, 2), dtype=np.int64)]  # node 0: the empty subtree
    n = 1 + len(level)  # the next free index of the new arena
    for l in range(depth):
        kids = child[level]  # the rows of this level's nodes (at their new indices already)
        below = np.unique(kids[kids != 0])  # the next level's distinct nodes (or leaves), each once
        first = 1 if l == depth - 1 else n  # leaves are numbered from 1 in their own arrays
        rows.append(np.where(kids == 0, 0, first + np.searchsorted(below, kids)))
        if l < depth - 1:
            n += len(below)
        level = below
    keep = np.concatenate([[0], level])  # leaf 0 and the reachable leaves
    return np.concatenate(rows), leaf_mu[keep], leaf_Sigma[keep], new_roots
