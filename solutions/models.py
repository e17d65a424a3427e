"""FastSLAM's models and its FastSLAM 1.0 step: the functions students write in lesson 1, as the reference.

The functions of lesson 1's tasks (see :data:`solutions.lesson1.FUNCTIONS`)
are the ones the reference filter :class:`solutions.fastslam.FastSLAM` calls.
Where the kit needs more than the lesson teaches (an outlier gate for real
data), that is a parameter whose default is the lesson's behaviour. The other
functions here (the motion model's Jacobian and covariance, the innovation,
the Mahalanobis distance and the gated likelihood) serve FastSLAM 2.0, data
association and the gate.

Every function is pure and vectorised: leading axes broadcast, so one call
handles one particle or all ``M`` particles, one observation or ``K`` of
them. Notation follows Probabilistic Robotics (see the kit's notation
table): pose ``x = (x, y, theta)``, control ``u = (rot1, trans, rot2)``,
measurement ``z = (range, bearing)``, motion noise ``alpha`` / ``R``,
measurement noise ``Q``, landmark mean ``mu`` and covariance ``Sigma``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import apply_motion, point_from_range_bearing, range_bearing, wrap_angle
from sim.linalg import inv2

__all__ = [
    "motion_std",
    "sample_motion",
    "motion_jacobian",
    "motion_covariance",
    "measurement_model",
    "measurement_jacobians",
    "landmark_init",
    "innovation",
    "ekf_update",
    "mahalanobis2",
    "outlier_gate",
    "gated_log_likelihood",
    "update_landmarks",
    "normalize_log_weights",
    "effective_sample_size",
    "low_variance_resample",
    "fastslam_step",
]

LOG_2PI = float(np.log(2.0 * np.pi))


# ------------------------------------------------------------------ motion
def motion_std(u: ArrayLike, alpha: ArrayLike) -> NDArray[np.float64]:
    """Standard deviations of the odometry increments (PR table 5.6).

    Parameters
    ----------
    u : (..., 3) array_like, ``(rot1 [rad], trans [m], rot2 [rad])``
    alpha : (4,) array_like, the odometry noise parameters ``a1..a4``

    Returns
    -------
    (..., 3) ndarray, standard deviations of ``rot1, trans, rot2``.
    """
    u = np.asarray(u, dtype=float)
    a1, a2, a3, a4 = np.asarray(alpha, dtype=float)
    r1, t, r2 = u[..., 0], u[..., 1], u[..., 2]
    return np.stack(
        [
            np.sqrt(a1 * r1**2 + a2 * t**2),
            np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2)),
            np.sqrt(a1 * r2**2 + a2 * t**2),
        ],
        axis=-1,
    )


def sample_motion(
    pose: ArrayLike, u: ArrayLike, alpha: ArrayLike, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Sample new poses from the odometry motion model, independently per particle.

    Parameters
    ----------
    pose : (M, 3) array_like, [m, m, rad]
    u : (3,) array_like, the measured increments ``(rot1, trans, rot2)``
    alpha : (4,) array_like, odometry noise parameters
    rng : numpy.random.Generator

    Returns
    -------
    (M, 3) ndarray, each row moved by its own noisy copy of ``u``.
    """
    pose = np.asarray(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    noisy = u + motion_std(u, alpha) * rng.standard_normal(pose.shape)
    return apply_motion(pose, noisy)


def motion_jacobian(pose: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """Jacobian ``V`` of the new pose with respect to the increments ``(rot1, trans, rot2)``.

    Parameters
    ----------
    pose : (..., 3) array_like, the pose before the motion
    u : (..., 3) array_like

    Returns
    -------
    (..., 3, 3) ndarray
    """
    pose = np.asarray(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    heading = pose[..., 2] + u[..., 0]
    c, s, t = np.cos(heading), np.sin(heading), u[..., 1]
    shape = np.broadcast_shapes(pose.shape[:-1], u.shape[:-1])
    V = np.zeros(shape + (3, 3))
    V[..., 0, 0] = -t * s
    V[..., 0, 1] = c
    V[..., 1, 0] = t * c
    V[..., 1, 1] = s
    V[..., 2, 0] = 1.0
    V[..., 2, 2] = 1.0
    return V


def motion_covariance(pose: ArrayLike, u: ArrayLike, alpha: ArrayLike) -> NDArray[np.float64]:
    """Covariance ``R = V M V^T`` of the new pose under the odometry model (linearised).

    Returns
    -------
    (..., 3, 3) ndarray, [m^2, m^2, rad^2] blocks.
    """
    V = motion_jacobian(pose, u)
    var = motion_std(u, alpha) ** 2
    return np.einsum("...ij,...j,...kj->...ik", V, np.broadcast_to(var, V.shape[:-1]), V)


# ------------------------------------------------------------- measurement
def measurement_model(pose: ArrayLike, mu: ArrayLike) -> NDArray[np.float64]:
    """Predicted measurement ``h(x, mu)``: range and bearing of landmark ``mu`` from ``pose``.

    Parameters
    ----------
    pose : (..., 3) array_like
    mu : (..., 2) array_like, landmark position [m]

    Returns
    -------
    (..., 2) ndarray, ``(range [m], bearing [rad])``
    """
    return range_bearing(pose, mu)


def measurement_jacobians(pose: ArrayLike, mu: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Jacobians of ``h`` with respect to the landmark and to the pose.

    Parameters
    ----------
    pose : (..., 3) array_like
    mu : (..., 2) array_like

    Returns
    -------
    H_m : (..., 2, 2) ndarray, ``dh/dmu``
    H_x : (..., 2, 3) ndarray, ``dh/dx``
    """
    pose = np.asarray(pose, dtype=float)
    mu = np.asarray(mu, dtype=float)
    dx = mu[..., 0] - pose[..., 0]
    dy = mu[..., 1] - pose[..., 1]
    q = dx**2 + dy**2
    r = np.sqrt(q)
    shape = dx.shape
    H_m = np.empty(shape + (2, 2))
    H_m[..., 0, 0] = dx / r
    H_m[..., 0, 1] = dy / r
    H_m[..., 1, 0] = -dy / q
    H_m[..., 1, 1] = dx / q
    H_x = np.zeros(shape + (2, 3))
    H_x[..., :, :2] = -H_m
    H_x[..., 1, 2] = -1.0
    return H_m, H_x


def landmark_init(pose: ArrayLike, z: ArrayLike, Q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Initialise a landmark EKF from its first measurement (inverse model ``g``).

    ``mu = g(x, z)`` and ``Sigma = H_m^-1 Q H_m^-T`` with ``H_m`` evaluated at
    the new mean.

    Parameters
    ----------
    pose : (..., 3) array_like
    z : (..., 2) array_like
    Q : (2, 2) array_like

    Returns
    -------
    mu : (..., 2) ndarray
    Sigma : (..., 2, 2) ndarray, symmetric positive definite
    """
    mu = point_from_range_bearing(pose, z)
    H_m, _ = measurement_jacobians(pose, mu)
    H_inv, _ = inv2(H_m)
    Sigma = H_inv @ np.asarray(Q, dtype=float) @ np.swapaxes(H_inv, -1, -2)
    return mu, 0.5 * (Sigma + np.swapaxes(Sigma, -1, -2))


def innovation(z: ArrayLike, z_hat: ArrayLike) -> NDArray[np.float64]:
    """Measurement innovation ``z - z_hat`` with the bearing wrapped to ``[-pi, pi)``."""
    nu = np.asarray(z, dtype=float) - np.asarray(z_hat, dtype=float)
    nu[..., 1] = wrap_angle(nu[..., 1])
    return nu


def ekf_update(
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    pose: NDArray[np.float64],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float | None = None,
    tail: str = "huber",
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """EKF update of landmarks observed from known poses.

    Parameters
    ----------
    mu : (..., 2) ndarray
    Sigma : (..., 2, 2) ndarray
    pose : (..., 3) ndarray, broadcastable against ``mu``
    z : (..., 2) ndarray, broadcastable against ``mu``
    Q : (2, 2) array_like
    gate, tail : float or None, "huber" or "flat"
        Not used in lesson 1 (leave them). The kit's filter on real data
        treats an observation whose squared Mahalanobis distance
        ``nu^T S^-1 nu`` exceeds ``gate`` as an outlier: its landmark stays
        unchanged, and its ``log_lik`` follows the heavier ``tail`` of
        :func:`solutions.models.gated_log_likelihood`.

    Returns
    -------
    mu : (..., 2) ndarray, updated means
    Sigma : (..., 2, 2) ndarray, updated covariances ``(I - K H) Sigma``, symmetric
    log_lik : (...) ndarray, ``log N(z; h(x, mu), H Sigma H^T + Q)``, the
        importance weight factor of this observation.
    """
    Q = np.asarray(Q, dtype=float)
    z_hat = range_bearing(pose, mu)  # predicted measurement h(x, mu)
    H, _ = measurement_jacobians(pose, mu)
    Ht = np.swapaxes(H, -1, -2).copy()
    Sigma_Ht = Sigma @ Ht
    S = H @ Sigma_Ht + Q  # innovation covariance
    S_inv, det_S = inv2(S)
    K = Sigma_Ht @ S_inv  # Kalman gain
    nu = np.asarray(z, dtype=float) - z_hat  # innovation, with the bearing wrapped
    nu[..., 1] = wrap_angle(nu[..., 1])
    mu_new = mu + (K @ nu[..., None])[..., 0]
    # (I - K H) Sigma = Sigma - K S K^T, written so that it is symmetric by construction.
    Sigma_new = Sigma - K @ (S @ np.swapaxes(K, -1, -2))
    Sigma_new = 0.5 * (Sigma_new + np.swapaxes(Sigma_new, -1, -2))
    d2 = (nu[..., None, :] @ S_inv @ nu[..., :, None])[..., 0, 0]  # squared Mahalanobis distance
    log_lik = -0.5 * d2 - 0.5 * np.log(det_S) - np.log(2.0 * np.pi)
    if gate is not None:  # the kit's outlier gate (not part of lesson 1)
        inside, log_lik = outlier_gate(nu, S_inv, det_S, gate, tail)
        mu_new = np.where(inside[..., None], mu_new, mu)
        Sigma_new = np.where(inside[..., None, None], Sigma_new, Sigma)
    return mu_new, Sigma_new, log_lik


def mahalanobis2(nu: NDArray[np.float64], S_inv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Squared Mahalanobis distances ``d2 = nu^T S^-1 nu`` of 2D innovations.

    Parameters
    ----------
    nu : (..., 2) ndarray, innovations (bearing wrapped, see :func:`innovation`)
    S_inv : (..., 2, 2) ndarray, inverse innovation covariances, broadcastable against ``nu``

    Returns
    -------
    (...) ndarray
    """
    n0, n1 = nu[..., 0], nu[..., 1]
    return n0 * (S_inv[..., 0, 0] * n0 + S_inv[..., 0, 1] * n1) + n1 * (S_inv[..., 1, 0] * n0 + S_inv[..., 1, 1] * n1)


def outlier_gate(
    nu: NDArray[np.float64], S_inv: NDArray[np.float64], det_S: NDArray[np.float64], gate: float, tail: str = "huber"
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Which innovations fall inside a gate, and their log-likelihood with an outlier tail.

    The gate of :func:`ekf_update`: an innovation whose squared Mahalanobis
    distance (:func:`mahalanobis2`) exceeds ``gate`` is an outlier; its
    log-likelihood follows ``tail`` (:func:`gated_log_likelihood`). The gate
    measures the distance itself, with the one formula that data association
    uses too, whatever way the lesson's :func:`ekf_update` writes its ``d2``.

    Parameters
    ----------
    nu : (..., 2) ndarray, S_inv : (..., 2, 2) ndarray, det_S : (...) ndarray
        Innovations and the inverses and determinants of their covariances ``S``.
    gate : float, positive
    tail : "huber" or "flat"

    Returns
    -------
    inside : (...) bool ndarray, ``d2 <= gate``
    log_lik : (...) ndarray
    """
    d2 = mahalanobis2(nu, S_inv)
    return d2 <= gate, gated_log_likelihood(d2, det_S, gate, tail)


def gated_log_likelihood(
    d2: NDArray[np.float64], det_S: NDArray[np.float64], gate: float | None = None, tail: str = "huber"
) -> NDArray[np.float64]:
    """Log-likelihood of 2D innovations from their Mahalanobis distance, with an outlier tail beyond a gate.

    Inside the gate (``d2 <= gate``, or everywhere when ``gate`` is ``None``)
    it is the Gaussian ``-d2/2 - log(det S)/2 - log(2 pi)``. Beyond it,
    ``tail`` chooses the squared distance used in its place:

    - ``"flat"``: ``gate``, the value at the boundary. Every particle farther
      than the gate gets the same factor, so the observation no longer tells
      the particles apart. When the whole cloud has drifted beyond the gate of
      a correct observation (after a long stretch without landmarks, at a
      loop closure) the filter ignores exactly the sightings that would bring
      it back, and stays lost.
    - ``"huber"``: ``2 sqrt(gate d2) - gate``, the Huber loss in the
      Mahalanobis distance ``d = sqrt(d2)``: continuous with the Gaussian in
      value and slope at the gate, then linear in ``d`` instead of quadratic
      (the log-likelihood of a Laplace-like heavy tail). An outlier costs
      every particle about the same, while a cloud that has drifted is still
      pulled back towards the poses that explain the sighting.

    Parameters
    ----------
    d2 : (...) ndarray, squared Mahalanobis distances ``nu^T S^-1 nu``
    det_S : (...) ndarray, ``det S``
    gate : float (positive) or None
    tail : "huber" or "flat"

    Returns
    -------
    (...) ndarray
    """
    if tail not in ("flat", "huber"):
        raise ValueError(f"tail must be 'flat' or 'huber', got {tail!r}")
    if gate is None:
        q = d2
    elif tail == "flat":
        q = np.minimum(d2, gate)
    else:
        q = np.where(d2 <= gate, d2, 2.0 * np.sqrt(gate * np.maximum(d2, gate)) - gate)
    return -0.5 * q - 0.5 * np.log(det_S) - LOG_2PI


# ------------------------------------------------------- landmark updates
def update_landmarks(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float | None = None,
    tail: str = "huber",
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """FastSLAM's measurement step for the landmarks observed in one scan.

    Each particle initialises the landmarks it has not mapped yet and
    EKF-updates the others; the importance weight factor is the product of the
    updated landmarks' measurement likelihoods (a sum of log-likelihoods).
    A first sighting says nothing about the pose, so it contributes factor 1.

    Parameters
    ----------
    pose : (M, 3) ndarray, the particles' poses
    mu : (M, K, 2) ndarray, the observed landmarks in every particle's map
    Sigma : (M, K, 2, 2) ndarray
    exists : (M, K) bool, whether each particle has mapped each landmark
    z : (K, 2) ndarray, the observations (no landmark twice)
    Q : (2, 2) array_like
    gate, tail : not used in lesson 1 (leave them); passed to :func:`ekf_update`

    Returns
    -------
    mu : (M, K, 2), Sigma : (M, K, 2, 2), new arrays
    log_lik : (M,) ndarray, the log weight factor of each particle
    """
    pose = np.asarray(pose, dtype=float)
    z = np.asarray(z, dtype=float)
    new_m, new_k = np.nonzero(~exists)
    if len(new_m):
        # Unmapped entries hold no landmark: initialise them first, so that the
        # (discarded) update below never computes with an empty slot.
        mu_0, Sigma_0 = landmark_init(pose[new_m], z[new_k], Q)
        mu, Sigma = mu.copy(), Sigma.copy()
        mu[new_m, new_k], Sigma[new_m, new_k] = mu_0, Sigma_0
    mu_u, Sigma_u, ll = ekf_update(mu, Sigma, pose[:, None, :], z[None], Q, gate, tail)
    if len(new_m):
        mu_u[new_m, new_k], Sigma_u[new_m, new_k] = mu_0, Sigma_0
    return mu_u, Sigma_u, np.where(exists, ll, 0.0).sum(axis=1)


# ---------------------------------------------------------------- weights
def normalize_log_weights(log_w: ArrayLike) -> NDArray[np.float64]:
    """Normalise log-weights with log-sum-exp so that ``sum(exp(log_w)) == 1``.

    All ``-inf`` (every particle impossible) falls back to uniform weights
    rather than NaN.
    """
    log_w = np.asarray(log_w, dtype=float)
    top = np.max(log_w)
    if not np.isfinite(top):
        return np.full(log_w.shape, -np.log(log_w.size))
    return log_w - (top + np.log(np.sum(np.exp(log_w - top))))


def effective_sample_size(log_w: ArrayLike) -> float:
    """``N_eff = 1 / sum(w^2)`` of the normalised weights."""
    w = np.exp(normalize_log_weights(log_w))
    return float(1.0 / np.sum(w**2))


def low_variance_resample(log_w: ArrayLike, rng: np.random.Generator) -> NDArray[np.intp]:
    """Low-variance (systematic) resampling: indices of the particles to keep.

    One uniform draw ``r ~ U[0, 1/M)`` places ``M`` equally spaced pointers on
    the cumulative weights; particle ``i`` is chosen about ``M w_i`` times.

    Parameters
    ----------
    log_w : (M,) array_like, log-weights (need not be normalised)
    rng : numpy.random.Generator

    Returns
    -------
    (M,) int ndarray, non-decreasing indices; gather with ``particles.take(idx)``.
    """
    w = np.exp(normalize_log_weights(log_w))
    M = w.size
    pointers = (rng.uniform(0.0, 1.0 / M) + np.arange(M) / M)
    cumulative = np.cumsum(w)
    cumulative[-1] = 1.0  # guard against round-off leaving the last pointer unmatched
    return np.searchsorted(cumulative, pointers, side="right").astype(np.intp)


# ------------------------------------------------------------ the filter step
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
    gate: float | None = None,
    tail: str = "huber",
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
        Resample when ``N_eff < resample_threshold * M`` (0: never).
    gate, tail : not used in lesson 1 (leave them); passed to :func:`update_landmarks`

    Returns
    -------
    pose, log_w, mu, Sigma, exists : the particle set after the step (new arrays),
        with normalised log-weights
    n_eff : float, the effective sample size before resampling
    """
    pose = sample_motion(pose, u, alpha, rng)
    mu, Sigma, exists = mu.copy(), Sigma.copy(), exists.copy()
    if len(slots):
        mu_k, Sigma_k, log_lik = update_landmarks(pose, mu[:, slots], Sigma[:, slots], exists[:, slots], z, Q, gate, tail)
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
