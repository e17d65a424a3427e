"""The map backends (solutions.maps.MapBackend): the same properties of DenseMap and TreeMap.

Every test but the last runs once per backend. A small dictionary model (one
dict per particle: slot -> landmark) says what a map must hold after any
sequence of writes, removals and resamplings.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from sim.synthetic import SyntheticWorld, simulate
from solutions.fastslam import FastSLAMConfig, run_fastslam
from solutions.maps import DenseMap, MapBackend
from solutions.tree import TreeMap

pytestmark = pytest.mark.fast


@pytest.fixture(params=[DenseMap, TreeMap], ids=lambda cls: cls.__name__)
def backend(request) -> type:
    return request.param


class Model:
    """What the maps must hold: ``maps[m][slot] = (mu, Sigma, odds)``."""

    def __init__(self, M: int):
        self.maps: list[dict] = [{} for _ in range(M)]

    def scatter(self, slots, mu, Sigma, mask=None, odds=None):
        M, K = mu.shape[:2]
        slots = np.broadcast_to(slots, (M, K))
        for m in range(M):
            for k in range(K):
                if mask is None or mask[m, k]:
                    s = int(slots[m, k])
                    o = self.maps[m].get(s, (None, None, 0.0))[2] if odds is None else float(odds[m, k])
                    self.maps[m][s] = (mu[m, k].copy(), Sigma[m, k].copy(), o)

    def remove(self, slots, mask):
        slots = np.broadcast_to(slots, mask.shape)
        for m, k in zip(*np.nonzero(mask)):
            self.maps[m].pop(int(slots[m, k]), None)

    def take(self, idx) -> "Model":
        new = Model(0)
        new.maps = [dict(self.maps[i]) for i in idx]
        return new


def assert_holds(maps, model: Model) -> None:
    """``maps`` holds exactly the model's landmarks, read through every read method of the protocol."""
    M, N = maps.n_particles, maps.capacity
    assert M == len(model.maps)
    want_exists = np.zeros((M, N), dtype=bool)
    want_mu, want_Sigma, want_odds = np.zeros((M, N, 2)), np.zeros((M, N, 2, 2)), np.zeros((M, N))
    for m, held in enumerate(model.maps):
        for s, (mu_s, Sigma_s, odds_s) in held.items():
            want_exists[m, s], want_mu[m, s], want_Sigma[m, s], want_odds[m, s] = True, mu_s, Sigma_s, odds_s
    mu, Sigma, exists = maps.gather(np.arange(N))
    np.testing.assert_array_equal(exists, want_exists)
    np.testing.assert_array_equal(mu[exists], want_mu[exists])
    np.testing.assert_array_equal(Sigma[exists], want_Sigma[exists])
    np.testing.assert_array_equal(maps.gather_odds(np.arange(N)), want_odds)  # 0 where no landmark is
    mu_all, exists_all = maps.all_landmarks()
    np.testing.assert_array_equal(exists_all, want_exists)
    np.testing.assert_array_equal(mu_all[exists], want_mu[exists])
    for m in range(M):
        p_slots, p_mu, p_Sigma = maps.particle(m)
        np.testing.assert_array_equal(p_slots, np.flatnonzero(want_exists[m]))
        np.testing.assert_array_equal(p_mu, want_mu[m, p_slots])
        np.testing.assert_array_equal(p_Sigma, want_Sigma[m, p_slots])


def landmarks(rng, M: int, K: int):
    return rng.normal(size=(M, K, 2)), rng.normal(size=(M, K, 2, 2))


def test_both_implement_the_protocol_with_its_signatures(backend):
    assert isinstance(backend.empty(3), MapBackend)
    for name, member in vars(MapBackend).items():
        if name.startswith("_"):
            continue
        if isinstance(member, property):
            assert isinstance(getattr(backend, name), property), name
        else:
            want = inspect.signature(getattr(MapBackend, name)).parameters
            assert inspect.signature(getattr(backend, name)).parameters == want, name


def test_empty_maps_hold_nothing(backend):
    maps = backend.empty(4, capacity=10)
    assert maps.n_particles == 4 and maps.capacity >= 10
    assert_holds(maps, Model(4))
    assert isinstance(maps.nbytes(), int) and maps.nbytes() > 0


def test_gather_after_scatter_reads_what_was_written(backend):
    rng = np.random.default_rng(0)
    M = 5
    maps, model = backend.empty(M, 16), Model(M)
    for slots in (np.array([3, 0, 9]), np.stack([rng.choice(16, 4, replace=False) for _ in range(M)])):
        mu, Sigma = landmarks(rng, M, slots.shape[-1])
        maps.scatter(slots, mu, Sigma)
        model.scatter(slots, mu, Sigma)
        assert_holds(maps, model)
        got_mu, got_Sigma, exists = maps.gather(slots)
        np.testing.assert_array_equal(got_mu, mu)
        np.testing.assert_array_equal(got_Sigma, Sigma)
        assert exists.all()


def test_a_masked_scatter_writes_only_its_entries_and_padding_may_repeat_a_written_slot(backend):
    rng = np.random.default_rng(1)
    M = 3
    for first_masked in (True, False):
        maps, model = backend.empty(M, 8), Model(M)
        slots = np.array([[0, 0, 2]] * M)  # entries 0 and 1 share a slot; one of them is padding
        mask = np.array([[first_masked, not first_masked, True]] * M)
        mu, Sigma = landmarks(rng, M, 3)
        maps.scatter(slots, mu, Sigma, mask)
        model.scatter(slots, mu, Sigma, mask)
        assert_holds(maps, model)
        gone = np.array([[False, True, False]] * M)
        maps.remove(slots, gone)
        model.remove(slots, gone)
        assert_holds(maps, model)


def test_odds_are_stored_kept_by_a_write_without_odds_and_cleared_by_removal(backend):
    rng = np.random.default_rng(2)
    M = 4
    maps, model = backend.empty(M, 8), Model(M)
    slots = np.array([1, 6])
    mu, Sigma = landmarks(rng, M, 2)
    maps.scatter(slots, mu, Sigma)  # new landmarks without odds: 0
    model.scatter(slots, mu, Sigma)
    odds = rng.normal(size=(M, 2))
    for m in (maps, model):
        m.scatter(slots, mu, Sigma, odds=odds)
        m.scatter(slots, mu + 1.0, Sigma)  # keeps the odds
    assert_holds(maps, model)
    mask = np.array([[True, False]] * M)
    maps.remove(slots, mask)
    model.remove(slots, mask)
    maps.scatter(slots, mu, Sigma, mask=mask)  # slot 1 again, a new landmark: odds 0
    model.scatter(slots, mu, Sigma, mask=mask)
    assert_holds(maps, model)


def test_reserve_keeps_every_landmark_in_its_slot(backend):
    rng = np.random.default_rng(3)
    M = 3
    maps, model = backend.empty(M, 4), Model(M)
    mu, Sigma = landmarks(rng, M, 2)
    maps.scatter(np.array([3, 1]), mu, Sigma)
    model.scatter(np.array([3, 1]), mu, Sigma)
    for capacity in (2, 4, 5, 1000):
        maps.reserve(capacity)
        assert maps.capacity >= capacity
        assert_holds(maps, model)
    mu, Sigma = landmarks(rng, M, 1)
    maps.scatter(np.array([999]), mu, Sigma)
    model.scatter(np.array([999]), mu, Sigma)
    assert_holds(maps, model)


def test_slots_beyond_the_capacity_are_an_error(backend):
    maps = backend.empty(2, 8)
    with pytest.raises(IndexError):
        maps.gather(np.array([maps.capacity]))


def test_take_gives_maps_that_later_writes_to_either_side_leave_unchanged(backend):
    rng = np.random.default_rng(4)
    M = 4
    maps, model = backend.empty(M, 8), Model(M)
    slots = np.stack([rng.choice(8, 3, replace=False) for _ in range(M)])
    mu, Sigma = landmarks(rng, M, 3)
    maps.scatter(slots, mu, Sigma)
    model.scatter(slots, mu, Sigma)
    idx = np.array([2, 2, 0])
    taken, taken_model = maps.take(idx), model.take(idx)
    assert taken.n_particles == 3
    assert_holds(taken, taken_model)
    mu, Sigma = landmarks(rng, 3, 1)
    taken.scatter(np.array([5]), mu, Sigma)  # particles 0 and 1 of the copy share a parent: each writes its own
    taken_model.scatter(np.array([5]), mu, Sigma)
    assert_holds(taken, taken_model)
    assert_holds(maps, model)
    maps.remove(slots, np.ones(slots.shape, dtype=bool))
    model.remove(slots, np.ones(slots.shape, dtype=bool))
    assert_holds(maps, model)
    assert_holds(taken, taken_model)


def test_gather_returns_copies(backend):
    maps = backend.empty(2, 4)
    maps.scatter(np.array([1]), np.ones((2, 1, 2)), np.ones((2, 1, 2, 2)))
    mu, Sigma, _ = maps.gather(np.array([1]))
    mu[:] = 7.0
    Sigma[:] = 7.0
    mu, Sigma, _ = maps.gather(np.array([1]))
    assert np.all(mu == 1.0) and np.all(Sigma == 1.0)


@pytest.mark.parametrize("seed", range(3))
def test_random_writes_removals_and_resamplings_agree_with_the_model_and_snapshots_persist(backend, seed):
    """Snapshots (``take`` of every particle) stay what they were: the tree shares them, the dense map copies."""
    rng = np.random.default_rng(seed)
    M = 6
    maps, model = backend.empty(M, 4), Model(M)
    snapshots = []
    for _ in range(60):
        op = rng.random()
        if op < 0.2:
            idx = np.sort(rng.integers(0, M, M))
            maps, model = maps.take(idx), model.take(idx)
            continue
        N = int(rng.integers(4, 150))
        maps.reserve(N)
        K = int(rng.integers(1, 6))
        if rng.random() < 0.5:
            slots = rng.choice(N, K, replace=False)
        else:
            slots = np.stack([rng.choice(N, K, replace=False) for _ in range(M)])
        mask = rng.random((M, K)) < 0.7 if rng.random() < 0.5 else None
        if op < 0.35:
            mask = np.ones((M, K), dtype=bool) if mask is None else mask
            maps.remove(slots, mask)
            model.remove(slots, mask)
        else:
            mu, Sigma = landmarks(rng, M, K)
            odds = rng.normal(size=(M, K)) if rng.random() < 0.5 else None
            maps.scatter(slots, mu, Sigma, mask, odds)
            model.scatter(slots, mu, Sigma, mask, odds)
        snapshots.append((maps.take(np.arange(M)), model.take(range(M))))
    assert_holds(maps, model)
    for snapshot, snapshot_model in snapshots:
        assert_holds(snapshot, snapshot_model)


@pytest.mark.parametrize("variant, association", [("1.0", "known"), ("2.0", "known"), ("1.0", "ml")])
def test_the_filter_gives_the_same_estimates_on_either_backend(variant, association):
    log = simulate(SyntheticWorld(n_steps=150), rng=5)
    runs = [run_fastslam(log, FastSLAMConfig(30, variant, association=association, map_backend=b), rng=9)
            for b in ("dense", "tree")]
    for field in ("path", "landmark_id", "landmark_mu", "landmark_Sigma"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field), err_msg=field)
