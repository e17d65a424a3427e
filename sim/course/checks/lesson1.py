"""Public self-checks of lesson 1 (the basic filter).

A student calls, right after implementing a function::

    checks.run(checks1.check_sample_motion, sample_motion)

Each check runs the function on small inputs with known answers or checkable
properties (numerical Jacobians, normalisation, resampling frequencies) and
says *what* is wrong, never how to fix it by copying an answer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.geometry import apply_motion, range_bearing
from sim.course.checks.base import (
    _array,
    _close,
    _fail,
    _symmetric_pd,
    _tuple,
    call,
    numerical_jacobian,
    run,
)

__all__ = [
    "check_motion_std",
    "check_sample_motion",
    "check_measurement_jacobians",
    "check_landmark_init",
    "check_ekf_update",
    "check_update_landmarks",
    "check_normalize_log_weights",
    "check_effective_sample_size",
    "check_low_variance_resample",
    "check_fastslam_step",
    "check_run_filter",
    "numerical_jacobian",
    "run",
]


def _random_pose_landmark(rng: np.random.Generator, n: int = 1) -> tuple[NDArray, NDArray]:
    pose = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    ang = rng.uniform(-np.pi, np.pi, n)
    dist = rng.uniform(1.0, 8.0, n)
    mu = pose[:, :2] + np.column_stack([dist * np.cos(ang), dist * np.sin(ang)])
    return pose, mu


# ------------------------------------------------------------ motion model
def check_motion_std(motion_std: Callable) -> None:
    """Shapes, zero noise for no motion, and two values of PR table 5.6."""
    out = _array(call(motion_std, np.array([0.0, 0.0, 0.0]), np.array([0.1, 0.2, 0.3, 0.4])), "motion_std(u, alpha)", (3,))
    if np.any(out != 0):
        _fail("motion_std: no motion (u = 0) should have zero noise")
    u = np.array([0.5, 2.0, -0.3])
    alpha = np.array([0.1, 0.01, 0.05, 0.02])
    out = _array(call(motion_std, u, alpha), "motion_std(u, alpha)", (3,))
    if np.any(out < 0):
        _fail("motion_std returns standard deviations, which cannot be negative")
    # sqrt(a1 rot1^2 + a2 trans^2), sqrt(a3 trans^2 + a4 (rot1^2 + rot2^2)), sqrt(a1 rot2^2 + a2 trans^2)
    expected = np.array([0.25495097567963926, 0.45475268003608466, 0.22135943621178655])
    if np.allclose(out, expected**2, rtol=1e-6):
        _fail("motion_std: these look like variances; return standard deviations (take the square root)")
    _close(out, expected, "motion_std(u=(0.5, 2, -0.3), alpha=(0.1, 0.01, 0.05, 0.02)) does not match the "
           "noise model of the table: check which alpha goes with which increment", rtol=1e-6)
    many = call(motion_std, np.tile(u, (4, 1)), alpha)
    _array(many, "motion_std(u of shape (4, 3), alpha)", (4, 3))


def check_sample_motion(sample_motion: Callable) -> None:
    """Shapes, inputs unchanged, independent draws, zero-noise motion, the generator argument."""
    M = 200
    pose = np.tile([1.0, -2.0, 0.3], (M, 1))
    u = np.array([0.2, 1.0, -0.1])
    alpha = np.array([0.05, 0.01, 0.02, 0.01])
    out = _array(call(sample_motion, pose, u, alpha, np.random.default_rng(0),
                      pure="sample_motion changed its input arrays (`pose`?); return new poses instead"),
                 "sample_motion(pose (200, 3), ...)", (M, 3))
    if len(np.unique(out[:, 0])) < M // 2:
        _fail("sample_motion: the particles moved (almost) identically. Every particle needs its own noise "
              "draw; one draw shared by all particles makes the whole cloud move as one")
    exact = call(sample_motion, pose, u, np.zeros(4), np.random.default_rng(0))
    _close(exact, np.tile(apply_motion(pose[0], u), (M, 1)), "sample_motion with zero noise (alpha = 0) should move "
           "every particle exactly by u (rot1, then trans, then rot2)", atol=1e-9)
    again = call(sample_motion, pose, u, alpha, np.random.default_rng(0))
    if not np.allclose(out, again):
        _fail("sample_motion gave different results for two generators with the same seed: draw all randomness "
              "from the `rng` argument (not from np.random.* functions)")
    if np.any(np.abs(out[:, 2]) > np.pi + 1e-9):
        _fail("sample_motion: headings should be wrapped to [-pi, pi)")


# ------------------------------------------------------- measurement model
def check_measurement_jacobians(measurement_jacobians: Callable) -> None:
    """Shapes and agreement with numerical derivatives of ``h`` at random points."""
    rng = np.random.default_rng(1)
    pose, mu = _random_pose_landmark(rng, 3)
    for p, m in zip(pose, mu):
        out = _tuple(call(measurement_jacobians, p, m), 2, "measurement_jacobians")
        H_m = _array(out[0], "H_m", (2, 2))
        H_x = _array(out[1], "H_x", (2, 3))
        num_m = numerical_jacobian(lambda q: range_bearing(p, q), m)
        num_x = numerical_jacobian(lambda q: range_bearing(q, m), p)
        if np.allclose(H_m, num_m.T, atol=1e-5) and not np.allclose(H_m, num_m, atol=1e-5):
            _fail("H_m is transposed: row i holds the derivatives of measurement component i (range, bearing)")
        _close(H_m, num_m, "H_m = dh/dmu does not match the numerical derivative of h with respect to the landmark", atol=1e-5)
        _close(H_x, num_x, "H_x = dh/dx does not match the numerical derivative of h with respect to the pose", atol=1e-5)
    out = _tuple(call(measurement_jacobians, np.zeros((5, 1, 3)), np.ones((1, 4, 2)) * [3.0, 1.0]), 2, "measurement_jacobians")
    _array(out[0], "H_m for pose (5, 1, 3) and mu (1, 4, 2)", (5, 4, 2, 2))
    _array(out[1], "H_x for pose (5, 1, 3) and mu (1, 4, 2)", (5, 4, 2, 3))


def check_landmark_init(landmark_init: Callable) -> None:
    """The mean is seen at ``z`` from the pose; the covariance is symmetric positive definite."""
    Q = np.diag([0.1**2, 0.05**2])
    pose = np.array([1.0, 2.0, 0.5])
    z = np.array([4.0, -0.7])
    mu, Sigma = _tuple(call(landmark_init, pose, z, Q), 2, "landmark_init")
    mu = _array(mu, "mu", (2,))
    Sigma = _array(Sigma, "Sigma", (2, 2))
    _close(range_bearing(pose, mu), z, "landmark_init: from `pose`, the new landmark mean should be seen at exactly "
           "the measured range and bearing z (check the angle: heading + bearing)", atol=1e-9)
    _symmetric_pd(Sigma, "landmark_init's Sigma")
    # Far away, the bearing noise dominates: the ellipse is long across the line of sight.
    w, V = np.linalg.eigh(Sigma)
    across = np.array([-np.sin(pose[2] + z[1]), np.cos(pose[2] + z[1])])
    if abs(V[:, 1] @ across) < 0.9 or w[1] < 2 * w[0]:
        _fail("landmark_init's Sigma has the wrong shape: 4 m away with 0.05 rad bearing noise and 0.1 m range "
              "noise the uncertainty should be largest across the line of sight (map Q through the inverse of H_m)")
    mu, Sigma = _tuple(call(landmark_init, np.zeros((6, 1, 3)), np.tile(z, (1, 3, 1)), Q), 2, "landmark_init")
    _array(mu, "mu for pose (6, 1, 3) and z (1, 3, 2)", (6, 3, 2))
    _array(Sigma, "Sigma for pose (6, 1, 3) and z (1, 3, 2)", (6, 3, 2, 2))


def check_ekf_update(ekf_update: Callable) -> None:
    """Shapes, a move towards the measurement, shrinking symmetric covariance, wrapped bearings."""
    Q = np.diag([0.1**2, 0.02**2])
    pose = np.zeros(3)
    mu = np.array([5.0, 0.0])
    Sigma = np.diag([0.3, 0.3])
    z = np.array([5.4, 0.02])
    out = _tuple(call(ekf_update, mu, Sigma, pose, z, Q), 3, "ekf_update")
    mu2 = _array(out[0], "mu", (2,))
    S2 = _array(out[1], "Sigma", (2, 2))
    ll = _array(out[2], "log_lik", ())
    if not 5.0 < mu2[0] < 5.4 + 1e-9 or not 0.0 < mu2[1]:
        _fail("ekf_update: a landmark measured farther away and to the left should move away and to the left")
    _symmetric_pd(S2, "ekf_update's Sigma")
    if not np.all(np.linalg.eigvalsh(Sigma - S2) > -1e-12):
        _fail("ekf_update: a measurement can only reduce the uncertainty, but Sigma grew")
    if not ll < 5.0:
        _fail("ekf_update: log_lik should be the log of the Gaussian density N(z; z_hat, S)")
    # bearing near +-pi
    mu = np.array([-5.0, 0.01])
    z = np.array([5.0, -np.pi + 0.01])
    out = _tuple(call(ekf_update, mu, np.eye(2) * 0.1, pose, z, Q), 3, "ekf_update")
    if np.linalg.norm(np.asarray(out[0]) - mu) > 0.2:
        _fail("ekf_update: a landmark behind the robot, measured at bearing -pi + 0.01 while predicted at +pi - 0.002, "
              "jumped far away. Wrap the bearing innovation to [-pi, pi)")
    out = _tuple(call(ekf_update, np.zeros((4, 3, 2)) + [3.0, 1.0], np.tile(np.eye(2), (4, 3, 1, 1)) * 0.2,
                      np.zeros((4, 1, 3)), np.ones((1, 3, 2)) * [3.1, 0.3], Q), 3, "ekf_update")
    _array(out[0], "mu for M = 4 particles and K = 3 landmarks", (4, 3, 2))
    _array(out[1], "Sigma for M = 4 particles and K = 3 landmarks", (4, 3, 2, 2))
    _array(out[2], "log_lik for M = 4 particles and K = 3 landmarks", (4, 3))


def check_update_landmarks(update_landmarks: Callable) -> None:
    """New landmarks are initialised and weigh nothing; mapped ones are updated; inputs unchanged."""
    Q = np.diag([0.1**2, 0.02**2])
    M, K = 3, 2
    pose = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.1]])
    mu = np.zeros((M, K, 2))
    Sigma = np.zeros((M, K, 2, 2))
    exists = np.zeros((M, K), dtype=bool)
    z = np.array([[4.0, 0.3], [2.0, -1.0]])
    out = _tuple(call(update_landmarks, pose, mu, Sigma, exists, z, Q,
                      pure="update_landmarks changed its input arrays; return new arrays instead"), 3, "update_landmarks")
    mu1 = _array(out[0], "mu", (M, K, 2))
    S1 = _array(out[1], "Sigma", (M, K, 2, 2))
    ll = _array(out[2], "log_lik", (M,))
    _close(range_bearing(pose[:, None, :], mu1), np.broadcast_to(z, (M, K, 2)),
           "update_landmarks: a landmark seen for the first time should be initialised where its measurement puts it", atol=1e-9)
    _symmetric_pd(S1, "update_landmarks' Sigma")
    if np.any(ll != 0):
        _fail("update_landmarks: first sightings carry no information about the pose, so they must not change "
              "the weights (log_lik 0)")
    z2 = z + [0.05, 0.01]
    out = _tuple(call(update_landmarks, pose, mu1, S1, np.ones((M, K), bool), z2, Q), 3, "update_landmarks")
    ll = _array(out[2], "log_lik", (M,))
    if np.all(ll == 0):
        _fail("update_landmarks: re-observed landmarks should contribute their measurement likelihood to log_lik")
    if not np.all(np.trace(np.asarray(out[1]), axis1=-2, axis2=-1) < np.trace(S1, axis1=-2, axis2=-1)):
        _fail("update_landmarks: re-observed landmarks should be EKF-updated (their covariance shrinks)")


# ----------------------------------------------------------------- weights
def check_normalize_log_weights(normalize_log_weights: Callable) -> None:
    """Normalised in exp, differences kept, no overflow for large log-weights."""
    lw = np.log(np.array([1.0, 2.0, 3.0, 4.0]))
    out = _array(call(normalize_log_weights, lw), "normalize_log_weights(log_w (4,))", (4,))
    _close(np.exp(out), [0.1, 0.2, 0.3, 0.4], "normalize_log_weights should return log-weights whose exp sums to 1 "
           "(still logarithms, not linear weights)")
    big = np.array([-1000.0, -1001.0, -1002.0])
    out = call(normalize_log_weights, big)
    out = np.asarray(out, dtype=float)
    if out.shape != (3,) or not np.isfinite(out).all():
        _fail("normalize_log_weights([-1000, -1001, -1002]) gave nan or -inf: exp(-1000) underflows to 0. "
              "Subtract the largest log-weight before exponentiating (log-sum-exp)")
    _close(np.exp(out).sum(), 1.0, "normalize_log_weights([-1000, -1001, -1002]) is not normalised")


def check_effective_sample_size(effective_sample_size: Callable) -> None:
    """N_eff of uniform and of one-hot weights, and of unnormalised log-weights."""
    ess = call(effective_sample_size, np.zeros(10))
    _close(ess, 10.0, "effective_sample_size of 10 equal weights should be 10")
    ess = call(effective_sample_size, np.log(np.array([1.0, 1e-30, 1e-30, 1e-30])))
    _close(ess, 1.0, "effective_sample_size should be 1 when one particle carries all the weight", atol=1e-6)
    ess = call(effective_sample_size, np.log(np.array([2.0, 2.0, 4.0, 8.0])) + 50.0)
    _close(ess, 1.0 / np.sum((np.array([2, 2, 4, 8]) / 16.0) ** 2), "effective_sample_size should be 1 / sum(w^2) "
           "of the normalised weights (it gets unnormalised log-weights)")


def check_low_variance_resample(low_variance_resample: Callable) -> None:
    """Indices in range, one-hot weights, counts close to ``M w``."""
    M = 8
    lw = np.log(np.array([1e-12, 1, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12]))
    idx = _array(call(low_variance_resample, lw, np.random.default_rng(0)), "low_variance_resample(log_w (8,), rng)", (M,))
    if idx.dtype.kind not in "iu":
        _fail("low_variance_resample should return integer indices of the particles to keep")
    if np.any(idx != 1):
        _fail("low_variance_resample: when particle 1 carries all the weight, every pick should be particle 1")
    w = np.array([0.05, 0.05, 0.4, 0.1, 0.1, 0.05, 0.05, 0.2])
    for seed in range(20):
        idx = np.asarray(call(low_variance_resample, np.log(w), np.random.default_rng(seed)))
        if idx.shape != (M,) or idx.min() < 0 or idx.max() >= M:
            _fail("low_variance_resample should return M indices in 0..M-1")
        counts = np.bincount(idx, minlength=M)
        if np.any(np.abs(counts - M * w) >= 1.0 + 1e-9):
            _fail(f"low_variance_resample picked particles {counts.tolist()} times for weights {w.tolist()} "
                  f"(M w = {(M * w).tolist()}). Low-variance resampling picks each particle floor(M w) or "
                  "ceil(M w) times: one random start, then M equally spaced pointers")


# ------------------------------------------------------------------ filter
def check_fastslam_step(fastslam_step: Callable) -> None:
    """Shapes and normalised weights after one step with two new landmarks."""
    M, N = 20, 5
    rng = np.random.default_rng(0)
    pose = np.zeros((M, 3))
    log_w = np.full(M, -np.log(M))
    mu, Sigma, exists = np.zeros((M, N, 2)), np.zeros((M, N, 2, 2)), np.zeros((M, N), bool)
    args = (np.array([0.0, 0.5, 0.0]), np.array([[3.0, 0.2], [4.0, -0.4]]), np.array([1, 3]),
            np.array([0.01, 0.001, 0.01, 0.001]), np.diag([0.01, 0.001]), rng)
    out = _tuple(call(fastslam_step, pose, log_w, mu, Sigma, exists, *args,
                      pure="fastslam_step changed its input arrays; return new arrays instead"), 6, "fastslam_step")
    names = ["pose", "log_w", "mu", "Sigma", "exists", "n_eff"]
    shapes = [(M, 3), (M,), (M, N, 2), (M, N, 2, 2), (M, N), ()]
    for o, n, s in zip(out, names, shapes):
        _array(o, f"fastslam_step's {n}", s)
    if not np.allclose(np.exp(np.asarray(out[1], float)).sum(), 1.0):
        _fail("fastslam_step should return normalised log-weights")
    if not np.array_equal(np.asarray(out[4]), np.tile([False, True, False, True, False], (M, 1))):
        _fail("fastslam_step: after observing landmarks 1 and 3, exactly those should exist in every particle's map")


def check_run_filter(run_filter: Callable, log: Any, n_particles: int = 30, seconds: float = 30.0) -> None:
    """Shapes, and that the filter beats dead reckoning on ``log`` (needs ground truth)."""
    out = _tuple(call(run_filter, log, n_particles, np.random.default_rng(0), seconds=seconds), 3, "run_filter")
    T = log.n_steps
    est = _array(out[0], "run_filter's estimate", (T, 3))
    _array(out[1], "run_filter's n_eff", (T,))
    final = _tuple(out[2], 5, "run_filter's final particle set (pose, log_w, mu, Sigma, exists)")
    _array(final[0], "the final pose", (n_particles, 3))
    dr = log.dead_reckoning()
    e_est = np.sqrt(np.mean(np.sum((est[:, :2] - log.truth[:, :2]) ** 2, axis=1)))
    e_dr = np.sqrt(np.mean(np.sum((dr[:, :2] - log.truth[:, :2]) ** 2, axis=1)))
    if not e_est < e_dr:
        _fail(f"run_filter: the estimate (RMSE {e_est:.2f} m) is no better than dead reckoning (RMSE {e_dr:.2f} m)")
