"""Landmark map error, matched by id or by optimal assignment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from sim.metrics._common import _frozen, _rmse
from sim.metrics.alignment import apply_transform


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
