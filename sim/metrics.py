"""Scoring an estimate against the truth: trajectory, map, consistency, repeated runs.

All functions are pure and take plain arrays (a pose is ``(x, y, theta)`` in
``[m, m, rad]``); none of them draws anything (see :mod:`sim.plotting`).

- :func:`ate`: absolute trajectory error, optionally after the best rigid
  alignment of the estimate onto the truth (:func:`rigid_alignment`).
- :func:`rpe`: relative pose error over a fixed step offset.
- :func:`map_error`: landmark map error, matched by id or by optimal assignment.
- :func:`nees`, :func:`nees_bounds`, :func:`particle_mean_cov`: filter
  consistency (normalised estimation error squared) and the chi-square test.
- :func:`summarize_runs`, :func:`format_table`: statistics of a metric over
  repeated runs of a sampling method, with a stated failure criterion.

Every heading difference goes through :func:`sim.geometry.wrap_angle` and every
heading average through :func:`sim.geometry.circular_mean`. Ground truth may
hold ``nan`` (unknown poses, or position-only truth with ``nan`` headings);
the metrics use the steps where the truth they need is finite and report how
many that were. A ``nan`` in an *estimate* is a bug in the filter and raises
:class:`ValueError`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.special import logsumexp
from scipy.stats import chi2

from sim.geometry import circular_mean, to_local, wrap_angle

__all__ = [
    "TrajectoryError",
    "RelativePoseError",
    "MapError",
    "RunSummary",
    "ate",
    "rpe",
    "rigid_alignment",
    "apply_transform",
    "map_error",
    "nees",
    "nees_bounds",
    "particle_mean_cov",
    "summarize_runs",
    "format_table",
    "AssociationMetrics",
    "association_metrics",
]


# ------------------------------------------------------------------ helpers
def _frozen(a: ArrayLike, dtype: type = float) -> NDArray:
    """A read-only copy of ``a`` (results are immutable like their dataclasses)."""
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


def _pose_array(name: str, a: ArrayLike, allow_2: bool = True) -> NDArray[np.float64]:
    """``a`` as a ``(T, 3)`` (or ``(T, 2)`` if ``allow_2``) float array, or ValueError."""
    arr = np.asarray(a, dtype=float)
    dims = (2, 3) if allow_2 else (3,)
    if arr.ndim != 2 or arr.shape[1] not in dims:
        want = "(T, 2) or (T, 3)" if allow_2 else "(T, 3)"
        raise ValueError(f"{name} must have shape {want} [m, m(, rad)], got {arr.shape}")
    return arr


def _rmse(e: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if e.size else float("nan")


def _rotation(phi: float) -> NDArray[np.float64]:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _check_transform(transform: tuple[ArrayLike, ArrayLike]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    try:
        R, t = transform
    except (TypeError, ValueError):
        raise ValueError("transform must be a pair (R (2, 2), t (2,)), e.g. TrajectoryError.transform") from None
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    if R.shape != (2, 2) or t.shape != (2,):
        raise ValueError(f"transform must be (R (2, 2), t (2,)), got shapes {R.shape} and {t.shape}")
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        raise ValueError("transform holds nan or inf values")
    if not np.allclose(R @ R.T, np.eye(2), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError("transform R must be a rotation matrix (orthonormal, det +1)")
    return R, t


def apply_transform(transform: tuple[ArrayLike, ArrayLike], points: ArrayLike) -> NDArray[np.float64]:
    """Apply a planar rigid transform ``p -> R p + t`` to points or poses.

    Parameters
    ----------
    transform : (R (2, 2), t (2,))
        A rotation and translation [m], e.g. :attr:`TrajectoryError.transform`.
    points : (..., 2) or (..., 3) array_like
        Points [m] or poses [m, m, rad]; a pose's heading is rotated too
        (and wrapped).

    Returns
    -------
    ndarray, same shape as ``points``.
    """
    R, t = _check_transform(transform)
    p = np.asarray(points, dtype=float)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise ValueError(f"points must have shape (..., 2) or (..., 3), got {p.shape}")
    out = p.copy()
    out[..., :2] = p[..., :2] @ R.T + t
    if p.shape[-1] == 3:
        out[..., 2] = wrap_angle(p[..., 2] + np.arctan2(R[1, 0], R[0, 0]))
    return out


def rigid_alignment(source_xy: ArrayLike, target_xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The rotation and translation that best map ``source_xy`` onto ``target_xy``.

    Closed-form least squares without scale (Kabsch / Umeyama in 2D): it
    minimises ``sum_k |R s_k + t - g_k|^2``. In the plane the optimal angle is
    ``atan2(sum s'_k x g'_k, sum s'_k . g'_k)`` of the centred point sets.

    Parameters
    ----------
    source_xy, target_xy : (n, 2) array_like, [m]
        Corresponding points; all finite, ``n >= 1`` (with one point only the
        translation is determined and ``R`` is the identity).

    Returns
    -------
    R : (2, 2) ndarray
        Rotation matrix (det +1).
    t : (2,) ndarray, [m]
    """
    s = np.asarray(source_xy, dtype=float)
    g = np.asarray(target_xy, dtype=float)
    if s.ndim != 2 or s.shape[1] != 2 or s.shape != g.shape:
        raise ValueError(f"source_xy and target_xy must both have shape (n, 2), got {s.shape} and {g.shape}")
    if s.shape[0] == 0:
        raise ValueError("rigid_alignment needs at least one pair of points")
    if not (np.isfinite(s).all() and np.isfinite(g).all()):
        raise ValueError("rigid_alignment needs finite points")
    s_bar, g_bar = s.mean(axis=0), g.mean(axis=0)
    sc, gc = s - s_bar, g - g_bar
    cross = float(np.sum(sc[:, 0] * gc[:, 1] - sc[:, 1] * gc[:, 0]))
    dot = float(np.sum(sc[:, 0] * gc[:, 0] + sc[:, 1] * gc[:, 1]))
    R = _rotation(np.arctan2(cross, dot))
    return R, g_bar - R @ s_bar


# ------------------------------------------------------------------------ ATE
@dataclass(frozen=True, eq=False)
class TrajectoryError:
    """Absolute trajectory error of an estimate (see :func:`ate`).

    Attributes
    ----------
    rmse_xy : float, [m]
        Root mean square position error over the ``n`` steps used.
    rmse_theta : float, [rad]
        Root mean square of the wrapped heading errors over the ``n_theta``
        steps with heading truth; ``nan`` if there are none (or the estimate
        has no heading).
    max_xy : float, [m]
        Largest position error.
    final_xy : float, [m]
        Position error at the last step used.
    n : int
        Number of steps with finite position truth (the steps used).
    n_theta : int
        Number of steps with finite heading truth.
    R : (2, 2) ndarray
        Rotation of the alignment applied to the estimate (identity for
        ``align="none"``).
    t : (2,) ndarray, [m]
        Translation of the alignment.
    align : str
        ``"none"`` or ``"rigid"``.
    errors_xy : (T,) ndarray, [m]
        Position error at every step, ``nan`` where the truth is unknown.
    errors_theta : (T,) ndarray, [rad]
        Signed wrapped heading error ``estimate - truth``, ``nan`` where unknown.
    """

    rmse_xy: float
    rmse_theta: float
    max_xy: float
    final_xy: float
    n: int
    n_theta: int
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    align: str
    errors_xy: NDArray[np.float64]
    errors_theta: NDArray[np.float64]

    @property
    def transform(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The alignment ``(R, t)``, to pass to :func:`map_error` or :func:`apply_transform`."""
        return self.R, self.t

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Apply the alignment to ``(..., 2)`` points or ``(..., 3)`` poses."""
        return apply_transform(self.transform, points)


def ate(estimate: ArrayLike, truth: ArrayLike, align: Literal["none", "rigid"] = "none") -> TrajectoryError:
    """Absolute trajectory error of ``estimate`` against ``truth``.

    Parameters
    ----------
    estimate : (T, 3) or (T, 2) array_like, [m, m, rad]
        Estimated poses (or positions); must be finite where the truth is.
    truth : (T, 3) or (T, 2) array_like, [m, m, rad]
        True poses; ``nan`` where unknown. A step is used for the position
        error when both truth coordinates are finite and for the heading error
        when, in addition, the true heading is finite.
    align : {"none", "rigid"}
        ``"rigid"`` first maps the estimate onto the truth with the best 2D
        rotation and translation (:func:`rigid_alignment`, fitted on the
        positions of the steps used); the estimated headings are rotated by
        the same angle.

    Returns
    -------
    TrajectoryError

    Raises
    ------
    ValueError
        On shape mismatch, an unknown ``align``, no step with finite truth, or a
        non-finite estimate at a step with truth.
    """
    est = _pose_array("estimate", estimate)
    gt = _pose_array("truth", truth)
    if est.shape[0] != gt.shape[0]:
        raise ValueError(f"estimate and truth must have the same number of steps, got {est.shape[0]} and {gt.shape[0]}")
    if align not in ("none", "rigid"):
        raise ValueError(f"align must be 'none' or 'rigid', got {align!r}")
    T = est.shape[0]
    use = np.isfinite(gt[:, :2]).all(axis=1)
    n = int(use.sum())
    if n == 0:
        raise ValueError("ate: the truth has no step with a finite position")
    if not np.isfinite(est[use, :2]).all():
        bad = int(np.flatnonzero(use & ~np.isfinite(est[:, :2]).all(axis=1))[0])
        raise ValueError(f"ate: the estimate is not finite at step {bad}, where the truth is known")
    if align == "rigid":
        R, t = rigid_alignment(est[use, :2], gt[use, :2])
    else:
        R, t = np.eye(2), np.zeros(2)
    xy = est[use, :2] @ R.T + t  # only the used rows: the estimate may be anything elsewhere
    errors_xy = np.full(T, np.nan)
    errors_xy[use] = np.hypot(xy[:, 0] - gt[use, 0], xy[:, 1] - gt[use, 1])

    errors_theta = np.full(T, np.nan)
    if est.shape[1] == 3 and gt.shape[1] == 3:
        use_th = use & np.isfinite(gt[:, 2])
        if not np.isfinite(est[use_th, 2]).all():
            bad = int(np.flatnonzero(use_th & ~np.isfinite(est[:, 2]))[0])
            raise ValueError(f"ate: the estimated heading is not finite at step {bad}, where the truth is known")
        phi = np.arctan2(R[1, 0], R[0, 0])
        errors_theta[use_th] = wrap_angle(est[use_th, 2] + phi - gt[use_th, 2])
    else:
        use_th = np.zeros(T, dtype=bool)
    e_xy = errors_xy[use]
    return TrajectoryError(
        rmse_xy=_rmse(e_xy),
        rmse_theta=_rmse(errors_theta[use_th]),
        max_xy=float(e_xy.max()),
        final_xy=float(e_xy[-1]),
        n=n,
        n_theta=int(use_th.sum()),
        R=_frozen(R),
        t=_frozen(t),
        align=align,
        errors_xy=_frozen(errors_xy),
        errors_theta=_frozen(errors_theta),
    )


# ------------------------------------------------------------------------ RPE
@dataclass(frozen=True, eq=False)
class RelativePoseError:
    """Relative pose error over a step offset (see :func:`rpe`).

    Attributes
    ----------
    rmse_trans : float, [m]
        RMSE of the translation part of the relative-motion errors.
    rmse_rot : float, [rad]
        RMSE of the wrapped rotation part.
    mean_trans, max_trans : float, [m]
    delta : int
        Step offset of the pairs.
    n : int
        Number of pairs ``(k, k + delta)`` used (both true poses finite).
    start : (n,) ndarray of int
        First step ``k`` of each pair.
    errors_trans : (n,) ndarray, [m]
    errors_rot : (n,) ndarray, [rad], signed and wrapped.
    """

    rmse_trans: float
    rmse_rot: float
    mean_trans: float
    max_trans: float
    delta: int
    n: int
    start: NDArray[np.int64]
    errors_trans: NDArray[np.float64]
    errors_rot: NDArray[np.float64]


def rpe(estimate: ArrayLike, truth: ArrayLike, delta: int = 1) -> RelativePoseError:
    """Relative pose error of ``estimate`` against ``truth`` over ``delta`` steps.

    For every pair of steps ``(k, k + delta)`` with a fully known true pose at
    both, the relative motion ``x_k^-1 (+) x_{k+delta}`` is expressed in the
    robot frame at step ``k`` for the estimate and for the truth; the error
    is the relative motion between the two (translation [m] in the frame of
    the true relative pose, rotation wrapped). The metric is invariant to any
    rigid motion of the whole estimate, so it measures local drift.

    Parameters
    ----------
    estimate : (T, 3) array_like, [m, m, rad]
    truth : (T, 3) array_like, [m, m, rad], ``nan`` where unknown
    delta : int
        Step offset, ``1 <= delta < T``.

    Returns
    -------
    RelativePoseError

    Raises
    ------
    ValueError
        On shape mismatch, a bad ``delta``, no usable pair (e.g. position-only
        truth), or a non-finite estimate in a used pair.
    """
    est = _pose_array("estimate", estimate, allow_2=False)
    gt = _pose_array("truth", truth, allow_2=False)
    if est.shape[0] != gt.shape[0]:
        raise ValueError(f"estimate and truth must have the same number of steps, got {est.shape[0]} and {gt.shape[0]}")
    T = est.shape[0]
    if isinstance(delta, bool) or not isinstance(delta, (int, np.integer)) or not 1 <= delta < T:
        raise ValueError(f"delta must be an integer step offset in 1..{T - 1}, got {delta!r}")
    delta = int(delta)
    known = np.isfinite(gt).all(axis=1)
    start = np.flatnonzero(known[:-delta] & known[delta:])
    if start.size == 0:
        raise ValueError(f"rpe: no pair of steps {delta} apart with a fully known true pose (rpe needs heading truth)")
    end = start + delta
    if not (np.isfinite(est[start]).all() and np.isfinite(est[end]).all()):
        raise ValueError("rpe: the estimate is not finite at a step where the truth is known")
    d_est = to_local(est[start], est[end, :2])
    d_gt = to_local(gt[start], gt[end, :2])
    # Translation of (rel_gt)^-1 (+) rel_est is R(-dtheta_gt) (d_est - d_gt): same norm.
    e_trans = np.hypot(d_est[:, 0] - d_gt[:, 0], d_est[:, 1] - d_gt[:, 1])
    e_rot = wrap_angle(wrap_angle(est[end, 2] - est[start, 2]) - wrap_angle(gt[end, 2] - gt[start, 2]))
    return RelativePoseError(
        rmse_trans=_rmse(e_trans),
        rmse_rot=_rmse(e_rot),
        mean_trans=float(e_trans.mean()),
        max_trans=float(e_trans.max()),
        delta=delta,
        n=int(start.size),
        start=_frozen(start, np.int64),
        errors_trans=_frozen(e_trans),
        errors_rot=_frozen(e_rot),
    )


# ------------------------------------------------------------------ map error
@dataclass(frozen=True, eq=False)
class MapError:
    """Landmark map error (see :func:`map_error`).

    Attributes
    ----------
    rmse, median, mean, max : float, [m]
        Statistics of the matched landmarks' position errors (``nan`` if none
        matched).
    errors : (n_matched,) ndarray, [m]
        Position error of each matched pair.
    est_index, truth_index : (n_matched,) ndarray of int
        Rows of the estimate and of the truth that were matched.
    truth_matched_id : (n_matched,) ndarray of int
        Truth ids of the matched landmarks (the truth row numbers if no
        ``truth_id`` was given).
    n_matched : int
    n_missed : int
        True landmarks without a matching estimate.
    n_spurious : int
        Estimated landmarks matching no true landmark.
    missed_index, spurious_index : ndarray of int
        Rows of the truth that were missed and of the estimate that are spurious.
    method : str
        ``"id"`` or ``"assignment"``.
    max_distance : float or None, [m]
        The gate used.
    """

    rmse: float
    median: float
    mean: float
    max: float
    errors: NDArray[np.float64]
    est_index: NDArray[np.int64]
    truth_index: NDArray[np.int64]
    truth_matched_id: NDArray[np.int64]
    n_matched: int
    n_missed: int
    n_spurious: int
    missed_index: NDArray[np.int64]
    spurious_index: NDArray[np.int64]
    method: str
    max_distance: float | None


def _xy_array(name: str, a: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=float)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) [m], got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds nan or inf values (pass only the landmarks that exist)")
    return arr


def _id_array(name: str, a: ArrayLike, n: int) -> NDArray[np.int64]:
    arr = np.asarray(a)
    if arr.size == 0:
        arr = arr.reshape(0)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) to match its positions, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integers, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def map_error(
    est_xy: ArrayLike,
    truth_xy: ArrayLike,
    est_id: ArrayLike | None = None,
    truth_id: ArrayLike | None = None,
    *,
    max_distance: float | None = None,
    transform: tuple[ArrayLike, ArrayLike] | None = None,
) -> MapError:
    """Error of an estimated landmark map against the true landmarks.

    Matching:

    - by id when both ``est_id`` and ``truth_id`` are given: estimate ``i`` is
      matched to the true landmark with the same id; estimated ids that occur
      in the truth must be unique, other estimated ids are spurious;
    - otherwise by optimal assignment (Hungarian method,
      :func:`scipy.optimize.linear_sum_assignment`) minimising the sum of
      Euclidean distances; with a gate ``max_distance`` the assignment first
      maximises the number of pairs within the gate, and pairs beyond it are
      not matches. ``truth_id`` alone only labels the result.

    With a gate, id-matched pairs farther apart than ``max_distance`` also
    count as one missed and one spurious landmark.

    Parameters
    ----------
    est_xy : (N_est, 2) array_like, [m]
        Estimated landmark positions (only landmarks that exist; finite).
    truth_xy : (N_true, 2) array_like, [m]
    est_id : (N_est,) array_like of int or None
    truth_id : (N_true,) array_like of int or None
    max_distance : float or None, [m]
        Gate on the distance of a match (``None``: no gate).
    transform : (R (2, 2), t (2,)) or None
        Applied to the estimate first, e.g. ``ate(..., align="rigid").transform``
        so that the map is scored in the frame the trajectory was aligned to.

    Returns
    -------
    MapError
    """
    est = _xy_array("est_xy", est_xy)
    gt = _xy_array("truth_xy", truth_xy)
    e_id = None if est_id is None else _id_array("est_id", est_id, est.shape[0])
    g_id = None if truth_id is None else _id_array("truth_id", truth_id, gt.shape[0])
    if max_distance is not None:
        max_distance = float(max_distance)
        if not max_distance > 0:
            raise ValueError(f"max_distance must be positive, got {max_distance}")
    if transform is not None:
        est = apply_transform(transform, est)

    if e_id is not None and g_id is not None:
        method = "id"
        if len(np.unique(g_id)) != len(g_id):
            raise ValueError("truth_id must be unique")
        in_truth = np.isin(e_id, g_id)
        if len(np.unique(e_id[in_truth])) != int(in_truth.sum()):
            raise ValueError("est_id holds a true landmark id more than once; match by assignment instead")
        row_of = {int(k): i for i, k in enumerate(g_id)}
        ei = np.flatnonzero(in_truth)
        gi = np.array([row_of[int(k)] for k in e_id[ei]], dtype=np.int64)
    else:
        method = "assignment"
        ei = gi = np.zeros(0, dtype=np.int64)
        if est.shape[0] and gt.shape[0]:
            d = np.hypot(est[:, None, 0] - gt[None, :, 0], est[:, None, 1] - gt[None, :, 1])
            cost = d
            if max_distance is not None:
                # Any pair beyond the gate costs more than all gated pairs together,
                # so the optimum first maximises the number of pairs inside the gate.
                big = max_distance * (min(d.shape) + 1) + 1.0
                cost = np.where(d <= max_distance, d, big)
            ei, gi = linear_sum_assignment(cost)
            ei, gi = ei.astype(np.int64), gi.astype(np.int64)
    errors = np.hypot(est[ei, 0] - gt[gi, 0], est[ei, 1] - gt[gi, 1])
    if max_distance is not None:
        keep = errors <= max_distance
        ei, gi, errors = ei[keep], gi[keep], errors[keep]
    order = np.argsort(gi, kind="stable")
    ei, gi, errors = ei[order], gi[order], errors[order]
    missed = np.setdiff1d(np.arange(gt.shape[0]), gi)
    spurious = np.setdiff1d(np.arange(est.shape[0]), ei)
    has = errors.size > 0
    return MapError(
        rmse=_rmse(errors),
        median=float(np.median(errors)) if has else float("nan"),
        mean=float(np.mean(errors)) if has else float("nan"),
        max=float(np.max(errors)) if has else float("nan"),
        errors=_frozen(errors),
        est_index=_frozen(ei, np.int64),
        truth_index=_frozen(gi, np.int64),
        truth_matched_id=_frozen(gi if g_id is None else g_id[gi], np.int64),
        n_matched=int(errors.size),
        n_missed=int(missed.size),
        n_spurious=int(spurious.size),
        missed_index=_frozen(missed, np.int64),
        spurious_index=_frozen(spurious, np.int64),
        method=method,
        max_distance=max_distance,
    )


# ------------------------------------------------------------------------ NEES
def nees(
    estimate_mean: ArrayLike,
    estimate_cov: ArrayLike,
    truth: ArrayLike,
    *,
    position_only: bool = False,
) -> NDArray[np.float64]:
    """Normalised estimation error squared of the pose, ``e^T P^-1 e``.

    ``e = mean - truth`` with the heading difference wrapped. For a consistent
    filter the NEES is chi-square distributed with 3 degrees of freedom
    (2 with ``position_only``): its average is about 3 (see :func:`nees_bounds`).

    Parameters
    ----------
    estimate_mean : (..., 3) array_like, [m, m, rad]
    estimate_cov : (..., 3, 3) array_like, [m^2, m^2 rad, rad^2]
        Symmetric positive definite, broadcastable against the mean.
    truth : (..., 3) array_like, [m, m, rad]
        ``nan`` where unknown.
    position_only : bool
        Use only ``x, y`` and the upper-left ``2 x 2`` block of the covariance
        (2-dof NEES, e.g. for GPS truth without heading).

    Returns
    -------
    (...,) ndarray
        NEES per step; ``nan`` where the needed truth is not finite.

    Raises
    ------
    ValueError
        On shape mismatch, a non-finite estimate where the truth is known, or a
        singular covariance.
    """
    mean = np.asarray(estimate_mean, dtype=float)
    cov = np.asarray(estimate_cov, dtype=float)
    gt = np.asarray(truth, dtype=float)
    if mean.ndim < 1 or mean.shape[-1] != 3:
        raise ValueError(f"estimate_mean must have shape (..., 3), got {mean.shape}")
    if gt.ndim < 1 or gt.shape[-1] != 3:
        raise ValueError(f"truth must have shape (..., 3), got {gt.shape}")
    if cov.ndim < 2 or cov.shape[-2:] != (3, 3):
        raise ValueError(f"estimate_cov must have shape (..., 3, 3), got {cov.shape}")
    try:
        lead = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2], gt.shape[:-1])
    except ValueError:
        raise ValueError(
            f"estimate_mean {mean.shape}, estimate_cov {cov.shape} and truth {gt.shape} do not broadcast"
        ) from None
    k = 2 if position_only else 3
    mean = np.broadcast_to(mean, lead + (3,))[..., :k]
    gt = np.broadcast_to(gt, lead + (3,))[..., :k]
    cov = np.broadcast_to(cov, lead + (3, 3))[..., :k, :k]
    valid = np.isfinite(gt).all(axis=-1)
    out = np.full(lead, np.nan)
    if not valid.any():
        return out
    m, g, P = mean[valid], gt[valid], cov[valid]
    if not (np.isfinite(m).all() and np.isfinite(P).all()):
        raise ValueError("nees: the estimate (mean or covariance) is not finite where the truth is known")
    e = m - g
    if k == 3:
        e[:, 2] = wrap_angle(e[:, 2])
    try:
        x = np.linalg.solve(P, e[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        raise ValueError("nees: an estimate covariance is singular") from None
    out[valid] = np.einsum("ni,ni->n", e, x)
    return out


def nees_bounds(n_dof: int, n_samples: int, p: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square acceptance interval of an *average* NEES.

    If ``n_samples`` independent NEES values (over runs, or over steps taken as
    independent) are each chi-square with ``n_dof`` degrees of freedom, their
    sum is chi-square with ``n_samples * n_dof``; the average lies in the
    returned interval with probability ``p`` (Bar-Shalom, Li, Kirubarajan,
    *Estimation with Applications to Tracking and Navigation*, ch. 5.4).

    Parameters
    ----------
    n_dof : int
        Degrees of freedom of one NEES value (3 for a planar pose).
    n_samples : int
        Number of values averaged (runs or steps).
    p : float
        Probability mass of the interval, in ``(0, 1)``.

    Returns
    -------
    (lower, upper) : tuple of float
    """
    if int(n_dof) != n_dof or n_dof < 1:
        raise ValueError(f"n_dof must be a positive integer, got {n_dof}")
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples}")
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    df = int(n_dof) * int(n_samples)
    lo, hi = chi2.ppf([(1.0 - p) / 2.0, (1.0 + p) / 2.0], df) / int(n_samples)
    return float(lo), float(hi)


def particle_mean_cov(pose: ArrayLike, log_w: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean and covariance of a particle set's poses.

    The heading mean is the weighted circular mean and the heading deviations
    are wrapped, so particles on both sides of ``+-pi`` average correctly. The
    covariance is the weighted population covariance ``sum_m w_m d_m d_m^T``.

    Parameters
    ----------
    pose : (..., M, 3) array_like, [m, m, rad]
    log_w : (..., M) array_like or None
        Unnormalised log weights (normalised here with log-sum-exp; ``-inf``
        is a zero weight); ``None`` for equal weights.

    Returns
    -------
    mean : (..., 3) ndarray, [m, m, rad]
    cov : (..., 3, 3) ndarray
    """
    x = np.asarray(pose, dtype=float)
    if x.ndim < 2 or x.shape[-1] != 3 or x.shape[-2] == 0:
        raise ValueError(f"pose must have shape (..., M, 3) with M >= 1, got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("pose holds nan or inf values")
    if log_w is None:
        lw = np.zeros(x.shape[:-1])
    else:
        lw = np.asarray(log_w, dtype=float)
        if lw.shape != x.shape[:-1]:
            raise ValueError(f"log_w must have shape {x.shape[:-1]} to match pose {x.shape}, got {lw.shape}")
        if np.isnan(lw).any() or np.isposinf(lw).any():
            raise ValueError("log_w holds nan or +inf values")
        if not np.isfinite(lw).any(axis=-1).all():
            raise ValueError("log_w: all weights of a particle set are zero (-inf)")
    w = np.exp(lw - logsumexp(lw, axis=-1, keepdims=True))
    mean = np.empty(x.shape[:-2] + (3,))
    mean[..., :2] = np.einsum("...m,...mi->...i", w, x[..., :2])
    mean[..., 2] = circular_mean(x[..., 2], w, axis=-1)
    d = x - mean[..., None, :]
    d[..., 2] = wrap_angle(d[..., 2])
    cov = np.einsum("...m,...mi,...mj->...ij", w, d, d)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    return mean, cov


# ---------------------------------------------------------------- repeated runs
@dataclass(frozen=True, eq=False)
class RunSummary:
    """Statistics of one metric over repeated runs (see :func:`summarize_runs`).

    Attributes
    ----------
    n : int
        Number of runs.
    n_finite : int
        Runs with a finite value; the statistics below are over these.
    mean, std, median, min, max : float
        ``std`` is the sample standard deviation (``ddof=1``; ``nan`` for
        fewer than two finite values). All ``nan`` if no value is finite.
    n_failed : int
        Runs that failed the criterion (0 if there is none).
    failure_rate : float
        ``n_failed / n``; ``nan`` if no criterion was given.
    failure : str or None
        Description of the failure criterion.
    values : (n,) ndarray
        The values summarised (read-only).
    """

    n: int
    n_finite: int
    mean: float
    std: float
    median: float
    min: float
    max: float
    n_failed: int
    failure_rate: float
    failure: str | None
    values: NDArray[np.float64]


def summarize_runs(
    values: ArrayLike,
    *,
    failure: float | Callable[[float], bool] | None = None,
    failure_description: str | None = None,
) -> RunSummary:
    """Summarise a metric over repeated runs of a sampling method.

    Parameters
    ----------
    values : (n,) array_like
        One value per run (e.g. the ATE RMSE [m] of each seed), ``n >= 1``.
        ``nan`` / ``inf`` (a diverged run) are left out of the statistics and
        count as failures when a criterion is given.
    failure : float, callable or None
        The failure criterion: a threshold (a run fails if its value is
        *greater* than it), or a function of one value returning ``True`` for
        a failure. ``None``: no criterion (``failure_rate`` is ``nan``).
    failure_description : str or None
        Human-readable statement of the criterion, e.g. ``"ATE > 0.5 m"``.
        Defaults to ``"value > <threshold>"`` for a threshold and the
        function's name for a named function; required for a lambda.

    Returns
    -------
    RunSummary
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values must be a non-empty 1-D array (one value per run), got shape {v.shape}")
    finite = np.isfinite(v)
    f = v[finite]
    n_failed, rate, desc = 0, float("nan"), None
    if failure is not None:
        if callable(failure):
            name = getattr(failure, "__name__", "")
            if failure_description is None and (not name or name == "<lambda>"):
                raise ValueError("a failure function needs a failure_description (e.g. 'ATE > 0.5 m')")
            desc = failure_description or name
            failed = ~finite
            failed[finite] = [bool(failure(float(x))) for x in f]
        elif isinstance(failure, (int, float, np.integer, np.floating)) and not isinstance(failure, bool):
            thr = float(failure)
            if np.isnan(thr):
                raise ValueError("failure threshold is nan")
            desc = failure_description or f"value > {thr:g}"
            failed = ~finite | (v > thr)
        else:
            raise ValueError(f"failure must be a threshold, a function or None, got {type(failure).__name__}")
        desc = desc + " (non-finite values fail)" if not finite.all() else desc
        n_failed = int(failed.sum())
        rate = n_failed / v.size
    elif failure_description is not None:
        raise ValueError("failure_description given without a failure criterion")
    has = f.size > 0
    return RunSummary(
        n=int(v.size),
        n_finite=int(f.size),
        mean=float(f.mean()) if has else float("nan"),
        std=float(f.std(ddof=1)) if f.size > 1 else float("nan"),
        median=float(np.median(f)) if has else float("nan"),
        min=float(f.min()) if has else float("nan"),
        max=float(f.max()) if has else float("nan"),
        n_failed=n_failed,
        failure_rate=rate,
        failure=desc,
        values=_frozen(v),
    )


def format_table(
    rows: Mapping[str, RunSummary] | Sequence[tuple[str, RunSummary]],
    *,
    unit: str = "",
    precision: int = 3,
    title: str | None = None,
    name_header: str = "method",
) -> str:
    """Render run summaries as a small plain-text table.

    Parameters
    ----------
    rows : dict of name -> RunSummary, or a list of ``(name, RunSummary)`` pairs
    unit : str
        Unit of the values, shown in the header (e.g. ``"m"``).
    precision : int
        Significant digits of the statistics.
    title : str or None
        A line printed above the table.
    name_header : str
        Header of the first column.

    Returns
    -------
    str
        The table; failure criteria are stated below it.
    """
    items = list(rows.items()) if isinstance(rows, Mapping) else list(rows)
    for item in items:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], RunSummary)):
            raise ValueError("rows must be a dict of name -> RunSummary or a list of (name, RunSummary) pairs")
    u = f" [{unit}]" if unit else ""

    def num(x: float) -> str:
        return "-" if np.isnan(x) else f"{x:.{precision}g}"

    header = [name_header, "n", f"mean{u}", "std", "median", "min", "max", "failed"]
    body = []
    for name, s in items:
        failed = "-" if s.failure is None else f"{s.n_failed}/{s.n} ({100 * s.failure_rate:.0f}%)"
        n = str(s.n) if s.n_finite == s.n else f"{s.n_finite}/{s.n}"
        body.append([str(name), n, num(s.mean), num(s.std), num(s.median), num(s.min), num(s.max), failed])
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        return "  ".join([first] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]).rstrip()

    out = [] if title is None else [title]
    out += [line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in body]
    criteria = {s.failure for _, s in items if s.failure is not None}
    if len(criteria) == 1:
        out.append(f"failed: {criteria.pop()}")
    elif criteria:
        out += [f"failed ({name}): {s.failure}" for name, s in items if s.failure is not None]
    if any(s.n_finite != s.n for _, s in items):
        out.append("n = finite/total where some runs gave no finite value")
    return "\n".join(out)


# ---------------------------------------------------------- data association
@dataclass(frozen=True, eq=False)
class AssociationMetrics:
    """How a filter associated observations, against the true landmark ids.

    Every map slot the filter used is labelled with the true landmark that
    most of its observations came from (clutter counts as a label of its
    own); the slot with the most observations of a landmark is that
    landmark's *primary* slot.

    Attributes
    ----------
    n_observations : int
        Observations of real landmarks (true id >= 0).
    correct : float
        Fraction of them given to the primary slot of their landmark.
    wrong : float
        Fraction given to a slot labelled with another landmark (or clutter).
    false_new : float
        Fraction given to a duplicate slot of their own landmark (a new
        landmark where the existing one should have been used).
    n_clutter, clutter_absorbed : int, float
        Clutter observations, and the fraction of them merged into a slot
        labelled with a real landmark.
    n_duplicates : int
        Slots that duplicate a landmark's primary slot (missed merges).
    n_merged : int
        Slots that took observations of two or more real landmarks.
    """

    n_observations: int
    correct: float
    wrong: float
    false_new: float
    n_clutter: int
    clutter_absorbed: float
    n_duplicates: int
    n_merged: int


def association_metrics(true_id: ArrayLike, slot: ArrayLike) -> AssociationMetrics:
    """Score associations ``slot (K,)`` of observations with true ids ``true_id (K,)`` (-1 clutter).

    Slots are the filter's own landmark numbers (any integers); ``slot < 0``
    means the observation was not associated at all (counted as wrong).
    """
    tid = np.asarray(true_id).astype(np.int64).reshape(-1)
    sl = np.asarray(slot).astype(np.int64).reshape(-1)
    if tid.shape != sl.shape:
        raise ValueError(f"true_id and slot must have the same length, got {tid.shape} and {sl.shape}")
    used = sl >= 0
    pairs, counts = np.unique(np.stack([sl[used], tid[used]], axis=1), axis=0, return_counts=True) if used.any() else (np.zeros((0, 2), np.int64), np.zeros(0, np.int64))
    label: dict[int, int] = {}
    best_count: dict[int, int] = {}
    for (s, t), c in zip(pairs.tolist(), counts.tolist()):
        if c > best_count.get(s, -1):
            label[s], best_count[s] = t, c
    primary: dict[int, tuple[int, int]] = {}
    for (s, t), c in zip(pairs.tolist(), counts.tolist()):
        if t >= 0 and label[s] == t and c > primary.get(t, (-1, -1))[1]:
            primary[t] = (s, c)
    real = tid >= 0
    n = int(real.sum())
    lab = np.array([label.get(s, -2) for s in sl.tolist()], dtype=np.int64)
    prim = np.array([primary.get(t, (-9, 0))[0] for t in tid.tolist()], dtype=np.int64)
    correct = real & used & (sl == prim)
    false_new = real & used & (lab == tid) & (sl != prim)
    wrong = real & ~correct & ~false_new
    clutter = ~real
    real_ids_per_slot: dict[int, set[int]] = {}
    for s, t in pairs.tolist():
        if t >= 0:
            real_ids_per_slot.setdefault(s, set()).add(t)
    duplicates = sum(1 for s, t in label.items() if t >= 0 and primary.get(t, (None,))[0] != s)
    return AssociationMetrics(
        n_observations=n,
        correct=float(correct.sum() / n) if n else float("nan"),
        wrong=float(wrong.sum() / n) if n else float("nan"),
        false_new=float(false_new.sum() / n) if n else float("nan"),
        n_clutter=int(clutter.sum()),
        clutter_absorbed=float(np.mean(lab[clutter] >= 0)) if clutter.any() else float("nan"),
        n_duplicates=int(duplicates),
        n_merged=int(sum(1 for ids in real_ids_per_slot.values() if len(ids) > 1)),
    )


# ------------------------------------------------------------ landmark detection
# Scoring a landmark detector (lesson 4) against the simulator's ground truth:
# the lidar scans record which landmark each beam hit (``LidarScans.hit_id``).

from sim.geometry import point_from_range_bearing, range_bearing  # noqa: E402
from sim.log import Log  # noqa: E402

#: Default range bins [m] of :func:`detection_metrics` (the last bin is open).
DETECTION_RANGE_BINS = (0.0, 2.0, 4.0, 6.0, 8.0)

#: ``DetectionMetrics.match`` of a detection that was not scored (beyond
#: ``max_range``, or at a step without ground truth).
NOT_SCORED = -2


@dataclass(frozen=True, eq=False)
class DetectionMetrics:
    """How well detections found the true landmarks (see :func:`detection_metrics`).

    Counts are over (scan, landmark) pairs and (scan, detection) pairs: a
    landmark seen in 100 scans counts 100 times.

    Attributes
    ----------
    precision : float
        Correct detections / scored detections (``nan`` if none).
    recall : float
        Eligible landmarks found / eligible landmarks (``nan`` if none).
    n_detections : int
        Scored detections: range at most ``max_range``, at a step with truth.
    n_true_positive : int
        Scored detections matched to a true landmark (at most one per landmark
        and scan; a second detection of the same landmark is a false positive).
    n_false_positive : int
    n_eligible : int
        (scan, landmark) pairs the detector should find: the landmark was hit
        by at least ``min_beams`` beams of the scan and its true range is at
        most ``max_range``.
    n_found : int
        Eligible pairs matched by a detection.
    median_error, rmse_error, max_error : float, [m]
        Distance between a true positive's centre (placed with the true pose)
        and its landmark's true position; ``nan`` if there are no true positives.
    errors : (n_true_positive,) ndarray, [m]
    mean_nees : float
        Average of ``nu^T Q^-1 nu`` over the true positives, ``nu`` the
        range-bearing innovation against the truth (bearing wrapped); about 2
        for consistent covariances. ``nan`` if no ``Q`` was given.
    median_radius_error : float, [m]
        Median of ``|radius - true radius|`` over the true positives, if radii
        were given and the log's world records ``landmark_radius``; else ``nan``.
    match : (K,) ndarray of int
        Per detection: the matched landmark id, ``-1`` for a false positive,
        :data:`NOT_SCORED` (``-2``) for a detection that was not scored.
    bins : (nb + 1,) ndarray, [m]
        Range bin edges; the last edge is ``inf``.
    bin_precision, bin_recall, bin_median_error : (nb,) ndarray
        Per bin; detections are binned by their measured range, eligible
        landmarks by their true range. ``nan`` for an empty bin.
    bin_n_detections, bin_n_eligible : (nb,) ndarray of int
    method : str
        ``"hit_id"`` (detections labelled by the beams of their segments) or
        ``"nearest"`` (optimal assignment to the true landmarks within ``gate``).
    max_range : float, [m]
    min_beams : int
    gate : float, [m]
    """

    precision: float
    recall: float
    n_detections: int
    n_true_positive: int
    n_false_positive: int
    n_eligible: int
    n_found: int
    median_error: float
    rmse_error: float
    max_error: float
    errors: NDArray[np.float64]
    mean_nees: float
    median_radius_error: float
    match: NDArray[np.int64]
    bins: NDArray[np.float64]
    bin_precision: NDArray[np.float64]
    bin_recall: NDArray[np.float64]
    bin_median_error: NDArray[np.float64]
    bin_n_detections: NDArray[np.int64]
    bin_n_eligible: NDArray[np.int64]
    method: str
    max_range: float
    min_beams: int
    gate: float


def _ratio(a: float, b: float) -> float:
    return float(a) / float(b) if b else float("nan")


def detection_metrics(
    log: Log,
    step: ArrayLike,
    z: ArrayLike,
    *,
    segment: ArrayLike | None = None,
    Q: ArrayLike | None = None,
    radius: ArrayLike | None = None,
    max_range: float = 8.0,
    min_beams: int = 3,
    gate: float = 0.5,
    range_bins: Sequence[float] = DETECTION_RANGE_BINS,
) -> DetectionMetrics:
    """Precision, recall and centre error of landmark detections in a log's scans.

    Every detection is scored in the scan it came from, against the landmarks
    that scan actually saw:

    - *Eligible* landmarks of a scan are those hit by at least ``min_beams``
      of its beams (``log.scans.hit_id``) whose true range from the true pose
      is at most ``max_range``; recall is the fraction of them found.
    - A detection is *scored* if its range is at most ``max_range`` (and the
      step has a true pose). With ``segment``, it is labelled with the most
      frequent ``hit_id`` of its segment's beams; a landmark label whose
      centre lies within ``gate`` of that landmark is a candidate match. Without
      ``segment``, detections and true landmarks are paired by optimal
      assignment within ``gate`` (:func:`map_error`). Of several candidates
      for one landmark in one scan the closest is the true positive; all other
      scored detections are false positives. A match with a landmark that is
      not eligible (e.g. hit by fewer beams) still counts as correct for the
      precision.

    Parameters
    ----------
    log : Log
        With lidar scans, ground-truth poses and true landmarks (e.g. a
        recorded simulation).
    step : (K,) array_like of int
        Log step of each detection; each must be a step with a scan.
    z : (K, 2) array_like, ``(range [m], bearing [rad])``
        Detected centres in the robot frame.
    segment : (K, 2) array_like of int or None
        ``[start, stop)`` beam indices of each detection's segment, taken
        modulo the number of beams (``stop`` may exceed it for a segment
        across the seam of a full-turn scan).
    Q : (K, 2, 2) array_like or None, [m^2, m rad, rad^2]
        Covariance of each ``z``, for the NEES.
    radius : (K,) array_like or None, [m]
        Detected radii, for the radius error.
    max_range : float, [m]
    min_beams : int
    gate : float, [m]
        Largest centre error of a match.
    range_bins : sequence of float, [m]
        Increasing bin edges starting at 0; a last bin up to ``inf`` is added.

    Returns
    -------
    DetectionMetrics

    Raises
    ------
    ValueError
        If the log has no scans or no true landmarks, on shape mismatches, or
        if a detection's step has no scan.
    """
    scans = log.scans
    if scans is None:
        raise ValueError("detection_metrics needs a log with lidar scans (the ground truth is in scans.hit_id)")
    if log.landmark_id.size == 0:
        raise ValueError("detection_metrics needs a log with true landmarks")
    step = np.asarray(step, dtype=np.int64).reshape(-1)
    K = step.shape[0]
    z = np.asarray(z, dtype=float).reshape(-1, 2) if K else np.zeros((0, 2))
    if z.shape != (K, 2):
        raise ValueError(f"z must have shape ({K}, 2) to match step, got {z.shape}")
    if not np.isfinite(z).all():
        raise ValueError("z holds nan or inf values")
    if segment is not None:
        segment = np.asarray(segment, dtype=np.int64).reshape(-1, 2) if K else np.zeros((0, 2), np.int64)
        if segment.shape != (K, 2) or np.any(segment[:, 1] <= segment[:, 0]):
            raise ValueError(f"segment must have shape ({K}, 2) with start < stop")
    if Q is not None:
        Q = np.asarray(Q, dtype=float).reshape(-1, 2, 2) if K else np.zeros((0, 2, 2))
        if Q.shape != (K, 2, 2):
            raise ValueError(f"Q must have shape ({K}, 2, 2), got {Q.shape}")
    if radius is not None:
        radius = np.asarray(radius, dtype=float).reshape(-1)
        if radius.shape != (K,):
            raise ValueError(f"radius must have shape ({K},), got {radius.shape}")
    edges = np.asarray(range_bins, dtype=float)
    if edges.ndim != 1 or edges.size < 1 or edges[0] != 0 or np.any(np.diff(edges) <= 0):
        raise ValueError("range_bins must be increasing edges starting at 0")
    edges = np.concatenate([edges, [np.inf]])
    if not (max_range > 0 and gate > 0 and int(min_beams) == min_beams and min_beams >= 1):
        raise ValueError("max_range and gate must be positive and min_beams a positive integer")
    scan_of = np.searchsorted(scans.step, step)
    if K and (np.any(scan_of >= scans.step.size) or np.any(scans.step[np.minimum(scan_of, scans.step.size - 1)] != step)):
        raise ValueError("every detection's step must be a step with a lidar scan")

    lm_id, lm_xy = log.landmark_id, log.landmark_xy
    N = lm_id.size
    order = np.argsort(lm_id)
    sorted_id = lm_id[order]

    def row_of(ids: NDArray[np.int64]) -> NDArray[np.int64]:
        """Row in ``landmark_id`` of each id, ``-1`` for ids that are no landmark."""
        pos = np.minimum(np.searchsorted(sorted_id, ids), N - 1)
        return np.where(sorted_id[pos] == ids, order[pos], -1)

    true_radius = None
    r_world = log.world.get("landmark_radius") if isinstance(log.world, dict) else None
    if radius is not None and r_world is not None:
        true_radius = np.broadcast_to(np.asarray(r_world, dtype=float), lm_id.shape)

    S, B = scans.ranges.shape
    nb = edges.size - 1
    # Ground truth per scan: which landmarks were hit by how many beams, and how far they were.
    pose_s = log.truth[scans.step]
    truth_ok = np.isfinite(pose_s[:, :2]).all(axis=1)
    if np.any(truth_ok & ~np.isfinite(pose_s[:, 2])):
        raise ValueError("detection_metrics needs true headings at the scans' steps")
    hit_row = np.where(scans.hit_id >= 0, row_of(scans.hit_id.astype(np.int64)), -1)
    s_idx = np.broadcast_to(np.arange(S)[:, None], hit_row.shape)
    counts = np.bincount((s_idx * N + hit_row)[hit_row >= 0], minlength=S * N).reshape(S, N)
    true_r = np.full((S, N), np.inf)
    true_r[truth_ok] = range_bearing(pose_s[truth_ok][:, None, :], lm_xy[None, :, :])[..., 0]
    eligible = (counts >= min_beams) & (true_r <= max_range) & truth_ok[:, None]

    # Candidate landmark of each scored detection.
    pose_d = pose_s[scan_of] if K else np.zeros((0, 3))
    scored = truth_ok[scan_of] & (z[:, 0] <= max_range) if K else np.zeros(0, bool)
    xy = point_from_range_bearing(np.where(scored[:, None], pose_d, 0.0), z)
    cand = np.full(K, -1, dtype=np.int64)
    if segment is not None and K:
        n = segment[:, 1] - segment[:, 0]
        j = np.arange(int(n.max()))
        inside = j < n[:, None]
        cls = hit_row[scan_of[:, None], (segment[:, :1] + j) % B]
        cls = np.where(cls >= 0, cls, N)  # every beam on something else votes "no landmark"
        votes = np.zeros((K, N + 1), dtype=np.int64)
        np.add.at(votes, (np.broadcast_to(np.arange(K)[:, None], cls.shape)[inside], cls[inside]), 1)
        label = np.argmax(votes, axis=1)
        cand = np.where(label < N, label, -1)
    elif K:
        for s in np.unique(scan_of[scored]):
            d = np.flatnonzero(scored & (scan_of == s))
            m = map_error(xy[d], lm_xy, max_distance=gate)
            cand[d[m.est_index]] = m.truth_index
    dist = np.full(K, np.inf)
    has = scored & (cand >= 0)
    dist[has] = np.hypot(*(xy[has] - lm_xy[cand[has]]).T)
    has &= dist <= gate
    # Of several candidates for one landmark in one scan, the closest is the true positive.
    c_idx = np.flatnonzero(has)
    c_idx = c_idx[np.lexsort((dist[c_idx], cand[c_idx], scan_of[c_idx]))]
    key = scan_of[c_idx] * N + cand[c_idx]
    tp_idx = c_idx[np.concatenate([[True], key[1:] != key[:-1]])] if c_idx.size else c_idx
    match = np.full(K, NOT_SCORED, dtype=np.int64)
    match[scored] = -1
    match[tp_idx] = lm_id[cand[tp_idx]]
    tp = match >= 0
    found = np.zeros((S, N), dtype=bool)
    found[scan_of[tp_idx], cand[tp_idx]] = True
    found &= eligible
    elig_r = true_r[eligible]
    found_r = true_r[found]

    errors = dist[tp]
    nees_tp = np.full(int(tp.sum()), np.nan)
    if Q is not None and tp.any():
        nu = z[tp] - range_bearing(pose_d[tp], lm_xy[cand[tp]])
        nu[:, 1] = wrap_angle(nu[:, 1])
        nees_tp = np.einsum("ni,ni->n", nu, np.linalg.solve(Q[tp], nu[:, :, None])[:, :, 0])
    rad_tp = np.abs(radius[tp] - true_radius[cand[tp]]) if true_radius is not None else np.zeros(0)
    det_bin = np.clip(np.digitize(z[:, 0], edges) - 1, 0, nb - 1)
    b_det = np.bincount(det_bin[scored], minlength=nb)
    b_tp = np.bincount(det_bin[tp], minlength=nb)
    b_el = np.histogram(elig_r, edges)[0]
    b_fd = np.histogram(found_r, edges)[0]
    b_err = np.array([np.median(dist[tp & (det_bin == b)]) if np.any(tp & (det_bin == b)) else np.nan for b in range(nb)])
    has = errors.size > 0
    return DetectionMetrics(
        precision=_ratio(tp.sum(), scored.sum()),
        recall=_ratio(found_r.size, elig_r.size),
        n_detections=int(scored.sum()),
        n_true_positive=int(tp.sum()),
        n_false_positive=int(scored.sum() - tp.sum()),
        n_eligible=int(elig_r.size),
        n_found=int(found_r.size),
        median_error=float(np.median(errors)) if has else float("nan"),
        rmse_error=_rmse(errors),
        max_error=float(np.max(errors)) if has else float("nan"),
        errors=_frozen(errors),
        mean_nees=float(np.mean(nees_tp)) if Q is not None and has else float("nan"),
        median_radius_error=float(np.median(rad_tp)) if true_radius is not None and has else float("nan"),
        match=_frozen(match, np.int64),
        bins=_frozen(edges),
        bin_precision=_frozen([_ratio(t, d) for t, d in zip(b_tp, b_det)]),
        bin_recall=_frozen([_ratio(f, e) for f, e in zip(b_fd, b_el)]),
        bin_median_error=_frozen(b_err),
        bin_n_detections=_frozen(b_det, np.int64),
        bin_n_eligible=_frozen(b_el, np.int64),
        method="hit_id" if segment is not None else "nearest",
        max_range=float(max_range),
        min_beams=int(min_beams),
        gate=float(gate),
    )


def log_detection_metrics(
    detected: Log,
    *,
    max_range: float = 8.0,
    min_beams: int = 3,
    gate: float = 0.5,
    range_bins: Sequence[float] = DETECTION_RANGE_BINS,
) -> DetectionMetrics:
    """:func:`detection_metrics` of a log whose observations are detections.

    Reads the observations' steps and ``z``, and from ``obs_extra`` (as the
    reference detector's ``detect_log`` writes them) the segments (``"beam_start"``,
    ``"beam_stop"``), covariances (``"q_rr"``, ``"q_rb"``, ``"q_bb"``) and
    ``"radius"`` where present. The other parameters are those of
    :func:`detection_metrics`.
    """
    ex = detected.obs_extra
    segment = Q = radius = None
    if "beam_start" in ex and "beam_stop" in ex:
        segment = np.stack([ex["beam_start"], ex["beam_stop"]], axis=-1).astype(np.int64)
    if all(k in ex for k in ("q_rr", "q_rb", "q_bb")):
        rr, rb, bb = ex["q_rr"], ex["q_rb"], ex["q_bb"]
        Q = np.stack([np.stack([rr, rb], axis=-1), np.stack([rb, bb], axis=-1)], axis=-2)
    if "radius" in ex:
        radius = ex["radius"]
    return detection_metrics(
        detected,
        detected.obs_step(),
        detected.obs_z,
        segment=segment,
        Q=Q,
        radius=radius,
        max_range=max_range,
        min_beams=min_beams,
        gate=gate,
        range_bins=range_bins,
    )


def format_detection_table(m: DetectionMetrics, *, title: str | None = None) -> str:
    """Render :class:`DetectionMetrics` as a plain-text table: all ranges, then per range bin.

    Returns
    -------
    str
        Columns: range bin [m], eligible landmarks, recall, detections,
        precision, median centre error [cm]; then the overall RMSE, NEES and
        matching rule.
    """

    def pct(x: float) -> str:
        return "-" if np.isnan(x) else f"{x:.3f}"

    def cm(x: float) -> str:
        return "-" if np.isnan(x) else f"{100 * x:.1f}"

    header = ["range [m]", "eligible", "recall", "detections", "precision", "median err [cm]"]
    body = [["all", str(m.n_eligible), pct(m.recall), str(m.n_detections), pct(m.precision), cm(m.median_error)]]
    for b in range(m.bins.size - 1):
        lo, hi = m.bins[b], m.bins[b + 1]
        name = f"{lo:g}-{hi:g}" if np.isfinite(hi) else f"{lo:g}+"
        body.append(
            [
                name,
                str(m.bin_n_eligible[b]),
                pct(m.bin_recall[b]),
                str(m.bin_n_detections[b]),
                pct(m.bin_precision[b]),
                cm(m.bin_median_error[b]),
            ]
        )
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        return "  ".join([cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]).rstrip()

    out = [] if title is None else [title]
    out += [line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in body]
    extra = f"centre error RMSE {cm(m.rmse_error)} cm, max {cm(m.max_error)} cm"
    if not np.isnan(m.mean_nees):
        extra += f"; mean NEES {m.mean_nees:.2f} (2 dof)"
    if not np.isnan(m.median_radius_error):
        extra += f"; median radius error {cm(m.median_radius_error)} cm"
    out.append(extra)
    out.append(
        f"eligible: hit by >= {m.min_beams} beams within {m.max_range:g} m; "
        f"matched by {'segment hit ids' if m.method == 'hit_id' else 'nearest landmark'} within {m.gate:g} m"
    )
    return "\n".join(out)


__all__ += [
    "DetectionMetrics",
    "DETECTION_RANGE_BINS",
    "NOT_SCORED",
    "detection_metrics",
    "log_detection_metrics",
    "format_detection_table",
]
