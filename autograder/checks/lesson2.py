"""Hidden checks of lesson 2 (the landmark map as a persistent shared tree). Instructor side: never released.

Every check tests one property on randomised (seeded) trees: lookups against a
dense map of leaf indices, broadcasting, persistence of every earlier version
after long random sequences, the number of new nodes per update. The trees
a check needs are built with the reference functions, and only the function
under test is the student's, so one mistake costs the points of its own task
only, and within the task the cells of the properties it breaks. (``compact``
is provided, not graded.) The public self-checks test the same properties on
small hand-made trees; the checks here do not run them (a self-check tests
several properties at once).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from autograder.checks import HiddenTests, isolated, make_grader, student_function
from sim.course.checks import CheckFailed, NotImplementedYet, call
from sim.treemaps import NodeStore, slot_leaves
from solutions import tree as ref

__all__ = ["grade", "GRADERS", "TASKS", "REFERENCE"]

#: The lesson's hidden tests (see :class:`autograder.checks.HiddenTests`).
tests = HiddenTests()


#: The graded functions of the lesson and their reference implementations.
REFERENCE = {
    "tree_lookup": ref.tree_lookup,
    "path_copy": ref.path_copy,
    "tree_insert": ref.tree_insert,
    "resample_roots": ref.resample_roots,
}


def _fail(msg: str) -> None:
    raise CheckFailed(msg)


def _get(ns: dict, name: str):
    fn = student_function(ns, name)
    return fn, isolated(ns, REFERENCE, {name})


# ------------------------------------------------------------ random trees
class _History:
    """Random versions of M particles' maps, built with the reference, and a dense copy of each."""

    def __init__(self, seed: int, M: int = 5, n_slots: int = 40, n_ops: int = 120, p_resample: float = 0.15):
        rng = np.random.default_rng(seed)
        self.rng, self.M, self.n_slots = rng, M, n_slots
        self.store = NodeStore()
        self.roots, self.depth = np.zeros(M, dtype=np.int64), 1
        self.dense = np.zeros((M, n_slots), dtype=np.int64)
        self.versions: list[tuple[np.ndarray, int, np.ndarray]] = []
        for _ in range(n_ops):
            self.step(p_resample)

    @property
    def child(self) -> np.ndarray:
        return self.store.child

    def new_leaves(self) -> np.ndarray:
        return self.store.add_leaves(np.zeros((self.M, 2)), np.zeros((self.M, 2, 2)))

    def step(self, p_resample: float, insert: Callable | None = None, slot: int | None = None) -> None:
        """Resample (with probability ``p_resample``) or give a random slot (or ``slot``) new leaves.

        A new landmark goes in with ``insert`` (default the reference's), an existing one is updated by the
        reference's ``path_copy``.
        """
        rng, M = self.rng, self.M
        if slot is None and rng.random() < p_resample:
            idx = np.sort(rng.integers(0, M, M))
            self.roots = ref.resample_roots(self.roots, idx)
            self.dense = self.dense[idx]
        else:
            s = int(rng.integers(0, self.n_slots)) if slot is None else slot
            leaves = self.new_leaves()
            if self.dense[0, s] == 0:
                roots, rows, self.depth = (insert or ref.tree_insert)(self.child, self.roots, s, leaves, self.depth, len(self.child))
            else:
                roots, rows = ref.path_copy(self.child, self.roots, s, leaves, self.depth, len(self.child))
            self.roots = np.asarray(roots, dtype=np.int64)
            self.store.add_nodes(rows)
            self.dense[:, s] = leaves
        self.versions.append((self.roots.copy(), self.depth, self.dense.copy()))

    def width(self, depth: int | None = None) -> int:
        return min(self.n_slots, 2 ** (self.depth if depth is None else depth))


def _walk(child: np.ndarray, roots: np.ndarray, depth: int, width: int | None = None) -> np.ndarray:
    """The first ``width`` slots (default all) of every tree, with a clear failure for dangling indices."""
    try:
        if np.min(roots, initial=0) < 0 or np.min(child, initial=0) < 0:
            raise IndexError("negative node index")
        return slot_leaves(child, roots, depth)[:, :width]
    except IndexError:
        _fail("a tree points to a node that does not exist")


def _nodes_of(child: np.ndarray, root: int, depth: int) -> set[int]:
    """The internal nodes of one tree (without node 0)."""
    out, level = set(), {int(root)} - {0}
    for _ in range(depth):
        out |= level
        level = {int(c) for n in level for c in child[n]} - {0}
    return out


def _path(child: np.ndarray, root: int, slot: int, depth: int) -> set[int]:
    node, out = int(root), set()
    for level in range(depth):
        out.add(node)
        node = int(child[node, (slot >> (depth - 1 - level)) & 1])
    return out - {0}


def _update_out(out: Any, M: int, name: str, n_old: int, n: int = 2) -> tuple[np.ndarray, np.ndarray]:
    if not (isinstance(out, tuple) and len(out) == n):
        _fail(f"{name} should return {n} values (a tuple)")
    roots = np.asarray(out[0])
    rows = np.asarray(out[1])
    if roots.shape != (M,) or roots.dtype.kind not in "iu":
        _fail(f"{name}'s new roots should be an integer array of shape ({M},), got {roots.dtype} {roots.shape}")
    if rows.ndim != 2 or rows.shape[1:] != (2,) or rows.dtype.kind not in "iu":
        _fail(f"{name}'s new rows should be an integer array of shape (n, 2), got {rows.dtype} {rows.shape}")
    if (rows.size and rows.min() < 0) or roots.min() < 0 or roots.max() >= n_old + len(rows):
        _fail(f"{name} returned node indices outside the tree")
    return roots.astype(np.int64), rows.astype(np.int64)


# ------------------------------------------------------------ lookup (2 points)
@tests.of("tree_lookup")
def lookup_values(ns: dict) -> None:
    f, iso = _get(ns, "tree_lookup")
    with iso:
        for seed in (1, 2, 3):
            h = _History(seed)
            for roots, depth, dense in h.versions[::7] + [h.versions[-1]]:
                w = min(h.n_slots, 2**depth)
                # One entry per (tree, slot) pair: roots and slots of the same shape (K,), nothing to broadcast.
                r, s = np.repeat(roots, w), np.tile(np.arange(w), h.M)
                got = np.asarray(call(f, h.child, r, s, depth))
                if got.shape != r.shape:
                    _fail(f"tree_lookup(child, roots (K,), slots (K,), depth) should have shape (K,) = {r.shape}, got {got.shape}")
                if not np.array_equal(got, dense[:, :w].reshape(-1)):
                    bad = int(s[np.flatnonzero(got != dense[:, :w].reshape(-1))[0]])
                    _fail(f"tree_lookup finds the wrong leaf in random trees of depth {depth} (e.g. slot {bad}, "
                          f"binary {bad:0{depth}b}: the first bit is the root's direction)")
        w = h.width()
        empty = np.asarray(call(f, h.child, np.zeros(3, np.int64), np.array([0, w - 1, w // 2]), h.depth))
        if np.any(empty != 0):
            _fail("tree_lookup in the empty tree (root 0) should find leaf 0 in every slot")


@tests.of("tree_lookup")
def lookup_broadcast(ns: dict) -> None:
    f, iso = _get(ns, "tree_lookup")
    with iso:
        h = _History(4, M=6, n_slots=30)
        roots, depth, _ = h.versions[-1]
        w = h.width()

        def one_pair_each(r: np.ndarray, s: np.ndarray) -> np.ndarray:
            """The student's own lookups with one (root, slot) pair per entry, in the broadcast shape."""
            r, s = np.broadcast_arrays(r, s)
            got = np.asarray(call(f, h.child, r.reshape(-1), s.reshape(-1), depth))
            if got.shape != (r.size,):
                _fail(f"tree_lookup(child, roots (K,), slots (K,), depth) should have shape (K,) = {(r.size,)}, got {got.shape}")
            return got.reshape(r.shape)

        sl = h.rng.integers(0, w, (3, 4))
        for r, s in ((roots[2], np.arange(w)), (roots, np.int64(3)), (roots[:, None], np.arange(w)[None, :]),
                     (roots[:, None, None], sl[None])):
            want = one_pair_each(r, s)
            got = np.asarray(call(f, h.child, r, s, depth))
            if got.shape != want.shape or not np.array_equal(got, want):
                _fail(f"tree_lookup should broadcast roots and slots: roots of shape {np.shape(r)} and slots of shape "
                      f"{np.shape(s)} should give shape {want.shape}, the leaves that one lookup per (root, slot) pair "
                      f"gives, got shape {got.shape}{'' if got.shape != want.shape else ' with other leaves'}")


# ------------------------------------------------------- path copy (3 points)
@tests.of("path_copy")
def path_copy_update(ns: dict) -> None:
    f, iso = _get(ns, "path_copy")
    with iso:
        for seed in (11, 12, 13):
            h = _History(seed)
            for _ in range(5):
                occupied = np.flatnonzero(h.dense[0])
                s = int(h.rng.choice(occupied))
                leaves = h.new_leaves()
                roots, rows = _update_out(call(f, h.child, h.roots, s, leaves, h.depth, len(h.child)), h.M, "path_copy", len(h.child))
                h.store.add_nodes(rows)
                want = h.dense.copy()
                want[:, s] = leaves
                got = _walk(h.child, roots, h.depth, h.width())
                if not np.array_equal(got[:, s], leaves):
                    _fail(f"path_copy: the new trees do not hold the new leaves at slot {s} (depth {h.depth})")
                if not np.array_equal(got, want[:, : h.width()]):
                    _fail("path_copy changed slots other than the one it updates")
                h.roots, h.dense = roots, want


def _held(child: np.ndarray, roots: np.ndarray, depth: int, width: int) -> np.ndarray | None:
    """What the trees hold in their first ``width`` slots, or None if they point to nodes that do not exist."""
    try:
        return slot_leaves(child, roots, depth)[:, :width] if np.min(roots, initial=0) >= 0 else None
    except IndexError:
        return None


@tests.of("path_copy")
def path_copy_persistent(ns: dict) -> None:
    f, iso = _get(ns, "path_copy")
    pure = ("path_copy changed its input arrays (existing nodes of `child`, or `roots`): old nodes must never be "
            "modified (persistence); return new rows instead")
    with iso:
        for seed in (21, 22):
            h = _History(seed, n_ops=40)  # the reference's versions, then 100 of the student's updates and resampling
            occupied = np.flatnonzero(h.dense[0])
            versions = [(roots, depth, dense[:, : h.width(depth)]) for roots, depth, dense in h.versions]
            for _ in range(100):
                if h.rng.random() < 0.15:
                    h.roots = ref.resample_roots(h.roots, np.sort(h.rng.integers(0, h.M, h.M)))
                else:
                    out = call(f, h.child, h.roots, int(h.rng.choice(occupied)), h.new_leaves(), h.depth, len(h.child), pure=pure)
                    h.roots, rows = _update_out(out, h.M, "path_copy", len(h.child))
                    h.store.add_nodes(rows)
                versions.append((h.roots.copy(), h.depth, _held(h.child, h.roots, h.depth, h.width())))
            for roots, depth, held in versions:  # what each version held when it was made (where it could be read)
                if held is not None and not np.array_equal(_held(h.child, roots, depth, held.shape[1]), held):
                    _fail("after a long random sequence of updates, an earlier version of the maps no longer holds what "
                          "it held: the old trees must stay valid (persistence)")


@tests.of("path_copy")
def path_copy_sharing(ns: dict) -> None:
    f, iso = _get(ns, "path_copy")
    with iso:
        for seed, n_slots in ((31, 40), (32, 200), (33, 1000)):
            h = _History(seed, M=4, n_slots=n_slots, n_ops=3 * n_slots, p_resample=0.05)
            occupied = np.flatnonzero(h.dense[0])
            for s in h.rng.choice(occupied, 5):
                s = int(s)
                roots, rows = _update_out(call(f, h.child, h.roots, s, h.new_leaves(), h.depth, len(h.child)), h.M,
                                          "path_copy", len(h.child))
                if len(rows) != h.depth * h.M:
                    _fail(f"path_copy created {len(rows)} nodes for {h.M} particles in a tree of depth {h.depth} "
                          f"({n_slots} landmarks): it should create exactly one per level and particle ({h.depth * h.M}), "
                          "about log2(N), not N")
                n_old = len(h.child)
                h.store.add_nodes(rows)  # the old trees are the same in the grown store
                before = _walk(h.child, h.roots, h.depth)
                after = _walk(h.child, roots, h.depth)
                for m in range(h.M):
                    new = _nodes_of(h.child, roots[m], h.depth)
                    old = _nodes_of(h.child, h.roots[m], h.depth)
                    shared = {n for n in new if n < n_old}
                    # The path of the slot the new version changed (the one asked for, if it holds another leaf there).
                    changed = [s] + [int(c) for c in np.flatnonzero(before[m] != after[m])[:3]]
                    if len(new) - len(shared) != h.depth or all(shared != old - _path(h.child, h.roots[m], c, h.depth)
                                                               for c in changed):
                        _fail("path_copy: a new version should be the old tree with one path copied (one new node per "
                              "level) and every subtree off that path shared with the old tree (the same node indices)")
                h.roots = roots
                h.dense[:, s] = after[:, s]


# ---------------------------------------------------------- insert (2 points)
@tests.of("tree_insert")
def insert_new(ns: dict) -> None:
    f, iso = _get(ns, "tree_insert")
    pure = "tree_insert changed its input arrays (existing nodes): old nodes must never be modified (return new rows)"
    with iso:
        for seed in (41, 42, 43):
            h = _History(seed, n_ops=0, n_slots=300)  # empty trees of depth 1 (slots 0 and 1)
            # First: growth to exactly 2**depth, by several levels, none, into an occupied tree, to 2**depth again.
            for slot in (2, 37, 4, 0, 128, 1, *[None] * 40):
                old_depth = h.depth
                h.step(0.1, insert=lambda *a: call(f, *a, name="tree_insert", pure=pure), slot=slot)
                roots, depth, dense = h.versions[-1]
                need = max(1, int(np.flatnonzero(dense[0]).max(initial=0)).bit_length())
                if depth != need:
                    _fail(f"tree_insert gave depth {depth} for a tree of depth {old_depth} holding slots up to "
                          f"{int(np.flatnonzero(dense[0]).max())}: the new depth should be the smallest whose 2**depth "
                          f"slots include the new slot ({need})")
                w = h.width(depth)
                if not np.array_equal(_walk(h.child, roots, depth, w), dense[:, :w]):
                    _fail("after inserts into empty trees and random inserts (some growing the trees), the maps do not "
                          "hold what was inserted: growing must keep every old slot's leaf in its place")
            for roots, depth, dense in h.versions:
                w = h.width(depth)
                if not np.array_equal(_walk(h.child, roots, depth, w), dense[:, :w]):
                    _fail("after tree_insert, an earlier version of the maps changed (persistence)")


@tests.of("tree_insert")
def insert_occupied(ns: dict) -> None:
    f, iso = _get(ns, "tree_insert")
    with iso:
        h = _History(51, M=4, n_slots=30, n_ops=40, p_resample=0.0)
        occupied = np.flatnonzero(h.dense[0])
        s = int(occupied[0])
        for roots, what in ((h.roots, "all"), (np.array([0, 0, h.roots[2], 0]), "one")):
            try:
                f(h.child, roots, s, h.new_leaves(), h.depth, len(h.child))
            except ValueError:
                continue
            except NotImplementedError:
                _fail("tree_insert is not implemented yet")
            except Exception as e:  # noqa: BLE001 (the student's error becomes the message)
                _fail(f"tree_insert into an occupied slot should raise ValueError, it raised {type(e).__name__}")
            _fail(f"tree_insert into a slot that already holds a landmark in {what} of the trees should raise ValueError")
        # Empty slots (also in empty trees, and beyond the trees' size): no ValueError. Whether the result is right
        # is insert_new's to grade.
        empty = [i for i in range(h.width()) if h.dense[0, i] == 0]
        cases = [(h.child, h.roots, int(s), h.depth) for s in empty[:3] + [2**h.depth + 3]]
        cases.append((np.zeros((1, 2), np.int64), np.zeros(3, np.int64), 0, 1))
        for child, roots, slot, depth in cases:
            try:
                call(f, child, roots, slot, h.new_leaves()[: len(roots)], depth, len(child))
            except NotImplementedYet:
                raise
            except CheckFailed as e:
                if "raised ValueError" in str(e):
                    _fail(f"tree_insert raised ValueError for slot {slot}, which is empty in every tree: only an occupied "
                          "slot is an error")


# -------------------------------------------------------- resample (1 point)
@tests.of("resample_roots")
def resample(ns: dict) -> None:
    f, iso = _get(ns, "resample_roots")
    with iso:
        rng = np.random.default_rng(61)
        for M in (1, 5, 100):
            roots = rng.integers(1, 10_000, M).astype(np.int64)
            idx = np.sort(rng.integers(0, M, M))
            got = np.asarray(call(f, roots, idx, pure=(
                "resample_roots modified the `roots` it was given: the particle set before resampling must stay valid")))
            if got.shape != (M,) or not np.array_equal(got, roots[idx]):
                _fail("resample_roots does not give particle i the root of particle idx[i]")
        h = _History(62, M=6, n_ops=60, p_resample=0.0)
        idx = np.array([5, 5, 0, 1, 1, 1])
        got = np.asarray(call(f, h.roots, idx), dtype=np.int64)
        if not np.array_equal(_walk(h.child, got, h.depth, h.width()), h.dense[idx, : h.width()]):
            _fail("after resample_roots, particle i should hold the map of particle idx[i]")


#: Grading check of every test cell (grade id -> check), and each task's test cells.
GRADERS, TASKS = tests.graders, tests.tasks

grade = make_grader(GRADERS)
