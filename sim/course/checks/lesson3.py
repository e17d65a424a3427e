"""Public self-checks of lesson 3 (data association), in the style of :mod:`sim.course.checks`.

A student calls, right after implementing a function::

    from sim.course.checks import lesson3 as checks3
    checks.run(checks3.check_association_log_likelihoods, association_log_likelihoods, gate=da.gate)

Each check tests a few hand-made cases and says what is wrong, never how to
copy an answer. The instructor's hidden grading checks run these too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.course.checks.base import _array, _fail, _tuple, call
from sim.geometry import range_bearing

__all__ = [
    "check_association_log_likelihoods",
    "check_associate",
    "check_update_existence",
    "check_fastslam_step_unknown",
    "one_particle_map",
]

#: Measurement noise of the hand-made cases: 10 cm in range, about 1.1 degrees in bearing.
Q_CHECK = np.diag([0.1**2, 0.02**2])


def one_particle_map(landmarks: Any, sigma: float = 0.05) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """One particle at the origin (heading 0) whose map holds ``landmarks (N, 2)`` with round covariances."""
    mu = np.asarray(landmarks, dtype=float)[None]
    N = mu.shape[1]
    Sigma = np.tile(np.eye(2) * sigma**2, (1, N, 1, 1))
    return np.zeros((1, 3)), mu, Sigma, np.ones((1, N), dtype=bool)


def _ll(f: Callable, pose, mu, Sigma, exists, z, Q, gate) -> tuple[NDArray, NDArray]:
    out = _tuple(call(f, pose, mu, Sigma, exists, z, Q, gate, pure="association_log_likelihoods changed its input arrays "
                      "(pose, mu, Sigma, exists or z); return new arrays instead"), 2, "association_log_likelihoods")
    M, N = exists.shape
    K = len(z)
    ll = np.asarray(out[0], dtype=float)
    d2 = np.asarray(out[1], dtype=float)
    for a, name in ((ll, "log_lik"), (d2, "d2")):
        if a.shape != (M, K, N):
            _fail(f"association_log_likelihoods' {name} should have shape (M, K, N) = {(M, K, N)}, got {a.shape}")
        if np.isnan(a).any():
            _fail(f"association_log_likelihoods' {name} holds nan values")
    return ll, d2


# ----------------------------------------------------------- likelihoods
def check_association_log_likelihoods(association_log_likelihoods: Callable, gate: float) -> None:
    """Shapes, the nearer landmark, the gate, unmapped slots and inputs unchanged.

    ``gate``: the lesson's gate (``AssociationConfig().gate``, 99.9 % of correct pairings inside).
    """
    f = association_log_likelihoods
    pose, mu, Sigma, exists = one_particle_map([[5.0, -0.3], [5.0, 0.3]])
    z = range_bearing(pose[0], np.array([[5.0, 0.1], [2.0, 3.0]]))  # near landmark 1; far from both
    ll, d2 = _ll(f, pose, mu, Sigma, exists, z, Q_CHECK, gate)
    if not (np.all(d2 >= 0) and np.all(np.isfinite(d2))):
        _fail("association_log_likelihoods: d2 is a squared distance of mapped landmarks: finite and not negative")
    if not ll[0, 0, 1] > ll[0, 0, 0]:
        _fail("association_log_likelihoods: an observation at (5.0, 0.1) should be more likely to come from the "
              "landmark at (5, 0.3) than from the one at (5, -0.3)")
    if not np.all(np.isneginf(ll[0, 1])):
        _fail("association_log_likelihoods: an observation 3 m away from every landmark should be outside the gate "
              "(log_lik -inf)")
    if not np.isfinite(ll[0, 0, 1]):
        _fail("association_log_likelihoods: an observation 0.2 m from a landmark should be inside the gate")
    if not ll[0, 0, 1] < 5.0:
        _fail("association_log_likelihoods: log_lik should be the log of a Gaussian density N(z; z_hat, S)")
    # An unmapped slot is never a candidate.
    exists2 = np.array([[True, False]])
    ll2, d22 = _ll(f, pose, mu, Sigma, exists2, z, Q_CHECK, gate)
    if not (np.all(np.isneginf(ll2[..., 1])) and np.all(np.isposinf(d22[..., 1]))):
        _fail("association_log_likelihoods: a slot with exists False holds no landmark: log_lik -inf and d2 inf there")
    # Several particles, several observations.
    M, N = 4, 3
    pose = np.column_stack([np.linspace(0, 0.3, M), np.zeros(M), np.zeros(M)])
    mu = np.tile(np.array([[4.0, 1.0], [3.0, -2.0], [6.0, 0.5]]), (M, 1, 1))
    Sigma = np.tile(np.eye(2) * 0.02, (M, N, 1, 1))
    z = range_bearing(np.zeros(3), mu[0])
    ll, d2 = _ll(f, pose, mu, Sigma, np.ones((M, N), bool), z, Q_CHECK, 1e9)
    if not np.all(np.argmax(ll, axis=2)[0] == np.arange(N)):
        _fail("association_log_likelihoods: observations made exactly at the landmarks should each be most likely "
              "for their own landmark (axes: particle, observation, landmark)")


# ------------------------------------------------------------ decisions
def _choice(f: Callable, ll: NDArray, log_p0: float, mutual_exclusion: bool = True) -> NDArray:
    out = np.asarray(call(f, ll, log_p0, mutual_exclusion))
    if out.shape != ll.shape[:2] or out.dtype.kind not in "iu":
        _fail(f"associate should return integers of shape (M, K) = {ll.shape[:2]}, got {out.shape} ({out.dtype})")
    if out.min(initial=0) < -1 or out.max(initial=0) >= ll.shape[2]:
        _fail("associate should return a landmark index 0..N-1 or NEW (-1) for every observation")
    return out


def check_associate(associate: Callable) -> None:
    """The best landmark, the new-landmark threshold, and mutual exclusion on hand-made likelihoods."""
    ll = np.array([[[-3.0, -1.0, -np.inf], [-np.inf, -np.inf, -np.inf], [-20.0, -np.inf, -15.0]]])
    out = _choice(associate, ll, -8.0)
    if out[0, 0] != 1:
        _fail("associate: an observation should go to its most likely landmark")
    if out[0, 1] != -1:
        _fail("associate: an observation outside every gate (all log_lik -inf) should start a new landmark (NEW)")
    if out[0, 2] != -1:
        _fail("associate: an observation whose best log-likelihood (-15) is below the threshold log p0 (-8) should "
              "start a new landmark")
    ll = np.array([[[-1.0, -2.0]]])
    if _choice(associate, ll, -0.5)[0, 0] != -1 or _choice(associate, ll, -1.5)[0, 0] != 0:
        _fail("associate: use a landmark when its log-likelihood is above log p0, start a new one otherwise")
    # Two observations that both like landmark 0 best.
    ll = np.array([[[-1.0, -2.0], [-1.5, -6.0]]])
    out = _choice(associate, ll, -10.0, True)
    if out[0, 0] == out[0, 1]:
        _fail("associate with mutual_exclusion=True gave two observations of one scan the same landmark")
    if 0 not in out[0]:
        _fail("associate with mutual exclusion: both observations want landmark 0, so one of them should get it")
    if list(_choice(associate, ll, -10.0, False)[0]) != [0, 0]:
        _fail("associate with mutual_exclusion=False should let each observation take its most likely landmark")


# ------------------------------------------------------------- existence
def check_update_existence(update_existence: Callable) -> None:
    """Hits, misses in view, nothing outside the view, removal, inputs unchanged."""
    pose = np.zeros((1, 3))
    # 0: observed, 1: in view not observed, 2: behind the robot, 3: too far, 4: not mapped
    mu = np.array([[[3.0, 0.0], [4.0, 1.0], [-3.0, 0.0], [30.0, 0.0], [0.0, 0.0]]])
    exists = np.array([[True, True, True, True, False]])
    log_odds = np.array([[2.0, 2.0, 2.0, 2.0, 0.0]])
    observed = np.array([[True, False, False, False, False]])
    out = _tuple(call(update_existence, pose, mu, exists, log_odds, observed, 9.0, np.pi, 1.0, -0.25, 0.0, 6.0,
                      pure="update_existence changed its input arrays; return new arrays"), 2, "update_existence")
    odds = _array(out[0], "update_existence's log_odds", (1, 5)).astype(float)
    ex = _array(out[1], "update_existence's exists", (1, 5))
    if ex.dtype.kind != "b":
        _fail("update_existence's exists should be a boolean array")
    if not np.isclose(odds[0, 0], 3.0):
        _fail("update_existence: an observed landmark's log-odds should grow by `hit`")
    if not np.isclose(odds[0, 1], 1.75):
        _fail("update_existence: a landmark in view that was not observed should get `miss` added (it is negative)")
    if not (np.isclose(odds[0, 2], 2.0) and np.isclose(odds[0, 3], 2.0)):
        _fail("update_existence: landmarks behind the robot or beyond view_range could not be seen: keep their log-odds")
    if ex[0, 4]:
        _fail("update_existence: an unmapped slot must stay unmapped")
    odds2, ex2 = call(update_existence, pose, mu, exists, np.array([[5.8, 0.1, 2.0, 2.0, 0.0]]), observed, 9.0, np.pi,
                      1.0, -0.25, 0.0, 6.0)
    if not np.isclose(np.asarray(odds2)[0, 0], 6.0):
        _fail("update_existence: the log-odds should never exceed max_odds")
    if np.asarray(ex2)[0, 1] or not np.asarray(ex2)[0, :4].sum() == 3:
        _fail("update_existence: a landmark whose log-odds fall below remove_below should be removed (exists False), "
              "and only that one")


# ------------------------------------------------------------------ step
def check_fastslam_step_unknown(fastslam_step_unknown: Callable, da: Any, existence: Any) -> None:
    """Shapes, a first scan (all new landmarks), a second scan of the same landmarks (all matched).

    ``da``, ``existence``: the lesson's settings (``AssociationConfig()``, ``ExistenceConfig()``).
    """
    f = fastslam_step_unknown
    sensor = (10.0, np.pi)  # max_range, fov
    M = 10
    rng = np.random.default_rng(0)
    pose = np.zeros((M, 3))
    log_w = np.full(M, -np.log(M))
    mu, Sigma = np.zeros((M, 0, 2)), np.zeros((M, 0, 2, 2))
    exists, log_odds = np.zeros((M, 0), bool), np.zeros((M, 0))
    lm = np.array([[4.0, 1.0], [5.0, -2.0]])
    z = range_bearing(np.zeros(3), lm)
    u0 = np.zeros(3)
    alpha = np.zeros(4)
    out = _tuple(call(f, pose, log_w, mu, Sigma, exists, log_odds, u0, z, alpha, Q_CHECK, rng, da, existence, *sensor), 7,
                 "fastslam_step_unknown")
    pose1, lw1, mu1, S1, ex1, lo1, slots1 = (np.asarray(o) for o in out)
    N = ex1.shape[1] if ex1.ndim == 2 else -1
    for a, name, shape in ((pose1, "pose", (M, 3)), (lw1, "log_w", (M,)), (mu1, "mu", (M, N, 2)),
                           (S1, "Sigma", (M, N, 2, 2)), (lo1, "log_odds", (M, N)), (slots1, "slots", (M, 2))):
        _array(a, f"fastslam_step_unknown's {name}", shape)
    if not np.allclose(np.exp(lw1).sum(), 1.0):
        _fail("fastslam_step_unknown should return normalised log-weights")
    if not np.array_equal(ex1.sum(axis=1), np.full(M, 2)):
        _fail("fastslam_step_unknown: after a first scan of two landmarks, every particle should have mapped exactly two")
    if np.any(slots1[:, 0] == slots1[:, 1]) or not np.all(ex1[np.arange(M)[:, None], slots1]):
        _fail("fastslam_step_unknown: the two new landmarks should get two different slots, which then exist")
    z2 = z + np.array([0.03, 0.005])
    out = _tuple(call(f, pose1, lw1, mu1, S1, ex1, lo1, u0, z2, alpha, Q_CHECK, rng, da, existence, *sensor), 7,
                 "fastslam_step_unknown")
    ex2, slots2 = np.asarray(out[4]), np.asarray(out[6])
    if not np.array_equal(slots2, slots1) or not np.array_equal(ex2.sum(axis=1), np.full(M, 2)):
        _fail("fastslam_step_unknown: seeing the same two landmarks again (from the same place) should associate each "
              "observation with the landmark it created, without new landmarks")
