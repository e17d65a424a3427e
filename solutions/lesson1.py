"""Lesson 1, the basic filter (FastSLAM 1.0, known data association): which reference functions are its tasks.

The student writes five functions of :mod:`solutions.models` (``motion_std``,
``sample_motion``, ``ekf_update``, ``low_variance_resample``,
``fastslam_step``); the notebook provides the others, in locked cells. The
kit's filter (:class:`solutions.fastslam.FastSLAM`) calls the same functions:
its FastSLAM 1.0 step is :func:`solutions.models.fastslam_step` on the
observed landmarks gathered from its map. :func:`run_filter` (provided) is the
lesson's own loop over a log on plain arrays; the kit's loop, with map
backends, history and FastSLAM 2.0, is :func:`solutions.fastslam.run_fastslam`
(the two are tested against each other).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import NDArray

from sim.log import Log, landmark_slots
from sim.metrics import particle_mean_cov
from solutions import models
from solutions.models import fastslam_step

__all__ = ["FUNCTIONS", "run_filter"]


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


#: Lesson 1's functions by name, in the notebook's order (five are solution cells, the rest provided cells).
FUNCTIONS: dict[str, Callable] = {
    f.__name__: f
    for f in (
        models.motion_std,
        models.sample_motion,
        models.measurement_jacobians,
        models.landmark_init,
        models.ekf_update,
        models.update_landmarks,
        models.normalize_log_weights,
        models.effective_sample_size,
        models.low_variance_resample,
        models.fastslam_step,
        run_filter,
    )
}
