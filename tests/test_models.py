"""The reference pieces students write in lesson 1: properties, not just 'it ran'."""

import numpy as np
import pytest

from sim.geometry import apply_motion, wrap_angle
from solutions import models as m


def numerical_jacobian(f, x, eps=1e-6):
    x = np.asarray(x, float)
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        diff = f(x + d) - f(x - d)
        diff[..., 1] = wrap_angle(diff[..., 1]) if diff.shape[-1] == 2 else diff[..., 1]
        cols.append(diff / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("seed", range(5))
def test_measurement_jacobians_match_numerical(seed):
    rng = np.random.default_rng(seed)
    pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)])
    mu = pose[:2] + rng.uniform(1, 6, 2) * rng.choice([-1, 1], 2)
    H_m, H_x = m.measurement_jacobians(pose, mu)
    np.testing.assert_allclose(H_m, numerical_jacobian(lambda q: m.measurement_model(pose, q), mu), atol=1e-6)
    np.testing.assert_allclose(H_x, numerical_jacobian(lambda p: m.measurement_model(p, mu), pose), atol=1e-6)


def test_measurement_jacobians_broadcast_over_particles_and_landmarks():
    rng = np.random.default_rng(1)
    pose = rng.normal(size=(7, 1, 3))
    mu = rng.normal(size=(1, 4, 2)) * 5
    H_m, H_x = m.measurement_jacobians(pose, mu)
    assert H_m.shape == (7, 4, 2, 2) and H_x.shape == (7, 4, 2, 3)
    H_m1, H_x1 = m.measurement_jacobians(pose[3, 0], mu[0, 2])
    np.testing.assert_allclose(H_m[3, 2], H_m1)
    np.testing.assert_allclose(H_x[3, 2], H_x1)


def test_motion_jacobian_matches_numerical():
    pose = np.array([1.0, -2.0, 0.7])
    u = np.array([0.3, 1.5, -0.2])
    V = m.motion_jacobian(pose, u)
    np.testing.assert_allclose(V, numerical_jacobian(lambda q: apply_motion(pose, q), u), atol=1e-6)


def test_landmark_init_inverts_the_measurement_and_maps_the_noise():
    pose = np.array([1.0, 2.0, 0.5])
    z = np.array([4.0, -0.3])
    Q = np.diag([0.1**2, 0.02**2])
    mu, Sigma = m.landmark_init(pose, z, Q)
    np.testing.assert_allclose(m.measurement_model(pose, mu), z, atol=1e-12)
    H_m, _ = m.measurement_jacobians(pose, mu)
    np.testing.assert_allclose(H_m @ Sigma @ H_m.T, Q, atol=1e-12)
    assert np.allclose(Sigma, Sigma.T) and np.all(np.linalg.eigvalsh(Sigma) > 0)


def test_ekf_update_equals_the_closed_form_for_a_linear_case():
    """Robot at the origin looking along x, landmark straight ahead: range is x, bearing is y/x.

    Near the linearisation point the model is linear, H = diag(1, 1/x), and
    the update must equal the textbook Kalman update.
    """
    pose = np.zeros(3)
    mu = np.array([5.0, 0.0])
    Sigma = np.diag([0.5, 0.8])
    Q = np.diag([0.2, 0.01])
    z = np.array([5.3, 0.0])
    mu2, Sigma2, ll = m.ekf_update(mu, Sigma, pose, z, Q)
    H = np.diag([1.0, 1.0 / 5.0])
    S = H @ Sigma @ H.T + Q
    K = Sigma @ H.T @ np.linalg.inv(S)
    np.testing.assert_allclose(mu2, mu + K @ (z - [5.0, 0.0]))
    np.testing.assert_allclose(Sigma2, (np.eye(2) - K @ H) @ Sigma, atol=1e-12)
    nu = z - [5.0, 0.0]
    expected = -0.5 * nu @ np.linalg.solve(S, nu) - 0.5 * np.log(np.linalg.det(S)) - np.log(2 * np.pi)
    assert ll == pytest.approx(expected)


def test_ekf_update_1d_range_only_fusion():
    """Range along x only: the x-variance fuses like two scalar Gaussians."""
    pose = np.zeros(3)
    mu = np.array([4.0, 0.0])
    Sigma = np.diag([0.3, 1e-9])
    Q = np.diag([0.6, 1e6])  # bearing carries no information
    mu2, Sigma2, _ = m.ekf_update(mu, Sigma, pose, np.array([4.9, 0.0]), Q)
    var = 1 / (1 / 0.3 + 1 / 0.6)
    assert Sigma2[0, 0] == pytest.approx(var, rel=1e-6)
    assert mu2[0] == pytest.approx(4.0 + var / 0.6 * 0.9, rel=1e-6)


def test_bearing_innovation_wraps_at_the_pi_crossing():
    pose = np.array([0.0, 0.0, 0.0])
    mu = np.array([-5.0, 0.01])  # bearing just below +pi
    z = np.array([5.0, -np.pi + 0.01])  # measured just above -pi
    nu = m.innovation(z, m.measurement_model(pose, mu))
    assert abs(nu[1]) < 0.05
    mu2, _, _ = m.ekf_update(mu, np.eye(2) * 0.1, pose, z, np.diag([0.01, 0.001]))
    assert np.linalg.norm(mu2 - mu) < 0.2


def test_covariances_stay_symmetric_positive_definite_after_many_updates():
    rng = np.random.default_rng(3)
    Q = np.diag([0.05**2, 0.01**2])
    true = np.array([3.0, 4.0])
    pose = np.zeros((200, 3))
    pose[:, :2] = rng.uniform(-4, 4, (200, 2))
    pose[:, 2] = rng.uniform(-np.pi, np.pi, 200)
    mu, Sigma = m.landmark_init(pose[0], m.measurement_model(pose[0], true), Q)
    for p in pose[1:]:
        z = m.measurement_model(p, true) + rng.normal(0, [0.05, 0.01])
        mu, Sigma, _ = m.ekf_update(mu, Sigma, p, z, Q)
        assert np.array_equal(Sigma, Sigma.T)
        assert np.all(np.linalg.eigvalsh(Sigma) > 0)
    assert np.linalg.norm(mu - true) < 0.05
    assert np.trace(Sigma) < 1e-3


def _ekf_case(seed, n=200):
    """Random landmarks, covariances, poses and measurements, some far off (outliers for a gate)."""
    rng = np.random.default_rng(seed)
    pose = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    mu = pose[:, :2] + rng.uniform(1, 8, (n, 1)) * np.column_stack([np.cos(a := rng.uniform(-np.pi, np.pi, n)), np.sin(a)])
    A = rng.normal(0, 0.3, (n, 2, 2))
    Sigma = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(2)
    Q = np.array([[0.04, 0.002], [0.002, 0.003]])
    z = m.measurement_model(pose, mu) + rng.normal(0, [0.2, 0.05], (n, 2)) * rng.choice([1, 1, 1, 30], (n, 1))
    return mu, Sigma, pose, z, Q


@pytest.mark.parametrize("tail", ["huber", "flat"])
def test_the_gated_ekf_update_is_the_lessons_update_inside_the_gate_and_none_outside(tail):
    mu, Sigma, pose, z, Q = _ekf_case(4)
    gate = 13.8
    mu1, Sigma1, ll1 = m.ekf_update(mu, Sigma, pose, z, Q)
    mu2, Sigma2, ll2 = m.ekf_update(mu, Sigma, pose, z, Q, gate=gate, tail=tail)
    nu = m.innovation(z, m.measurement_model(pose, mu))
    H, _ = m.measurement_jacobians(pose, mu)
    S = H @ Sigma @ np.swapaxes(H, -1, -2) + Q
    d2 = np.einsum("ni,nij,nj->n", nu, np.linalg.inv(S), nu)
    inside = d2 <= gate
    assert 10 < inside.sum() < len(inside) - 10
    np.testing.assert_array_equal(mu2[inside], mu1[inside])
    np.testing.assert_array_equal(Sigma2[inside], Sigma1[inside])
    np.testing.assert_allclose(ll2[inside], ll1[inside], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(mu2[~inside], mu[~inside])  # an outlier leaves its landmark alone
    np.testing.assert_array_equal(Sigma2[~inside], Sigma[~inside])
    assert np.all(ll2[~inside] > ll1[~inside])  # ... and costs less than the Gaussian says
    np.testing.assert_allclose(ll2, m.gated_log_likelihood(d2, np.linalg.det(S), gate, tail), rtol=1e-9)


def test_the_kits_likelihood_pieces_agree_with_the_lessons_ekf_update():
    """mahalanobis2, outlier_gate and gated_log_likelihood (gate None) against ekf_update's log_lik."""
    mu, Sigma, pose, z, Q = _ekf_case(5)
    _, _, ll = m.ekf_update(mu, Sigma, pose, z, Q)
    nu = m.innovation(z, m.measurement_model(pose, mu))
    H, _ = m.measurement_jacobians(pose, mu)
    S = H @ Sigma @ np.swapaxes(H, -1, -2) + Q
    S_inv, det = np.linalg.inv(S), np.linalg.det(S)
    d2 = m.mahalanobis2(nu, S_inv)
    np.testing.assert_allclose(m.gated_log_likelihood(d2, det), ll, rtol=1e-10)
    inside, ll_gated = m.outlier_gate(nu, S_inv, det, np.inf, "flat")
    assert inside.all()
    np.testing.assert_allclose(ll_gated, ll, rtol=1e-10)


def test_association_likelihoods_are_the_ekf_updates_likelihoods_of_every_pairing():
    """Lesson 3's likelihood of every (observation, landmark) pair is lesson 1's EKF likelihood of that pair."""
    from solutions.association import association_log_likelihoods

    mu, Sigma, pose, z, Q = _ekf_case(6, n=12)
    M, C, K = 3, 4, 4
    pose, mu, Sigma, z = pose[:M], mu.reshape(M, C, 2), Sigma.reshape(M, C, 2, 2), z[:K]
    valid = np.ones((M, C), bool)
    ll, d2 = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, np.inf)
    _, _, want = m.ekf_update(mu[:, None], Sigma[:, None], pose[:, None, None], z[None, :, None], Q)
    assert ll.shape == want.shape == (M, K, C)
    np.testing.assert_allclose(ll, want, rtol=1e-10)
    nu = m.innovation(z[None, :, None], m.measurement_model(pose[:, None, None], mu[:, None]))
    H, _ = m.measurement_jacobians(pose[:, None], mu)
    S_inv = np.linalg.inv(H @ Sigma @ np.swapaxes(H, -1, -2) + Q)
    np.testing.assert_allclose(d2, m.mahalanobis2(nu, S_inv[:, None]), rtol=1e-10)


def test_sample_motion_draws_independent_noise_per_particle_with_the_model_spread():
    rng = np.random.default_rng(0)
    pose = np.zeros((20000, 3))
    u = np.array([0.2, 1.0, -0.1])
    alpha = np.array([0.05, 0.01, 0.02, 0.01])
    out = m.sample_motion(pose, u, alpha, rng)
    assert len(np.unique(out[:, 0])) == len(out)
    # compare the empirical covariance with the linearised model covariance
    R = m.motion_covariance(pose[0], u, alpha)
    emp = np.cov(np.c_[out[:, :2], wrap_angle(out[:, 2])].T)
    np.testing.assert_allclose(emp, R, rtol=0.1, atol=2e-4)
    np.testing.assert_allclose(out.mean(axis=0), apply_motion(pose[0], u), atol=0.01)


def test_normalize_log_weights_never_gives_nan():
    lw = m.normalize_log_weights([-1e9, -1e9 - 1, -1e9 - 2])
    assert np.isfinite(lw).all() and np.exp(lw).sum() == pytest.approx(1)
    lw = m.normalize_log_weights([-np.inf, -np.inf])
    np.testing.assert_allclose(np.exp(lw), [0.5, 0.5])
    lw = m.normalize_log_weights([0.0, -np.inf])
    np.testing.assert_allclose(np.exp(lw), [1.0, 0.0])


def test_effective_sample_size_extremes():
    assert m.effective_sample_size(np.zeros(50)) == pytest.approx(50)
    assert m.effective_sample_size(np.r_[0.0, np.full(49, -np.inf)]) == pytest.approx(1)


def test_low_variance_resampling_frequencies_match_the_weights():
    rng = np.random.default_rng(42)
    w = np.array([0.5, 0.25, 0.125, 0.0625, 0.0625, 0.0])
    counts = np.zeros(len(w))
    draws = 2000
    for _ in range(draws):
        idx = m.low_variance_resample(np.log(np.maximum(w, 1e-300)), rng)
        assert len(idx) == len(w)
        counts += np.bincount(idx, minlength=len(w))
    freq = counts / (draws * len(w))
    np.testing.assert_allclose(freq, w, atol=0.01)
    # low variance: each particle is chosen floor(M w) or ceil(M w) times
    for _ in range(100):
        c = np.bincount(m.low_variance_resample(np.log(np.maximum(w, 1e-300)), rng), minlength=len(w))
        assert np.all(c >= np.floor(len(w) * w)) and np.all(c <= np.ceil(len(w) * w))


def test_low_variance_resampling_of_uniform_weights_keeps_every_particle():
    rng = np.random.default_rng(0)
    idx = m.low_variance_resample(np.zeros(100), rng)
    np.testing.assert_array_equal(idx, np.arange(100))
