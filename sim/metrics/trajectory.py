"""Trajectory error: absolute (ATE, optionally after rigid alignment) and relative (RPE)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import to_local, wrap_angle
from sim.metrics._common import _frozen, _pose_array, _rmse
from sim.metrics.alignment import apply_transform, rigid_alignment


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
