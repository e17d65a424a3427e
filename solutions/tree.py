"""Landmark maps as persistent balanced binary trees shared between particles (lesson 2).

Montemerlo's data structure for FastSLAM (AAAI 2002, section 4): each
particle's map is a balanced binary tree whose leaves are the landmark EKFs,
indexed by landmark slot. Updating a landmark copies only the path from the
root to its leaf (*path copying*) and shares every other subtree with the map
it came from; resampling copies only root references. An update therefore
costs ``O(log N)`` instead of the ``O(N)`` map copy of the dense arrays, and
every earlier version of a map stays valid (*persistence*).

The trees are arrays, not one Python object per node (the layout of
:mod:`sim.treemaps`, whose :class:`~sim.treemaps.NodeStore` holds them):

- ``child (P, 2)`` int: row ``n`` holds the left and the right child of
  internal node ``n``. Node 0 is the empty subtree (its row is ``[0, 0]``).
- a tree of depth ``D`` has ``2**D`` slots. From the root, slot ``s``'s path
  goes left (0) or right (1) by the bits of ``s``, the most significant first:
  at level ``l`` (0 = the root) the direction is ``(s >> (D - 1 - l)) & 1``.
- at the bottom level the child entries are *leaf* indices (rows of the leaf
  arrays ``leaf_mu (L, 2)``, ``leaf_Sigma (L, 2, 2)``); leaf 0 means "no
  landmark in this slot".
- the maps of all ``M`` particles are the roots ``roots (M,)`` and one depth.

Rows of ``child`` are never changed once written: an update returns *new*
rows for the caller to append.

Lesson 2's tasks are :func:`tree_lookup`, :func:`path_copy`,
:func:`tree_insert`, :func:`resample_roots` and :func:`compact`, vectorised
over the particles, one slot at a time. :func:`path_copy_many` is
:func:`path_copy` for many slots at once (the entries of one tree share the
copies of the nodes their paths have in common). :class:`TreeMap`, the
filter's tree backend (:class:`solutions.maps.MapBackend`), is built on them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.treemaps import NodeStore, slot_leaves

__all__ = ["tree_lookup", "path_copy", "path_copy_many", "tree_insert", "resample_roots", "compact", "TreeMap"]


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
    dropped. Node 0 and leaf 0 stay the empty node and leaf. The rows of the
    leaf arrays are moved as they are.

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
    level, index = np.unique(roots[roots != 0], return_inverse=True)  # the distinct nodes of the top level
    new_roots = np.zeros_like(roots)
    new_roots[roots != 0] = 1 + index  # which of them each root is: its new index
    rows = [np.zeros((1, 2), dtype=np.int64)]  # node 0: the empty subtree
    n = 1 + len(level)  # the next free index of the new arena
    for l in range(depth):
        kids = child[level]  # the rows of this level's nodes (at their new indices already)
        below, index = np.unique(kids[kids != 0], return_inverse=True)  # the next level's distinct nodes (or leaves)
        first = 1 if l == depth - 1 else n  # leaves are numbered from 1 in their own arrays
        new_kids = np.zeros_like(kids)
        new_kids[kids != 0] = first + index
        rows.append(new_kids)
        if l < depth - 1:
            n += len(below)
        level = below
    keep = np.concatenate([[0], level])  # leaf 0 and the reachable leaves
    return np.concatenate(rows), leaf_mu[keep], leaf_Sigma[keep], new_roots


def path_copy_many(
    child: NDArray[np.int64], roots: ArrayLike, particle: ArrayLike, slots: ArrayLike, leaves: ArrayLike, depth: int,
    n_nodes: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """:func:`path_copy` of many entries at once: tree ``particle[e]`` gets leaf ``leaves[e]`` at ``slots[e]``.

    The new trees read what one :func:`path_copy` per entry, one after the
    other, would give them, but each tree copies a node once however many of
    its entries pass through it (the top levels of K paths are mostly the
    same nodes). With one entry per tree, in tree order, the result is
    :func:`path_copy`'s to the row.

    Parameters
    ----------
    child : (P, 2) int
    roots : (M,) int
        Roots of the old trees.
    particle : (E,) int
        The tree each entry changes.
    slots : (E,) int
        Its slot, ``0 <= slot < 2**depth``; the pairs ``(particle, slot)`` are distinct.
    leaves : (E,) int
        The leaf it puts there (0: the slot becomes empty).
    depth : int
    n_nodes : int
        The index the first new node will get.

    Returns
    -------
    new_roots : (M,) int
        Roots of the new trees (a tree without entries keeps its root).
    new_rows : (G, 2) int
        The new internal nodes, level by level from the roots; within a level
        by tree, and within a tree by slot.
    """
    roots = np.asarray(roots, dtype=np.int64)
    particle, slots, leaves = (np.asarray(a, dtype=np.int64).reshape(-1) for a in (particle, slots, leaves))
    new_roots = roots.copy()
    if len(slots) == 0:
        return new_roots, np.zeros((0, 2), dtype=np.int64)
    key = (particle << depth) | slots  # sorted, the entries of one tree are adjacent and in slot order
    order = np.argsort(key, kind="stable")
    key, leaves = key[order], leaves[order]
    flat = child.reshape(-1)  # child[n, c] is flat[2 n + c]
    node = roots[key >> depth]
    first = np.empty(len(key), dtype=bool)
    first[0] = True
    copies, where = [], []
    for level in range(depth):
        prefix = key >> (depth - level)  # which node of which tree the entry passes at this level
        np.not_equal(prefix[1:], prefix[:-1], out=first[1:])
        if level == 0:
            tops = key[first] >> depth  # the trees with entries, in order
        bit = (key >> (depth - 1 - level)) & 1
        copies.append(child[node[first]])  # one copy of each distinct node on the paths ...
        where.append(2 * (np.cumsum(first) - 1) + bit)  # ... and the child entry of the copy each entry changes
        node = flat[2 * node + bit]
    start = n_nodes + np.cumsum([0] + [len(c) for c in copies])  # the index of each level's first copy
    for level in range(depth):
        below = start[level + 1] + (where[level + 1] >> 1) if level < depth - 1 else leaves
        copies[level].reshape(-1)[where[level]] = below  # each copy points to the copies one level down
    new_roots[tops] = start[0] + np.arange(len(tops))
    return new_roots, np.concatenate(copies)


class TreeMap:
    """All particles' landmark maps as persistent binary trees in one shared :class:`~sim.treemaps.NodeStore`.

    A :class:`solutions.maps.MapBackend`: lookups are :func:`tree_lookup`,
    updates :func:`path_copy_many`, growing the trees :func:`tree_insert`,
    resampling :func:`resample_roots`, reclaiming memory :func:`compact`.

    Parameters
    ----------
    store : NodeStore
    roots : (M,) int
        Root node of each particle's tree.
    depth : int
        Tree depth ``D``; the trees index ``2**D`` slots.
    compact_factor : float
        The store is compacted when it holds more than ``compact_factor``
        times the nodes it held after its last compaction (lesson 2's
        ``run_tree_filter`` does the same with 4): the store holds at most
        that multiple of what the particles used then, and each compaction,
        whose cost grows with the nodes it keeps, comes after
        ``compact_factor - 1`` times as many new ones.

    Notes
    -----
    Map versions are values: :meth:`updated`, :meth:`removed` and :meth:`take`
    return new versions and leave this one unchanged. :meth:`scatter`,
    :meth:`remove` and :meth:`reserve` replace this object's roots by those of
    the new version (the in-place protocol of the filter's map backends);
    nodes are never overwritten, so every other version sharing the store stays
    valid. A compaction gives this version a fresh store; the others keep the old one.
    """

    def __init__(self, store: NodeStore, roots: ArrayLike, depth: int, compact_factor: float = 4.0):
        self.store = store
        self.roots = np.asarray(roots, dtype=np.int64)
        self.depth = int(depth)
        self.compact_factor = float(compact_factor)
        self._compact_at = self.compact_factor * store.n_nodes

    @classmethod
    def empty(cls, n_particles: int, capacity: int = 16) -> "TreeMap":
        """``n_particles`` empty maps with room for ``capacity`` slots (rounded up to a power of 2)."""
        depth = max(1, int(np.ceil(np.log2(max(capacity, 2)))))
        return cls(NodeStore(), np.zeros(int(n_particles), dtype=np.int64), depth)

    def _version(self, roots: NDArray[np.int64]) -> "TreeMap":
        """Another version in the same store, with the same settings."""
        new = TreeMap(self.store, roots, self.depth, self.compact_factor)
        new._compact_at = self._compact_at
        return new

    def _become(self, other: "TreeMap") -> None:
        self.store, self.roots, self.depth, self._compact_at = other.store, other.roots, other.depth, other._compact_at

    # ----------------------------------------------------------- properties
    @property
    def n_particles(self) -> int:
        return int(self.roots.shape[0])

    @property
    def capacity(self) -> int:
        return 1 << self.depth

    def nbytes(self) -> int:
        """Memory of the nodes and leaves in use in this version's store [bytes], shared with the versions in it.

        Garbage counts until a compaction; the store's arrays allocate up to twice this to grow into.
        """
        return self.store.nbytes()

    # ------------------------------------------------------------- lookups
    def _slots(self, slots: ArrayLike) -> NDArray[np.int64]:
        slots = np.asarray(slots, dtype=np.int64)
        if slots.size and (slots.min() < 0 or slots.max() >= self.capacity):
            raise IndexError(f"slots must be in 0..{self.capacity - 1}; call reserve() first")
        return slots

    def _leaves(self, slots: ArrayLike) -> NDArray[np.int64]:
        """The leaves at ``slots`` ((K,) or (M, K)) of every particle, ``(M, K)``."""
        return tree_lookup(self.store.child, self.roots[:, None], self._slots(slots), self.depth)

    def gather(self, slots: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Landmarks at ``slots`` ((K,) or (M, K)): ``mu (M, K, 2)``, ``Sigma (M, K, 2, 2)``, ``exists (M, K)``, copies."""
        leaf = self._leaves(slots)
        return self.store.leaf_mu[leaf], self.store.leaf_Sigma[leaf], leaf != 0

    def gather_odds(self, slots: NDArray[np.intp]) -> NDArray[np.float64]:
        """Existence log-odds of the landmarks at ``slots``, ``(M, K)`` (0 where none)."""
        return self.store.leaf_odds[self._leaves(slots)]

    def all_landmarks(self) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Every slot's mean and existence flag, ``(M, 2**D, 2)`` and ``(M, 2**D)`` (``O(M N)``)."""
        leaves = slot_leaves(self.store.child, self.roots, self.depth)
        return self.store.leaf_mu[leaves], leaves != 0

    def particle(self, i: int) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """Slots, means and covariances of the landmarks in particle ``i``'s map."""
        leaves = slot_leaves(self.store.child, self.roots[i], self.depth)[0]
        slots = np.flatnonzero(leaves)
        return slots, self.store.leaf_mu[leaves[slots]], self.store.leaf_Sigma[leaves[slots]]

    # ------------------------------------------------------------- updates
    def updated(
        self,
        slots: NDArray[np.intp],
        mu: NDArray[np.float64],
        Sigma: NDArray[np.float64],
        mask: NDArray[np.bool_] | None = None,
        odds: NDArray[np.float64] | None = None,
    ) -> "TreeMap":
        """A new version with landmarks written into ``slots`` (path copying).

        Parameters
        ----------
        slots : (K,) or (M, K) int, below :attr:`capacity`; no written slot may repeat
            within one particle (masked-out entries may repeat any slot)
        mu : (M, K, 2), Sigma : (M, K, 2, 2)
        mask : (M, K) bool or None
            Only entries where ``mask`` is true are written; the others are untouched.
        odds : (M, K) float or None
            Existence log-odds to store; ``None`` keeps each slot's old value (0 for new landmarks).

        Returns
        -------
        TreeMap sharing every unchanged subtree with this one. Each written
        entry creates one leaf and at most ``D`` internal nodes (fewer where
        the paths of one particle's entries meet).
        """
        M, K = mu.shape[:2]
        slots = np.broadcast_to(self._slots(slots), (M, K))
        m, k = np.nonzero(np.ones((M, K), dtype=bool) if mask is None else mask)
        s = slots[m, k]
        if odds is None:
            odds_e = self.store.leaf_odds[tree_lookup(self.store.child, self.roots[m], s, self.depth)]
        else:
            odds_e = np.broadcast_to(odds, (M, K))[m, k]
        leaves = self.store.add_leaves(mu[m, k], Sigma[m, k], odds_e)
        return self._path_copied(m, s, leaves)

    def removed(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> "TreeMap":
        """A new version without the landmarks at ``slots`` ((K,) or (M, K)) where ``mask (M, K)`` is true."""
        m, k = np.nonzero(mask)
        s = np.broadcast_to(self._slots(slots), np.shape(mask))[m, k]
        return self._path_copied(m, s, np.zeros(len(s), dtype=np.int64))

    def _path_copied(self, particle: NDArray[np.intp], slots: NDArray[np.int64], leaves: NDArray[np.int64]) -> "TreeMap":
        roots, rows = path_copy_many(self.store.child, self.roots, particle, slots, leaves, self.depth, self.store.n_nodes)
        self.store.add_nodes(rows)
        new = self._version(roots)
        new._maybe_compact()
        return new

    def scatter(
        self,
        slots: NDArray[np.intp],
        mu: NDArray[np.float64],
        Sigma: NDArray[np.float64],
        mask: NDArray[np.bool_] | None = None,
        odds: NDArray[np.float64] | None = None,
    ) -> None:
        """Write landmarks into ``slots``: this object becomes the :meth:`updated` version."""
        self._become(self.updated(slots, mu, Sigma, mask, odds))

    def remove(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> None:
        """Delete landmarks: this object becomes the :meth:`removed` version."""
        self._become(self.removed(slots, mask))

    def take(self, idx: NDArray[np.intp]) -> "TreeMap":
        """The maps of particles ``idx``: copies of root references (:func:`resample_roots`), ``O(M)``."""
        return self._version(resample_roots(self.roots, idx))

    def reserve(self, capacity: int) -> None:
        """Deepen the trees until they index at least ``capacity`` slots; existing slots keep their numbers.

        :func:`tree_insert` grows the trees (each new level puts the old root
        under a new root as its left subtree) before it inserts: inserting the
        empty leaf 0 into the last slot needed grows them and fills no slot.
        """
        if capacity > self.capacity:
            self.roots, rows, self.depth = tree_insert(self.store.child, self.roots, capacity - 1, 0, self.depth,
                                                       self.store.n_nodes)
            self.store.add_nodes(rows)
            self._maybe_compact()

    # ------------------------------------------------------ memory reclaim
    def compact(self) -> None:
        """Move the nodes and leaves this version's trees use into a fresh store (:func:`compact`).

        Nodes no particle refers to any more are dropped; other versions keep
        the old store (and stay valid) for as long as they are alive.
        """
        store = self.store
        ids = np.arange(store.n_leaves)
        # compact() keeps the rows of the leaf arrays it is given: given the leaf indices, it says which
        # old leaf each new one is, and the store's leaf data (means, covariances, log-odds) follow them.
        child, kept, _, self.roots = compact(store.child, ids, ids, self.roots, self.depth)
        self.store = NodeStore.from_arrays(child, store.leaf_mu[kept], store.leaf_Sigma[kept], store.leaf_odds[kept])
        self._compact_at = self.compact_factor * self.store.n_nodes

    def _maybe_compact(self) -> None:
        if self.store.n_nodes > self._compact_at:
            self.compact()
