"""Data association for FastSLAM with unknown correspondences (lesson 3's reference).

Each particle decides for itself which of its landmarks each observation
belongs to, so wrong decisions die out with the particles that made them
(Montemerlo et al. 2002; Nieto, Guivant, Nebot 2003):

- **likelihood**: observation ``z_k`` against landmark ``n`` of particle
  ``m`` has innovation ``nu = z_k - h(x_m, mu_mn)`` (bearing wrapped) and
  covariance ``S = H Sigma H^T + Q``; its log-likelihood is
  ``-d2/2 - log det(2 pi S)/2`` with the squared Mahalanobis distance
  ``d2 = nu^T S^-1 nu``;
- **gating**: pairs with ``d2`` above a chi-square gate are impossible;
- **new-landmark threshold**: an observation whose best likelihood is below
  ``p0`` starts a new landmark, and contributes ``p0`` to the weight;
- **mutual exclusion**: within one scan a landmark explains at most one
  observation. The joint decision that maximises the product of likelihoods
  (each new landmark counting ``p0``) is an assignment problem, solved per
  particle with the Hungarian method
  (:func:`scipy.optimize.linear_sum_assignment`).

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

Everything is vectorised across particles except the assignment itself; only
landmarks near each particle's pose are considered, so the cost does not grow
with the size of the map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from sim.linalg import inv2
from solutions.models import LOG_2PI, innovation, measurement_jacobians, measurement_model

__all__ = [
    "AssociationConfig",
    "candidate_landmarks",
    "association_log_likelihoods",
    "associate",
    "sample_association",
    "gumbel_perturbed",
    "association_log_weight",
]

NEW = -1  #: association of an observation that starts a new landmark


@dataclass(frozen=True)
class AssociationConfig:
    """Settings of maximum-likelihood data association.

    Attributes
    ----------
    gate : float
        Squared Mahalanobis distance beyond which a pairing is impossible
        (``chi2_gate(0.999)``, about 13.8 for 2 dof).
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
        tentative ones (see :class:`solutions.fastslam.ExistenceConfig`).
        Otherwise a tentative landmark started by clutter next to a real
        post, whose covariance is still wide, often explains the post's next
        observation better than the post's own tight estimate, takes it, and
        lives on as a copy of the post. A confirmed landmark takes part in
        the first round only if its log-likelihood is within this margin of
        the observation's best tentative one, so that a newly found post
        next to a confirmed one still gets its own observations. ``None``:
        one round over all landmarks. Measured while landmarks were confirmed
        at 3 log-odds (now 6, see :class:`~solutions.fastslam.ExistenceConfig`):
        on the ambiguous world
        (``benchmarks/bench_association.py --seeds 20 --filter-seeds 2``,
        M=100, worlds 0-19 and, with ``--first-seed 20``, worlds 20-39: 80
        runs) the default of 5 associates 0.925 and 0.936 of the real
        observations correctly against 0.875 and 0.884 in one round
        (``--confirmed-margin none``), leaves 10 loops of 80 open instead of
        19, and maps 1.04 instead of 1.09-1.10 times the true number of
        landmarks; paired run by run on worlds 20-39 it is better in 24,
        worse in 6. With M=50 (worlds 0-19) it is 0.888 against 0.832, 8
        loops open against 12. On the whole Victoria Park run (``--part
        victoria --filter-seeds 10``) the path is 11.4 +- 1.8 m from the GPS
        against 12.1 +- 2.3 m. Margins of 2 and 10 did worse (0.896 and
        0.898 on worlds 0-19). With landmarks confirmed at 6 it still counts
        (worlds 0-19): 0.949 correct and 3 loops of 40 open, against 0.900
        and 7 in one round. Pairings of real sightings with landmarks that
        clutter began are what still opens loops: ``--oracle``, which forbids
        them (it knows the true ids), associates 0.966 and leaves 2 loops of
        40 open on the same runs (0.953 and 1 in one round, confirmed at 3).
    sample : bool
        Draw each particle's association in proportion to the likelihoods
        (:func:`sample_association`) instead of taking the most likely one;
        the weight factor is then :func:`association_log_weight`. Off by
        default: on the ambiguous world (one round, confirmed at 3, seeds 0-19) it associated
        only 0.53 of the observations correctly and mapped 1.8 times the true
        number of landmarks, since it starts a new landmark for about one in
        a hundred sightings that a mapped one explains well, and the
        marginalised weight does not penalise the copy.
    """

    gate: float = 13.8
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
    valid: NDArray[np.bool_],
    z: NDArray[np.float64],
    Q: ArrayLike,
    gate: float,
    pose_cov: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Log-likelihood of every observation against every candidate landmark, gated.

    Parameters
    ----------
    pose : (M, 3)
    mu : (M, C, 2), Sigma : (M, C, 2, 2), valid : (M, C) bool
        Each particle's candidate landmarks (invalid entries are padding).
    z : (K, 2)
    Q : (2, 2)
    gate : float
    pose_cov : (M, 3, 3) or None
        The pose's uncertainty, for FastSLAM 2.0, which associates before it
        draws the pose: ``pose`` is then the motion model's mean and the
        innovation covariance gains the pose term, ``S = H_x P H_x^T + H Sigma H^T + Q``.
        ``None``: the pose is known (FastSLAM 1.0, after sampling).

    Returns
    -------
    log_lik : (M, K, C) ndarray, ``-inf`` for padding and for pairs outside the gate
    d2 : (M, K, C) ndarray, squared Mahalanobis distances (``inf`` for padding)
    """
    Q = np.asarray(Q, dtype=float)
    safe_mu = np.where(valid[..., None], mu, pose[:, None, :2] + 1.0)  # padding: any point off the pose
    H, H_x = measurement_jacobians(pose[:, None, :], safe_mu)
    S = H @ Sigma @ np.swapaxes(H, -1, -2) + Q  # (M, C, 2, 2): the same for every observation
    if pose_cov is not None:
        S = S + H_x @ pose_cov[:, None] @ np.swapaxes(H_x, -1, -2)
    S_inv, det = inv2(S)
    nu = innovation(z[None, :, None, :], measurement_model(pose[:, None, None, :], safe_mu[:, None, :, :]))
    n0, n1 = nu[..., 0], nu[..., 1]
    Si = S_inv[:, None]
    d2 = n0 * (Si[..., 0, 0] * n0 + Si[..., 0, 1] * n1) + n1 * (Si[..., 1, 0] * n0 + Si[..., 1, 1] * n1)
    d2 = np.where(valid[:, None, :], d2, np.inf)
    ll = -0.5 * d2 - 0.5 * np.log(det)[:, None, :] - LOG_2PI
    return np.where(d2 <= gate, ll, -np.inf), d2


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
