"""Storage for the tree maps of lesson 2: append-only arrays of nodes and leaves.

The tree operations (lookup, path copying, insertion, compaction) are what
the student writes in lesson 2 (the reference is :mod:`solutions.tree`); this
module only *stores* what they return, in the layout the lesson describes:

- ``child (P, 2)`` int: the left and right child of every internal node; node
  0 is the empty subtree (its row is ``[0, 0]``);
- ``leaf_mu (L, 2)``, ``leaf_Sigma (L, 2, 2)``: the landmark EKFs, and
  ``leaf_odds (L,)`` their existence log-odds (kept by the filter with unknown
  data association, lesson 3; 0 otherwise); leaf 0 is the empty leaf ("no
  landmark here").

Rows are appended, never changed, so every version of every particle's map
stays valid. The arrays grow by doubling, so appending costs ``O(1)``
amortised per row instead of a copy of everything stored so far.

:func:`slot_leaves` reads every slot of some trees: the kit's own walk, for
the lesson's checks and for reading whole maps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["NodeStore", "balanced_tree", "slot_leaves"]


def _grow(a: NDArray, needed: int) -> NDArray:
    out = np.zeros((max(needed, 2 * len(a)), *a.shape[1:]), dtype=a.dtype)
    out[: len(a)] = a
    return out


class NodeStore:
    """Append-only arrays of tree nodes and leaves, shared by all particles' maps.

    Attributes
    ----------
    n_nodes, n_leaves : int
        Rows in use (the next node / leaf gets this index).
    """

    def __init__(self, node_capacity: int = 1024, leaf_capacity: int = 1024) -> None:
        self._child = np.zeros((max(node_capacity, 1), 2), dtype=np.int64)
        self._mu = np.zeros((max(leaf_capacity, 1), 2))
        self._Sigma = np.zeros((max(leaf_capacity, 1), 2, 2))
        self._odds = np.zeros(max(leaf_capacity, 1))
        self.n_nodes = 1
        self.n_leaves = 1

    @classmethod
    def from_arrays(cls, child: ArrayLike, leaf_mu: ArrayLike, leaf_Sigma: ArrayLike,
                    leaf_odds: ArrayLike | None = None) -> "NodeStore":
        """A store holding these arrays (e.g. the result of a compaction), with room for as many again; ``leaf_odds`` default 0."""
        child, leaf_mu, leaf_Sigma = np.asarray(child, np.int64), np.asarray(leaf_mu, float), np.asarray(leaf_Sigma, float)
        store = cls(2 * len(child), 2 * len(leaf_mu))
        store._child[: len(child)] = child
        store._mu[: len(leaf_mu)] = leaf_mu
        store._Sigma[: len(leaf_Sigma)] = leaf_Sigma
        if leaf_odds is not None:
            store._odds[: len(leaf_mu)] = leaf_odds
        store.n_nodes, store.n_leaves = len(child), len(leaf_mu)
        return store

    @property
    def child(self) -> NDArray[np.int64]:
        """``(n_nodes, 2)``: the nodes in use (a view; do not write into it)."""
        return self._child[: self.n_nodes]

    @property
    def leaf_mu(self) -> NDArray[np.float64]:
        """``(n_leaves, 2)``: the landmark means of the leaves in use (a view)."""
        return self._mu[: self.n_leaves]

    @property
    def leaf_Sigma(self) -> NDArray[np.float64]:
        """``(n_leaves, 2, 2)``: the landmark covariances of the leaves in use (a view)."""
        return self._Sigma[: self.n_leaves]

    @property
    def leaf_odds(self) -> NDArray[np.float64]:
        """``(n_leaves,)``: the existence log-odds of the leaves in use (a view)."""
        return self._odds[: self.n_leaves]

    def add_nodes(self, rows: ArrayLike) -> NDArray[np.int64]:
        """Append internal nodes ``rows (n, 2)``; return their indices ``n_nodes ...``."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1, 2)
        n = len(rows)
        if self.n_nodes + n > len(self._child):
            self._child = _grow(self._child, self.n_nodes + n)
        self._child[self.n_nodes : self.n_nodes + n] = rows
        self.n_nodes += n
        return np.arange(self.n_nodes - n, self.n_nodes, dtype=np.int64)

    def add_leaves(self, mu: ArrayLike, Sigma: ArrayLike, odds: ArrayLike | None = None) -> NDArray[np.int64]:
        """Append leaves (landmark EKFs ``mu (n, 2)``, ``Sigma (n, 2, 2)``, log-odds ``(n,)``, default 0); return their indices."""
        mu, Sigma = np.asarray(mu, float).reshape(-1, 2), np.asarray(Sigma, float).reshape(-1, 2, 2)
        n = len(mu)
        if self.n_leaves + n > len(self._mu):
            self._mu = _grow(self._mu, self.n_leaves + n)
            self._Sigma = _grow(self._Sigma, self.n_leaves + n)
            self._odds = _grow(self._odds, self.n_leaves + n)
        self._mu[self.n_leaves : self.n_leaves + n] = mu
        self._Sigma[self.n_leaves : self.n_leaves + n] = Sigma
        self._odds[self.n_leaves : self.n_leaves + n] = 0.0 if odds is None else np.reshape(odds, -1)
        self.n_leaves += n
        return np.arange(self.n_leaves - n, self.n_leaves, dtype=np.int64)

    def nbytes(self) -> int:
        """Bytes of the rows in use (nodes and leaves)."""
        return int(self.child.nbytes + self.leaf_mu.nbytes + self.leaf_Sigma.nbytes + self.leaf_odds.nbytes)


def slot_leaves(child: ArrayLike, roots: ArrayLike, depth: int) -> NDArray[np.int64]:
    """The leaf in every slot of each tree ``roots``, ``(M, 2**depth)``, in slot order.

    One walk down the levels that keeps both children of every node: ``O(M N)``
    for ``N = 2**depth`` slots (a lookup of all slots one by one costs
    ``O(M N log N)``).

    Raises
    ------
    IndexError
        If a tree points to a node beyond the last row of ``child``.
    """
    child = np.asarray(child, dtype=np.int64)
    roots = np.asarray(roots, dtype=np.int64).reshape(-1)
    level = roots[:, None]
    for _ in range(depth):
        level = child[level].reshape(len(roots), 2 * level.shape[1])  # the children of each node, left before right
    return level


def balanced_tree(store: NodeStore, mu: ArrayLike, Sigma: ArrayLike) -> tuple[int, int]:
    """Build one tree holding landmarks ``mu (N, 2)``, ``Sigma (N, 2, 2)`` in slots ``0 .. N - 1``, bottom up.

    A quick way to get a big map for measurements (``N`` leaves, about ``N``
    nodes, no path copying involved).

    Returns
    -------
    root : int
    depth : int
        The smallest depth with ``2**depth >= N`` (at least 1).
    """
    mu = np.asarray(mu, float).reshape(-1, 2)
    N = len(mu)
    depth = max(1, int(np.ceil(np.log2(max(N, 1)))))
    level = np.zeros(2**depth, dtype=np.int64)
    level[:N] = store.add_leaves(mu, Sigma)
    for _ in range(depth):
        pairs = level.reshape(-1, 2)
        filled = pairs.any(axis=1)
        up = np.zeros(len(pairs), dtype=np.int64)
        up[filled] = store.add_nodes(pairs[filled])  # an all-empty pair stays the empty node 0
        level = up
    return int(level[0]), depth
