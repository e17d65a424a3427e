"""Reference of lesson 3 (data association): the functions students write, and the loop they are given.

The kit's filter with unknown association is :class:`solutions.fastslam.FastSLAM`
(``association="ml"``) on :mod:`solutions.association`. Lesson 3's notebook gets
its solution cells from here and from :mod:`solutions.association`:

- :func:`association_log_likelihoods`: the likelihood of every observation
  against every landmark of every particle, with the squared Mahalanobis
  distance and the gate. It computes the same as
  :func:`solutions.association.association_log_likelihoods` (a test checks
  that), spelled out with the kit's public helpers only, because its body is
  the students' reference solution and must stand on its own;
- :func:`solutions.association.associate`: the new-landmark threshold and
  mutual exclusion, used as it is;
- :func:`update_existence`: the landmark existence log-odds and removal;
- :func:`fastslam_step`: one FastSLAM 1.0 step with unknown association,
  built on lesson 1's pieces (:mod:`solutions.models`).

:func:`make_room` and :func:`run_filter` are given to the students (the
notebook's provided cells): bookkeeping, not the lesson's subject.

Arrays as in lesson 1: ``pose (M, 3)``, ``log_w (M,)``, ``mu (M, N, 2)``,
``Sigma (M, N, 2, 2)``, ``exists (M, N)``, plus ``log_odds (M, N)``, each
mapped landmark's existence log-odds. The ``N`` slots are each particle's own:
slot ``n`` of two particles may hold different landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import range_bearing, wrap_angle
from sim.linalg import inv2
from sim.log import Log
from sim.metrics import particle_mean_cov
from solutions.association import NEW, associate
from solutions.models import (
    effective_sample_size,
    low_variance_resample,
    measurement_jacobians,
    normalize_log_weights,
    sample_motion,
    update_landmarks,
)

__all__ = [
    "AssociationSettings",
    "association_log_likelihoods",
    "associate",
    "update_existence",
    "make_room",
    "fastslam_step",
    "run_filter",
    "NEW",
]


@dataclass(frozen=True)
class AssociationSettings:
    """Settings of the lesson's filter with unknown data association.

    Attributes
    ----------
    gate : float
        Squared Mahalanobis distance beyond which an observation cannot belong
        to a landmark (13.8: 99.9 % of a 2D Gaussian lies inside).
    log_p0 : float
        The new-landmark threshold ``log p0``: an observation whose best
        log-likelihood is not above it starts a new landmark, and ``p0`` is its
        weight factor.
    mutual_exclusion : bool
        Each landmark explains at most one observation of a scan.
    hit, miss : float
        Existence log-odds added when a landmark is observed, and when it is in
        view but not observed (``miss < 0``).
    remove_below : float
        Landmarks whose log-odds fall below this are removed.
    max_odds : float
        The log-odds never exceed this, so that a landmark that stops being
        seen is forgotten in bounded time.
    view_range : float, [m]
        A landmark is expected to be seen within this range ...
    fov : float, [rad]
        ... and within this field of view, centred straight ahead.
    resample_threshold : float
        Resample when ``N_eff < resample_threshold * M``.
    """

    gate: float = 13.8
    log_p0: float = -8.0
    mutual_exclusion: bool = True
    hit: float = 1.0
    miss: float = -0.25
    remove_below: float = 0.0
    max_odds: float = 6.0
    view_range: float = 9.0
    fov: float = np.pi
    resample_threshold: float = 0.5


def association_log_likelihoods(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Log-likelihood of every observation against every landmark of every particle, gated.

    Parameters
    ----------
    pose : (M, 3) ndarray, the particles' poses [m, m, rad]
    mu : (M, N, 2) ndarray, Sigma : (M, N, 2, 2) ndarray, exists : (M, N) bool
        Every particle's map (slots with ``exists`` False hold no landmark).
    z : (K, 2) ndarray, the observations of one scan [m, rad]
    Q : (2, 2) array_like, measurement noise
    gate : float
        Largest squared Mahalanobis distance of a possible pairing.

    Returns
    -------
    log_lik : (M, K, N) ndarray
        ``log N(z_k; h(x_m, mu_mn), S_mn)`` with ``S = H Sigma H^T + Q``;
        ``-inf`` for unmapped slots and for pairs outside the gate.
    d2 : (M, K, N) ndarray
        Squared Mahalanobis distances ``nu^T S^-1 nu``; ``inf`` for unmapped slots.
    """
    Q = np.asarray(Q, dtype=float)
    z = np.asarray(z, dtype=float)
    # Unmapped slots hold no landmark: put a harmless point there so that the algebra stays finite.
    mu = np.where(exists[..., None], mu, pose[:, None, :2] + 1.0)
    # Axes (particle m, observation k, landmark n): the landmark terms do not depend on k.
    P, L = pose[:, None, None, :], mu[:, None, :, :]  # (M, 1, 1, 3), (M, 1, N, 2)
    z_hat = range_bearing(P, L)  # (M, 1, N, 2)
    H, _ = measurement_jacobians(P, L)  # (M, 1, N, 2, 2)
    S = H @ Sigma[:, None] @ np.swapaxes(H, -1, -2) + Q  # innovation covariance
    S_inv, det_S = inv2(S)
    nu = z[None, :, None, :] - z_hat  # (M, K, N, 2) innovations, the bearing wrapped
    nu[..., 1] = wrap_angle(nu[..., 1])
    d2 = np.einsum("...i,...ij,...j->...", nu, S_inv, nu)  # squared Mahalanobis distance
    log_lik = -0.5 * d2 - 0.5 * np.log(det_S) - np.log(2.0 * np.pi)
    d2 = np.where(exists[:, None, :], d2, np.inf)
    log_lik = np.where(d2 <= gate, log_lik, -np.inf)  # the gate (and no unmapped slot)
    return log_lik, d2


def update_existence(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    exists: NDArray[np.bool_],
    log_odds: NDArray[np.float64],
    observed: NDArray[np.bool_],
    view_range: float,
    fov: float,
    hit: float = 1.0,
    miss: float = -0.25,
    remove_below: float = 0.0,
    max_odds: float = 6.0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Update every mapped landmark's existence log-odds after a scan; remove the unlikely.

    A landmark observed in the scan gains ``hit``; one that the particle
    expected to see (within ``view_range`` and the field of view ``fov`` from
    its pose) but did not observe gains ``miss`` (negative); others keep their
    log-odds. The log-odds are capped at ``max_odds``. Landmarks whose log-odds
    fall below ``remove_below`` are removed (``exists`` False, log-odds 0).

    Parameters
    ----------
    pose : (M, 3) ndarray
    mu : (M, N, 2) ndarray, exists : (M, N) bool, log_odds : (M, N) ndarray
    observed : (M, N) bool, the landmarks each particle associated an observation with
    view_range : float, [m], fov : float, [rad]
    hit, miss, remove_below, max_odds : float

    Returns
    -------
    log_odds : (M, N) ndarray, exists : (M, N) bool, new arrays
    """
    z_hat = range_bearing(pose[:, None, :], mu)  # (M, N, 2)
    in_view = exists & (z_hat[..., 0] <= view_range) & (np.abs(z_hat[..., 1]) <= 0.5 * fov)
    log_odds = np.where(observed, log_odds + hit, np.where(in_view, log_odds + miss, log_odds))
    log_odds = np.minimum(log_odds, max_odds)
    keep = exists & (log_odds >= remove_below)
    return np.where(keep, log_odds, 0.0), keep


def make_room(
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    log_odds: NDArray[np.float64],
    n_free: int,
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Copies of the maps with at least ``n_free`` unused slots in every particle.

    With unknown association the filter does not know how many landmarks there
    are: the map arrays grow (by appending empty slots) when a particle could
    run out of slots for new landmarks.

    Returns
    -------
    mu, Sigma, exists, log_odds : new arrays, ``(M, N', ...)`` with ``N' >= N``
    """
    M, N = exists.shape
    missing = int(n_free) - int((~exists).sum(axis=1).min(initial=N))
    grow = max(missing, 0)
    if grow and N:
        grow = max(grow, N // 2)  # grow in chunks: fewer copies
    return (
        np.concatenate([mu, np.zeros((M, grow, 2))], axis=1),
        np.concatenate([Sigma, np.zeros((M, grow, 2, 2))], axis=1),
        np.concatenate([exists, np.zeros((M, grow), dtype=bool)], axis=1),
        np.concatenate([log_odds, np.zeros((M, grow))], axis=1),
    )


def fastslam_step(
    pose: NDArray[np.float64],
    log_w: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    log_odds: NDArray[np.float64],
    u: ArrayLike,
    z: NDArray[np.float64],
    alpha: ArrayLike,
    Q: ArrayLike,
    rng: np.random.Generator,
    settings: AssociationSettings,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray[np.intp]]:
    """One step of FastSLAM 1.0 with unknown data association (without resampling).

    Sample the new poses; every particle associates the scan with its own map
    (gate, new-landmark threshold, mutual exclusion); matched landmarks are
    EKF-updated, the others start new landmarks in free slots; the weights
    multiply by the likelihoods of the matches and ``p0`` per new landmark;
    finally the existence log-odds are updated and unlikely landmarks removed.

    Parameters
    ----------
    pose, log_w, mu, Sigma, exists, log_odds : the particle set (not modified)
    u : (3,) array_like, odometry increments
    z : (K, 2) ndarray, the scan
    alpha : (4,) array_like, Q : (2, 2) array_like
    rng : numpy.random.Generator
    settings : AssociationSettings

    Returns
    -------
    pose, log_w, mu, Sigma, exists, log_odds : the particle set after the step
        (new arrays, the maps possibly with more slots), normalised log-weights
    slots : (M, K) int, the slot each particle gave each observation
    """
    s = settings
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    M, K = len(pose), len(z)
    pose = sample_motion(pose, u, alpha, rng)
    mu, Sigma, exists, log_odds = make_room(mu, Sigma, exists, log_odds, K)  # new arrays
    slots = np.zeros((M, K), dtype=np.intp)
    observed = np.zeros(exists.shape, dtype=bool)
    log_lik = np.zeros(M)
    if K:
        ll, _ = association_log_likelihoods(pose, mu, Sigma, exists, z, Q, s.gate)
        choice = associate(ll, s.log_p0, s.mutual_exclusion)  # (M, K): a slot, or NEW
        new = choice == NEW
        # New landmarks go to each particle's free slots, in order.
        free = np.argsort(exists, axis=1, kind="stable")
        rank = np.maximum(np.cumsum(new, axis=1) - 1, 0)
        slots = np.where(new, np.take_along_axis(free, rank, axis=1), choice)
        rows = np.arange(M)[:, None]
        mu_k, Sigma_k, ll_k = update_landmarks(pose, mu[rows, slots], Sigma[rows, slots], exists[rows, slots], z, Q)
        mu[rows, slots], Sigma[rows, slots] = mu_k, Sigma_k
        log_odds[rows, slots] = np.where(new, 0.0, log_odds[rows, slots])  # a new landmark starts at even odds
        exists[rows, slots] = True
        observed[rows, slots] = True
        log_lik = ll_k + new.sum(axis=1) * s.log_p0  # each new landmark weighs p0
    log_odds, exists = update_existence(pose, mu, exists, log_odds, observed, s.view_range, s.fov,
                                        s.hit, s.miss, s.remove_below, s.max_odds)
    log_w = normalize_log_weights(log_w + log_lik)
    return pose, log_w, mu, Sigma, exists, log_odds, slots


def run_filter(
    log: Log,
    n_particles: int,
    rng: np.random.Generator,
    settings: AssociationSettings,
    callback: Callable[..., None] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple, NDArray[np.intp]]:
    """Run FastSLAM 1.0 with unknown data association over a log (the observations' ids are not used).

    After every step: record the weighted mean pose and ``N_eff``, call
    ``callback(k, pose, log_w, mu, Sigma, exists)``, and resample (low
    variance) when ``N_eff < settings.resample_threshold * M``, except after
    the last step. Each particle carries its own association history, which is
    resampled with it.

    Returns
    -------
    estimate : (T, 3) ndarray, n_eff : (T,) ndarray
    final : tuple (pose, log_w, mu, Sigma, exists, log_odds)
    assoc : (M, K_total) int ndarray
        The slot that each final particle (and its ancestors) gave every
        observation of the log.
    """
    M, T = int(n_particles), log.n_steps
    pose = np.tile(np.asarray(log.initial_pose, dtype=float), (M, 1))
    log_w = np.full(M, -np.log(M))
    mu, Sigma = np.zeros((M, 0, 2)), np.zeros((M, 0, 2, 2))
    exists, log_odds = np.zeros((M, 0), dtype=bool), np.zeros((M, 0))
    assoc = np.full((M, log.n_observations), -1, dtype=np.intp)
    estimate, n_eff = np.empty((T, 3)), np.empty(T)
    for k in range(T):
        a, b = log.obs_index[k], log.obs_index[k + 1]
        pose, log_w, mu, Sigma, exists, log_odds, slots = fastslam_step(
            pose, log_w, mu, Sigma, exists, log_odds, log.u[k], log.obs_z[a:b], log.alpha, log.Q, rng, settings)
        assoc[:, a:b] = slots
        n_eff[k] = effective_sample_size(log_w)
        estimate[k] = particle_mean_cov(pose, log_w)[0]
        if callback is not None:
            callback(k, pose, log_w, mu, Sigma, exists)
        if k < T - 1 and n_eff[k] < settings.resample_threshold * M:
            idx = low_variance_resample(log_w, rng)
            pose, mu, Sigma, exists, log_odds, assoc = pose[idx], mu[idx], Sigma[idx], exists[idx], log_odds[idx], assoc[idx]
            log_w = np.full(M, -np.log(M))
    return estimate, n_eff, (pose, log_w, mu, Sigma, exists, log_odds), assoc
