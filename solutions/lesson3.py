"""Lesson 3, data association (unknown correspondences): which reference functions are its tasks.

Tasks 1 to 3 are functions of :mod:`solutions.association`, which the kit's
filter (:class:`solutions.fastslam.FastSLAM` with ``association="ml"``) calls:
:func:`~solutions.association.association_log_likelihoods` (the likelihood of
every pairing, with the gate), :func:`~solutions.association.associate` (the
new-landmark threshold and mutual exclusion) and
:func:`~solutions.association.update_existence` (the existence log-odds that
remove landmarks begun by clutter). :func:`fastslam_step_unknown` is the
lesson's own filter step on plain arrays, built on lesson 1's pieces
(:mod:`solutions.models`) and the three tasks, and :func:`run_filter` its loop. The kit's filter
adds what the lesson leaves out (candidate landmarks near each particle,
confirmed landmarks first, tentative landmarks weighing like new ones, map
backends, FastSLAM 2.0); with ``AssociationConfig(confirmed_margin=None)``
and ``ExistenceConfig(weigh_tentative=True)`` it computes what the lesson's
filter computes (the two are tested against each other).

The settings are the kit's: :class:`~solutions.association.AssociationConfig`
and :class:`~solutions.association.ExistenceConfig`. They, :func:`make_room`,
:func:`fastslam_step_unknown` and :func:`run_filter` are given to the students
(the notebook's provided cells). The notebook gets the tasks' bodies as its
solution cells.

Arrays as in lesson 1: ``pose (M, 3)``, ``log_w (M,)``, ``mu (M, N, 2)``,
``Sigma (M, N, 2, 2)``, ``exists (M, N)``, plus ``log_odds (M, N)``, each
mapped landmark's existence log-odds. The ``N`` slots are each particle's own:
slot ``n`` of two particles may hold different landmarks.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.log import Log
from sim.metrics import particle_mean_cov
from solutions import association, lesson1, models
from solutions.association import (
    NEW,
    AssociationConfig,
    ExistenceConfig,
    associate,
    association_log_likelihoods,
    update_existence,
)
from solutions.models import (
    effective_sample_size,
    low_variance_resample,
    normalize_log_weights,
    sample_motion,
    update_landmarks,
)

__all__ = ["FUNCTIONS", "make_room", "fastslam_step_unknown", "run_filter"]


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


def fastslam_step_unknown(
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
    da: AssociationConfig,
    existence: ExistenceConfig,
    max_range: float,
    fov: float,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray[np.intp]]:
    """One step of FastSLAM 1.0 with unknown data association (without resampling).

    Sample the new poses; every particle associates the scan with its own map
    (gate, new-landmark threshold, mutual exclusion: ``da``); matched
    landmarks are EKF-updated, the others start new landmarks in free slots;
    the weights multiply by the likelihoods of the matches and ``p0`` per new
    landmark; finally the existence log-odds are updated and unlikely
    landmarks removed (``existence``).

    Parameters
    ----------
    pose, log_w, mu, Sigma, exists, log_odds : the particle set (not modified)
    u : (3,) array_like, odometry increments
    z : (K, 2) ndarray, the scan
    alpha : (4,) array_like, Q : (2, 2) array_like
    rng : numpy.random.Generator
    da : AssociationConfig, uses ``gate``, ``new_log_likelihood``, ``mutual_exclusion``
    existence : ExistenceConfig, uses ``hit``, ``miss``, ``remove_below``, ``max_odds``, ``range_fraction``
    max_range, fov : float, [m], [rad], the sensor's limits: a landmark is expected to be
        seen within ``existence.range_fraction * max_range`` and ``fov``

    Returns
    -------
    pose, log_w, mu, Sigma, exists, log_odds : the particle set after the step
        (new arrays, the maps possibly with more slots), normalised log-weights
    slots : (M, K) int, the slot each particle gave each observation
    """
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    M, K = len(pose), len(z)
    pose = sample_motion(pose, u, alpha, rng)
    mu, Sigma, exists, log_odds = make_room(mu, Sigma, exists, log_odds, K)  # new arrays
    slots = np.zeros((M, K), dtype=np.intp)
    observed = np.zeros(exists.shape, dtype=bool)
    log_lik = np.zeros(M)
    if K:
        ll, _ = association_log_likelihoods(pose, mu, Sigma, exists, z, Q, da.gate)
        choice = associate(ll, da.new_log_likelihood, da.mutual_exclusion)  # (M, K): a slot, or NEW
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
        log_lik = ll_k + new.sum(axis=1) * da.new_log_likelihood  # each new landmark weighs p0
    ex = existence
    log_odds, exists = update_existence(pose, mu, exists, log_odds, observed, ex.range_fraction * max_range, fov,
                                        ex.hit, ex.miss, ex.remove_below, ex.max_odds)
    log_w = normalize_log_weights(log_w + log_lik)
    return pose, log_w, mu, Sigma, exists, log_odds, slots


def run_filter(
    log: Log,
    n_particles: int,
    rng: np.random.Generator,
    da: AssociationConfig = AssociationConfig(),
    existence: ExistenceConfig = ExistenceConfig(),
    resample_threshold: float = 0.5,
    callback: Callable[..., None] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple, NDArray[np.intp]]:
    """Run FastSLAM 1.0 with unknown data association over a log (the observations' ids are not used).

    After every step: record the weighted mean pose and ``N_eff``, call
    ``callback(k, pose, log_w, mu, Sigma, exists)``, and resample (low
    variance) when ``N_eff < resample_threshold * M``, except after the last
    step. Each particle carries its own association history, which is
    resampled with it. The sensor's limits are the log's.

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
        pose, log_w, mu, Sigma, exists, log_odds, slots = fastslam_step_unknown(
            pose, log_w, mu, Sigma, exists, log_odds, log.u[k], log.obs_z[a:b], log.alpha, log.Q, rng,
            da, existence, log.max_range, log.fov)
        assoc[:, a:b] = slots
        n_eff[k] = effective_sample_size(log_w)
        estimate[k] = particle_mean_cov(pose, log_w)[0]
        if callback is not None:
            callback(k, pose, log_w, mu, Sigma, exists)
        if k < T - 1 and n_eff[k] < resample_threshold * M:
            idx = low_variance_resample(log_w, rng)
            pose, mu, Sigma, exists, log_odds, assoc = pose[idx], mu[idx], Sigma[idx], exists[idx], log_odds[idx], assoc[idx]
            log_w = np.full(M, -np.log(M))
    return estimate, n_eff, (pose, log_w, mu, Sigma, exists, log_odds), assoc


#: The graded functions of lesson 3 and the provided ones they use, by name: the reference's own (the hidden
#: checks swap them in; the provided loop, :func:`run_filter`, calls the step). Lesson 1's pieces are provided
#: (its filter step and loop are not), with the helpers that the likelihood uses.
FUNCTIONS: dict[str, Callable] = {
    **{name: f for name, f in lesson1.FUNCTIONS.items() if name not in ("fastslam_step", "run_filter")},
    **{
        f.__name__: f
        for f in (
            models.measurement_model,
            models.innovation,
            models.mahalanobis2,
            association.chi2_gate,
            make_room,
            association.association_log_likelihoods,
            association.associate,
            association.update_existence,
            fastslam_step_unknown,
        )
    },
}
