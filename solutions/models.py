"""The pieces of FastSLAM that students write in lesson 1, as the reference.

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
from sim.linalg import inv2  # re-exported: solutions.models.inv2 stays valid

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
    "ekf_update_gated",
    "gated_log_likelihood",
    "update_landmarks",
    "update_landmarks_gated",
    "gaussian_log_likelihood",
    "inv2",
    "normalize_log_weights",
    "effective_sample_size",
    "low_variance_resample",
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


def gaussian_log_likelihood(nu: NDArray[np.float64], S: NDArray[np.float64]) -> NDArray[np.float64]:
    """``log N(nu; 0, S)`` for 2D innovations.

    Parameters
    ----------
    nu : (..., 2) ndarray
    S : (..., 2, 2) ndarray, positive definite

    Returns
    -------
    (...) ndarray
    """
    S_inv, det = inv2(S)
    return _log_normal(nu, S_inv, det)


def _ekf(mu, Sigma, pose, z, Q):
    """The EKF algebra of :func:`ekf_update`, also returning the innovation, S^-1 and det S (for gating).

    :func:`ekf_update` spells the same algebra out in full, because its body is
    lesson 1's reference solution and must stand on its own.
    """
    z_hat = measurement_model(pose, mu)
    H, _ = measurement_jacobians(pose, mu)
    Ht = np.swapaxes(H, -1, -2).copy()
    Sigma_Ht = Sigma @ Ht
    S = H @ Sigma_Ht + Q
    S_inv, det = inv2(S)
    K = Sigma_Ht @ S_inv
    nu = innovation(z, z_hat)
    mu_new = mu + (K @ nu[..., None])[..., 0]
    # Sigma - K S K^T = (I - K H) Sigma, written so that it is symmetric by construction.
    Sigma_new = Sigma - K @ (S @ np.swapaxes(K, -1, -2))
    Sigma_new = 0.5 * (Sigma_new + np.swapaxes(Sigma_new, -1, -2))
    return mu_new, Sigma_new, nu, S_inv, det


def ekf_update(
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    pose: NDArray[np.float64],
    z: NDArray[np.float64],
    Q: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """EKF update of landmarks observed from known poses.

    Parameters
    ----------
    mu : (..., 2) ndarray
    Sigma : (..., 2, 2) ndarray
    pose : (..., 3) ndarray, broadcastable against ``mu``
    z : (..., 2) ndarray, broadcastable against ``mu``
    Q : (2, 2) array_like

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
    return mu_new, Sigma_new, log_lik


def ekf_update_gated(
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    pose: NDArray[np.float64],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float,
    tail: str = "flat",
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`ekf_update` that rejects outliers by their Mahalanobis distance.

    An observation whose squared Mahalanobis distance ``d2 = nu^T S^-1 nu``
    exceeds ``gate`` leaves its landmark unchanged, so one outlier does not
    drag the landmark away. Its likelihood (see :func:`gated_log_likelihood`)
    is either the value at the gate's boundary (``tail="flat"``) or a Huber
    tail that keeps falling, more slowly than the Gaussian
    (``tail="huber"``), so that it bounds an outlier's influence without
    wiping out the particles, yet still favours the particles that explain
    the observation better.

    Returns
    -------
    mu, Sigma, log_lik : as :func:`ekf_update`
    accepted : (...) bool ndarray
    """
    mu_new, Sigma_new, nu, S_inv, det = _ekf(mu, Sigma, pose, z, np.asarray(Q, dtype=float))
    d2 = _mahalanobis2(nu, S_inv)
    ok = d2 <= gate
    log_lik = gated_log_likelihood(d2, det, gate, tail)
    return (
        np.where(ok[..., None], mu_new, mu),
        np.where(ok[..., None, None], Sigma_new, Sigma),
        log_lik,
        ok,
    )


def gated_log_likelihood(d2: NDArray[np.float64], det_S: NDArray[np.float64], gate: float, tail: str = "flat") -> NDArray[np.float64]:
    """Log-likelihood of 2D innovations with an outlier tail beyond the gate.

    Inside the gate (``d2 <= gate``) it is the Gaussian ``-d2/2 - log(det S)/2 - log(2 pi)``.
    Beyond it, ``tail`` chooses the squared distance used in its place:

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
    gate : float, positive
    tail : "flat" or "huber"

    Returns
    -------
    (...) ndarray
    """
    if tail == "flat":
        q = np.minimum(d2, gate)
    elif tail == "huber":
        q = np.where(d2 <= gate, d2, 2.0 * np.sqrt(gate * np.maximum(d2, gate)) - gate)
    else:
        raise ValueError(f"tail must be 'flat' or 'huber', got {tail!r}")
    return -0.5 * q - 0.5 * np.log(det_S) - LOG_2PI


def _mahalanobis2(nu, S_inv):
    """``nu^T S^-1 nu`` for stacks of 2-vectors."""
    n0, n1 = nu[..., 0], nu[..., 1]
    return n0 * (S_inv[..., 0, 0] * n0 + S_inv[..., 0, 1] * n1) + n1 * (S_inv[..., 1, 0] * n0 + S_inv[..., 1, 1] * n1)


def _log_normal(nu, S_inv, det):
    d2 = _mahalanobis2(nu, S_inv)
    return -0.5 * d2 - 0.5 * np.log(det) - LOG_2PI


# ------------------------------------------------------- landmark updates
def update_landmarks(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    z: NDArray[np.float64],
    Q: ArrayLike,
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
    mu_u, Sigma_u, ll = ekf_update(mu, Sigma, pose[:, None, :], z[None], Q)
    if len(new_m):
        mu_u[new_m, new_k], Sigma_u[new_m, new_k] = mu_0, Sigma_0
    return mu_u, Sigma_u, np.where(exists, ll, 0.0).sum(axis=1)


def update_landmarks_gated(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float,
    tail: str = "flat",
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`update_landmarks` with outlier gating (see :func:`ekf_update_gated`).

    An observation farther than ``gate`` (squared Mahalanobis distance) from a
    mapped landmark leaves it unchanged and contributes the likelihood of
    :func:`gated_log_likelihood` with ``tail``. Parameters and returns as
    :func:`update_landmarks`.
    """
    pose = np.asarray(pose, dtype=float)
    z = np.asarray(z, dtype=float)
    new_m, new_k = np.nonzero(~exists)
    if len(new_m):
        mu_0, Sigma_0 = landmark_init(pose[new_m], z[new_k], Q)
        mu, Sigma = mu.copy(), Sigma.copy()
        mu[new_m, new_k], Sigma[new_m, new_k] = mu_0, Sigma_0
    mu_u, Sigma_u, ll, _ = ekf_update_gated(mu, Sigma, pose[:, None, :], z[None], Q, gate, tail)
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
