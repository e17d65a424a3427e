"""Landmark maps as persistent balanced binary trees shared between particles.

Montemerlo's data structure for FastSLAM (AAAI 2002, section 4): each
particle's map is a balanced binary tree whose leaves are the landmark EKFs,
indexed by landmark slot. Updating a landmark copies only the path from the
root to its leaf (*path copying*) and shares every other subtree with the map
it came from; resampling copies only root references. An update therefore
costs ``O(log N)`` instead of the ``O(N)`` map copy of the dense arrays, and
every earlier version of a map stays valid (*persistence*).

Storage is designed for NumPy rather than one Python object per node:

- all nodes of all versions live in one append-only :class:`Arena` of arrays:
  internal nodes as rows of ``child (P, 2)`` (indices of the left and right
  child), leaves as rows of ``leaf_mu (L, 2)`` and ``leaf_Sigma (L, 2, 2)``;
- node 0 is the empty subtree (both its children are node 0) and leaf 0 the
  empty leaf, so an empty map of any depth is ``root = 0`` and "does slot s
  exist" is "is its leaf not 0";
- a map version is just an array of ``M`` roots plus the tree depth ``D``
  (``2**D`` slots); lookups and path copies walk all particles and all
  observed landmarks at once, one tree level per vectorised step;
- nodes are never modified after they are written, so versions can share an
  arena freely; memory no version refers to any more is reclaimed by
  compaction (mark the nodes reachable from the roots, copy them into a fresh
  arena), done automatically when the arena fills up.

:class:`TreeMap` offers the same operations as :class:`solutions.maps.DenseMap`
(``gather``, ``scatter``, ``take``, ``particle``, ``reserve``), so the FastSLAM
filter runs on either backend and gives the same estimates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Arena", "TreeMap"]

_INDEX = np.int64


@dataclass(eq=False)
class Arena:
    """Append-only storage of tree nodes and leaves, shared by map versions.

    Rows ``[0, n_nodes)`` of ``child`` and ``[0, n_leaves)`` of the leaf arrays
    are in use; the arrays grow geometrically. Row 0 of each is the empty
    node / leaf.
    """

    child: NDArray[np.int64]
    leaf_mu: NDArray[np.float64]
    leaf_Sigma: NDArray[np.float64]
    leaf_odds: NDArray[np.float64]
    n_nodes: int = 1
    n_leaves: int = 1

    @classmethod
    def empty(cls, node_capacity: int = 1024, leaf_capacity: int = 1024) -> "Arena":
        return cls(
            np.zeros((max(node_capacity, 1), 2), dtype=_INDEX),
            np.zeros((max(leaf_capacity, 1), 2)),
            np.zeros((max(leaf_capacity, 1), 2, 2)),
            np.zeros(max(leaf_capacity, 1)),
        )

    def add_nodes(self, rows: NDArray[np.int64]) -> NDArray[np.int64]:
        """Append internal nodes (rows of child indices); return their indices."""
        n = len(rows)
        if self.n_nodes + n > len(self.child):
            self.child = _grown(self.child, self.n_nodes + n)
        self.child[self.n_nodes : self.n_nodes + n] = rows
        self.n_nodes += n
        return np.arange(self.n_nodes - n, self.n_nodes, dtype=_INDEX)

    def add_leaves(self, mu: NDArray[np.float64], Sigma: NDArray[np.float64], odds: NDArray[np.float64]) -> NDArray[np.int64]:
        """Append leaves (landmark EKFs and existence log-odds); return their indices."""
        n = len(mu)
        if self.n_leaves + n > len(self.leaf_mu):
            self.grow_leaves(self.n_leaves + n)
        self.leaf_mu[self.n_leaves : self.n_leaves + n] = mu
        self.leaf_Sigma[self.n_leaves : self.n_leaves + n] = Sigma
        self.leaf_odds[self.n_leaves : self.n_leaves + n] = odds
        self.n_leaves += n
        return np.arange(self.n_leaves - n, self.n_leaves, dtype=_INDEX)

    def grow_leaves(self, needed: int) -> None:
        self.leaf_mu = _grown(self.leaf_mu, needed)
        self.leaf_Sigma = _grown(self.leaf_Sigma, needed)
        self.leaf_odds = _grown(self.leaf_odds, needed)

    def nbytes(self) -> int:
        """Memory allocated by the arena's arrays [bytes]."""
        return self.child.nbytes + self.leaf_mu.nbytes + self.leaf_Sigma.nbytes + self.leaf_odds.nbytes


def _grown(a: np.ndarray, needed: int) -> np.ndarray:
    new = np.zeros((max(needed, 2 * len(a)),) + a.shape[1:], dtype=a.dtype)
    new[: len(a)] = a
    return new


class TreeMap:
    """All particles' landmark maps as persistent binary trees in one shared arena.

    Parameters
    ----------
    arena : Arena
    roots : (M,) int
        Root node of each particle's tree.
    depth : int
        Tree depth ``D``; the trees index ``2**D`` slots.
    compact_factor : float
        The arena is compacted when it is full and holds more than
        ``compact_factor`` times the nodes reachable from the roots... it is
        grown otherwise.

    Notes
    -----
    Map versions are values: :meth:`updated` and :meth:`take` return new
    versions and leave this one unchanged. :meth:`scatter` and
    :meth:`reserve` replace this object's roots by those of the updated
    version (the in-place protocol of the filter's map backends); nodes are
    never overwritten, so every other version sharing the arena stays valid.
    """

    def __init__(self, arena: Arena, roots: NDArray[np.int64], depth: int, compact_factor: float = 2.0):
        self.arena = arena
        self.roots = np.asarray(roots, dtype=_INDEX)
        self.depth = int(depth)
        self.compact_factor = float(compact_factor)

    @classmethod
    def empty(cls, n_particles: int, capacity: int = 16) -> "TreeMap":
        """``n_particles`` empty maps with room for ``capacity`` slots (rounded up to a power of 2)."""
        depth = max(1, int(np.ceil(np.log2(max(capacity, 2)))))
        return cls(Arena.empty(), np.zeros(int(n_particles), dtype=_INDEX), depth)

    # ----------------------------------------------------------- properties
    @property
    def n_particles(self) -> int:
        return int(self.roots.shape[0])

    @property
    def capacity(self) -> int:
        return 1 << self.depth

    def nbytes(self) -> int:
        """Memory allocated by the arena this version uses [bytes]."""
        return self.arena.nbytes()

    # ------------------------------------------------------------- lookups
    def _descend(self, slots: NDArray[np.intp]) -> list[NDArray[np.int64]]:
        """Nodes on the paths to ``slots``: ``D + 1`` arrays of shape ``(M, K)``, the last the leaves."""
        slots = np.asarray(slots, dtype=_INDEX)
        node = np.broadcast_to(self.roots[:, None], (self.n_particles,) + slots.shape[-1:])
        path = [node]
        flat = self.arena.child.reshape(-1)  # child c of node n is flat[2 n + c]
        for level in range(self.depth):
            node = flat[2 * node + ((slots >> (self.depth - 1 - level)) & 1)]
            path.append(node)
        return path

    def gather(self, slots: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Landmarks at ``slots`` of every particle.

        Parameters
        ----------
        slots : (K,) int (the same slots in every particle) or (M, K) int

        Returns
        -------
        mu (M, K, 2), Sigma (M, K, 2, 2), exists (M, K): copies.
        """
        slots = np.asarray(slots, dtype=_INDEX)
        inside = slots < self.capacity
        leaf = self._descend(np.where(inside, slots, 0))[-1]
        leaf = np.where(inside, leaf, 0)
        return self.arena.leaf_mu[leaf], self.arena.leaf_Sigma[leaf], leaf != 0

    def all_landmarks(self) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Every slot's mean and existence flag, ``(M, 2**D, 2)`` and ``(M, 2**D)`` (``O(M N)``)."""
        leaves = _leaves_of(self.arena.child, self.roots, self.depth)
        return self.arena.leaf_mu[leaves], leaves != 0

    def gather_odds(self, slots: NDArray[np.intp]) -> NDArray[np.float64]:
        """Existence log-odds of the landmarks at ``slots``, ``(M, K)`` (0 where none)."""
        slots = np.asarray(slots, dtype=_INDEX)
        inside = slots < self.capacity
        leaf = np.where(inside, self._descend(np.where(inside, slots, 0))[-1], 0)
        return self.arena.leaf_odds[leaf]

    def particle(self, i: int) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """Slots, means and covariances of the landmarks in particle ``i``'s map."""
        leaves = _leaves_of(self.arena.child, np.array([self.roots[i]]), self.depth)[0]
        slots = np.flatnonzero(leaves)
        return slots, self.arena.leaf_mu[leaves[slots]].copy(), self.arena.leaf_Sigma[leaves[slots]].copy()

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
        slots = np.asarray(slots, dtype=_INDEX)
        M, K = mu.shape[:2]
        self._check_slots(slots)
        self._maybe_compact(extra_leaves=M * K, extra_nodes=M * K * self.depth)
        if mask is not None and slots.ndim == 2 and not np.all(mask):
            # Masked-out entries may repeat a written slot (padding): put them
            # first, so that the written leaf is the one that lands.
            order = np.argsort(mask, axis=1, kind="stable")
            slots, mask = np.take_along_axis(slots, order, 1), np.take_along_axis(mask, order, 1)
            mu, Sigma = np.take_along_axis(mu, order[..., None], 1), np.take_along_axis(Sigma, order[..., None, None], 1)
            odds = None if odds is None else np.take_along_axis(np.broadcast_to(odds, (M, K)), order, 1)
        path = self._descend(slots)
        old_leaf = path[-1]
        if odds is None:
            odds = self.arena.leaf_odds[old_leaf]
        if mask is None or np.all(mask):
            leaves = self.arena.add_leaves(mu.reshape(-1, 2), Sigma.reshape(-1, 2, 2), np.ravel(odds)).reshape(M, K)
        else:
            mask = np.broadcast_to(mask, (M, K))
            leaves = old_leaf.copy()  # entries left out keep their old leaf
            leaves[mask] = self.arena.add_leaves(mu[mask], Sigma[mask], np.broadcast_to(odds, (M, K))[mask])
        return self._with_leaves(slots, path, leaves)

    def removed(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> "TreeMap":
        """A new version without the landmarks at ``slots`` where ``mask`` is true."""
        slots = np.asarray(slots, dtype=_INDEX)
        self._check_slots(slots)
        M, K = np.shape(mask)
        self._maybe_compact(extra_leaves=0, extra_nodes=M * K * self.depth)
        if slots.ndim == 2:
            order = np.argsort(mask, axis=1, kind="stable")  # as in updated(): removals land last
            slots, mask = np.take_along_axis(slots, order, 1), np.take_along_axis(mask, order, 1)
        path = self._descend(slots)
        return self._with_leaves(slots, path, np.where(mask, 0, path[-1]))

    def _check_slots(self, slots: NDArray[np.int64]) -> None:
        if np.any(slots >= self.capacity) or np.any(slots < 0):
            raise IndexError(f"slots must be in 0..{self.capacity - 1}; call reserve() first")

    def _with_leaves(self, slots: NDArray[np.int64], path: list[NDArray[np.int64]], new: NDArray[np.int64]) -> "TreeMap":
        """Path-copy the trees so that ``slots`` lead to the leaves ``new (M, K)``."""
        arena = self.arena
        M, K = new.shape
        if K == 0:
            return TreeMap(arena, self.roots.copy(), self.depth, self.compact_factor)
        if slots.ndim == 1:
            # The same slots in every particle: group the entries once, on (K,),
            # in slot order so that entries passing the same node are adjacent.
            order = np.argsort(slots, kind="stable")
            s_sorted, new = slots[order], new[:, order]
            rows_m = np.arange(M)[:, None]
            for level in range(self.depth - 1, -1, -1):
                shift = self.depth - level
                prefix = s_sorted >> shift
                starts = np.empty(K, dtype=bool)
                starts[0] = True
                np.not_equal(prefix[1:], prefix[:-1], out=starts[1:])
                first = np.flatnonzero(starts)
                inv = np.cumsum(starts) - 1
                rows = arena.child[path[level][:, order[first]]].reshape(M, 2 * len(first))  # copies of the nodes passed
                rows[rows_m, 2 * inv + ((s_sorted >> (shift - 1)) & 1)] = new  # with their new children
                new = arena.add_nodes(rows.reshape(-1, 2)).reshape(M, len(first))[:, inv]
        else:
            m_key = np.arange(M, dtype=_INDEX)[:, None] << (self.depth + 1)
            for level in range(self.depth - 1, -1, -1):
                shift = self.depth - level
                _, first, inv = np.unique((m_key | (slots >> shift)).ravel(), return_index=True, return_inverse=True)
                rows = arena.child[path[level].ravel()[first]]  # (G, 2)
                rows[inv, ((slots >> (shift - 1)) & 1).ravel()] = new.ravel()
                new = arena.add_nodes(rows)[inv].reshape(M, K)
        roots = new[:, 0].copy()  # every entry of a particle ends at its one new root
        return TreeMap(arena, roots, self.depth, self.compact_factor)

    def scatter(
        self,
        slots: NDArray[np.intp],
        mu: NDArray[np.float64],
        Sigma: NDArray[np.float64],
        mask: NDArray[np.bool_] | None = None,
        odds: NDArray[np.float64] | None = None,
    ) -> None:
        """Write landmarks into ``slots``: this object becomes the :meth:`updated` version."""
        new = self.updated(slots, mu, Sigma, mask, odds)
        self.arena, self.roots = new.arena, new.roots

    def remove(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> None:
        """Delete landmarks: this object becomes the :meth:`removed` version."""
        new = self.removed(slots, mask)
        self.arena, self.roots = new.arena, new.roots

    def take(self, idx: NDArray[np.intp]) -> "TreeMap":
        """The maps of particles ``idx``: copies of root references, ``O(M)``."""
        return TreeMap(self.arena, self.roots[np.asarray(idx)], self.depth, self.compact_factor)

    def reserve(self, capacity: int) -> None:
        """Deepen the trees until they index at least ``capacity`` slots.

        Each extra level puts every root under a new root as its left subtree
        (the right one empty), so existing slots keep their numbers.
        """
        while self.capacity < capacity:
            self.roots = self.arena.add_nodes(np.stack([self.roots, np.zeros_like(self.roots)], axis=1))
            self.depth += 1

    # ------------------------------------------------------ memory reclaim
    def live_counts(self) -> tuple[int, int]:
        """Numbers of internal nodes and leaves reachable from the roots (the empty ones excluded)."""
        nodes, leaves = _reachable(self.arena.child, self.roots, self.depth)
        return int(np.count_nonzero(nodes[1:])), int(np.count_nonzero(leaves[1:]))

    def compact(self) -> None:
        """Copy the nodes reachable from this version's roots into a fresh arena.

        Nodes no particle refers to any more are dropped; other versions keep
        the old arena (and stay valid) for as long as they are alive.
        """
        child = self.arena.child
        nodes, leaves = _reachable(child, self.roots, self.depth)
        nodes[0] = leaves[0] = False
        old_nodes, old_leaves = np.flatnonzero(nodes), np.flatnonzero(leaves)
        node_map = np.zeros(self.arena.n_nodes, dtype=_INDEX)
        node_map[old_nodes] = np.arange(1, len(old_nodes) + 1)
        leaf_map = np.zeros(self.arena.n_leaves, dtype=_INDEX)
        leaf_map[old_leaves] = np.arange(1, len(old_leaves) + 1)
        # Internal nodes whose children are leaves are those at the bottom level.
        bottom = _bottom_level_mask(child, self.roots, self.depth, self.arena.n_nodes)
        rows = child[old_nodes]
        is_bottom = bottom[old_nodes]
        rows[is_bottom] = leaf_map[rows[is_bottom]]
        rows[~is_bottom] = node_map[rows[~is_bottom]]
        arena = Arena.empty(2 * (len(old_nodes) + 1), 2 * (len(old_leaves) + 1))
        arena.add_nodes(rows)
        arena.add_leaves(self.arena.leaf_mu[old_leaves], self.arena.leaf_Sigma[old_leaves], self.arena.leaf_odds[old_leaves])
        self.arena, self.roots = arena, node_map[self.roots]

    def _maybe_compact(self, extra_leaves: int, extra_nodes: int) -> None:
        """Before an update that may fill the arena: compact it if mostly garbage, else grow it."""
        a = self.arena
        if a.n_nodes + extra_nodes <= len(a.child) and a.n_leaves + extra_leaves <= len(a.leaf_mu):
            return
        live_nodes, live_leaves = self.live_counts()
        if a.n_nodes > self.compact_factor * (live_nodes + 1) or a.n_leaves > self.compact_factor * (live_leaves + 1):
            self.compact()
            a = self.arena
        # Room for this update and more, so that the check above stays rare.
        if a.n_nodes + extra_nodes > len(a.child):
            a.child = _grown(a.child, 2 * (a.n_nodes + extra_nodes))
        if a.n_leaves + extra_leaves > len(a.leaf_mu):
            a.grow_leaves(2 * (a.n_leaves + extra_leaves))


def _reachable(child: NDArray[np.int64], roots: NDArray[np.int64], depth: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Masks of the internal nodes and leaves reachable from ``roots`` (one level at a time)."""
    nodes = np.zeros(len(child), dtype=bool)
    level = _distinct(roots, len(child))
    for _ in range(depth - 1):
        nodes[level] = True
        level = _distinct(child[level].ravel(), len(child))
    nodes[level] = True
    below = child[level].ravel()
    leaves = np.zeros(int(below.max()) + 1 if below.size else 1, dtype=bool)
    leaves[below] = True
    return nodes, leaves


def _distinct(index: NDArray[np.int64], size: int) -> NDArray[np.int64]:
    """The distinct values of ``index`` (all in ``[0, size)``), sorted; a mask beats sorting here."""
    mark = np.zeros(size, dtype=bool)
    mark[index] = True
    return np.flatnonzero(mark)


def _bottom_level_mask(child: NDArray[np.int64], roots: NDArray[np.int64], depth: int, n_nodes: int) -> NDArray[np.bool_]:
    """Mask of the reachable internal nodes whose children are leaves."""
    level = _distinct(roots, n_nodes)
    for _ in range(depth - 1):
        level = _distinct(child[level].ravel(), n_nodes)
    mask = np.zeros(n_nodes, dtype=bool)
    mask[level] = True
    mask[0] = False
    return mask


def _leaves_of(child: NDArray[np.int64], roots: NDArray[np.int64], depth: int) -> NDArray[np.int64]:
    """Leaf index of every slot of each tree, ``(len(roots), 2**depth)``, in slot order."""
    level = roots[:, None]
    for _ in range(depth):
        level = child[level].reshape(len(roots), -1)
    return level
