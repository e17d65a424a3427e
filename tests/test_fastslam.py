"""The reference FastSLAM filters (known data association)."""

import numpy as np
import pytest

from sim.synthetic import SyntheticWorld, simulate
from solutions import models as m
from solutions.fastslam import FastSLAM, FastSLAMConfig, chi2_gate, run_fastslam
from solutions.maps import DenseMap


@pytest.fixture(scope="module")
def log():
    return simulate(SyntheticWorld(n_steps=400), rng=7)


def rmse_xy(a, b):
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def make_filter(M=5, variant="1.0", seed=0, **kw):
    cfg = FastSLAMConfig(n_particles=M, variant=variant, **kw)
    return FastSLAM(cfg, [0, 0, 0], [0.01, 0.001, 0.01, 0.001], np.diag([0.01, 0.001]), np.random.default_rng(seed))


def test_weights_multiply_over_several_observations_in_one_step():
    f = make_filter(M=4)
    f.update([0, 0, 0], [[3, 0.2], [4, -0.5]], [1, 2])  # initialise both landmarks
    f.pose = f.pose + np.random.default_rng(1).normal(0, 0.05, f.pose.shape)
    pose, mu_map, Sigma_map = f.pose.copy(), f.map.mu.copy(), f.map.Sigma.copy()
    log_w0 = f.log_w.copy()
    z = np.array([[3.1, 0.25], [3.9, -0.45]])
    # expected: sum of the two single-observation log-likelihoods from the same poses
    ll = sum(m.ekf_update(mu_map[:, j], Sigma_map[:, j], pose, z[j], f.Q)[2] for j in range(2))
    f.alpha = np.zeros(4)  # no motion noise: poses stay as set
    f.update([0, 0, 0], z, [1, 2])
    np.testing.assert_allclose(f.log_w, m.normalize_log_weights(log_w0 + ll), atol=1e-12)


def test_first_sightings_do_not_change_the_weights():
    f = make_filter(M=6)
    f.update([0.1, 1.0, 0.0], [[3, 0.2]], [5])
    np.testing.assert_allclose(f.log_w, np.full(6, -np.log(6)))
    assert f.map.exists[:, 0].all()


def test_resampled_particles_share_nothing_mutable():
    f = make_filter(M=4)
    f.update([0, 1.0, 0], [[3, 0.2], [5, 1.0]], [0, 1])
    f.resample(np.array([2, 2, 2, 3]))
    before = f.map.mu[1].copy(), f.map.Sigma[1].copy(), f.pose[1].copy()
    # change particle 0's copy of the map and pose only
    f.map.scatter(np.array([0]), np.full((4, 1, 2), 99.0), np.tile(np.eye(2), (4, 1, 1, 1)), mask=np.array([[True], [False], [False], [False]]))
    f.pose[0] += 1.0
    np.testing.assert_array_equal(f.map.mu[1], before[0])
    np.testing.assert_array_equal(f.map.Sigma[1], before[1])
    np.testing.assert_array_equal(f.pose[1], before[2])
    assert not np.shares_memory(f.map.mu[0], f.map.mu[1])


def test_dense_map_take_copies():
    dm = DenseMap.empty(3, capacity=2)
    other = dm.take(np.array([0, 0, 1]))
    other.mu[0, 0] = 5
    assert dm.mu[0, 0, 0] == 0 and other.mu[1, 0, 0] == 0


def test_repeated_id_in_one_step_is_applied_sequentially():
    f = make_filter(M=3)
    f.update([0, 0, 0], [[3, 0.2], [3.02, 0.21]], [4, 4])
    assert len(f.landmark_ids) == 1
    _, mu, Sigma = f.landmarks(0)
    assert mu.shape == (1, 2)
    # the second sighting updated the freshly initialised landmark
    _, Sigma_once = m.landmark_init(np.zeros(3), [3, 0.2], f.Q)
    assert np.trace(Sigma[0]) < np.trace(Sigma_once)


def test_negative_ids_are_ignored_with_known_association():
    f = make_filter(M=3)
    f.update([0, 0, 0], [[3, 0.2], [2, 0.1]], [-1, 7])
    assert f.landmark_ids == [7]


@pytest.mark.parametrize("variant,M", [("1.0", 50), ("2.0", 10)])
def test_end_to_end_accuracy_on_a_fixed_log(log, variant, M):
    dr = rmse_xy(log.dead_reckoning(), log.truth)
    res = run_fastslam(log, FastSLAMConfig(n_particles=M, variant=variant), rng=1)
    err = rmse_xy(res.path, log.truth)
    assert dr > 2.0, "the fixed log must drift for the test to mean anything"
    assert err < 0.35 * dr
    map_err = np.linalg.norm(res.landmark_mu - log.landmark_xy[res.landmark_id], axis=1)
    assert np.median(map_err) < 1.0
    assert np.all(np.isfinite(res.n_eff)) and np.all(res.n_eff >= 1 - 1e-9)
    # covariances of every mapped landmark symmetric positive definite
    assert np.allclose(res.landmark_Sigma, np.swapaxes(res.landmark_Sigma, 1, 2))
    assert np.all(np.linalg.eigvalsh(res.landmark_Sigma) > 0)


def test_fastslam2_proposal_samples_the_posterior_that_fastslam1_weights():
    """With a precisely known map, the poses FastSLAM 2.0 draws (equal weights)
    follow the same posterior as FastSLAM 1.0's weighted motion samples."""
    from sim.geometry import range_bearing
    from sim.metrics import particle_mean_cov

    Q = np.diag([0.1**2, 0.02**2])
    alpha = [0.01, 0.005, 0.02, 0.005]
    landmarks = np.array([[4.0, 1.0], [3.0, -2.0], [6.0, 0.5]])
    u = np.array([0.1, 1.0, -0.05])
    z = range_bearing(np.array([1.05, 0.12, 0.02]), landmarks)
    stats = {}
    for variant in ("1.0", "2.0"):
        f = FastSLAM(FastSLAMConfig(n_particles=40000, variant=variant, resample_threshold=0), [0, 0, 0], alpha, Q, np.random.default_rng(0))
        f.update([0, 0, 0], range_bearing(np.zeros(3), landmarks), [0, 1, 2])
        f.map.mu[:, :3], f.map.Sigma[:, :3] = landmarks, np.eye(2) * 1e-4
        f.update(u, z, [0, 1, 2])
        stats[variant] = particle_mean_cov(f.pose, f.log_w), m.effective_sample_size(f.log_w)
    (mean1, cov1), neff1 = stats["1.0"]
    (mean2, cov2), neff2 = stats["2.0"]
    np.testing.assert_allclose(mean2, mean1, atol=0.01)
    np.testing.assert_allclose(np.sqrt(np.diag(cov2)), np.sqrt(np.diag(cov1)), rtol=0.1)
    assert neff2 > 0.99 * 40000 > 4 * neff1  # 2.0 wastes no samples


def test_run_is_deterministic_for_a_seed(log):
    short = log.head(100)
    a = run_fastslam(short, FastSLAMConfig(n_particles=20), rng=3)
    b = run_fastslam(short, FastSLAMConfig(n_particles=20), rng=3)
    np.testing.assert_array_equal(a.path, b.path)
    np.testing.assert_array_equal(a.landmark_mu, b.landmark_mu)


def test_history_traces_the_best_particles_ancestry(log):
    res = run_fastslam(log.head(120), FastSLAMConfig(n_particles=30, resample_threshold=1.0), rng=0)
    assert res.resampled[:-1].any()
    assert not res.resampled[-1]
    i = int(np.argmax(res.log_w[-1]))
    np.testing.assert_allclose(res.path[-1], res.particles[-1, i], atol=1e-5)
    # every step of the path is a particle of that step
    for k in range(0, 120, 17):
        d = np.abs(res.particles[k] - res.path[k]).sum(axis=1)
        assert d.min() < 1e-4


def test_gate_rejects_an_outlier_without_moving_the_landmark():
    f = make_filter(M=3, gate=chi2_gate(0.999))
    f.alpha = np.zeros(4)
    f.update([0, 0, 0], [[3, 0.2]], [1])
    _, mu0, _ = f.landmarks(0)
    f.update([0, 0, 0], [[8, -1.0]], [1])  # wildly wrong
    _, mu1, _ = f.landmarks(0)
    np.testing.assert_allclose(mu0, mu1)
    assert np.all(np.isfinite(f.log_w))


def test_config_validation():
    with pytest.raises(ValueError, match="variant"):
        FastSLAMConfig(variant="3.0")
    with pytest.raises(ValueError, match="n_particles"):
        FastSLAMConfig(n_particles=0)
