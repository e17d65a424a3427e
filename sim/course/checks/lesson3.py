"""Public self-checks of lesson 3 (data association), in the style of :mod:`sim.course.checks`.

A student calls, right after implementing a function::

    from sim.course.checks import lesson3 as checks3
    checks.run(checks3.check_association_log_likelihoods, association_log_likelihoods, gate=da.gate)

Each check tests a few hand-made cases and says what is wrong, never how to
copy an answer. The instructor's hidden checks test the same properties on
other cases, one property per graded cell.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.course.checks.base import _array, _fail, _tuple, call, numerical_jacobian
from sim.geometry import range_bearing

__all__ = [
    "check_association_log_likelihoods",
    "check_associate",
    "check_update_existence",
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


def _ll(f: Callable, pose, mu, Sigma, exists, z, Q, gate, pure: bool = True) -> tuple[NDArray, NDArray]:
    """``f``'s ``(log_lik, d2)``, checked for shape and nan (and, if ``pure``, for inputs left unchanged)."""
    out = _tuple(call(f, pose, mu, Sigma, exists, z, Q, gate, pure=pure and "association_log_likelihoods changed its "
                      "input arrays (pose, mu, Sigma, exists or z); return new arrays instead"), 2,
                 "association_log_likelihoods")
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
    """Shapes, Mahalanobis against Euclidean, the wrapped bearing, d2, the gate, unmapped slots, the density.

    ``gate``: the lesson's gate (``AssociationConfig().gate``, 99.9 % of correct pairings inside).
    """
    f = association_log_likelihoods
    pose, mu, Sigma, exists = one_particle_map([[5.0, -0.3], [5.0, 0.3]])
    z = range_bearing(pose[0], np.array([[5.0, 0.1], [2.0, 3.0]]))  # near landmark 1; far from both
    ll, d2 = _ll(f, pose, mu, Sigma, exists, z, Q_CHECK, gate)
    if not (np.all(d2 >= 0) and np.all(np.isfinite(d2))):
        _fail("association_log_likelihoods: d2 is a squared distance of mapped landmarks: finite and not negative")
    # A well-known landmark and an uncertain one; the observation is nearer (in metres) to the well-known one.
    mu_m = np.array([[[5.0, -0.6], [5.0, 0.6]]])
    Sigma_m = np.array([[np.eye(2) * 0.02**2, np.diag([0.3**2, 0.5**2])]])
    ll_m, _ = _ll(f, pose, mu_m, Sigma_m, np.ones((1, 2), bool), range_bearing(pose[0], np.array([[5.0, -0.2]])),
                  Q_CHECK, 1e9)
    if not ll_m[0, 0, 1] > ll_m[0, 0, 0]:
        _fail("association_log_likelihoods: an observation 0.4 m from a precisely known landmark (sigma 2 cm) and "
              "0.8 m from an uncertain one (sigma 0.5 m sideways) should be more likely for the uncertain one: "
              "measure the distance in standard deviations of S = H Sigma H^T + Q, not in metres and radians")
    # A landmark behind the robot: measured and predicted bearing on both sides of +-pi.
    pose_b, mu_b, Sigma_b, exists_b = one_particle_map([[-5.0, 0.01]])
    _, d2_b = _ll(f, pose_b, mu_b, Sigma_b, exists_b, range_bearing(pose_b[0], np.array([[-5.0, -0.02]])), Q_CHECK, 1e9)
    if not d2_b[0, 0, 0] < 1.0:
        _fail(f"association_log_likelihoods: an observation 3 cm from a landmark right behind the robot (bearings "
              f"near +pi and -pi) got d2 = {d2_b[0, 0, 0]:.3g}, as if it were far away: the bearing difference must "
              "be wrapped to [-pi, pi)")
    # d2 against a numerical Jacobian, for a landmark off the axes with an elongated, tilted covariance.
    lm = np.array([4.0, 3.0])
    c, s = np.cos(0.5), np.sin(0.5)
    rot = np.array([[c, -s], [s, c]])
    Sigma_e = rot @ np.diag([0.05**2, 0.3**2]) @ rot.T
    H = numerical_jacobian(lambda p: range_bearing(np.zeros(3), p), lm)
    S = H @ Sigma_e @ H.T + Q_CHECK
    pts = lm + np.array([[0.1, -0.2], [-0.3, 0.1], [0.2, 0.25]])
    z_e = range_bearing(np.zeros(3), pts)
    nu = z_e - range_bearing(np.zeros(3), lm)
    want = np.einsum("ki,ij,kj->k", nu, np.linalg.inv(S), nu)
    _, d2_e = _ll(f, np.zeros((1, 3)), lm[None, None], Sigma_e[None, None], np.ones((1, 1), bool), z_e, Q_CHECK, 1e9)
    if not np.allclose(d2_e[0, :, 0], want, rtol=1e-3):
        _fail("association_log_likelihoods: d2 is wrong for a landmark at (4, 3) with an elongated, tilted "
              "covariance: d2 = nu^T S^-1 nu with S = H Sigma H^T + Q, H the 2 x 2 Jacobian of (range, bearing) "
              "with respect to the landmark's (x, y)")
    if not ll[0, 0, 1] > ll[0, 0, 0]:
        _fail("association_log_likelihoods: an observation at (5.0, 0.1) should be more likely to come from the "
              "landmark at (5, 0.3) than from the one at (5, -0.3)")
    if not np.all(np.isneginf(ll[0, 1])):
        _fail("association_log_likelihoods: an observation 3 m away from every landmark should be outside the gate "
              "(log_lik -inf)")
    if not np.isfinite(ll[0, 0, 1]):
        _fail("association_log_likelihoods: an observation 0.2 m from a landmark should be inside the gate")
    # The gate against the function's own d2: observations ever farther to the side of one landmark.
    pose_g, mu_g, Sigma_g, exists_g = one_particle_map([[5.0, 0.0]])
    z_g = range_bearing(pose_g[0], np.column_stack([np.full(9, 5.0), np.linspace(0.0, 1.6, 9)]))
    ll_g, d2_g = _ll(f, pose_g, mu_g, Sigma_g, exists_g, z_g, Q_CHECK, gate)
    for k in range(len(z_g)):
        if d2_g[0, k, 0] > gate and np.isfinite(ll_g[0, k, 0]):
            _fail(f"association_log_likelihoods: a pair whose squared Mahalanobis distance (your d2 = "
                  f"{d2_g[0, k, 0]:.1f}) is beyond the gate ({gate:.1f}) should be impossible (log_lik -inf)")
        if d2_g[0, k, 0] <= gate and not np.isfinite(ll_g[0, k, 0]):
            _fail(f"association_log_likelihoods: a pair inside the gate (your d2 = {d2_g[0, k, 0]:.1f}, gate "
                  f"{gate:.1f}) should keep its finite log-likelihood")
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
    # exp(log_lik) is a probability density of z: it integrates to 1 over all observations of one landmark.
    pose_d, mu_d, Sigma_d, exists_d = one_particle_map([[5.0, 0.0]])
    r, b = np.meshgrid(np.linspace(4.0, 6.0, 81), np.linspace(-0.2, 0.2, 81), indexing="ij")
    ll_d, _ = _ll(f, pose_d, mu_d, Sigma_d, exists_d, np.column_stack([r.ravel(), b.ravel()]), Q_CHECK, 1e9)
    total = float(np.sum(np.exp(ll_d)) * (r[1, 0] - r[0, 0]) * (b[0, 1] - b[0, 0]))
    if not abs(total - 1.0) < 0.02:
        _fail(f"association_log_likelihoods: exp(log_lik) over all observations z of one landmark should integrate "
              f"to 1 (it is the Gaussian density of z, N(z; z_hat, S)), but it integrates to {total:.3g}: check "
              "every term of the log-density")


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
    out = _choice(associate, np.array([[[-3.0, -1.0, -2.0]]]), -8.0)
    if out[0, 0] == -1:
        _fail("associate: an observation whose best log-likelihood (-1) is above the threshold log p0 (-8) should be "
              "associated with that landmark, not start a new one")
    if out[0, 0] != 1:
        _fail("associate: an observation should go to its most likely landmark (the largest log_lik)")
    ll = np.array([[[-3.0, -1.0, -np.inf], [-np.inf, -np.inf, -np.inf], [-20.0, -np.inf, -15.0]]])
    out = _choice(associate, ll, -8.0)
    if out[0, 0] != 1:
        _fail("associate: an observation should go to its most likely landmark (the largest log_lik; -inf: outside "
              "the gate)")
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
    if out[0, 0] == out[0, 1] >= 0:
        _fail("associate with mutual_exclusion=True gave two observations of one scan the same landmark")
    if 0 not in out[0]:
        _fail("associate with mutual exclusion: both observations want landmark 0, so one of them should get it")
    if list(_choice(associate, ll, -10.0, False)[0]) != [0, 0]:
        _fail("associate with mutual_exclusion=False should let each observation take its most likely landmark")
    if _total(out[0], ll[0], -10.0) < _best_total(ll[0], -10.0) - 1e-9:
        _fail(f"associate with mutual exclusion, log_lik {ll[0].tolist()} and log p0 = -10: your decision's joint "
              f"log-likelihood is {_total(out[0], ll[0], -10.0):g}, another decision without a shared landmark has a "
              "larger one; decide the scan jointly (an assignment problem), not one observation after the other")
    # Observations 0 and 2 want landmark 0, and landmark 1 is impossible for two of them.
    ll = np.array([[[-1.0, -np.inf], [-3.0, -1.0], [-1.2, -np.inf], [-np.inf, -np.inf]]])
    out = _choice(associate, ll, -10.0, True)
    used = out[0][out[0] >= 0]
    if len(np.unique(used)) != len(used):
        _fail("associate with mutual_exclusion=True gave two observations of one scan (not next to each other) the "
              "same landmark")
    if _total(out[0], ll[0], -10.0) < _best_total(ll[0], -10.0) - 1e-9:
        _fail("associate with mutual exclusion chose a decision that is not the most likely joint one, for a scan "
              "with impossible pairings (log_lik -inf)")
    # Two observations want landmark 0, a third is outside every gate: two new landmarks in one scan.
    ll = np.array([[[-1.0, -np.inf, -np.inf], [-1.5, -np.inf, -np.inf], [-np.inf, -np.inf, -np.inf]]])
    out = _choice(associate, ll, -10.0, True)
    if any(n >= 0 and not ll[0, k, n] > -10.0 for k, n in enumerate(out[0])):
        _fail("associate with mutual exclusion gave an observation a landmark outside its gate (log_lik -inf) or less "
              "likely than a new landmark, in a scan where two observations should start new landmarks")
    # Three observations, three landmarks: every joint decision compared.
    rng = np.random.default_rng(3)
    for _ in range(5):
        ll = rng.normal(-5.0, 2.0, (1, 3, 3))
        ll[0, :, 0] += 3.0  # everybody likes landmark 0
        out = _choice(associate, ll, -7.0, True)
        if _total(out[0], ll[0], -7.0) < _best_total(ll[0], -7.0) - 1e-9:
            _fail("associate with mutual exclusion: on random 3 x 3 likelihoods (log p0 = -7) some joint decision "
                  "has a larger product of likelihoods than yours (new landmarks counting p0)")


def _total(pick: NDArray, ll: NDArray, log_p0: float) -> float:
    """The joint log-likelihood of one scan's decision (``-inf`` if a landmark is used twice)."""
    used = [n for n in pick if n >= 0]
    if len(set(used)) != len(used):
        return -np.inf
    return float(sum(log_p0 if n < 0 else ll[k, n] for k, n in enumerate(pick)))


def _best_total(ll: NDArray, log_p0: float) -> float:
    """The largest joint log-likelihood of a scan ``ll (K, N)`` over every decision, by enumeration."""
    K, N = ll.shape
    return max(_total(np.array(pick), ll, log_p0) for pick in itertools.product(range(-1, N), repeat=K))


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
    if not np.allclose(np.asarray(odds2, dtype=float)[0, 1], 0.0):
        _fail("update_existence: a removed landmark's log-odds should be reset to 0 (its slot is free again)")
    odds3, ex3 = call(update_existence, pose, mu, exists, np.array([[2.0, 0.25, 2.0, 2.0, 0.0]]), observed, 9.0, np.pi,
                      1.0, -0.25, 0.0, 6.0)
    if not np.asarray(ex3)[0, 1]:
        _fail("update_existence: a landmark whose log-odds fall exactly to remove_below (0.25 - 0.25 = 0) should stay: "
              "only those below remove_below are removed")
    # A particle at (1, 2) heading 90 degrees (+y), field of view 90 degrees: 0 is ahead of it, 1 to its right.
    pose4 = np.array([[1.0, 2.0, np.pi / 2]])
    mu4 = np.array([[[1.0, 6.0], [5.0, 2.5]]])
    odds4, _ = call(update_existence, pose4, mu4, np.ones((1, 2), bool), np.full((1, 2), 2.0), np.zeros((1, 2), bool),
                    9.0, np.pi / 2, 1.0, -0.25, 0.0, 6.0)
    if not (np.isclose(np.asarray(odds4)[0, 0], 1.75) and np.isclose(np.asarray(odds4)[0, 1], 2.0)):
        _fail("update_existence: for a particle at (1, 2) heading +y with a 90 degree field of view, a landmark 4 m "
              "ahead is in view (missed) and one 4 m to its right is not: range and bearing are seen from the "
              "particle's own pose and heading")
