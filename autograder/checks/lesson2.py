"""Hidden checks of lesson 2 (the landmark map as a persistent shared tree). Instructor side: never released.

Every check tests properties on randomised (seeded) trees: lookups against a
dense map of leaf indices, persistence of every earlier version after long
random sequences, the number of new nodes per update, and what compaction
keeps. The trees a check needs are built with the reference functions, and
only the function under test is the student's, so one mistake costs the
points of its own task only. The first check of each task runs the public
self-check too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from autograder.checks import HiddenTests, isolated, make_grader, student_function
from sim.course.checks import lesson2 as public
from sim.course.checks import CheckFailed, call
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
    "compact": ref.compact,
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

    def step(self, p_resample: float, update: Callable | None = None, insert: Callable | None = None,
             resample: Callable | None = None) -> None:
        rng, M = self.rng, self.M
        if rng.random() < p_resample:
            idx = np.sort(rng.integers(0, M, M))
            self.roots = np.asarray((resample or ref.resample_roots)(self.roots, idx), dtype=np.int64)
            self.dense = self.dense[idx]
        else:
            s = int(rng.integers(0, self.n_slots))
            leaves = self.new_leaves()
            if self.dense[0, s] == 0:
                roots, rows, self.depth = (insert or ref.tree_insert)(self.child, self.roots, s, leaves, self.depth, len(self.child))
            else:
                roots, rows = (update or ref.path_copy)(self.child, self.roots, s, leaves, self.depth, len(self.child))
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
        public.check_tree_lookup(f)
        for seed in (1, 2, 3):
            h = _History(seed)
            for roots, depth, dense in h.versions[::7] + [h.versions[-1]]:
                w = min(h.n_slots, 2**depth)
                got = np.asarray(call(f, h.child, roots[:, None], np.arange(w)[None, :], depth))
                if got.shape != (h.M, w):
                    _fail(f"tree_lookup(child, roots (M, 1), slots (1, K), depth) should have shape {(h.M, w)}, got {got.shape}")
                if not np.array_equal(got, dense[:, :w]):
                    bad = np.argwhere(got != dense[:, :w])[0]
                    _fail(f"tree_lookup finds the wrong leaf in random trees of depth {depth} (e.g. slot {bad[1]}, "
                          f"binary {int(bad[1]):0{depth}b}: the first bit is the root's direction)")


@tests.of("tree_lookup")
def lookup_broadcast(ns: dict) -> None:
    f, iso = _get(ns, "tree_lookup")
    with iso:
        h = _History(4, M=6, n_slots=30)
        roots, depth, dense = h.versions[-1]
        w = h.width()
        one = np.asarray(call(f, h.child, roots[2], np.arange(w), depth))
        if one.shape != (w,) or not np.array_equal(one, dense[2, :w]):
            _fail("tree_lookup with one root (a scalar) and an array of slots should give that tree's leaves at those slots")
        per = np.asarray(call(f, h.child, roots, np.full(h.M, 3), depth))
        if per.shape != (h.M,) or not np.array_equal(per, dense[:, 3]):
            _fail("tree_lookup with M roots and M slots should look up slot i in tree i")
        sl = h.rng.integers(0, w, (3, 4))
        grid = np.asarray(call(f, h.child, roots[:, None, None], sl[None], depth))
        if grid.shape != (h.M, 3, 4) or not np.array_equal(grid, dense[:, sl]):
            _fail("tree_lookup should broadcast roots and slots of any shapes (e.g. (M, 1, 1) against (1, 3, 4))")
        empty = np.asarray(call(f, h.child, np.zeros(3, np.int64), np.array([0, w - 1, 5]), depth))
        if np.any(empty != 0):
            _fail("tree_lookup in the empty tree (root 0) should find leaf 0 in every slot")


# ------------------------------------------------------- path copy (3 points)
@tests.of("path_copy")
def path_copy_update(ns: dict) -> None:
    f, iso = _get(ns, "path_copy")
    with iso:
        public.check_path_copy(f)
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


@tests.of("path_copy")
def path_copy_persistent(ns: dict) -> None:
    f, iso = _get(ns, "path_copy")
    with iso:
        for seed in (21, 22):
            h = _History(seed, n_ops=20)
            for _ in range(100):
                h.step(0.15, update=lambda *a: call(f, *a, name="path_copy", pure=(
                    "path_copy changed its input arrays (existing nodes of `child`, or `roots`): old nodes must never be "
                    "modified (persistence); return new rows instead")))
            for roots, depth, dense in h.versions:
                w = h.width(depth)
                if not np.array_equal(_walk(h.child, roots, depth, w), dense[:, :w]):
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
                for m in range(h.M):
                    new = _nodes_of(h.child, roots[m], h.depth)
                    old = _nodes_of(h.child, h.roots[m], h.depth)
                    shared = {n for n in new if n < n_old}
                    if shared != old - _path(h.child, h.roots[m], s, h.depth):
                        _fail("path_copy: every subtree off the path should be shared with the old tree (the same node "
                              "indices), and only the path copied")
                h.roots = roots
                h.dense[:, s] = _walk(h.child, roots, h.depth, h.width())[:, s]


# ---------------------------------------------------------- insert (2 points)
@tests.of("tree_insert")
def insert_new(ns: dict) -> None:
    f, iso = _get(ns, "tree_insert")
    with iso:
        public.check_tree_insert(f)
        for seed in (41, 42, 43):
            h = _History(seed, n_ops=5, n_slots=300)
            for _ in range(40):
                h.step(0.1, insert=lambda *a: call(f, *a, name="tree_insert", pure=(
                    "tree_insert changed its input arrays (existing nodes): old nodes must never be modified (return new rows)")))
                roots, depth, dense = h.versions[-1]
                if depth != max(1, int(np.flatnonzero(dense[0]).max(initial=0)).bit_length()):
                    _fail("tree_insert: the depth should grow only as far as needed (the smallest depth whose 2**depth "
                          "slots include the new slot)")
                w = h.width(depth)
                if not np.array_equal(_walk(h.child, roots, depth, w), dense[:, :w]):
                    _fail("after random inserts (some growing the trees), the maps do not hold what was inserted: "
                          "growing must keep every old slot's leaf in its place")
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
        empty = [i for i in range(h.width()) if h.dense[0, i] == 0]
        for s in empty[:3] + [2**h.depth + 3]:
            out = call(f, h.child, h.roots, int(s), h.new_leaves(), h.depth, len(h.child))
            if not (isinstance(out, tuple) and len(out) == 3):
                _fail("tree_insert should return three values: new_roots, new_rows and new_depth")
        out = call(f, np.zeros((1, 2), np.int64), np.zeros(3, np.int64), 0, np.array([1, 2, 3]), 1, 1)
        roots, rows = _update_out(out, 3, "tree_insert", 1, n=3)
        if int(out[2]) != 1 or not np.array_equal(_walk(np.concatenate([np.zeros((1, 2), np.int64), rows]), roots, 1)[:, 0], [1, 2, 3]):
            _fail("tree_insert into slot 0 of three empty trees (root 0, depth 1) should give each its own leaf there")


# -------------------------------------------------------- resample (1 point)
@tests.of("resample_roots")
def resample(ns: dict) -> None:
    f, iso = _get(ns, "resample_roots")
    with iso:
        public.check_resample_roots(f)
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


# ------------------------------------------------------ compaction (2 points)
def _compact_case(seed: int, M: int = 6, n_slots: int = 60):
    h = _History(seed, M=M, n_slots=n_slots, n_ops=150, p_resample=0.25)
    rng = np.random.default_rng(seed)
    mu = rng.normal(size=(h.store.n_leaves, 2))
    Sigma = rng.normal(size=(h.store.n_leaves, 2, 2))
    mu[0], Sigma[0] = 0.0, 0.0
    return h, mu, Sigma


def _compact_out(f, h, mu, Sigma, roots):
    args = (h.child, mu, Sigma, roots, h.depth)
    out = call(f, *args, pure="compact changed its input arrays")
    if not (isinstance(out, tuple) and len(out) == 4):
        _fail("compact should return four arrays: child, leaf_mu, leaf_Sigma and roots")
    c, m, S, r = map(np.asarray, out)
    if c.ndim != 2 or c.shape[1:] != (2,) or c.dtype.kind not in "iu" or m.shape[1:] != (2,) or S.shape[1:] != (2, 2) or r.shape != roots.shape:
        _fail("compact's results should be child (P, 2) integers, leaf_mu (L, 2), leaf_Sigma (L, 2, 2) and roots of the input's shape")
    return c.astype(np.int64), m, S, r.astype(np.int64)


@tests.of("compact")
def compact_maps(ns: dict) -> None:
    f, iso = _get(ns, "compact")
    with iso:
        public.check_compact(f)
        for seed in (71, 72, 73):
            h, mu, Sigma = _compact_case(seed)
            for roots in (h.roots, h.roots[[0, 3]]):  # all particles' maps, or only some of them
                c, m, S, r = _compact_out(f, h, mu, Sigma, roots)
                old = _walk(h.child, roots, h.depth)
                new = _walk(c, r, h.depth)
                if new.max(initial=0) >= len(m):
                    _fail("after compact, a tree points to a leaf beyond the new leaf arrays")
                if np.any((new == 0) != (old == 0)):
                    _fail("compact lost landmarks: a particle's map has empty slots where it held a landmark (were nodes "
                          "that some particle still reaches dropped?)")
                if not (np.array_equal(m[new], mu[old]) and np.array_equal(S[new], Sigma[old])):
                    _fail("after compact, some particle's map holds other landmark estimates (mu, Sigma) than before")


@tests.of("compact")
def compact_reclaims(ns: dict) -> None:
    f, iso = _get(ns, "compact")
    with iso:
        for seed in (81, 82):
            h, mu, Sigma = _compact_case(seed)
            c, m, S, r = _compact_out(f, h, mu, Sigma, h.roots)
            nodes = set().union(*(_nodes_of(h.child, int(x), h.depth) for x in h.roots))
            leaves = np.unique(_walk(h.child, h.roots, h.depth))
            n_leaves = int(np.count_nonzero(leaves))
            if len(c) != 1 + len(nodes) or len(m) != 1 + n_leaves:
                _fail(f"compact should keep node 0, leaf 0 and each node and leaf the trees reach once (here {len(nodes)} "
                      f"nodes and {n_leaves} leaves, of {len(h.child) - 1} and {len(mu) - 1} stored), got {len(c) - 1} "
                      f"and {len(m) - 1}")
            if not (np.all(c[0] == 0) and np.all(m[0] == 0) and np.all(S[0] == 0)):
                _fail("compact: node 0 must stay the empty subtree and leaf 0 the empty leaf")
            c2, m2, S2, r2 = call(f, c, m, S, r, h.depth)
            if len(c2) != len(c) or len(m2) != len(m):
                _fail("compacting an already compact store should keep everything")
            empty = call(f, h.child, mu, Sigma, np.zeros(3, np.int64), h.depth)
            if len(empty[0]) != 1 or len(empty[1]) != 1:
                _fail("compact with only empty maps (all roots 0) should keep just node 0 and leaf 0")




#: Grading check of every test cell (grade id -> check), and each task's test cells.
GRADERS, TASKS = tests.graders, tests.tasks

grade = make_grader(GRADERS)
