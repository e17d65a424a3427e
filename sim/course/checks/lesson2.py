"""Public self-checks of lesson 2 (the landmark map as a persistent binary tree).

Each check runs a student's function on a small hand-made tree with known
answers and raises :class:`sim.course.checks.CheckFailed` with a message when
something is off. Run them in a notebook with ``checks.run(check, function)``.
The grader runs these and more (random trees, long random sequences).

The small tree of the checks (depth 2, slots 0..3, root node 1)::

    child = [[0, 0],   # node 0: the empty subtree
             [2, 3],   # node 1: the root
             [1, 3],   # node 2: slot 0 -> leaf 1, slot 1 -> leaf 3
             [0, 2]]   # node 3: slot 2 empty,     slot 3 -> leaf 2
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sim.course.checks import CheckFailed, NotImplementedYet, call
from sim.treemaps import NodeStore, balanced_tree, slot_leaves

__all__ = [
    "small_tree",
    "SMALL_LEAVES",
    "check_tree_lookup",
    "check_path_copy",
    "check_tree_insert",
    "check_resample_roots",
    "check_compact",
    "check_persistence_and_sharing",
]

#: The leaf in each slot of the small tree.
SMALL_LEAVES = np.array([1, 3, 0, 2])


def small_tree() -> tuple[np.ndarray, int, int]:
    """``child (4, 2)``, root and depth of the checks' hand-made tree (see the module docstring)."""
    return np.array([[0, 0], [2, 3], [1, 3], [0, 2]], dtype=np.int64), 1, 2


def _fail(msg: str) -> None:
    raise CheckFailed(msg)


def _count(out: Any) -> int:
    """How many values a function returned as a tuple (-1: not a tuple)."""
    return len(out) if isinstance(out, tuple) else -1


def _slots(child: np.ndarray, roots: np.ndarray, depth: int) -> np.ndarray:
    """Every slot of every tree, by a walk that is known to be right (the kit's own)."""
    try:
        return slot_leaves(child, roots, depth)
    except IndexError:
        _fail("a tree points to a node that does not exist (beyond the last row of child and the new rows)")


def _ints(x: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(x)
    if a.shape != shape or a.dtype.kind not in "iu":
        _fail(f"{what} should be an integer array of shape {shape}, got {a.dtype} {a.shape}")
    return a.astype(np.int64)


def _new_version(out: Any, M: int, name: str, n_old: int) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(out, tuple) or len(out) < 2:
        _fail(f"{name} should return a tuple (new_roots, new_rows{', new_depth' if name == 'tree_insert' else ''})")
    roots = _ints(out[0], (M,), f"{name}'s new_roots")
    rows = np.asarray(out[1])
    if rows.ndim != 2 or rows.shape[1] != 2 or rows.dtype.kind not in "iu":
        _fail(f"{name}'s new_rows should be an integer array of shape (n, 2), got {rows.dtype} {rows.shape}")
    full = n_old + len(rows)
    if rows.size and rows.min() < 0:
        _fail(f"{name}'s new rows hold negative node indices")
    if roots.min() < 0 or roots.max() >= full:
        _fail(f"{name}'s new roots should be nodes of the tree (0 .. {full - 1}), got {roots.tolist()}")
    return roots, rows.astype(np.int64)


def check_tree_lookup(tree_lookup: Callable) -> None:
    child, root, depth = small_tree()
    for slot, leaf in enumerate(SMALL_LEAVES):
        got = np.asarray(call(tree_lookup, child, np.array([root]), np.array([slot]), depth))
        if got.shape != (1,) or int(got[0]) != leaf:
            _fail(f"tree_lookup(child, roots=[1], slots=[{slot}], depth=2) should be [{leaf}], got {got.tolist()} "
                  "(the tree is drawn in the lesson and in sim.course.checks.lesson2' docstring)")
    got = np.asarray(call(tree_lookup, child, np.array([0, 0]), np.array([3, 1]), depth))
    if got.shape != (2,) or np.any(got != 0):
        _fail("tree_lookup in the empty tree (root 0) should give leaf 0 for every slot")
    got = np.asarray(call(tree_lookup, child, np.array([1, 0, 1])[:, None], np.arange(4)[None, :], depth))
    want = np.array([SMALL_LEAVES, [0, 0, 0, 0], SMALL_LEAVES])
    if got.shape != (3, 4):
        _fail(f"tree_lookup should broadcast roots (3, 1) against slots (1, 4) to shape (3, 4), got {got.shape}")
    if not np.array_equal(got, want):
        _fail("tree_lookup gives the right leaves one at a time but not for many roots and slots at once")


def check_path_copy(path_copy: Callable) -> None:
    child, root, depth = small_tree()
    roots = np.array([root, root])
    new_roots, rows = _new_version(call(path_copy, child, roots, 2, np.array([4, 5]), depth, len(child), pure=(
        "path_copy changed its input arrays (`child` or `roots`): nodes must never change once written (return new rows "
        "instead)")), 2, "path_copy", len(child))
    if len(rows) != depth * 2:
        _fail(f"path_copy should create exactly one new node per level and particle ({depth * 2} here), created {len(rows)}")
    full = np.concatenate([child, rows])
    got = _slots(full, new_roots, depth)
    if not np.array_equal(got[:, 2], [4, 5]):
        _fail(f"path_copy: after setting slot 2 (binary 10: right, then left) to leaves [4, 5], the new trees hold "
              f"{got[:, 2].tolist()} there")
    if not np.array_equal(got[:, [0, 1, 3]], np.tile(SMALL_LEAVES[[0, 1, 3]], (2, 1))):
        _fail("path_copy changed other slots than the one it updates")
    if not np.array_equal(_slots(full, roots, depth), np.tile(SMALL_LEAVES, (2, 1))):
        _fail("path_copy: the old trees should still read their old leaves (persistence)")
    if not np.all(full[new_roots, 0] == 2):
        _fail("path_copy: the left subtree of the root (node 2) is off the path to slot 2 and should be shared, not copied")


def check_tree_insert(tree_insert: Callable) -> None:
    child, root, depth = small_tree()
    try:
        tree_insert(child, np.array([root]), 0, np.array([5]), depth, len(child))
    except ValueError:
        pass
    except NotImplementedError:
        raise NotImplementedYet("tree_insert is not implemented yet (it still raises NotImplementedError)") from None
    except Exception as e:  # noqa: BLE001 (report what the student's code raised)
        _fail(f"tree_insert into an occupied slot should raise ValueError, it raised {type(e).__name__}: {e}")
    else:
        _fail("tree_insert into slot 0, which already holds leaf 1, should raise ValueError")
    out = call(tree_insert, child, np.array([root]), 2, np.array([7]), depth, len(child))
    if _count(out) != 3:
        _fail("tree_insert should return (new_roots, new_rows, new_depth)")
    new_roots, rows = _new_version(out, 1, "tree_insert", len(child))
    if int(out[2]) != depth:
        _fail("tree_insert into slot 2 of a depth-2 tree (slots 0..3) should not change the depth")
    got = _slots(np.concatenate([child, rows]), new_roots, depth)[0]
    if not np.array_equal(got, [1, 3, 7, 2]):
        _fail(f"tree_insert of leaf 7 into slot 2: the new tree should hold leaves [1, 3, 7, 2], holds {got.tolist()}")
    for slot, new_depth in ((5, 3), (4, 3), (9, 4)):  # one level of growth (slot 4 = 2**depth: the first beyond), two
        out = call(tree_insert, child, np.array([root]), slot, np.array([9]), depth, len(child))
        new_roots, rows = _new_version(out, 1, "tree_insert", len(child))
        if int(out[2]) != new_depth:
            _fail(f"tree_insert into slot {slot} of a depth-2 tree (slots 0..3) should grow it to depth {new_depth} "
                  f"(slots 0..{2**new_depth - 1}), got depth {out[2]}")
        got = _slots(np.concatenate([child, rows]), new_roots, new_depth)[0]
        want = np.zeros(2**new_depth, dtype=np.int64)
        want[:4], want[slot] = SMALL_LEAVES, 9
        if not np.array_equal(got, want):
            _fail(f"tree_insert of leaf 9 into slot {slot} of a depth-2 tree (with growth): the tree should hold "
                  f"{want.tolist()}, holds {got.tolist()} (the old tree becomes the new root's left half)")
    # Two trees, the slot occupied in the second one only.
    try:
        tree_insert(child, np.array([0, root]), 3, np.array([5, 6]), depth, len(child))
    except Exception:  # noqa: BLE001 (ValueError is right; the first case above reported any other error)
        pass
    else:
        _fail("tree_insert into slot 3 of trees [empty, the small tree] should raise ValueError: the slot already holds "
              "a landmark in one of the trees")


def check_resample_roots(resample_roots: Callable) -> None:
    roots = np.array([1, 5, 9], dtype=np.int64)
    out = np.asarray(call(resample_roots, roots, np.array([2, 2, 0]),
                          pure="resample_roots changed its input `roots`: the old particle set must stay valid"))
    if not np.array_equal(out, [9, 9, 1]):
        _fail(f"resample_roots([1, 5, 9], idx=[2, 2, 0]) should be [9, 9, 1], got {out.tolist()}")


def check_compact(compact: Callable) -> None:
    """``compact`` (the lesson provides one; "Going further" invites writing it) on two small trees with garbage."""
    child, root, depth = small_tree()
    # Two versions: the small tree, and one with slot 3 -> leaf 4 (nodes 4, 5). Garbage: node 6, leaf 5.
    child = np.concatenate([child, [[2, 5], [0, 4], [3, 3]]])
    mu = np.arange(12.0).reshape(6, 2) - 2.0  # leaf 0 (the empty leaf) is all zeros
    Sigma = np.arange(24.0).reshape(6, 2, 2) - 4.0
    mu[0], Sigma[0] = 0.0, 0.0
    _check_compacted(compact, child, mu, Sigma, np.array([4, 1, 4]), depth, 5, 4, "")
    # Depth 3: an unused tree first (garbage at low indices), a used one, and a root sharing half of each.
    store = NodeStore()
    unused, depth = balanced_tree(store, -np.arange(16.0).reshape(8, 2), np.tile(np.eye(2), (8, 1, 1)))
    used, _ = balanced_tree(store, np.arange(16.0).reshape(8, 2), np.arange(32.0).reshape(8, 2, 2))
    mixed = int(store.add_nodes([[store.child[used, 0], store.child[unused, 1]]])[0])
    _check_compacted(compact, store.child, store.leaf_mu, store.leaf_Sigma, np.array([mixed, used, used]), depth,
                     7 + 1 + 3, 8 + 4, " (trees of depth 3 whose first rows are garbage)")


def _check_compacted(compact: Callable, child: np.ndarray, mu: np.ndarray, Sigma: np.ndarray, roots: np.ndarray,
                     depth: int, n_nodes: int, n_leaves: int, where: str) -> None:
    """``compact`` keeps every tree's landmarks and exactly ``n_nodes`` nodes and ``n_leaves`` leaves (besides 0)."""
    out = call(compact, child, mu, Sigma, roots, depth, pure=(
        "compact changed its input arrays: the old store must stay valid for the versions that still use it (write the "
        "kept nodes into new arrays)"))
    if _count(out) != 4:
        _fail("compact should return (child, leaf_mu, leaf_Sigma, roots)")
    c, m, S, r = (np.asarray(a) for a in out)
    r = _ints(r, roots.shape, "compact's roots")
    if c.ndim != 2 or c.shape[1] != 2 or c.dtype.kind not in "iu" or m.shape[1:] != (2,) or S.shape[1:] != (2, 2):
        _fail("compact should return child (P, 2) int, leaf_mu (L, 2), leaf_Sigma (L, 2, 2) and roots (M,)")
    if r.min() < 0 or r.max() >= len(c) or c.min() < 0:
        _fail(f"compact's new arrays point to nodes that do not exist{where}")
    old = _slots(child, roots, depth)
    new = _slots(c, r, depth)
    if new.max(initial=0) >= len(m):
        _fail(f"compact's trees point to leaves that do not exist in its leaf arrays{where}")
    if np.any((new == 0) != (old == 0)) or not (np.array_equal(m[new], mu[old]) and np.array_equal(S[new], Sigma[old])):
        _fail(f"compact changed a particle's map{where}: every tree must hold the same landmarks (mu, Sigma) afterwards")
    if len(c) != 1 + n_nodes or len(m) != 1 + n_leaves:
        _fail(f"compact should keep node 0, leaf 0 and exactly what the trees use{where} (here {n_nodes} nodes and "
              f"{n_leaves} leaves: {1 + n_nodes} and {1 + n_leaves} rows), got {len(c)} nodes and {len(m)} leaves")
    if not (np.all(c[0] == 0) and np.all(m[0] == 0)):
        _fail("compact: node 0 must stay the empty subtree, leaf 0 the empty leaf")


def check_persistence_and_sharing(tree_lookup: Callable, path_copy: Callable, tree_insert: Callable,
                                  resample_roots: Callable, seed: int = 0, n_ops: int = 80) -> None:
    """All tree functions together: random inserts, updates and resampling of 4 particles' maps.

    Every version is kept; at the end each must still hold what a dense copy of it holds, and each
    update must have created exactly one node per level and particle.
    """
    rng = np.random.default_rng(seed)
    M, n_slots = 4, 24
    store = NodeStore()
    roots, depth = np.zeros(M, dtype=np.int64), 1
    dense = np.zeros((M, n_slots), dtype=np.int64)
    versions = []
    for _ in range(n_ops):
        op = rng.random()
        if op < 0.2:
            idx = np.sort(rng.integers(0, M, M))
            roots = _ints(call(resample_roots, roots, idx), (M,), "resample_roots' result")
            dense = dense[idx]
        else:
            s = int(rng.integers(0, n_slots))
            leaves = store.add_leaves(np.zeros((M, 2)), np.zeros((M, 2, 2)))
            if dense[0, s] == 0:
                out = call(tree_insert, store.child, roots, s, leaves, depth, store.n_nodes)
                if _count(out) != 3:
                    _fail("tree_insert should return (new_roots, new_rows, new_depth)")
                new_depth = int(out[2])
                roots, rows = _new_version(out, M, "tree_insert", store.n_nodes)
                want = (new_depth - depth + new_depth) * M
                what = "tree_insert"
                depth = new_depth
            else:
                roots, rows = _new_version(call(path_copy, store.child, roots, s, leaves, depth, store.n_nodes), M,
                                           "path_copy", store.n_nodes)
                want, what = depth * M, "path_copy"
            if len(rows) != want:
                _fail(f"{what} created {len(rows)} nodes for {M} particles in a tree of depth {depth}: it should create "
                      f"exactly one per level and particle ({want}), sharing everything off the path")
            store.add_nodes(rows)
            dense[:, s] = leaves
        versions.append((roots.copy(), depth, dense.copy()))
        got = np.asarray(call(tree_lookup, store.child, roots[:, None], np.arange(min(n_slots, 2**depth))[None, :], depth))
        if not np.array_equal(got, dense[:, : min(n_slots, 2**depth)]):
            _fail("after a random sequence of inserts, updates and resampling, tree_lookup does not find what was stored")
    for roots_v, depth_v, dense_v in versions:
        width = min(n_slots, 2**depth_v)
        if not np.array_equal(_slots(store.child, roots_v, depth_v)[:, :width], dense_v[:, :width]):
            _fail("an earlier version of the maps changed after later updates: old nodes must never be modified "
                  "(persistence)")
