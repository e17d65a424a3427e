"""Data association for FastSLAM with unknown correspondences (lesson 3's reference).

Each particle decides for itself which of its landmarks each observation
belongs to, so wrong decisions die out with the particles that made them
(Montemerlo et al. 2002; Nieto, Guivant, Nebot 2003):

- **likelihood** (:func:`association_log_likelihoods`, lesson 3's task 1):
  observation ``z_k`` against landmark ``n`` of particle ``m`` has innovation
  ``nu = z_k - h(x_m, mu_mn)`` (bearing wrapped) and covariance
  ``S = H Sigma H^T + Q``; its log-likelihood is ``-d2/2 - log det(2 pi S)/2``
  with the squared Mahalanobis distance ``d2 = nu^T S^-1 nu``;
- **gating**: pairs with ``d2`` above a chi-square gate (:func:`chi2_gate`)
  are impossible;
- **new-landmark threshold** (:func:`associate`, task 2): an observation
  whose best likelihood is below ``p0`` starts a new landmark, and
  contributes ``p0`` to the weight;
- **mutual exclusion**: within one scan a landmark explains at most one
  observation. The joint decision that maximises the product of likelihoods
  (each new landmark counting ``p0``) is an assignment problem, solved per
  particle with the Hungarian method
  (:func:`scipy.optimize.linear_sum_assignment`);
- **existence** (:func:`update_existence`, task 3; :class:`ExistenceConfig`):
  each landmark's log-odds of existing grow when it is observed and shrink
  when it should have been seen but was not, and landmarks begun by clutter
  are removed.

- **sampled association** (optional, ``AssociationConfig.sample``): instead
  of the most likely decision, each particle draws one in proportion to the
  likelihoods, so that close calls (two posts of a pair, a post beside a
  clutter detection) are decided differently in different particles and the
  weights later sort them out. The draw is perturb-and-MAP: Gumbel noise on
  every log-likelihood (and on each "new landmark" option), then the same
  most likely joint decision (:func:`sample_association`). For a single
  observation this is an exact draw from ``p(c) ~ exp(log_lik_c)``, with a
  new landmark at ``p0``; for a scan with mutual exclusion it is a standard
  approximation. The weight factor is then each observation's total
  likelihood over all its options (:func:`association_log_weight`), not the
  chosen pairing's, since the choice was sampled (Montemerlo et al. 2002;
  Nieto, Guivant, Nebot 2003).

Everything is vectorised across particles except the assignment itself. The
filter (:class:`solutions.fastslam.FastSLAM`) considers only the landmarks
near each particle's pose (:func:`candidate_landmarks`), so the cost does not
grow with the size of the map; lesson 3's filter (:mod:`solutions.lesson3`)
considers every landmark of each particle's map. How well the settings
associate is measured by ``benchmarks/bench_association.py`` (results in
``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from sim.geometry import range_bearing
from sim.linalg import inv2
from solutions.models import innovation, mahalanobis2, measurement_jacobians, measurement_model

__all__ = [
    "NEW",
    "chi2_gate",
    "AssociationConfig",
    "ExistenceConfig",
    "candidate_landmarks",
    "association_log_likelihoods",
    "associate",
    "sample_association",
    "gumbel_perturbed",
    "association_log_weight",
    "update_existence",
]

NEW = -1  #: association of an observation that starts a new landmark


def chi2_gate(probability: float) -> float:
    """Squared Mahalanobis distance below which a 2D innovation falls with ``probability``.

    The quantile of the chi-square distribution with 2 degrees of freedom,
    ``-2 log(1 - probability)``: ``chi2_gate(0.999)`` is about 13.8.
    """
    return float(-2.0 * np.log1p(-probability))


@dataclass(frozen=True)
class AssociationConfig:
    """Settings of maximum-likelihood data association.

    Lesson 3's filter (:func:`solutions.lesson3.fastslam_step_unknown`) uses ``gate``,
    ``new_log_likelihood`` and ``mutual_exclusion``; the kit's filter
    (:class:`solutions.fastslam.FastSLAM`) all of them.

    Attributes
    ----------
    gate : float
        Squared Mahalanobis distance beyond which a pairing is impossible:
        99.9 % of the innovations of correct pairings fall inside.
    new_log_likelihood : float
        ``log p0``: an observation whose best pairing is less likely starts
        a new landmark (and this is its weight factor).
    mutual_exclusion : bool
        Solve each particle's scan jointly so that no landmark is used twice;
        otherwise each observation takes its most likely landmark on its own.
    search_margin : float, [m]
        Landmarks farther than the sensor's maximum range plus this margin
        from a particle are not considered.
    new_gate : float or None
        An observation left without a landmark starts a new one only if no
        landmark lies within this squared Mahalanobis distance; between
        ``gate`` and ``new_gate`` it is ambiguous and ignored (weight factor
        ``p0``), which keeps a landmark that is slightly off from being
        mapped twice. ``None``: no ambiguous band.
    confirmed_margin : float or None
        With an existence estimate: associate each scan with the confirmed
        landmarks first, and only the observations left over with the
        tentative ones (:class:`ExistenceConfig`). Otherwise a tentative
        landmark started by clutter next to a real post, whose covariance is
        still wide, often explains the post's next observation better than
        the post's own tight estimate, takes it, and lives on as a copy of the
        post. A confirmed landmark takes part in the first round only if its
        log-likelihood is within this margin of the observation's best
        tentative one, so that a newly found post next to a confirmed one
        still gets its own observations. ``None``: one round over all
        landmarks, as in lesson 3.
    sample : bool
        Draw each particle's association in proportion to the likelihoods
        (:func:`sample_association`) instead of taking the most likely one;
        the weight factor is then :func:`association_log_weight`. Off by
        default: the marginalised weight does not penalise a particle that
        starts a new landmark for a sighting that a mapped one explains well,
        so copies of landmarks accumulate.
    """

    gate: float = chi2_gate(0.999)
    new_log_likelihood: float = -8.0
    mutual_exclusion: bool = True
    search_margin: float = 2.0
    new_gate: float | None = None
    confirmed_margin: float | None = 5.0
    sample: bool = False

    def __post_init__(self) -> None:
        if not self.gate > 0:
            raise ValueError(f"gate must be positive, got {self.gate}")
        if self.new_gate is not None and not self.new_gate >= self.gate:
            raise ValueError(f"new_gate must be at least gate ({self.gate}), got {self.new_gate}")
        if not np.isfinite(self.new_log_likelihood):
            raise ValueError("new_log_likelihood must be finite")
        if self.confirmed_margin is not None and not (np.isfinite(self.confirmed_margin) and self.confirmed_margin >= 0):
            raise ValueError(f"confirmed_margin must be None or a finite number >= 0, got {self.confirmed_margin}")


@dataclass(frozen=True)
class ExistenceConfig:
    """Existence log-odds of landmarks under unknown data association (see :func:`update_existence`).

    A new landmark starts at ``hit``; each scan adds ``hit`` when it is
    observed and ``miss`` (not positive) when it should have been seen - within
    ``range_fraction`` of the sensor's maximum range and within its field of
    view from the particle's pose - but was not. It is removed when its
    log-odds fall below ``remove_below``; they never exceed ``max_odds``, so
    that a landmark that disappears is forgotten in bounded time, after
    ``(max_odds - remove_below) / -miss`` scans in view. Clutter seen once is
    gone after ``(hit - remove_below) / -miss`` scans in view, while a real
    landmark detected with probability ``p`` gains ``p hit + (1 - p) miss``
    per scan. ``range_fraction`` stays below 1 because a real landmark near
    the range limit that a particle places slightly too close would count as
    missed.

    Landmarks below ``confirm`` are tentative. The kit's filter
    (:class:`solutions.fastslam.FastSLAM`) keeps and uses them, but its
    reported map leaves them out (clutter seen once far away may never be
    checked again), it associates the confirmed ones first
    (:attr:`AssociationConfig.confirmed_margin`), and unless
    ``weigh_tentative`` a sighting that a tentative landmark explains weighs
    the particle like a new landmark (``p0``), not by its likelihood (and, in
    FastSLAM 2.0, does not steer the particle's proposal). A tentative
    landmark may be clutter, or a copy of a post begun by a sighting that fell
    just outside the post's gate; weighted by its likelihood, such a copy,
    still wide and so explaining the next sighting well, wins its particle the
    resampling over the particles that gave the sighting to the confirmed
    post, and lives on as a duplicate. A real post in view is confirmed after
    about ``confirm / (p hit + (1 - p) miss)`` scans, and stays confirmed
    through ``(max_odds - confirm) / -miss`` scans in view without a sighting.
    Lesson 3's filter reports the landmarks at ``confirm`` or above too, but
    associates in one round and weighs every pairing by its likelihood.
    """

    hit: float = 1.0
    miss: float = -0.25
    remove_below: float = 0.0
    confirm: float = 6.0
    max_odds: float = 8.0
    range_fraction: float = 0.9
    weigh_tentative: bool = False

    def __post_init__(self) -> None:
        if not (self.hit > 0 >= self.miss):
            raise ValueError(f"existence hit must be positive and miss not positive, got {self.hit}, {self.miss}")
        if not (self.remove_below < self.hit and self.remove_below < self.confirm <= self.max_odds):
            raise ValueError(f"existence thresholds must satisfy remove_below < hit and remove_below < confirm <= "
                             f"max_odds, got {self.remove_below}, {self.hit}, {self.confirm}, {self.max_odds}")
        if not 0 < self.range_fraction <= 1:
            raise ValueError(f"range_fraction must be in (0, 1], got {self.range_fraction}")


def candidate_landmarks(
    pose: NDArray[np.float64], mu: NDArray[np.float64], exists: NDArray[np.bool_], max_distance: float
) -> NDArray[np.intp]:
    """Slots of each particle's landmarks within ``max_distance`` of its pose.

    Parameters
    ----------
    pose : (M, 3), mu : (M, N, 2), exists : (M, N) bool
    max_distance : float, [m]

    Returns
    -------
    (M, C) int ndarray, padded with ``-1`` (``C`` is the largest count).
    """
    dx = mu[..., 0] - pose[:, None, 0]
    dy = mu[..., 1] - pose[:, None, 1]
    near = exists & (dx * dx + dy * dy <= max_distance**2)
    m, n = np.nonzero(near)  # row-major: slots in order within each particle
    counts = np.bincount(m, minlength=len(pose))
    C = int(counts.max()) if m.size else 0
    column = np.arange(m.size) - np.repeat(np.cumsum(counts) - counts, counts)
    out = np.full((len(pose), C), -1, dtype=np.intp)
    out[m, column] = n
    return out


def association_log_likelihoods(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    exists: NDArray[np.bool_],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float,
    pose_cov: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Log-likelihood of every observation against every landmark of every particle, gated.

    Parameters
    ----------
    pose : (M, 3) ndarray, the particles' poses [m, m, rad]
    mu : (M, N, 2) ndarray, Sigma : (M, N, 2, 2) ndarray, exists : (M, N) bool
        Every particle's landmarks (slots with ``exists`` False hold none).
    z : (K, 2) ndarray, the observations of one scan [m, rad]
    Q : (2, 2) array_like, measurement noise
    gate : float
        Largest squared Mahalanobis distance of a possible pairing.
    pose_cov : (M, 3, 3) ndarray or None
        Not used in lesson 3 (leave it ``None``): the pose's uncertainty, for
        FastSLAM 2.0, which associates before it draws the pose. ``pose`` is
        then the motion model's mean and the innovation covariance gains the
        pose term, ``S = H_x P H_x^T + H Sigma H^T + Q``.

    Returns
    -------
    log_lik : (M, K, N) ndarray
        ``log N(z_k; h(x_m, mu_mn), S_mn)`` with ``S = H Sigma H^T + Q``;
        ``-inf`` for empty slots and for pairs outside the gate.
    d2 : (M, K, N) ndarray
        Squared Mahalanobis distances ``nu^T S^-1 nu``; ``inf`` for empty slots.
    """
    Q = np.asarray(Q, dtype=float)
    z = np.asarray(z, dtype=float)
    # Empty slots hold no landmark: put a harmless point there so that the algebra stays finite.
    mu = np.where(exists[..., None], mu, pose[:, None, :2] + 1.0)
    # The landmark terms, (M, N, ...): they do not depend on the observation.
    H, H_x = measurement_jacobians(pose[:, None, :], mu)
    S = H @ Sigma @ np.swapaxes(H, -1, -2) + Q  # innovation covariance
    if pose_cov is not None:
        S = S + H_x @ pose_cov[:, None] @ np.swapaxes(H_x, -1, -2)
    S_inv, det_S = inv2(S)
    # Axes (particle m, observation k, landmark n): (M, K, N, 2) innovations, the bearing wrapped.
    nu = innovation(z[None, :, None, :], measurement_model(pose[:, None, None, :], mu[:, None, :, :]))
    d2 = mahalanobis2(nu, S_inv[:, None])  # squared Mahalanobis distance
    d2 = np.where(exists[:, None, :], d2, np.inf)
    log_lik = -0.5 * d2 - 0.5 * np.log(det_S[:, None]) - np.log(2.0 * np.pi)
    log_lik = np.where(d2 <= gate, log_lik, -np.inf)  # the gate (and no empty slot)
    return log_lik, d2


def associate(log_lik: NDArray[np.float64], new_log_likelihood: float, mutual_exclusion: bool = True) -> NDArray[np.intp]:
    """Each particle's most likely joint association of a scan.

    Parameters
    ----------
    log_lik : (M, K, C) ndarray
        From :func:`association_log_likelihoods` (``-inf``: impossible).
    new_log_likelihood : float
        ``log p0`` of starting a new landmark.
    mutual_exclusion : bool
        At most one observation per landmark (an assignment per particle);
        otherwise every observation picks its best landmark independently.

    Returns
    -------
    (M, K) int ndarray: the candidate column of each observation, or
    :data:`NEW` (``-1``) for a new landmark.
    """
    M, K, C = log_lik.shape
    best = np.argmax(log_lik, axis=2) if C else np.zeros((M, K), dtype=np.intp)
    best_ll = np.take_along_axis(log_lik, best[..., None], axis=2)[..., 0] if C else np.full((M, K), -np.inf)
    choice = np.where(best_ll > new_log_likelihood, best, NEW)
    if not mutual_exclusion or K < 2 or C == 0:
        return choice
    # Only particles where two observations want the same landmark need the assignment.
    taken = np.where(choice >= 0, choice, C + np.arange(K))
    sorted_taken = np.sort(taken, axis=1)
    conflict = np.any(sorted_taken[:, 1:] == sorted_taken[:, :-1], axis=1)
    big = 1e6
    for m in np.flatnonzero(conflict):
        # Columns: the C candidates, then one "new landmark" column per observation.
        cost = np.full((K, C + K), big)
        finite = np.isfinite(log_lik[m])
        cost[:, :C][finite] = -log_lik[m][finite]
        cost[np.arange(K), C + np.arange(K)] = -new_log_likelihood
        rows, cols = linear_sum_assignment(cost)
        out = np.full(K, NEW)
        out[rows] = np.where(cols < C, cols, NEW)
        choice[m] = out
    return choice


def sample_association(
    log_lik: NDArray[np.float64],
    new_log_likelihood: float,
    rng: np.random.Generator,
    mutual_exclusion: bool = True,
) -> NDArray[np.intp]:
    """Each particle's association of a scan, drawn in proportion to the likelihoods.

    Perturb-and-MAP: every finite log-likelihood gets independent standard
    Gumbel noise, so does each observation's "new landmark" option, and the
    most likely decision of the perturbed values is returned
    (:func:`associate`). Without a conflict between observations this draws
    observation ``k``'s landmark ``c`` with probability
    ``exp(log_lik[m, k, c]) / (sum_c' exp(log_lik[m, k, c']) + p0)`` and a new
    landmark with ``p0 / (...)``, exactly (the Gumbel-max trick); with mutual
    exclusion the joint draw is an approximation.

    Parameters
    ----------
    log_lik : (M, K, C) ndarray, ``-inf`` for impossible pairings
    new_log_likelihood : float, ``log p0``
    rng : numpy.random.Generator
    mutual_exclusion : bool

    Returns
    -------
    (M, K) int ndarray, as :func:`associate`.
    """
    return associate(gumbel_perturbed(log_lik, rng), new_log_likelihood, mutual_exclusion)


def gumbel_perturbed(log_lik: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    """``log_lik (M, K, C)`` plus standard Gumbel noise, the noise of each "new landmark" option included.

    The new-landmark option's noise is moved onto the other options of its
    observation (subtracted from them): each observation takes exactly one
    option, so shifting all of its options by one constant changes neither
    the draw nor the assignment, and the threshold stays ``log p0``.
    """
    M, K, C = log_lik.shape
    return log_lik + (rng.gumbel(size=(M, K, C)) - rng.gumbel(size=(M, K, 1)))


def association_log_weight(log_lik: NDArray[np.float64], new_log_likelihood: float) -> NDArray[np.float64]:
    """Log weight factor of a sampled association, ``(M,)``.

    The sum over observations of ``log(sum_c exp(log_lik[m, k, c]) + p0)``:
    the likelihood of each observation with its association marginalised out,
    which is the importance weight when the association is drawn from
    :func:`sample_association` (mutual exclusion is ignored here).
    """
    M, K, C = log_lik.shape
    options = np.concatenate([log_lik, np.full((M, K, 1), float(new_log_likelihood))], axis=2)
    top = options.max(axis=2, keepdims=True)  # finite: p0 is always an option
    return (top[..., 0] + np.log(np.exp(options - top).sum(axis=2))).sum(axis=1)


def update_existence(
    pose: NDArray[np.float64],
    mu: NDArray[np.float64],
    exists: NDArray[np.bool_],
    log_odds: NDArray[np.float64],
    observed: NDArray[np.bool_],
    view_range: float,
    fov: float,
    hit: float,
    miss: float,
    remove_below: float,
    max_odds: float,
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
        As in :class:`ExistenceConfig`.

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
