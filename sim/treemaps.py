"""Storage for lesson 2's tree maps: append-only arrays of nodes and leaves.

The tree operations of the lesson (lookup, path copying, insertion,
compaction) are the student's; this module only *stores* what they return, as
the layout of the lesson describes:

- ``child (P, 2)`` int: the left and right child of every internal node; node
  0 is the empty subtree;
- ``leaf_mu (L, 2)``, ``leaf_Sigma (L, 2, 2)``: the landmark EKFs; leaf 0 is
  the empty leaf ("no landmark here").

Rows are appended, never changed, so every version of every particle's map
stays valid. The arrays grow by doubling, so appending costs ``O(1)``
amortised per row instead of a copy of everything stored so far.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["NodeStore", "balanced_tree"]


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
        self.n_nodes = 1
        self.n_leaves = 1

    @classmethod
    def from_arrays(cls, child: ArrayLike, leaf_mu: ArrayLike, leaf_Sigma: ArrayLike) -> "NodeStore":
        """A store holding exactly these arrays (e.g. the result of a compaction)."""
        child, leaf_mu, leaf_Sigma = np.asarray(child, np.int64), np.asarray(leaf_mu, float), np.asarray(leaf_Sigma, float)
        store = cls(len(child), len(leaf_mu))
        store._child[: len(child)] = child
        store._mu[: len(leaf_mu)] = leaf_mu
        store._Sigma[: len(leaf_Sigma)] = leaf_Sigma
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

    def add_nodes(self, rows: ArrayLike) -> NDArray[np.int64]:
        """Append internal nodes ``rows (n, 2)``; return their indices ``n_nodes ...``."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1, 2)
        n = len(rows)
        if self.n_nodes + n > len(self._child):
            self._child = _grow(self._child, self.n_nodes + n)
        self._child[self.n_nodes : self.n_nodes + n] = rows
        self.n_nodes += n
        return np.arange(self.n_nodes - n, self.n_nodes, dtype=np.int64)

    def add_leaves(self, mu: ArrayLike, Sigma: ArrayLike) -> NDArray[np.int64]:
        """Append leaves (landmark EKFs ``mu (n, 2)``, ``Sigma (n, 2, 2)``); return their indices."""
        mu, Sigma = np.asarray(mu, float).reshape(-1, 2), np.asarray(Sigma, float).reshape(-1, 2, 2)
        n = len(mu)
        if self.n_leaves + n > len(self._mu):
            self._mu = _grow(self._mu, self.n_leaves + n)
            self._Sigma = _grow(self._Sigma, self.n_leaves + n)
        self._mu[self.n_leaves : self.n_leaves + n] = mu
        self._Sigma[self.n_leaves : self.n_leaves + n] = Sigma
        self.n_leaves += n
        return np.arange(self.n_leaves - n, self.n_leaves, dtype=np.int64)

    def nbytes(self) -> int:
        """Bytes of the rows in use (nodes and leaves)."""
        return int(self.child.nbytes + self.leaf_mu.nbytes + self.leaf_Sigma.nbytes)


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
