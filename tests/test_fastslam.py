"""The reference FastSLAM filters (known data association)."""

import re

import numpy as np
import pytest

from sim.synthetic import SyntheticWorld, simulate
from solutions import models as m
from solutions.association import chi2_gate
from solutions.fastslam import FastSLAM, FastSLAMConfig, run_fastslam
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


@pytest.mark.parametrize("backend", ["dense", "tree"])
def test_the_filter_steps_exactly_as_lesson_1s_loop(backend):
    """FastSLAM 1.0's step is lesson 1's: the class and lesson 1's run_filter (same seed) agree bit for bit.

    run_filter resamples in every step where N_eff is low, the last one included, as FastSLAM.step does.
    """
    from solutions.lesson1 import run_filter

    log = simulate(SyntheticWorld(n_landmarks=15, n_steps=120), rng=2)
    frames = []
    estimate, n_eff, (pose, log_w, mu, Sigma, exists) = run_filter(
        log, 20, np.random.default_rng(5), callback=lambda k, *particles: frames.append(particles))
    f = FastSLAM(FastSLAMConfig(20, map_backend=backend), log.initial_pose, log.alpha, log.Q, np.random.default_rng(5))
    resampled = 0
    for k in range(log.n_steps):
        info = f.step(log.u[k], *log.observations(k))
        resampled += info.resampled
        assert info.n_eff == n_eff[k]
        np.testing.assert_array_equal(f.pose, frames[k][0])
        np.testing.assert_array_equal(f.log_w, frames[k][1])
        np.testing.assert_array_equal(f.mean_and_cov()[0], estimate[k])
    assert 0 < resampled < log.n_steps
    slot_of = {int(i): n for n, i in enumerate(log.landmark_id)}  # run_filter's slots (sim.log.landmark_slots)
    for i in range(20):
        ids, mu_i, Sigma_i = f.landmarks(i)
        cols = [slot_of[int(j)] for j in ids]
        assert sorted(cols) == np.flatnonzero(exists[i]).tolist()
        np.testing.assert_array_equal(mu_i, mu[i, cols])
        np.testing.assert_array_equal(Sigma_i, Sigma[i, cols])


def test_fastslam_step_with_threshold_zero_never_resamples():
    M = 8
    args = (np.zeros((M, 3)), np.linspace(-30, 0, M), np.zeros((M, 1, 2)), np.zeros((M, 1, 2, 2)), np.zeros((M, 1), bool))
    out = m.fastslam_step(*args, [0, 1.0, 0], np.array([[3.0, 0.1]]), np.array([0]), np.full(4, 0.01), np.diag([0.01, 0.001]),
                          np.random.default_rng(0), resample_threshold=0.0)
    assert out[5] < 2  # N_eff: almost one particle carries the weight
    np.testing.assert_allclose(out[1], m.normalize_log_weights(args[1]))  # a first sighting: weights kept, no resampling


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


# ------------------------------------------------------------ the gate's tail
def test_gated_log_likelihood_tails():
    gate, det = chi2_gate(0.999), np.full(5, 0.3)
    d2 = np.array([0.0, 1.0, gate, gate + 1.0, 4 * gate])
    gauss = -0.5 * d2 - 0.5 * np.log(det) - m.LOG_2PI
    for tail in ("flat", "huber"):
        ll = m.gated_log_likelihood(d2, det, gate, tail)
        np.testing.assert_allclose(ll[:3], gauss[:3])  # the Gaussian inside the gate
        assert np.all(ll[3:] > gauss[3:])  # a heavier tail beyond it
    flat = m.gated_log_likelihood(d2, det, gate, "flat")
    np.testing.assert_allclose(flat[3:], flat[2])
    huber = m.gated_log_likelihood(d2, det, gate, "huber")
    assert np.all(np.diff(huber) < 0)  # keeps falling beyond the gate
    # continuous in value and slope (in the Mahalanobis distance d) at the gate
    d = np.sqrt(gate) + np.array([-1e-6, 1e-6])
    ll = m.gated_log_likelihood(d**2, det[:2], gate, "huber")
    np.testing.assert_allclose(np.diff(ll) / 2e-6, -np.sqrt(gate), rtol=1e-4)
    np.testing.assert_allclose(huber[4], -0.5 * (2 * np.sqrt(gate * 4 * gate) - gate) - 0.5 * np.log(0.3) - m.LOG_2PI)
    with pytest.raises(ValueError, match="tail"):
        m.gated_log_likelihood(d2, det, gate, "cauchy")
    with pytest.raises(ValueError, match="gate_tail"):
        FastSLAMConfig(gate_tail="cauchy")


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_huber_tail_pulls_a_drifted_cloud_back_where_the_flat_tail_ignores_it(variant):
    """All particles beyond the gate of a correct sighting: only the Huber tail still tells them apart."""
    weights = {}
    for tail in ("flat", "huber"):
        f = make_filter(M=3, variant=variant, gate=chi2_gate(0.999), gate_tail=tail)
        f.alpha = np.zeros(4)
        f.update([0, 0, 0], [[3.0, 0.0]], [1])  # landmark at (3, 0)
        _, mu0, _ = f.landmarks(0)
        f.pose = np.array([[0.0, 1.0, 0.0], [0.0, 2.0, 0.0], [0.0, 3.0, 0.0]])  # drifted 1, 2, 3 m
        f.alpha = np.full(4, 1e-12)
        f.update([0, 0, 0], [[3.0, 0.0]], [1])  # seen again from the true pose (0, 0, 0)
        _, mu1, _ = f.landmarks(0)
        if variant == "1.0":
            np.testing.assert_allclose(mu0, mu1)  # the gated sighting leaves the landmark alone
        weights[tail] = np.exp(f.log_w)
    # flat: only det S differs, which even favours the particle farthest away
    np.testing.assert_allclose(weights["flat"], 1 / 3, rtol=0.1)
    assert weights["flat"][0] <= weights["flat"][2]
    assert weights["huber"][0] > weights["huber"][1] > weights["huber"][2]
    assert weights["huber"][0] > 10 * weights["huber"][2]


# ------------------------------------------------------------ real data (skips without it)
def _mrclam_log(robot, **kw):
    from sim.datasets import find_data_root, load_mrclam

    try:
        folder = find_data_root() / "mrclam" / "MRCLAM_Dataset6"
    except FileNotFoundError as e:
        pytest.skip(f"public data sets not available: {e}")
    if not folder.is_dir():
        pytest.skip(f"data set folder {folder} is missing")
    return load_mrclam(folder, robot, **kw)


#: The Dataset 6 calibration (``calibrate_mrclam`` on robots 2-5 gives 0.2 s, (0.956, 0.952), depth, 1.039).
_MRCLAM_CALIBRATION = dict(command_delay=0.2, odometry_scale=(0.95, 0.95), range_is_depth=True, range_scale=1.039)


@pytest.mark.data
def test_real_mrclam_robot3_the_flat_gate_locks_in_the_huber_tail_recovers():
    from solutions.evaluate import score_run

    log = _mrclam_log(3, **_MRCLAM_CALIBRATION)
    rmse = {}
    for tail in ("flat", "huber"):
        cfg = FastSLAMConfig(100, "1.0", gate=chi2_gate(0.999), gate_tail=tail, keep_history=False)
        rmse[tail] = score_run(log, run_fastslam(log, cfg, rng=0)).path_rmse
    # the measured figures: benchmarks/RESULTS.md, section fastslam.real (robot 3, calibrated)
    assert rmse["flat"] > 2.0
    assert rmse["huber"] < 0.6


@pytest.mark.data
def test_real_mrclam_robot1_fastslam2_under_0_3_m():
    from solutions.evaluate import score_run

    log = _mrclam_log(1, **_MRCLAM_CALIBRATION)
    cfg = FastSLAMConfig(20, "2.0", gate=chi2_gate(0.999), keep_history=False, Q=tuple(map(tuple, 4 * log.Q)))
    s = score_run(log, run_fastslam(log, cfg, rng=0))
    assert s.path_rmse < 0.27  # benchmarks/RESULTS.md, section fastslam.real (robot 1, calibrated, 2.0 M=20 Qx4)
    assert s.path_rmse < 0.2 * s.dr_rmse


def test_the_score_reports_the_steps_inside_the_nees_bound(log):
    from solutions.evaluate import format_score, score_run
    from sim.metrics import nees, nees_summary

    result = run_fastslam(log, FastSLAMConfig(n_particles=20), 0)
    score = score_run(log, result)
    v = nees(result.mean, result.cov + 1e-12 * np.eye(3), log.truth)
    assert score.nees_inside == nees_summary(v, 3, 0.99).inside and 0.0 <= score.nees_inside <= 1.0
    assert re.search(rf"steps in the 99 % NEES bound \(99 % = consistent\) +{100 * score.nees_inside:.0f} %", format_score(score))
