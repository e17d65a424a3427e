"""Reference of lesson 1's complete filter: FastSLAM 1.0, known data association.

The filter step and loop that students write last, composed of the pieces in
:mod:`solutions.models`, on plain arrays: ``pose (M, 3)``, ``log_w (M,)``,
``mu (M, N, 2)``, ``Sigma (M, N, 2, 2)``, ``exists (M, N)``. The lesson's
notebook gets these functions' bodies as its solution cells; the kit's full
filter with history, FastSLAM 2.0 and gating is :mod:`solutions.fastslam`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.log import Log
from sim.metrics import particle_mean_cov
from sim.log import landmark_slots
from solutions.models import (
    effective_sample_size,
    low_variance_resample,
    normalize_log_weights,
    sample_motion,
    update_landmarks,
)

__all__ = ["fastslam_step", "run_filter"]


def fastslam_step(
    pose: NDArray[np.float64],
    log_w: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    u: ArrayLike,
    z: NDArray[np.float64],
    slots: NDArray[np.intp],
    alpha: ArrayLike,
    Q: ArrayLike,
    rng: np.random.Generator,
    resample_threshold: float = 0.5,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, float]:
    """One step of FastSLAM 1.0 with known data association.

    Sample every particle's new pose, update (or initialise) the observed
    landmarks in every particle's map, multiply the weights by the
    measurement likelihoods, and resample (low variance) when the effective
    sample size falls below ``resample_threshold * M``.

    Parameters
    ----------
    pose : (M, 3) ndarray, log_w : (M,) ndarray
    mu : (M, N, 2) ndarray, Sigma : (M, N, 2, 2) ndarray, exists : (M, N) bool
        The particle set before the step (not modified).
    u : (3,) array_like, the odometry increments ``(rot1, trans, rot2)``
    z : (K, 2) ndarray, the observations of this step
    slots : (K,) int, the map slot of each observation (no slot twice)
    alpha : (4,) array_like, Q : (2, 2) array_like
    rng : numpy.random.Generator
    resample_threshold : float

    Returns
    -------
    pose, log_w, mu, Sigma, exists : the particle set after the step (new arrays),
        with normalised log-weights
    n_eff : float, the effective sample size before resampling
    """
    pose = sample_motion(pose, u, alpha, rng)
    mu, Sigma, exists = mu.copy(), Sigma.copy(), exists.copy()
    if len(slots):
        mu_k, Sigma_k, log_lik = update_landmarks(pose, mu[:, slots], Sigma[:, slots], exists[:, slots], z, Q)
        mu[:, slots], Sigma[:, slots], exists[:, slots] = mu_k, Sigma_k, True
        log_w = log_w + log_lik  # weights multiply: log-weights add
    log_w = normalize_log_weights(log_w)
    n_eff = effective_sample_size(log_w)
    M = len(log_w)
    if n_eff < resample_threshold * M:
        idx = low_variance_resample(log_w, rng)
        pose, mu, Sigma, exists = pose[idx], mu[idx], Sigma[idx], exists[idx]
        log_w = np.full(M, -np.log(M))
    return pose, log_w, mu, Sigma, exists, n_eff


def run_filter(
    log: Log,
    n_particles: int,
    rng: np.random.Generator,
    resample_threshold: float = 0.5,
    callback: Callable[..., None] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple]:
    """Run FastSLAM 1.0 over a whole log.

    Parameters
    ----------
    log : Log
    n_particles : int, ``M``
    rng : numpy.random.Generator
    resample_threshold : float
    callback : callable(k, pose, log_w, mu, Sigma, exists) or None
        Called after every step (e.g. to record animation frames).

    Returns
    -------
    estimate : (T, 3) ndarray, the weighted mean pose after every step
    n_eff : (T,) ndarray, the effective sample size of every step
    final : tuple (pose, log_w, mu, Sigma, exists), the last particle set
    """
    slot, ids = landmark_slots(log)
    M, N, T = n_particles, len(ids), log.n_steps
    pose = np.tile(np.asarray(log.initial_pose, dtype=float), (M, 1))
    log_w = np.full(M, -np.log(M))
    mu, Sigma, exists = np.zeros((M, N, 2)), np.zeros((M, N, 2, 2)), np.zeros((M, N), dtype=bool)
    estimate, n_eff = np.empty((T, 3)), np.empty(T)
    for k in range(T):
        a, b = log.obs_index[k], log.obs_index[k + 1]
        known = slot[a:b] >= 0
        pose, log_w, mu, Sigma, exists, n_eff[k] = fastslam_step(
            pose, log_w, mu, Sigma, exists, log.u[k], log.obs_z[a:b][known], slot[a:b][known],
            log.alpha, log.Q, rng, resample_threshold,
        )
        estimate[k] = particle_mean_cov(pose, log_w)[0]
        if callback is not None:
            callback(k, pose, log_w, mu, Sigma, exists)
    return estimate, n_eff, (pose, log_w, mu, Sigma, exists)
