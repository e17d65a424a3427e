"""Reference FastSLAM 1.0 and 2.0, with known or unknown data association.

One core serves both variants; only the proposal differs:

- FastSLAM 1.0 samples each particle's pose from the motion model and weights
  it by the measurement likelihood of its landmark EKFs. With known data
  association its step is lesson 1's :func:`solutions.models.fastslam_step`,
  run on the observed landmarks gathered from the map backend.
- FastSLAM 2.0 (Montemerlo et al. 2003) samples from the proposal that also
  includes the current measurements: starting from the motion model's
  Gaussian ``N(g(x, u), R)``, each observed, already-mapped landmark refines
  the proposal like an EKF update of the pose with the innovation covariance
  ``Z = H_m Sigma H_m^T + Q``; the pose is then drawn from the final Gaussian.
  The weight is the product of the measurement predictive likelihoods
  ``N(z_j; z_hat_j, H_x P_{j-1} H_x^T + Z_j)``, which do not depend on the drawn
  pose.

Then both update the landmark EKFs from the drawn pose, add the log-weights,
and resample (low variance) when the effective sample size falls below a
threshold. Particles are arrays, vectorised across particles and observations.

With unknown association (``association="ml"``, :mod:`solutions.association`)
each particle pairs the scan with its own landmarks. FastSLAM 1.0 does so from
its drawn pose; FastSLAM 2.0 from the motion model's mean, with the pose term
``H_x R H_x^T`` in the innovation covariance, and then refines its proposal with
the sightings it paired with confirmed landmarks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import apply_motion, wrap_angle
from sim.linalg import inv2
from sim.log import Log
from sim.metrics import particle_mean_cov
from solutions.association import (
    AssociationConfig,
    ExistenceConfig,
    associate,
    association_log_likelihoods,
    association_log_weight,
    candidate_landmarks,
    gumbel_perturbed,
    update_existence,
)
from solutions.maps import DenseMap
from solutions.tree import TreeMap
from solutions.models import (
    effective_sample_size,
    fastslam_step,
    gated_log_likelihood,
    innovation,
    low_variance_resample,
    measurement_jacobians,
    measurement_model,
    motion_covariance,
    normalize_log_weights,
    sample_motion,
    update_landmarks,
)

__all__ = ["FastSLAMConfig", "FastSLAM", "FastSLAMResult", "run_fastslam"]


@dataclass(frozen=True)
class FastSLAMConfig:
    """Settings of a FastSLAM run.

    Attributes
    ----------
    n_particles : int
        ``M``.
    variant : "1.0" or "2.0"
        The proposal: motion model only (1.0) or including the measurements (2.0).
    resample_threshold : float
        Resample when ``N_eff < resample_threshold * M`` (1.0 resamples every step).
    alpha : tuple of 4 floats or None
        Odometry noise; ``None`` takes the log's.
    Q : 2x2 nested tuple or None
        Measurement noise; ``None`` takes the log's.
    gate : float or None
        Squared Mahalanobis distance beyond which a particle treats an
        observation as an outlier: it leaves the landmark unchanged and
        weighs the particle by ``gate_tail`` (the ``gate`` of
        :func:`solutions.models.ekf_update`); ``None`` accepts everything.
        :func:`solutions.association.chi2_gate` ``(0.999)`` suits real data.
    gate_tail : "huber" or "flat"
        The weight of an observation beyond the gate
        (:func:`solutions.models.gated_log_likelihood`): ``"huber"`` keeps
        telling the particles apart (log-likelihood linear in the
        Mahalanobis distance), ``"flat"`` gives every particle beyond the
        gate the same weight, so a filter whose whole cloud has drifted
        beyond the gate of correct sightings ignores them and stays lost.
        ``benchmarks/bench_fastslam.py real`` compares the two on MR.CLAM
        (``benchmarks/RESULTS.md``, section ``fastslam.real``).
    keep_history : bool
        Keep every step's particle poses and resampling ancestry, needed for
        the best particle's path and animations (``T M`` poses of memory).
    map_backend : "dense" or "tree"
        How the particles' maps are stored: dense arrays
        (:class:`solutions.maps.DenseMap`, resampling copies ``M N`` landmarks)
        or persistent trees shared between particles
        (:class:`solutions.tree.TreeMap`, ``O(M log N)``). Both give the same
        estimates for the same seed.
    association : "known" or "ml"
        Known data association (the observations' landmark ids) or
        per-particle maximum likelihood with gating, a new-landmark threshold
        and mutual exclusion (:mod:`solutions.association`, settings ``da``);
        observation ids are then ignored.
    da : AssociationConfig
        With ``association="ml"``: the association's settings.
    existence : ExistenceConfig or None
        With ``association="ml"``: the existence estimate that removes
        spurious landmarks (:func:`solutions.association.update_existence`;
        ``None`` keeps every landmark).
    """

    n_particles: int = 100
    variant: Literal["1.0", "2.0"] = "1.0"
    resample_threshold: float = 0.5
    alpha: tuple[float, float, float, float] | None = None
    Q: tuple[tuple[float, float], tuple[float, float]] | None = None
    gate: float | None = None
    gate_tail: Literal["huber", "flat"] = "huber"
    keep_history: bool = True
    map_backend: Literal["dense", "tree"] = "dense"
    association: Literal["known", "ml"] = "known"
    da: AssociationConfig = AssociationConfig()
    existence: ExistenceConfig | None = ExistenceConfig()

    def __post_init__(self) -> None:
        if int(self.n_particles) < 1:
            raise ValueError(f"n_particles must be at least 1, got {self.n_particles}")
        if self.variant not in ("1.0", "2.0"):
            raise ValueError(f"variant must be '1.0' or '2.0', got {self.variant!r}")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise ValueError(f"resample_threshold must be in [0, 1], got {self.resample_threshold}")
        if self.map_backend not in ("dense", "tree"):
            raise ValueError(f"map_backend must be 'dense' or 'tree', got {self.map_backend!r}")
        if self.association not in ("known", "ml"):
            raise ValueError(f"association must be 'known' or 'ml', got {self.association!r}")
        if self.gate is not None and not self.gate > 0:
            raise ValueError(f"gate must be positive, got {self.gate}")
        if self.gate_tail not in ("huber", "flat"):
            raise ValueError(f"gate_tail must be 'huber' or 'flat', got {self.gate_tail!r}")


@dataclass(frozen=True, eq=False)
class StepInfo:
    """What one filter step did."""

    n_eff: float
    resampled: bool
    n_updates: int  # particle-observation updates


class FastSLAM:
    """A FastSLAM filter (1.0 or 2.0; landmark ids given, or associated per particle: ``config.association``).

    Parameters
    ----------
    config : FastSLAMConfig
    initial_pose : (3,) array_like
        Every particle starts here (this fixes the map frame).
    alpha : (4,) array_like
    Q : (2, 2) array_like
    rng : numpy.random.Generator
    max_range, fov : float, [m], [rad]
        The sensor's limits, for the existence estimate of unknown association.

    Attributes
    ----------
    pose : (M, 3) ndarray
    log_w : (M,) ndarray, normalised log-weights
    map : DenseMap or TreeMap
    landmark_ids : list of int
        The landmark id held in each map slot (slots are shared by all
        particles because the association is known).
    """

    def __init__(
        self,
        config: FastSLAMConfig,
        initial_pose: ArrayLike,
        alpha: ArrayLike,
        Q: ArrayLike,
        rng: np.random.Generator,
        *,
        max_range: float = float("inf"),
        fov: float = 2 * np.pi,
    ):
        M = int(config.n_particles)
        self.max_range, self.fov = float(max_range), float(fov)
        self.n_slots = np.zeros(M, dtype=np.intp)  # slots used per particle (unknown association)
        self.last_slots: NDArray[np.intp] | None = None  # (M, K): each observation's slot in each particle
        self.config = config
        self.alpha = np.asarray(config.alpha if config.alpha is not None else alpha, dtype=float)
        self.Q = np.asarray(config.Q if config.Q is not None else Q, dtype=float)
        self.rng = rng
        self.pose = np.tile(np.asarray(initial_pose, dtype=float), (M, 1))
        self.log_w = np.full(M, -np.log(M))
        self.map = DenseMap.empty(M) if config.map_backend == "dense" else TreeMap.empty(M)
        self.landmark_ids: list[int] = []
        self._slot_of_id: dict[int, int] = {}

    # ----------------------------------------------------------- public API
    def step(self, u: ArrayLike, z: ArrayLike, ids: ArrayLike) -> StepInfo:
        """One filter step: :meth:`update`, then :meth:`resample_if_needed`.

        Parameters
        ----------
        u : (3,) array_like, odometry increments since the last step
        z : (K, 2) array_like, range-bearing observations
        ids : (K,) array_like of int, their landmark ids; negative ids
            (clutter, unknown) are ignored by this known-association filter.
        """
        n_updates = self.update(u, z, ids)
        n_eff = effective_sample_size(self.log_w)
        idx = self.resample_if_needed()
        return StepInfo(n_eff=n_eff, resampled=idx is not None, n_updates=n_updates)

    def update(self, u: ArrayLike, z: ArrayLike, ids: ArrayLike) -> int:
        """Propose new poses, update the observed landmarks and the weights.

        Returns the number of particle-observation updates done.
        """
        u = np.asarray(u, dtype=float)
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        ids = np.asarray(ids).reshape(-1)
        if self.config.association == "ml":
            self.log_w = normalize_log_weights(self.log_w + self._update_unknown(u, z))
            return len(z) * self.n_particles
        keep = ids >= 0
        z, ids = z[keep], ids[keep]
        slots = self._slots(ids)
        if self.config.variant == "2.0" and len(slots):
            self.pose, log_lik = self._propose_fastslam2(u, z, slots)
            self._update_landmarks(z, slots)
            self.log_w = normalize_log_weights(self.log_w + log_lik)
        else:
            self._fastslam1_step(u, z, slots)
        return len(slots) * self.n_particles

    def resample_if_needed(self) -> NDArray[np.intp] | None:
        """Low-variance resampling when ``N_eff < threshold * M``; returns the indices or ``None``."""
        if effective_sample_size(self.log_w) >= self.config.resample_threshold * self.n_particles:
            return None
        idx = low_variance_resample(self.log_w, self.rng)
        self.resample(idx)
        return idx

    def resample(self, idx: NDArray[np.intp]) -> None:
        """Replace the particles by copies of particles ``idx``, with uniform weights."""
        self.pose = self.pose[idx]
        self.n_slots = self.n_slots[idx]
        self.map = self.map.take(idx)
        self.log_w = np.full(len(idx), -np.log(len(idx)))

    @property
    def n_particles(self) -> int:
        return int(self.pose.shape[0])

    def best(self) -> int:
        """Index of the particle with the largest weight."""
        return int(np.argmax(self.log_w))

    def landmarks(self, i: int) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Ids ``(N,)``, means ``(N, 2)`` and covariances ``(N, 2, 2)`` of particle ``i``'s map.

        With unknown association the ids are the particle's own slot numbers.
        """
        slots, mu, Sigma = self.map.particle(i)
        if self.config.association == "ml":
            ex = self.config.existence
            if ex is not None:
                confirmed = self.map.gather_odds(slots[None].repeat(self.n_particles, 0))[i] >= ex.confirm
                slots, mu, Sigma = slots[confirmed], mu[confirmed], Sigma[confirmed]
            return slots.astype(np.int64), mu, Sigma  # ids are the particle's own slot numbers
        return np.asarray(self.landmark_ids, dtype=np.int64)[slots], mu, Sigma

    def mean_and_cov(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Weighted mean pose (circular mean heading) and covariance of the particles."""
        return particle_mean_cov(self.pose, self.log_w)

    # ------------------------------------------------------------ internals
    def _slots(self, ids: NDArray) -> NDArray[np.intp]:
        slots = np.empty(len(ids), dtype=np.intp)
        for j, i in enumerate(ids.tolist()):
            s = self._slot_of_id.get(i)
            if s is None:
                s = self._slot_of_id[i] = len(self.landmark_ids)
                self.landmark_ids.append(i)
            slots[j] = s
        self.map.reserve(len(self.landmark_ids))
        return slots

    def _fastslam1_step(self, u: NDArray, z: NDArray, slots: NDArray[np.intp]) -> None:
        """FastSLAM 1.0: lesson 1's step (:func:`solutions.models.fastslam_step`) on the observed landmarks.

        They are gathered from the map backend and scattered back. The step does not resample
        (``resample_threshold=0``): :meth:`resample_if_needed` does, with the same rule, and hands out the
        indices for the history. Further sightings of a landmark seen twice in one scan update it in turn.
        """
        first, *later = _unique_passes(slots)
        mu, Sigma, exists = self.map.gather(slots[first])
        self.pose, self.log_w, mu, Sigma, _, _ = fastslam_step(
            self.pose, self.log_w, mu, Sigma, exists, u, z[first], np.arange(len(first)), self.alpha, self.Q,
            self.rng, resample_threshold=0.0, gate=self.config.gate, tail=self.config.gate_tail,
        )
        self.map.scatter(slots[first], mu, Sigma)
        if later:
            rest = np.concatenate(later)
            self.log_w = normalize_log_weights(self.log_w + self._update_landmarks(z[rest], slots[rest]))

    def _update_landmarks(self, z: NDArray, slots: NDArray[np.intp]) -> NDArray[np.float64]:
        """EKF-update (or initialise) the observed landmarks from the current poses.

        Returns the log-likelihood of the observations per particle, ``(M,)``.
        """
        log_lik = np.zeros(self.n_particles)
        for sel in _unique_passes(slots):
            s = slots[sel]
            mu, Sigma, exists = self.map.gather(s)
            mu, Sigma, ll = update_landmarks(self.pose, mu, Sigma, exists, z[sel], self.Q, self.config.gate, self.config.gate_tail)
            log_lik += ll
            self.map.scatter(s, mu, Sigma)
        return log_lik

    def _update_unknown(self, u: NDArray, z: NDArray) -> NDArray[np.float64]:
        """Move the particles, associate, update or create landmarks per particle, keep the existence estimate.

        FastSLAM 1.0 draws the poses from the motion model first and associates from them. FastSLAM 2.0
        associates from the motion model's mean, with the pose's uncertainty in the likelihoods, then draws
        each pose from the proposal refined by the sightings of its confirmed landmarks (tentative ones may
        be clutter, so they neither steer the pose nor weigh), and updates the landmarks from the drawn pose.

        Returns the log weight factor of each particle, ``(M,)``.
        """
        M, da = self.n_particles, self.config.da
        fastslam2 = self.config.variant == "2.0"
        if fastslam2:
            pose, P = apply_motion(self.pose, u), motion_covariance(self.pose, u, self.alpha)
        else:
            pose, P = sample_motion(self.pose, u, self.alpha, self.rng), None
            self.pose = pose
        reach = self.max_range + da.search_margin if np.isfinite(self.max_range) else np.inf
        mu_all, exists_all = self.map.all_landmarks()
        cand = candidate_landmarks(pose, mu_all, exists_all, reach)  # (M, C), -1 padded
        valid = cand >= 0
        cand0 = np.where(valid, cand, 0)
        C = cand.shape[1]
        mu_c, Sigma_c, _ = self.map.gather(cand0)
        ll, d2 = association_log_likelihoods(pose, mu_c, Sigma_c, valid, z, self.Q, da.gate, pose_cov=P)
        ex = self.config.existence
        odds_c = self.map.gather_odds(cand0) if ex is not None and C else None  # (M, C) existence log-odds
        tentative = None  # (M, C): candidates below the confirmation odds, where needed
        if odds_c is not None and (da.confirmed_margin is not None or (da.sample and not ex.weigh_tentative)):
            tentative = valid & (odds_c < ex.confirm)
        if da.sample:
            # Draw the decisions (see sample_association): perturb the log-likelihoods, then decide as below.
            ll_w = ll if tentative is None or ex.weigh_tentative else np.where(tentative[:, None, :], -np.inf, ll)
            weight = association_log_weight(ll_w, da.new_log_likelihood)
            decide_on = gumbel_perturbed(ll, self.rng)
        else:
            decide_on = ll
        if tentative is not None and da.confirmed_margin is not None:
            # Two rounds: confirmed landmarks (unless a tentative one is far more likely), then tentative ones.
            best_tentative = np.where(tentative[:, None, :], decide_on, -np.inf).max(axis=2, keepdims=True)  # (M, K, 1)
            first = ~tentative[:, None, :] & (decide_on >= best_tentative - da.confirmed_margin)
            choice = associate(np.where(first, decide_on, -np.inf), da.new_log_likelihood, da.mutual_exclusion)
            left = choice < 0
            if (left.any(axis=1) & tentative.any(axis=1)).any():
                second = associate(np.where(tentative[:, None, :] & left[:, :, None], decide_on, -np.inf),
                                   da.new_log_likelihood, da.mutual_exclusion)
                choice = np.where(left, second, choice)
        else:
            choice = associate(decide_on, da.new_log_likelihood, da.mutual_exclusion)  # (M, K)
        unexplained = choice < 0
        # Near a landmark but outside its gate: ambiguous, neither used nor mapped.
        ignored = unexplained & (d2.min(axis=2, initial=np.inf) <= (da.new_gate if da.new_gate is not None else -1.0))
        new = unexplained & ~ignored
        fresh = self.n_slots[:, None] + np.cumsum(new, axis=1) - 1
        old = np.take_along_axis(cand0, np.maximum(choice, 0), axis=1) if C else fresh
        slots = np.where(new, fresh, np.where(ignored, -1, old))
        self.n_slots = self.n_slots + new.sum(axis=1)
        self.map.reserve(int(self.n_slots.max()) if M else 0)
        self.last_slots = slots
        log_lik = unexplained.sum(axis=1) * da.new_log_likelihood
        used = slots >= 0
        if fastslam2 and not used.any():  # nothing to refine the proposal with: the motion model, as with known ids
            self.pose = sample_motion(self.pose, u, self.alpha, self.rng)
        if used.any():
            slots0 = np.where(used, slots, 0)
            mu, Sigma, exists = self.map.gather(slots0)
            prior_odds = self.map.gather_odds(slots0) if ex is not None else None
            if fastslam2:
                steer = exists & used
                if ex is not None and not ex.weigh_tentative:
                    steer &= prior_odds >= ex.confirm
                mean, P, ll_steer = self._refine_proposal(pose, P, z, mu, Sigma, steer, None)
                self.pose = _draw(mean, P, self.rng)
        if odds_c is not None:
            # The existence estimate, from the final poses: candidates observed gain, those missed lose.
            seen = np.zeros((M, C + 1), dtype=bool)
            np.put_along_axis(seen, np.where(choice >= 0, choice, C), True, axis=1)
            seen = seen[:, :C]
            odds_new, keep = update_existence(self.pose, mu_c, valid, odds_c, seen, ex.range_fraction * self.max_range,
                                              self.fov, ex.hit, ex.miss, ex.remove_below, ex.max_odds)
        if used.any():
            mu, Sigma, ll_upd = update_landmarks(self.pose, mu, Sigma, exists & used, z, self.Q)
            if fastslam2:
                # The weight is the proposal's predictive likelihood; a tentative landmark's sighting weighs p0.
                ll_upd = ll_steer + (exists & used & ~steer).sum(axis=1) * da.new_log_likelihood
            elif ex is not None and not ex.weigh_tentative and not da.sample:
                # A tentative landmark may be clutter: a sighting it explains weighs like a new landmark. The
                # update's likelihood of a pairing is its association log-likelihood, taken out again here.
                on_tentative = exists & used & (prior_odds < ex.confirm)  # (M, K)
                if on_tentative.any():
                    picked = np.take_along_axis(ll, np.maximum(choice, 0)[..., None], axis=2)[..., 0]
                    ll_upd = ll_upd + np.where(on_tentative, da.new_log_likelihood - picked, 0.0).sum(axis=1)
            log_lik = log_lik + ll_upd
            odds = None
            if ex is not None:  # a new landmark starts at one hit; the others as update_existence says
                odds = np.where(new, ex.hit, np.take_along_axis(odds_new, np.maximum(choice, 0), axis=1) if C else 0.0)
            self.map.scatter(slots0, mu, Sigma, mask=None if used.all() else used, odds=odds)
        if odds_c is not None:
            self._forget_missed(cand0, mu_c, Sigma_c, keep & ~seen & (odds_new != odds_c), valid & ~keep, odds_new)
        return weight if da.sample else log_lik

    def _forget_missed(self, cand: NDArray, mu: NDArray, Sigma: NDArray, lowered: NDArray, gone: NDArray,
                       odds: NDArray) -> None:
        """Store the ``lowered`` log-odds ``odds`` of candidates ``cand (M, C)`` that a scan missed; remove the ``gone``.

        ``mu``, ``Sigma``: the candidates' landmarks (unchanged by the scan, since it did not observe them).
        """
        if lowered.any():
            self.map.scatter(cand, mu, Sigma, mask=lowered, odds=odds)
        if gone.any():
            self.map.remove(cand, gone)

    def _propose_fastslam2(self, u: NDArray, z: NDArray, slots: NDArray[np.intp]) -> tuple[NDArray, NDArray]:
        """Draw poses from the FastSLAM 2.0 proposal; return them and the log-weights ``(M,)``."""
        mean = apply_motion(self.pose, u)
        P = motion_covariance(self.pose, u, self.alpha)
        mu, Sigma, exists = self.map.gather(slots)
        mean, P, log_w = self._refine_proposal(mean, P, z, mu, Sigma, exists, self.config.gate)
        return _draw(mean, P, self.rng), log_w

    def _refine_proposal(self, mean: NDArray, P: NDArray, z: NDArray, mu: NDArray, Sigma: NDArray,
                         use: NDArray[np.bool_], gate: float | None) -> tuple[NDArray, NDArray, NDArray]:
        """FastSLAM 2.0's proposal: refine the motion Gaussian ``N(mean, P)`` by each observation in turn.

        ``mu (M, K, 2)``, ``Sigma (M, K, 2, 2)``: the landmark that observation ``z[j]`` is paired with in
        each particle, where ``use[:, j]``. Each pairing updates the pose like an EKF with the innovation
        covariance ``Z = H_m Sigma H_m^T + Q`` and adds its predictive log-likelihood
        ``N(z_j; z_hat_j, H_x P H_x^T + Z)`` to the weight; beyond ``gate`` (if not ``None``) it only
        weighs (:func:`solutions.models.gated_log_likelihood`). Returns the final mean, covariance and the
        log-weights ``(M,)``.
        """
        log_w = np.zeros(len(mean))
        for j in range(z.shape[0]):
            ok_j = use[:, j]
            if not ok_j.any():
                continue
            mu_j = np.where(ok_j[:, None], mu[:, j], mean[:, :2] + 1.0)  # unused entries: any point off the pose
            H_m, H_x = measurement_jacobians(mean, mu_j)
            Z = H_m @ Sigma[:, j] @ np.swapaxes(H_m, -1, -2) + self.Q
            Hxt = np.swapaxes(H_x, -1, -2)
            S = H_x @ P @ Hxt + Z
            S_inv, det = inv2(S)
            nu = innovation(z[j], measurement_model(mean, mu_j))
            d2 = np.einsum("mi,mij,mj->m", nu, S_inv, nu)
            ok = ok_j if gate is None else ok_j & (d2 <= gate)
            K = P @ Hxt @ S_inv
            new_mean = mean + np.einsum("mij,mj->mi", K, nu)
            new_mean[:, 2] = wrap_angle(new_mean[:, 2])
            I_KH = np.eye(3) - K @ H_x
            new_P = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ Z @ np.swapaxes(K, -1, -2)
            mean = np.where(ok[:, None], new_mean, mean)
            P = np.where(ok[:, None, None], 0.5 * (new_P + np.swapaxes(new_P, -1, -2)), P)
            log_w += np.where(ok_j, gated_log_likelihood(d2, det, gate, self.config.gate_tail), 0.0)
        return mean, P, log_w


def _draw(mean: NDArray[np.float64], P: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    """One pose from each Gaussian ``N(mean_m, P_m)``, heading wrapped."""
    pose = mean + np.einsum("mij,mj->mi", _chol_psd(P), rng.standard_normal(mean.shape))
    pose[:, 2] = wrap_angle(pose[:, 2])
    return pose


def _chol_psd(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cholesky factors of positive semi-definite 3x3 covariances (tiny jitter for zero motion)."""
    jitter = 1e-12 * np.eye(3)
    return np.linalg.cholesky(P + jitter)


def _unique_passes(slots: NDArray[np.intp]) -> list[NDArray[np.intp]]:
    """Split observation indices into passes in which no slot repeats (usually one pass)."""
    if len(np.unique(slots)) == len(slots):
        return [np.arange(len(slots))]
    rank = np.empty(len(slots), dtype=np.intp)
    seen: dict[int, int] = {}
    for j, s in enumerate(slots.tolist()):
        rank[j] = seen.get(s, 0)
        seen[s] = rank[j] + 1
    return [np.flatnonzero(rank == r) for r in range(rank.max() + 1)]


# ------------------------------------------------------------------ runs
@dataclass(frozen=True, eq=False)
class FastSLAMResult:
    """The outcome of :func:`run_fastslam`.

    Attributes
    ----------
    t : (T,) float, [s]
    mean : (T, 3) float
        Weighted mean pose after each step's update (circular mean heading).
    cov : (T, 3, 3) float
        Weighted covariance of the particle poses.
    path : (T, 3) float
        The path of the final best particle, traced back through resampling
        (needs ``keep_history``; otherwise the best particle at each step).
    n_eff : (T,) float
        Effective sample size after each step's weight update.
    resampled : (T,) bool
    landmark_id : (N,) int, landmark_mu : (N, 2), landmark_Sigma : (N, 2, 2)
        The final best particle's map.
    particles : (T, M, 3) float32 or None
        Each step's particle poses before resampling (``keep_history``).
    log_w : (T, M) float32 or None
        Their normalised log-weights.
    parents : (T, M) int32 or None
        ``parents[k][i]``: the step-``k`` particle that particle ``i`` of step ``k+1`` descends from.
    elapsed : float, [s]
        Wall time of the filter (excluding recording and plotting).
    n_updates : int
        Particle-observation updates done.
    config : FastSLAMConfig
    obs_slot : (K,) int or None
        With unknown association and ``keep_history``: the map slot that the
        final best particle's lineage gave each observation of the log
        (compare with the log's ``obs_id`` using :func:`sim.metrics.association_metrics`;
        slots of removed landmarks may appear).
    """

    t: NDArray[np.float64]
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    path: NDArray[np.float64]
    n_eff: NDArray[np.float64]
    resampled: NDArray[np.bool_]
    landmark_id: NDArray[np.int64]
    landmark_mu: NDArray[np.float64]
    landmark_Sigma: NDArray[np.float64]
    particles: NDArray[np.float32] | None
    log_w: NDArray[np.float32] | None
    parents: NDArray[np.int32] | None
    elapsed: float
    n_updates: int
    config: FastSLAMConfig = field(repr=False)
    obs_slot: NDArray[np.int64] | None = None


def run_fastslam(
    log: Log,
    config: FastSLAMConfig = FastSLAMConfig(),
    rng: np.random.Generator | int | None = 0,
    *,
    progress: bool = False,
    callback: Callable[[int, FastSLAM], None] | None = None,
) -> FastSLAMResult:
    """Run FastSLAM over a whole log.

    Parameters
    ----------
    log : Log
    config : FastSLAMConfig
    rng : Generator or int seed
    progress : bool
        Show a tqdm progress bar.
    callback : callable(step, filter) or None
        Called after every step's update, before resampling decisions are
        recorded; use it to take animation frames.
    """
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    slam = FastSLAM(config, log.initial_pose, log.alpha, log.Q, rng, max_range=log.max_range, fov=log.fov)
    T, M = log.n_steps, config.n_particles
    mean = np.empty((T, 3))
    cov = np.empty((T, 3, 3))
    best_pose = np.empty((T, 3))
    n_eff = np.empty(T)
    resampled = np.zeros(T, dtype=bool)
    hist = config.keep_history
    particles = np.empty((T, M, 3), dtype=np.float32) if hist else None
    log_w = np.empty((T, M), dtype=np.float32) if hist else None
    parents = np.empty((T, M), dtype=np.int32) if hist else None
    identity = np.arange(M, dtype=np.int32)
    slot_hist: list[NDArray[np.int32]] = []
    n_updates = 0
    steps = range(T)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc=f"FastSLAM {config.variant} ({M} particles)", unit="step")
    start = time.perf_counter()
    for k in steps:
        z, ids = log.observations(k)
        n_updates += slam.update(log.u[k], z, ids)
        n_eff[k] = effective_sample_size(slam.log_w)
        mean[k], cov[k] = slam.mean_and_cov()
        best_pose[k] = slam.pose[slam.best()]
        if hist:
            particles[k] = slam.pose
            log_w[k] = slam.log_w
        if hist and slam.last_slots is not None:
            slot_hist.append(slam.last_slots.astype(np.int32))
        if callback is not None:
            callback(k, slam)
        # The last step keeps its weights, so that the best particle is known.
        idx = slam.resample_if_needed() if k < T - 1 else None
        resampled[k] = idx is not None
        if hist:
            parents[k] = identity if idx is None else idx
    elapsed = time.perf_counter() - start
    ids, mu, Sigma = slam.landmarks(slam.best())
    path = _trace_back(particles, log_w, parents) if hist else best_pose
    obs_slot = None
    if hist and config.association == "ml":
        lineage = _lineage(log_w, parents)
        obs_slot = np.concatenate([slot_hist[k][lineage[k]] for k in range(T)]).astype(np.int64) if T else np.zeros(0, np.int64)
    return FastSLAMResult(
        t=log.t.copy(), mean=mean, cov=cov, path=path, n_eff=n_eff, resampled=resampled,
        landmark_id=ids, landmark_mu=mu, landmark_Sigma=Sigma,
        particles=particles, log_w=log_w, parents=parents,
        elapsed=elapsed, n_updates=n_updates, config=config, obs_slot=obs_slot,
    )


def _lineage(log_w: NDArray, parents: NDArray) -> NDArray[np.intp]:
    """Index, at every step, of the ancestor of the last step's best particle, ``(T,)``."""
    T = log_w.shape[0]
    lineage = np.empty(T, dtype=np.intp)
    i = int(np.argmax(log_w[-1]))
    for k in range(T - 1, -1, -1):
        lineage[k] = i
        if k > 0:
            i = int(parents[k - 1, i])
    return lineage


def _trace_back(particles: NDArray, log_w: NDArray, parents: NDArray) -> NDArray[np.float64]:
    """The path of the last step's best particle, following its ancestry back."""
    lineage = _lineage(log_w, parents)
    return particles[np.arange(len(lineage)), lineage].astype(np.float64)
