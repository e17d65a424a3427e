"""Public self-checks of lesson 1 (the basic filter).

A student calls, right after implementing a function::

    checks.run(checks1.check_sample_motion, sample_motion)

Each check runs the function on small inputs with known answers or checkable
properties (the Kalman update in its information form, normalisation,
resampling frequencies, the filter step against itself with other inputs) and
says *what* is wrong, never how to fix it by copying an answer.

A check of a function with several properties is made of parts, one per
property (``check_ekf_update`` runs :func:`ekf_update_mean_check`,
:func:`ekf_update_cov_check`, ...); the hidden test of a property runs the
public part of that property only, so that one mistake costs the points of
the property it breaks. The checks call a function only with the shapes its
docstring documents: a loop over particles is as welcome as array operations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.geometry import apply_motion, range_bearing, relative_motion, wrap_angle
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
    "sample_motion_moves_check",
    "sample_motion_rng_check",
    "check_ekf_update",
    "ekf_update_mean_check",
    "ekf_update_cov_check",
    "ekf_update_likelihood_check",
    "ekf_update_wrap_check",
    "check_low_variance_resample",
    "check_fastslam_step",
    "fastslam_step_weights_check",
    "fastslam_step_map_check",
    "fastslam_step_resampling_check",
    "check_run_filter",
    "run",
]


# ------------------------------------------------------------ motion model
def _motion_sigma(u: NDArray, alpha: NDArray) -> NDArray[np.float64]:
    """The standard deviations of PR table 5.6 (the check's own copy of the formula the lesson shows)."""
    a1, a2, a3, a4 = alpha
    r1, t, r2 = u
    return np.sqrt([a1 * r1**2 + a2 * t**2, a3 * t**2 + a4 * (r1**2 + r2**2), a1 * r2**2 + a2 * t**2])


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
    expected = _motion_sigma(u, alpha)
    if np.allclose(out, expected**2, rtol=1e-6):
        _fail("motion_std: these look like variances; return standard deviations (take the square root)")
    _close(out, expected, "motion_std(u=(0.5, 2, -0.3), alpha=(0.1, 0.01, 0.05, 0.02)) does not match the "
           "noise model of the table: check which alpha goes with which increment", rtol=1e-6)
    many = call(motion_std, np.tile(u, (4, 1)), alpha)
    _array(many, "motion_std(u of shape (4, 3), alpha)", (4, 3))


def sample_motion_moves_check(sample_motion: Callable) -> None:
    """Each particle moves by its own noisy copy of ``u``, in its own frame, with the model's spread."""
    M = 4000
    rng = np.random.default_rng(7)
    xy, heading = rng.uniform(-5, 5, (M, 2)), rng.uniform(-np.pi, np.pi, M)
    pose = np.column_stack([xy, heading])
    u = np.array([0.2, 1.0, -0.1])
    alpha = np.array([0.05, 0.01, 0.02, 0.01])
    out = _array(call(sample_motion, pose, u, alpha, np.random.default_rng(0)), f"sample_motion(pose ({M}, 3), ...)", (M, 3))
    exact = _array(call(sample_motion, pose, u, np.zeros(4), np.random.default_rng(0)), "sample_motion with alpha = 0", (M, 3))
    moved = apply_motion(pose, u)
    if not (np.allclose(exact[:, :2], moved[:, :2], atol=1e-9) and np.allclose(wrap_angle(exact[:, 2] - moved[:, 2]), 0, atol=1e-9)):
        _fail("sample_motion with zero noise (alpha = 0) should move every particle exactly by u, in its own frame "
              "(rot1, then trans, then rot2)")
    if np.any(np.abs(out[:, 2]) > np.pi + 1e-9):
        _fail("sample_motion: headings should be wrapped to [-pi, pi)")
    sampled = relative_motion(pose, out)  # the increments each particle was moved by
    if len(np.unique(np.round(sampled[:, 1], 9))) < M // 2:
        _fail("sample_motion: the particles moved (almost) identically. Every particle needs its own noise "
              "draw; one draw shared by all particles makes the whole cloud move as one")
    dev = sampled - u
    dev[:, [0, 2]] = wrap_angle(dev[:, [0, 2]])
    want = _motion_sigma(u, alpha)
    got = dev.std(axis=0)
    if np.any(np.abs(dev.mean(axis=0)) > 5 * want / np.sqrt(M)) or np.any(np.abs(got / want - 1) > 0.1):
        _fail("sample_motion: the increments (rot1, trans, rot2) the particles were moved by should scatter around u "
              "with the standard deviations motion_std(u, alpha), independently per particle: add that noise to u "
              "(not to the pose), then move each particle by its noisy u")
    corr = np.corrcoef(dev.T)
    if np.max(np.abs(corr - np.eye(3))) > 0.15:
        _fail("sample_motion: the noise of rot1, trans and rot2 should be drawn independently of each other "
              "(one standard normal number per increment and particle)")


def sample_motion_rng_check(sample_motion: Callable) -> None:
    """Inputs unchanged, and all randomness from the generator argument."""
    M = 200
    pose = np.tile([1.0, -2.0, 0.3], (M, 1))
    u = np.array([0.2, 1.0, -0.1])
    alpha = np.array([0.05, 0.01, 0.02, 0.01])
    out = _array(call(sample_motion, pose, u, alpha, np.random.default_rng(0),
                      pure="sample_motion changed its input arrays (`pose`?); return new poses instead"),
                 f"sample_motion(pose ({M}, 3), ...)", (M, 3))
    again = call(sample_motion, pose, u, alpha, np.random.default_rng(0))
    if not np.allclose(out, again):
        _fail("sample_motion gave different results for two generators with the same seed: draw all randomness "
              "from the `rng` argument (not from np.random.* functions)")


def check_sample_motion(sample_motion: Callable) -> None:
    """Shapes, inputs unchanged, independent draws with the model's spread, zero-noise motion, the generator argument."""
    sample_motion_rng_check(sample_motion)
    sample_motion_moves_check(sample_motion)


# ------------------------------------------------------------- EKF update
def _ekf_case() -> tuple[NDArray, ...]:
    """A landmark seen at an angle from a turned robot, with a correlated covariance (no bearing near +-pi)."""
    pose = np.array([1.0, -0.5, 0.7])
    mu = np.array([3.5, 2.5])
    Sigma = np.array([[0.30, 0.08], [0.08, 0.15]])
    z = range_bearing(pose, mu) + np.array([0.25, -0.04])
    return mu, Sigma, pose, z, np.diag([0.1**2, 0.02**2])


def _information_form(mu: NDArray, Sigma: NDArray, pose: NDArray, z: NDArray, Q: NDArray):
    """The posterior of the linearised update computed another way (information form), and S and the innovation."""
    H = numerical_jacobian(lambda m: range_bearing(pose, m), mu)
    nu = z - range_bearing(pose, mu)
    nu[1] = wrap_angle(nu[1])
    Sigma_post = np.linalg.inv(np.linalg.inv(Sigma) + H.T @ np.linalg.inv(Q) @ H)
    return mu + Sigma_post @ H.T @ np.linalg.inv(Q) @ nu, Sigma_post, H @ Sigma @ H.T + Q, nu


def _ekf_outputs(ekf_update: Callable, case: tuple, pure: bool | str = False) -> tuple[NDArray, NDArray, NDArray]:
    out = _tuple(call(ekf_update, *case, pure=pure), 3, "ekf_update")
    shape = np.shape(case[0])
    return (_array(out[0], "ekf_update's mu", shape), _array(out[1], "ekf_update's Sigma", shape[:-1] + (2, 2)),
            _array(out[2], "ekf_update's log_lik", shape[:-1]))


def ekf_update_mean_check(ekf_update: Callable) -> None:
    """The updated mean is the Kalman update's, for one landmark and for stacks; inputs unchanged."""
    Q = np.diag([0.1**2, 0.02**2])
    mu2, _, _ = _ekf_outputs(ekf_update, (np.array([5.0, 0.0]), np.diag([0.3, 0.3]), np.zeros(3), np.array([5.4, 0.02]), Q),
                             pure="ekf_update changed its input arrays (mu or Sigma?); return new arrays instead")
    if mu2[0] < 5.0 and mu2[1] < 0.0:
        _fail("ekf_update: a landmark measured farther away and to the left moved closer and to the right, away from "
              "the measurement: the innovation is z - z_hat (measured minus predicted)")
    if not (5.0 < mu2[0] < 5.4 + 1e-9 and 0.0 < mu2[1]):
        _fail("ekf_update: a landmark measured farther away and to the left should move away and to the left, "
              "part of the way towards the measurement")
    case = _ekf_case()
    mu, _, _ = _ekf_outputs(ekf_update, case)
    want, _, _, _ = _information_form(*case)
    if not np.allclose(mu, want, rtol=1e-6, atol=1e-8):
        _fail("ekf_update's updated mean is not the Kalman update of a landmark seen at an angle from a turned robot "
              "(check S = H Sigma H^T + Q, K = Sigma H^T S^-1 and mu + K (z - z_hat), with H = H_m)")
    out = _tuple(call(ekf_update, np.zeros((4, 3, 2)) + [3.0, 1.0], np.tile(np.eye(2), (4, 3, 1, 1)) * 0.2,
                      np.zeros((4, 1, 3)), np.ones((1, 3, 2)) * [3.1, 0.3], Q), 3, "ekf_update")
    _array(out[0], "mu for M = 4 particles and K = 3 landmarks", (4, 3, 2))
    _array(out[1], "Sigma for M = 4 particles and K = 3 landmarks", (4, 3, 2, 2))
    _array(out[2], "log_lik for M = 4 particles and K = 3 landmarks", (4, 3))
    stack = tuple(np.stack([a] * 3) for a in case[:4]) + (case[4],)
    mu3, _, _ = _ekf_outputs(ekf_update, stack)
    if not np.allclose(mu3, want, rtol=1e-6, atol=1e-8):
        _fail("ekf_update gives another mean for a stack of 3 equal landmarks than for one: every entry of a stack "
              "(..., 2) should get its own update")


def ekf_update_cov_check(ekf_update: Callable) -> None:
    """The updated covariance: symmetric, positive definite, smaller, and the Kalman update's."""
    case = _ekf_case()
    _, S2, _ = _ekf_outputs(ekf_update, case)
    _symmetric_pd(S2, "ekf_update's Sigma")
    if not np.all(np.linalg.eigvalsh(case[1] - S2) > -1e-12):
        _fail("ekf_update: a measurement can only reduce the uncertainty, but Sigma grew (Sigma' = (I - K H) Sigma)")
    _, want, _, _ = _information_form(*case)
    _close(S2, want, "ekf_update's updated covariance is not the Kalman update's (I - K H) Sigma for a landmark seen "
           "at an angle from a turned robot", rtol=1e-6, atol=1e-10)


def ekf_update_likelihood_check(ekf_update: Callable) -> None:
    """``log_lik`` is the logarithm of the 2D Gaussian density ``N(z; z_hat, S)``."""
    case = _ekf_case()
    _, _, ll = _ekf_outputs(ekf_update, case)
    _, _, S, nu = _information_form(*case)
    d2 = nu @ np.linalg.solve(S, nu)
    log_det = np.log(np.linalg.det(S))
    want = -0.5 * d2 - 0.5 * log_det - np.log(2 * np.pi)
    if np.isclose(ll, np.exp(want), rtol=1e-6, atol=1e-12):
        _fail("ekf_update's log_lik looks like the density N(z; z_hat, S) itself: return its logarithm (weights are "
              "kept as logarithms, so that products of many small numbers do not underflow)")
    if np.isclose(ll, want + np.log(2 * np.pi), rtol=1e-6, atol=1e-9):
        _fail("ekf_update's log_lik misses the constant of the 2D Gaussian's normalisation, -log(2 pi)")
    if np.isclose(ll, want + 0.5 * log_det, atol=1e-9) or np.isclose(ll, want - 0.5 * log_det, atol=1e-9):
        _fail("ekf_update's log_lik has the wrong log(det S) term: the normalisation is 1 / (2 pi sqrt(det S)), "
              "so its logarithm is -log(det S) / 2 - log(2 pi)")
    _close(ll, want, "ekf_update's log_lik is not log N(z; z_hat, S) with S = H Sigma H^T + Q (the squared "
           "Mahalanobis distance of the innovation, times -1/2, plus the normalisation)", rtol=1e-6, atol=1e-9)


def ekf_update_wrap_check(ekf_update: Callable) -> None:
    """A landmark behind the robot (bearings across +-pi) is updated as the same landmark in front would be."""
    Q = np.diag([0.1**2, 0.02**2])
    mu, Sigma = np.array([-5.0, 0.01]), np.eye(2) * 0.1
    behind = (mu, Sigma, np.zeros(3), np.array([5.0, -np.pi + 0.01]), Q)
    # The same scene with the robot turned around: every bearing moves by pi, nothing crosses +-pi.
    front = (mu, Sigma, np.array([0.0, 0.0, np.pi]), np.array([5.0, 0.01]), Q)
    # Only the wrap is checked here: values that are wrong in both scenes alike are the other parts' business.
    mu_b, _, ll_b = (np.asarray(o, dtype=float) for o in _tuple(call(ekf_update, *behind), 3, "ekf_update"))
    mu_f, _, ll_f = (np.asarray(o, dtype=float) for o in _tuple(call(ekf_update, *front), 3, "ekf_update"))
    same = mu_b.shape == mu_f.shape == (2,) and ll_b.shape == ll_f.shape == ()
    if not (same and np.allclose(mu_b, mu_f, atol=1e-8, equal_nan=True) and np.allclose(ll_b, ll_f, atol=1e-8, equal_nan=True)):
        _fail("ekf_update: a landmark behind the robot, measured at bearing -pi + 0.01 while predicted at +pi - 0.002, "
              "is updated differently from the same landmark seen from the robot turned around (it jumped far away "
              "or got another log_lik). The bearing innovation must be wrapped to [-pi, pi), everywhere it is used")


def check_ekf_update(ekf_update: Callable) -> None:
    """Mean, covariance and log-likelihood of the Kalman update, for one landmark and stacks; wrapped bearings."""
    ekf_update_mean_check(ekf_update)
    ekf_update_cov_check(ekf_update)
    ekf_update_likelihood_check(ekf_update)
    ekf_update_wrap_check(ekf_update)


# -------------------------------------------------------------- resampling
def check_low_variance_resample(low_variance_resample: Callable) -> None:
    """Indices in range, one-hot weights, unnormalised log-weights, counts close to ``M w``."""
    M = 8
    lw = np.log(np.array([1e-12, 1, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12, 1e-12]))
    idx = _array(call(low_variance_resample, lw, np.random.default_rng(0)), "low_variance_resample(log_w (8,), rng)", (M,))
    if idx.dtype.kind not in "iu":
        _fail("low_variance_resample should return integer indices of the particles to keep")
    if idx.min() < 0 or idx.max() >= M:
        _fail("low_variance_resample should return M integer indices in 0..M-1 (check where the pointers "
              "start and how far apart they are: all of them must lie in [0, 1))")
    if np.any(idx != 1):
        _fail("low_variance_resample: when particle 1 carries all the weight, every pick should be particle 1")
    w = np.array([0.05, 0.05, 0.4, 0.1, 0.1, 0.05, 0.05, 0.2])
    for offset, seeds in ((0.0, range(20)), (-700.0, range(3)), (3.0, range(3))):
        for seed in seeds:
            idx = np.asarray(call(low_variance_resample, np.log(w) + offset, np.random.default_rng(seed)))
            if idx.shape != (M,) or idx.dtype.kind not in "iu" or idx.min() < 0 or idx.max() >= M:
                _fail("low_variance_resample should return M integer indices in 0..M-1 (check where the pointers "
                      "start and how far apart they are: all of them must lie in [0, 1))")
            counts = np.bincount(idx, minlength=M)
            if np.any(np.abs(counts - M * w) >= 1.0 + 1e-9):
                if offset:
                    _fail(f"low_variance_resample picks other particles when all log-weights are shifted by {offset:g}: "
                          "it gets unnormalised log-weights (normalise them before using them as probabilities)")
                _fail(f"low_variance_resample picked particles {counts.tolist()} times for weights {w.tolist()} "
                      f"(M w = {(M * w).tolist()}). Low-variance resampling picks each particle floor(M w) or "
                      "ceil(M w) times: one random start, then M equally spaced pointers")


# ------------------------------------------------------------------ filter
def _step_world(M: int = 12) -> dict[str, Any]:
    """Particles around the true pose that have mapped landmarks 0-2 (not 3) where they are; observations of 0, 2, 3.

    The motion noise is zero, so every particle moves by ``u`` exactly and
    particle 0 (at the true pose) explains the observations best.
    """
    ang = np.linspace(0, 2 * np.pi, M - 1, endpoint=False)
    pose = np.zeros((M, 3))
    pose[1:, 0], pose[1:, 1] = 0.3 * np.cos(ang), 0.3 * np.sin(ang)
    pose[1:, 2] = 0.05 * np.where(np.arange(M - 1) % 2, 1.0, -1.0)
    lm = np.array([[4.0, 1.0], [3.0, -2.0], [6.0, 0.5], [5.0, 3.0]])
    N = len(lm)
    exists = np.ones((M, N), bool)
    exists[:, 3] = False
    mu = np.where(exists[..., None], lm[None], 0.0)
    Sigma = np.where(exists[..., None, None], np.eye(2) * 0.05, 0.0)
    u, slots = np.array([0.0, 0.5, 0.0]), np.array([0, 2, 3])
    z = range_bearing(apply_motion(np.zeros(3), u), lm[slots])
    return dict(pose=pose, log_w=np.full(M, -np.log(M)), mu=mu, Sigma=Sigma, exists=exists, u=u, z=z, slots=slots,
                alpha=np.zeros(4), Q=np.diag([0.1**2, 0.02**2]))


def _step(fastslam_step: Callable, world: dict, seed: int, threshold: float, pure: bool | str = False) -> tuple:
    w = world
    out = _tuple(call(fastslam_step, w["pose"], w["log_w"], w["mu"], w["Sigma"], w["exists"], w["u"], w["z"], w["slots"],
                      w["alpha"], w["Q"], np.random.default_rng(seed), threshold, pure=pure), 6, "fastslam_step")
    M, N = w["exists"].shape
    names = ["pose", "log_w", "mu", "Sigma", "exists"]
    shapes = [(M, 3), (M,), (M, N, 2), (M, N, 2, 2), (M, N)]
    res = tuple(_array(o, f"fastslam_step's {n}", s) for o, n, s in zip(out[:5], names, shapes))
    return res + (float(_array(out[5], "fastslam_step's n_eff", ())),)


def _never_resampled(pose: NDArray, moved: NDArray) -> None:
    """With ``resample_threshold = 0`` the particles are the moved ones, each once."""
    if not np.allclose(pose, moved, atol=1e-9) and len(np.unique(np.round(pose, 9), axis=0)) < len(pose):
        _fail("fastslam_step resampled with resample_threshold = 0, which means: never resample "
              "(resample only when N_eff < resample_threshold * M)")


def fastslam_step_weights_check(fastslam_step: Callable) -> None:
    """The motion, and the new weights: old weights times this step's likelihood, normalised; ``n_eff`` of them."""
    world = _step_world()
    M = len(world["pose"])
    pose, lw_u, *_, n_eff = _step(fastslam_step, world, 0, 0.0)
    _never_resampled(pose, apply_motion(world["pose"], world["u"]))
    if not np.allclose(pose, apply_motion(world["pose"], world["u"]), atol=1e-9):
        _fail("fastslam_step: without motion noise (alpha = 0) every particle should move by u (sample_motion)")
    if not np.isclose(np.exp(lw_u).sum(), 1.0):
        _fail("fastslam_step should return normalised log-weights (the sum of exp(log_w) is 1)")
    if np.allclose(lw_u, lw_u[0]):
        _fail("fastslam_step: the particles saw mapped landmarks from different poses but all kept the same weight: "
              "multiply each particle's weight by its measurement likelihood (add update_landmarks' log_lik to log_w)")
    if not np.isclose(n_eff, 1.0 / np.sum(np.exp(lw_u) ** 2), rtol=1e-6):
        _fail("fastslam_step's n_eff should be N_eff of this step's new weights, taken before resampling")
    prior = np.log(np.linspace(1.0, 3.0, M))
    lw_p = _step(fastslam_step, dict(world, log_w=prior), 0, 0.0)[1]
    diff = lw_p - lw_u - prior
    if np.allclose(lw_p, lw_u, atol=1e-9):
        _fail("fastslam_step: the new weights forget the old ones (other old weights gave the same new weights). "
              "Importance weights multiply over time: add the new log-likelihoods to log_w")
    if not np.allclose(diff, diff.mean(), atol=1e-8):
        _fail("fastslam_step: other old weights should change the new log-weights by exactly the old log-weights "
              "(plus a constant): weights multiply, so log-weights add (log_w + log_lik, not log_w * log_lik)")
    if int(np.argmax(lw_u)) != 0:
        _fail("fastslam_step: the particle whose pose explains the observations best did not get the largest weight "
              "(add the log-likelihood to log_w; do not subtract it)")


def fastslam_step_map_check(fastslam_step: Callable) -> None:
    """The observed landmarks are initialised or updated in every particle's map, the others kept; inputs unchanged."""
    M, N = 20, 5
    empty = dict(pose=np.zeros((M, 3)), log_w=np.full(M, -np.log(M)), mu=np.zeros((M, N, 2)), Sigma=np.zeros((M, N, 2, 2)),
                 exists=np.zeros((M, N), bool), u=np.array([0.0, 0.5, 0.0]), z=np.array([[3.0, 0.2], [4.0, -0.4]]),
                 slots=np.array([1, 3]), alpha=np.array([0.01, 0.001, 0.01, 0.001]), Q=np.diag([0.01, 0.001]))
    out = _step(fastslam_step, empty, 0, 0.5, pure="fastslam_step changed its input arrays; return new arrays instead")
    if not np.array_equal(out[4], np.tile([False, True, False, True, False], (M, 1))):
        _fail("fastslam_step: after observing landmarks 1 and 3, exactly those should exist in every particle's map")
    world = _step_world()
    pose, _, mu, Sigma, exists, _ = _step(fastslam_step, world, 0, 0.0)
    _never_resampled(pose, apply_motion(world["pose"], world["u"]))
    if not np.array_equal(exists, np.ones_like(exists)):
        _fail("fastslam_step: after the step every observed landmark should exist in every particle's map "
              "(set exists at `slots`)")
    if not (np.array_equal(mu[:, 1], world["mu"][:, 1]) and np.array_equal(Sigma[:, 1], world["Sigma"][:, 1])):
        _fail("fastslam_step changed a landmark that was not observed: only the slots `slots` change")
    shrunk = np.trace(Sigma[:, [0, 2]], axis1=-2, axis2=-1) < np.trace(world["Sigma"][:, [0, 2]], axis1=-2, axis2=-1)
    seen = range_bearing(pose, mu[:, 3])
    if not shrunk.all() or not np.allclose(seen, np.broadcast_to(world["z"][2], seen.shape), atol=1e-6):
        _fail("fastslam_step: the observed landmarks were not updated in the particles' maps: write update_landmarks' "
              "results back into mu and Sigma at `slots` (a re-observed landmark's covariance shrinks; a new one "
              "appears where its measurement puts it)")


def fastslam_step_resampling_check(fastslam_step: Callable) -> None:
    """Resampling when (and only when) N_eff is low: by the new weights, each pose with its map, weights reset."""
    world = _step_world()
    M = len(world["pose"])
    kept = _step(fastslam_step, world, 1, 0.0)  # the same step without resampling (no motion noise: same poses)
    res = _step(fastslam_step, world, 1, 1.0)
    if not np.allclose(res[1], -np.log(M)):
        _fail("fastslam_step: with resample_threshold 1 and unequal weights it should resample, and after "
              "resampling all weights are equal (log_w = -log M)")
    picks = np.zeros(M, int)
    for i in range(M):
        src = np.flatnonzero(np.all(np.isclose(kept[0], res[0][i], atol=1e-9), axis=1))
        if src.size == 0:
            _fail("fastslam_step: a resampled particle should be a copy of one of the moved particles")
        j = src[0]
        picks[j] += 1
        if not all(np.allclose(res[a][i], kept[a][j], atol=1e-9) for a in (2, 3, 4)):
            _fail("fastslam_step: resampling must keep each pose together with its own map: gather pose, mu, "
                  "Sigma and exists with the same indices")
    w = np.exp(kept[1] - kept[1].max())
    w /= w.sum()
    best = int(np.argmax(w))
    if picks[best] < np.floor(M * w[best]) - 1e-9:
        _fail("fastslam_step: the particle with the largest new weight was copied too rarely: resample with the "
              "weights of this step (after adding the log-likelihoods)")
    prior = np.log(np.linspace(1.0, 1.1, M))
    calm = dict(world, log_w=prior, z=np.zeros((0, 2)), slots=np.zeros(0, np.intp))
    lw = _step(fastslam_step, calm, 2, 0.5)[1]
    if not np.allclose(lw - lw.mean(), prior - prior.mean(), atol=1e-9):  # the weights kept (normalised or not)
        _fail("fastslam_step resampled while N_eff was above resample_threshold * M: resample only when "
              "N_eff falls below it")


def check_fastslam_step(fastslam_step: Callable) -> None:
    """Motion and weights, the map update, and resampling, on a step with mapped and new landmarks."""
    fastslam_step_map_check(fastslam_step)
    fastslam_step_weights_check(fastslam_step)
    fastslam_step_resampling_check(fastslam_step)


def check_run_filter(run_filter: Callable, log: Any, n_particles: int = 30, seconds: float = 120.0) -> None:
    """Shapes, and that the filter (your ``fastslam_step`` in the loop) beats dead reckoning on ``log``."""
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
        _fail(f"run_filter: the estimate (RMSE {e_est:.2f} m) is no better than dead reckoning (RMSE {e_dr:.2f} m); "
              "run_filter is provided, so look at fastslam_step and the functions it uses")
