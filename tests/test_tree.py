"""Lesson 2's tree functions (solutions.tree), their variants against each other, and TreeMap built on them.

What both map backends must do is tested in test_map_backends.py; here is what only the tree does:
persistence under path copying, sharing, ``O(log N)`` nodes per update, and compaction.
"""

import numpy as np
import pytest

from sim.synthetic import SyntheticWorld, simulate
from sim.treemaps import NodeStore, balanced_tree, slot_leaves
from solutions.fastslam import FastSLAMConfig, run_fastslam
from solutions.tree import TreeMap, compact, path_copy, path_copy_many, resample_roots, tree_insert, tree_lookup

pytestmark = pytest.mark.fast


def random_history(seed: int, M: int = 4, n_slots: int = 100, n_ops: int = 300):
    """Random inserts, updates and resampling with the lesson's functions; every version and its dense copy."""
    rng = np.random.default_rng(seed)
    store, roots, depth = NodeStore(), np.zeros(M, dtype=np.int64), 1
    dense = np.zeros((M, n_slots), dtype=np.int64)
    versions, created = [], []
    for _ in range(n_ops):
        if rng.random() < 0.2:
            idx = np.sort(rng.integers(0, M, M))
            roots, dense = resample_roots(roots, idx), dense[idx]
        else:
            s = int(rng.integers(0, n_slots))
            leaves = store.add_leaves(rng.normal(size=(M, 2)), np.tile(np.eye(2), (M, 1, 1)))
            if dense[0, s] == 0:
                roots, rows, depth = tree_insert(store.child, roots, s, leaves, depth, store.n_nodes)
            else:
                roots, rows = path_copy(store.child, roots, s, leaves, depth, store.n_nodes)
                created.append((len(rows), depth))
            store.add_nodes(rows)
            dense[:, s] = leaves
        versions.append((roots.copy(), depth, dense.copy()))
    return store, versions, created


def filled(M: int, N: int) -> TreeMap:
    """``M`` maps, all holding the same ``N`` landmarks (one shared tree)."""
    tree = TreeMap.empty(M, N)
    tree.scatter(np.arange(N), np.zeros((M, N, 2)), np.tile(np.eye(2), (M, N, 1, 1)))
    return tree.take(np.zeros(M, dtype=int))


# ------------------------------------------------------------- the lesson's functions
def test_every_earlier_version_is_unchanged_and_lookups_agree_with_a_dense_map():
    for seed in range(3):
        store, versions, _ = random_history(seed)
        for roots, depth, dense in versions:
            w = min(dense.shape[1], 2**depth)
            got = tree_lookup(store.child, roots[:, None], np.arange(w)[None, :], depth)
            np.testing.assert_array_equal(got, dense[:, :w])


def test_an_update_creates_log2_n_nodes_per_particle():
    store, versions, created = random_history(5, M=4, n_slots=1000, n_ops=2500)
    assert np.count_nonzero(versions[-1][2][0]) > 800
    for n_rows, depth in created:
        assert n_rows == 4 * depth
    assert created[-1][1] == int(np.ceil(np.log2(1000)))  # 10 levels for 1000 slots: log2(N), not N


def test_compaction_keeps_every_map_and_reclaims_exactly_the_unreachable_nodes():
    store, versions, _ = random_history(7)
    roots, depth, dense = versions[-1]
    child, mu, Sigma, new_roots = compact(store.child, store.leaf_mu, store.leaf_Sigma, roots, depth)
    old = slot_leaves(store.child, roots, depth)
    new = slot_leaves(child, new_roots, depth)
    np.testing.assert_array_equal(mu[new], store.leaf_mu[old])
    np.testing.assert_array_equal(Sigma[new], store.leaf_Sigma[old])
    assert len(mu) == 1 + len(np.unique(old[old != 0])) < store.n_leaves
    assert len(child) < store.n_nodes / 2  # most of the history was garbage
    # Compacting twice changes nothing; only empty maps leave only the empty node and leaf.
    again = compact(child, mu, Sigma, new_roots, depth)
    assert len(again[0]) == len(child) and len(again[1]) == len(mu)
    empty = compact(store.child, store.leaf_mu, store.leaf_Sigma, np.zeros(3, np.int64), depth)
    assert len(empty[0]) == 1 and len(empty[1]) == 1


def test_balanced_tree_holds_its_landmarks_in_their_slots():
    store = NodeStore(4, 4)  # grows on demand
    mu = np.random.default_rng(0).normal(size=(37, 2))
    root, depth = balanced_tree(store, mu, np.tile(np.eye(2), (37, 1, 1)))
    assert depth == 6
    leaves = tree_lookup(store.child, root, np.arange(64), depth)
    np.testing.assert_array_equal(store.leaf_mu[leaves[:37]], mu)
    assert np.all(leaves[37:] == 0)


# ------------------------------------------------------- variants against each other
def test_slot_leaves_is_tree_lookup_of_every_slot():
    store, versions, _ = random_history(3, M=5, n_slots=60)
    for roots, depth, _ in versions[::10]:
        want = tree_lookup(store.child, roots[:, None], np.arange(2**depth)[None, :], depth)
        np.testing.assert_array_equal(slot_leaves(store.child, roots, depth), want)


def test_path_copy_many_with_one_entry_per_tree_is_path_copy_to_the_row():
    store, versions, _ = random_history(4, M=6, n_slots=50)
    roots, depth, dense = versions[-1]
    M = len(roots)
    for slot in (0, 17, 2**depth - 1):
        leaves = 1000 + np.arange(M)
        want = path_copy(store.child, roots, slot, leaves, depth, store.n_nodes)
        got = path_copy_many(store.child, roots, np.arange(M), np.full(M, slot), leaves, depth, store.n_nodes)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("seed", range(3))
def test_path_copy_many_gives_the_maps_of_one_path_copy_per_entry_with_fewer_nodes(seed):
    store, versions, _ = random_history(10 + seed, M=5, n_slots=80)
    roots, depth, _ = versions[-1]
    rng = np.random.default_rng(seed)
    M, old = len(roots), slot_leaves(store.child, roots, depth)
    pairs = np.unique(rng.integers(0, M, 40) * 2**depth + rng.integers(0, 2**depth, 40))
    rng.shuffle(pairs)  # entries in any order
    particle, slots = pairs // 2**depth, pairs % 2**depth
    leaves = rng.integers(0, store.n_leaves, len(pairs))
    new_roots, rows = path_copy_many(store.child, roots, particle, slots, leaves, depth, store.n_nodes)
    child = np.concatenate([store.child, rows])
    one_by_one, seq_roots = store.child, roots.copy()
    for m, s, leaf in zip(particle, slots, leaves):
        r, new = path_copy(one_by_one, seq_roots[[m]], int(s), [leaf], depth, len(one_by_one))
        one_by_one, seq_roots[m] = np.concatenate([one_by_one, new]), r[0]
    np.testing.assert_array_equal(slot_leaves(child, new_roots, depth), slot_leaves(one_by_one, seq_roots, depth))
    np.testing.assert_array_equal(slot_leaves(child, roots, depth), old)  # the old trees are unchanged
    # Each tree copies each node on its entries' paths once: the distinct (tree, path prefix) pairs.
    prefixes = {(m, l, s >> (depth - l)) for m, s in zip(particle.tolist(), slots.tolist()) for l in range(depth)}
    assert len(rows) == len(prefixes) < len(one_by_one) - store.n_nodes
    untouched = np.setdiff1d(np.arange(M), particle)
    np.testing.assert_array_equal(new_roots[untouched], roots[untouched])


# ------------------------------------------------------------------- TreeMap
@pytest.mark.parametrize("N", [64, 1024, 8192])
def test_an_update_of_the_tree_map_creates_log2_n_nodes_per_particle(N):
    M = 5
    tree = filled(M, N)
    before = tree.store.n_nodes, tree.store.n_leaves
    tree.scatter(np.array([N // 3]), np.ones((M, 1, 2)), np.tile(np.eye(2), (M, 1, 1, 1)))
    assert tree.store.n_nodes - before[0] == M * int(np.log2(N))  # one path of D = log2 N internal nodes per particle
    assert tree.store.n_leaves - before[1] == M


def test_updated_returns_a_new_version_and_leaves_the_old_one():
    tree = TreeMap.empty(3, 8)
    tree.scatter(np.array([1, 5]), np.ones((3, 2, 2)), np.tile(np.eye(2), (3, 2, 1, 1)))
    new = tree.updated(np.array([5]), np.full((3, 1, 2), 7.0), np.tile(np.eye(2), (3, 1, 1, 1)))
    assert tree.gather(np.array([5]))[0][0, 0, 0] == 1.0
    assert new.gather(np.array([5]))[0][0, 0, 0] == 7.0
    np.testing.assert_array_equal(new.gather(np.array([1]))[0], tree.gather(np.array([1]))[0])
    gone = new.removed(np.array([1]), np.ones((3, 1), dtype=bool))
    assert not gone.gather(np.array([1]))[2].any() and new.gather(np.array([1]))[2].all()


def test_resampling_shares_the_maps_instead_of_copying():
    M, N = 50, 2000
    tree = filled(M, N)
    n_before = tree.store.n_nodes
    copy = tree.take(np.zeros(M, dtype=int))
    assert copy.store is tree.store and tree.store.n_nodes == n_before
    assert np.all(copy.roots == tree.roots[0])


def test_reserve_grows_the_trees_with_tree_insert_to_the_smallest_depth():
    tree = TreeMap.empty(2, 4)
    tree.scatter(np.array([3]), np.full((2, 1, 2), 3.0), np.tile(np.eye(2), (2, 1, 1, 1)))
    old = tree.take(np.arange(2))
    tree.reserve(1000)
    assert tree.capacity == 1024
    mu, _, exists = tree.gather(np.array([3, 999]))
    assert exists[:, 0].all() and not exists[:, 1].any() and mu[0, 0, 0] == 3.0
    assert old.capacity == 4 and old.gather(np.array([3]))[2].all()  # the old version keeps its depth


def test_compact_reclaims_what_no_particle_refers_to_and_keeps_the_maps():
    M, N = 20, 512
    tree = filled(M, N)
    tree.compact_factor = np.inf  # no automatic compaction here
    rng = np.random.default_rng(0)
    for _ in range(30):
        s = rng.choice(N, 5, replace=False)
        odds = rng.normal(size=(M, 5))
        tree.scatter(s, rng.normal(size=(M, 5, 2)), np.tile(np.eye(2), (M, 5, 1, 1)), odds=odds)
        tree = tree.take(np.zeros(M, dtype=int))  # every particle descends from particle 0
    before = tree.gather(np.arange(N)), tree.gather_odds(np.arange(N))
    n_before = tree.store.n_nodes
    tree.compact()
    # all particles share one map: N leaves and N - 1 internal nodes are alive
    assert tree.store.n_nodes == N and tree.store.n_leaves == N + 1 and n_before > 2 * N
    for a, b in zip(before[0], tree.gather(np.arange(N))):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(before[1], tree.gather_odds(np.arange(N)))


def test_a_filter_s_store_is_compacted_when_it_holds_its_factor_times_what_it_kept_last_time(monkeypatch):
    compactions, appended = [], []
    compact_method, add_nodes = TreeMap.compact, NodeStore.add_nodes

    def recorded(self):
        before = self.store.n_nodes
        compact_method(self)
        compactions.append((before, self.store.n_nodes, self.compact_factor))

    def counted(self, rows):
        appended.append(len(np.reshape(rows, (-1, 2))))
        return add_nodes(self, rows)

    monkeypatch.setattr(TreeMap, "compact", recorded)
    monkeypatch.setattr(NodeStore, "add_nodes", counted)
    res = run_fastslam(simulate(SyntheticWorld(n_steps=300), rng=2), FastSLAMConfig(30, map_backend="tree"), rng=0)
    assert np.isfinite(res.path).all() and len(compactions) >= 3
    kept = 1  # an empty store holds node 0
    for before, after, factor in compactions:
        assert factor * kept < before <= factor * kept + max(appended)
        kept = after
    assert sum(appended) > 3 * max(before for before, _, _ in compactions)  # most nodes ever made were reclaimed
