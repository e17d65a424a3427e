"""The shared persistent tree map (lesson 2's data structure) against the dense reference."""

import numpy as np
import pytest

from sim.synthetic import SyntheticWorld, simulate
from solutions.fastslam import FastSLAMConfig, run_fastslam
from solutions.maps import DenseMap
from solutions.tree import TreeMap


def random_ops(seed, M=12, steps=150):
    """Apply the same random inserts, updates (masked, shared and per-particle slots) and resamplings to both maps."""
    rng = np.random.default_rng(seed)
    tree, dense = TreeMap.empty(M, 4), DenseMap.empty(M, 4)
    history = []
    for _ in range(steps):
        if rng.random() < 0.75:
            N = int(rng.integers(10, 300))
            tree.reserve(N)
            dense.reserve(N)
            K = int(rng.integers(1, 9))
            slots = rng.choice(N, K, replace=False) if rng.random() < 0.5 else np.stack([rng.choice(N, K, replace=False) for _ in range(M)])
            mu, Sigma = rng.normal(size=(M, K, 2)), rng.normal(size=(M, K, 2, 2))
            mask = rng.random((M, K)) < 0.7 if rng.random() < 0.5 else None
            history.append((tree.take(np.arange(M)), dense.take(np.arange(M))))
            tree.scatter(slots, mu, Sigma, mask)
            dense.scatter(slots, mu, Sigma, mask)
        else:
            idx = np.sort(rng.integers(0, M, M))
            tree, dense = tree.take(idx), dense.take(idx)
    return tree, dense, history


def assert_same(tree, dense):
    slots = np.arange(dense.capacity)
    mu_t, Sigma_t, ex_t = tree.gather(slots)
    mu_d, Sigma_d, ex_d = dense.gather(slots)
    np.testing.assert_array_equal(ex_t, ex_d)
    np.testing.assert_array_equal(mu_t[ex_d], mu_d[ex_d])
    np.testing.assert_array_equal(Sigma_t[ex_d], Sigma_d[ex_d])


@pytest.mark.parametrize("seed", range(4))
def test_lookups_agree_with_dense_after_random_inserts_updates_and_resampling(seed):
    tree, dense, _ = random_ops(seed)
    assert_same(tree, dense)
    for i in range(tree.n_particles):
        s_t, mu_t, _ = tree.particle(i)
        s_d, mu_d, _ = dense.particle(i)
        np.testing.assert_array_equal(s_t, s_d)
        np.testing.assert_array_equal(mu_t, mu_d)


def test_every_earlier_version_stays_unchanged():
    tree, dense, history = random_ops(11)
    assert len(history) > 50
    for t, d in history:
        assert_same(t, d)


def test_updated_returns_a_new_version_and_leaves_the_old_one():
    tree = TreeMap.empty(3, 8)
    tree.scatter(np.array([1, 5]), np.ones((3, 2, 2)), np.tile(np.eye(2), (3, 2, 1, 1)))
    new = tree.updated(np.array([5]), np.full((3, 1, 2), 7.0), np.tile(np.eye(2), (3, 1, 1, 1)))
    assert tree.gather(np.array([5]))[0][0, 0, 0] == 1.0
    assert new.gather(np.array([5]))[0][0, 0, 0] == 7.0
    np.testing.assert_array_equal(new.gather(np.array([1]))[0], tree.gather(np.array([1]))[0])


@pytest.mark.parametrize("N", [64, 1024, 8192])
def test_an_update_creates_about_log2_n_nodes(N):
    M = 5
    tree = TreeMap.empty(M, N)
    tree.scatter(np.arange(N), np.zeros((M, N, 2)), np.tile(np.eye(2), (M, N, 1, 1)))
    before = tree.arena.n_nodes, tree.arena.n_leaves
    tree.scatter(np.array([N // 3]), np.ones((M, 1, 2)), np.tile(np.eye(2), (M, 1, 1, 1)))
    new_nodes = tree.arena.n_nodes - before[0]
    assert new_nodes == M * int(np.log2(N))  # one path of D = log2 N internal nodes per particle
    assert tree.arena.n_leaves - before[1] == M


def test_resampling_shares_the_maps_instead_of_copying():
    M, N = 50, 2000
    tree = TreeMap.empty(M, N)
    tree.scatter(np.arange(N), np.zeros((M, N, 2)), np.tile(np.eye(2), (M, N, 1, 1)))
    n_before = tree.arena.n_nodes
    copy = tree.take(np.zeros(M, dtype=int))
    assert copy.arena is tree.arena and tree.arena.n_nodes == n_before
    assert np.all(copy.roots == tree.roots[0])


def test_unreferenced_nodes_are_reclaimed():
    M, N = 20, 512
    tree = TreeMap.empty(M, N)
    tree.scatter(np.arange(N), np.zeros((M, N, 2)), np.tile(np.eye(2), (M, N, 1, 1)))
    rng = np.random.default_rng(0)
    for _ in range(30):
        s = rng.choice(N, 5, replace=False)
        tree.scatter(s, rng.normal(size=(M, 5, 2)), np.tile(np.eye(2), (M, 5, 1, 1)))
        tree = tree.take(np.zeros(M, dtype=int))  # every particle descends from particle 0
    slots = np.arange(N)
    before = tree.gather(slots)
    live_nodes, live_leaves = tree.live_counts()
    assert tree.arena.n_nodes > 2 * live_nodes  # plenty of garbage
    tree.compact()
    assert tree.arena.n_nodes == live_nodes + 1 and tree.arena.n_leaves == live_leaves + 1
    # all particles share one map: N leaves and N - 1 internal nodes are alive
    assert live_leaves == N and live_nodes == N - 1
    after = tree.gather(slots)
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)


def test_the_arena_compacts_itself_while_a_filter_runs():
    log = simulate(SyntheticWorld(n_steps=400), rng=2)
    res = run_fastslam(log, FastSLAMConfig(30, map_backend="tree"), rng=0)
    assert np.isfinite(res.path).all()


def test_reserve_keeps_slot_numbers():
    tree = TreeMap.empty(2, 4)
    tree.scatter(np.array([3]), np.full((2, 1, 2), 3.0), np.tile(np.eye(2), (2, 1, 1, 1)))
    tree.reserve(1000)
    assert tree.capacity >= 1000
    mu, _, ex = tree.gather(np.array([3, 999]))
    assert ex[:, 0].all() and not ex[:, 1].any() and mu[0, 0, 0] == 3.0


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_tree_backed_filter_matches_dense_backed_filter(variant):
    log = simulate(SyntheticWorld(n_steps=250), rng=5)
    a = run_fastslam(log, FastSLAMConfig(40, variant, map_backend="dense"), rng=9)
    b = run_fastslam(log, FastSLAMConfig(40, variant, map_backend="tree"), rng=9)
    np.testing.assert_array_equal(a.path, b.path)
    np.testing.assert_array_equal(a.landmark_id, b.landmark_id)
    np.testing.assert_array_equal(a.landmark_mu, b.landmark_mu)
    np.testing.assert_array_equal(a.landmark_Sigma, b.landmark_Sigma)


def test_masked_out_entries_may_repeat_a_written_slot():
    """Padding entries (masked out) that repeat a slot must not undo the write to it."""
    M = 3
    for first_masked in (True, False):
        tree, dense = TreeMap.empty(M, 8), DenseMap.empty(M, 8)
        slots = np.array([[0, 0, 2]] * M)
        mask = np.array([[first_masked, not first_masked, True]] * M)
        mu = np.arange(M * 3 * 2, dtype=float).reshape(M, 3, 2) + 1
        Sigma = np.tile(np.eye(2), (M, 3, 1, 1))
        tree.scatter(slots, mu, Sigma, mask)
        dense.scatter(slots, mu, Sigma, mask)
        assert_same(tree, dense)
        tree.remove(slots, np.array([[False, True, False]] * M))
        dense.remove(slots, np.array([[False, True, False]] * M))
        assert_same(tree, dense)
