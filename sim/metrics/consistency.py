"""Filter consistency: the weighted particle mean and covariance, NEES and its chi-square bounds, path degeneracy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincinv

from sim.geometry import circular_mean, wrap_angle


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
    lo, hi = chi2_quantile(np.array([(1.0 - p) / 2.0, (1.0 + p) / 2.0]), df) / int(n_samples)
    return float(lo), float(hi)


def chi2_quantile(p: ArrayLike, n_dof: float) -> NDArray[np.float64]:
    """The ``p`` quantile of the chi-square distribution with ``n_dof`` degrees of freedom.

    The inverse of the regularised lower incomplete gamma function, the same
    values as ``scipy.stats.chi2.ppf`` without importing ``scipy.stats``
    (which takes most of a second).
    """
    return 2.0 * gammaincinv(0.5 * n_dof, np.asarray(p, dtype=float))


def logsumexp(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``log(sum(exp(a)))`` over the last axis, kept as a length-1 axis, for finite or ``-inf`` values.

    The algorithm of ``scipy.special.logsumexp`` (Blanchard, Higham and Higham,
    IMA J. Numer. Anal. 2021): the terms at the maximum are counted apart,
    ``max + log(m) + log1p(sum of the others / m)``, with the same operations
    in the same order, so the values are the same to the bit, without the
    array-API dispatch of scipy's version, which at a filter's sizes costs many
    times the arithmetic (a filter calls this on every step). At least one
    value per row must be finite.
    """
    a_max = a.max(axis=-1, keepdims=True)
    at_max = a == a_max
    m = at_max.sum(axis=-1, keepdims=True, dtype=a.dtype)
    s = np.exp(np.where(at_max, -np.inf, a) - a_max).sum(axis=-1, keepdims=True)
    s = np.where(s == 0, s, s / m)
    return np.log1p(s) + np.log(m) + a_max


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
    w = np.exp(lw - logsumexp(lw))
    mean = np.empty(x.shape[:-2] + (3,))
    mean[..., :2] = np.einsum("...m,...mi->...i", w, x[..., :2])
    mean[..., 2] = circular_mean(x[..., 2], w, axis=-1)
    d = x - mean[..., None, :]
    d[..., 2] = wrap_angle(d[..., 2])
    cov = np.einsum("...m,...mi,...mj->...ij", w, d, d)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    return mean, cov


# ------------------------------------------------------- NEES over a run
@dataclass(frozen=True)
class NeesSummary:
    """NEES values of a run (or of several) against the chi-square distribution (see :func:`nees_summary`).

    Attributes
    ----------
    mean, median : float
        Of the finite NEES values (about ``n_dof`` and ``chi2(0.5, n_dof)`` if consistent).
    inside : float
        Fraction of the values inside the two-sided ``p`` interval of one NEES value
        (``bounds``); about ``p`` if consistent.
    above : float
        Fraction above the interval (the filter is overconfident there).
    bounds : (float, float)
        The interval, :func:`nees_bounds` ``(n_dof, 1, p)``.
    p : float
    n_dof : int
    n : int
        Number of finite values used.
    """

    mean: float
    median: float
    inside: float
    above: float
    bounds: tuple[float, float]
    p: float
    n_dof: int
    n: int


def nees_summary(values: ArrayLike, n_dof: int = 3, p: float = 0.99) -> NeesSummary:
    """Mean, median and the fraction of NEES values inside the chi-square ``p`` interval of one value.

    Each value is tested on its own (not their average, as :func:`nees_bounds` with
    ``n_samples > 1`` does): for a consistent filter a fraction ``p`` of the steps lies
    inside ``[chi2((1-p)/2), chi2((1+p)/2)]`` with ``n_dof`` degrees of freedom.

    Parameters
    ----------
    values : (...,) array_like
        NEES values, e.g. from :func:`nees`; ``nan`` (no truth) are left out.
    n_dof : int
        3 for a planar pose, 2 for a position.
    p : float
        Probability mass of the interval, in ``(0, 1)``.

    Returns
    -------
    NeesSummary
        ``nan`` statistics and ``n = 0`` if no value is finite.

    Raises
    ------
    ValueError
        On a negative or infinite value, or invalid ``n_dof`` or ``p``.
    """
    v = np.asarray(values, dtype=float).reshape(-1)
    v = v[~np.isnan(v)]
    if np.any(v < 0) or not np.isfinite(v).all():
        raise ValueError("nees_summary: NEES values must be finite and non-negative (nan for no truth)")
    lo, hi = nees_bounds(n_dof, 1, p)
    if not v.size:
        nan = float("nan")
        return NeesSummary(nan, nan, nan, nan, (lo, hi), float(p), int(n_dof), 0)
    return NeesSummary(
        mean=float(np.mean(v)), median=float(np.median(v)),
        inside=float(np.mean((v >= lo) & (v <= hi))), above=float(np.mean(v > hi)),
        bounds=(lo, hi), p=float(p), n_dof=int(n_dof), n=int(v.size),
    )


# ------------------------------------------------------- path degeneracy
def distinct_ancestors(parents: ArrayLike, t: ArrayLike, lags: ArrayLike) -> NDArray[np.float64]:
    """Path degeneracy: how many distinct ancestors the particles of each step have ``lag`` seconds earlier.

    Resampling makes the particles' histories coalesce: going back in time, the
    particles of step ``k`` descend from fewer and fewer particles, and beyond
    some lag from a single one. All their maps then share that ancestor's
    estimates of the landmarks seen before it (Bailey, Nieto, Nebot, "Consistency
    of the FastSLAM algorithm", ICRA 2006).

    Parameters
    ----------
    parents : (T, M) array_like of int
        ``parents[k, i]``: the step-``k`` particle that particle ``i`` of step
        ``k + 1`` descends from (:attr:`solutions.fastslam.FastSLAMResult.parents`;
        the identity where a step did not resample). The last row is not used.
    t : (T,) array_like, [s]
        Step times, non-decreasing.
    lags : (L,) array_like, [s]
        Non-negative; ``inf`` counts the ancestors at step 0 (the start).

    Returns
    -------
    (L, T) ndarray
        ``out[l, k]``: the number of distinct particles of the last step ``j``
        with ``t[j] <= t[k] - lags[l]`` that the particles of step ``k``
        descend from (``M`` at lag 0); ``nan`` where no step is that early
        (for ``inf``: every step has the start).
    """
    par = np.asarray(parents)
    if par.ndim != 2 or par.shape[0] == 0 or par.shape[1] == 0:
        raise ValueError(f"parents must have shape (T, M) with T, M >= 1, got {par.shape}")
    if not np.issubdtype(par.dtype, np.integer):
        raise ValueError(f"parents must hold integer particle indices, got dtype {par.dtype}")
    T, M = par.shape
    if par.min() < 0 or par.max() >= M:
        raise ValueError(f"parents must be particle indices in 0..{M - 1}")
    tt = np.asarray(t, dtype=float)
    if tt.shape != (T,) or not np.isfinite(tt).all() or np.any(np.diff(tt) < 0):
        raise ValueError(f"t must be ({T},) finite, non-decreasing step times, got shape {tt.shape}")
    lag = np.asarray(lags, dtype=float).reshape(-1)
    if np.isnan(lag).any() or np.any(lag < 0):
        raise ValueError("lags must be non-negative seconds (inf for the start)")
    par = par.astype(np.intp)
    out = np.full((len(lag), T), np.nan)
    for li, L in enumerate(lag):
        if np.isinf(L):
            root = np.arange(M)  # each particle's step-0 ancestor, carried forward
            for k in range(T):
                out[li, k] = _n_distinct(root[None])[0]
                root = root[par[k]]
            continue
        target = np.searchsorted(tt, tt - L, side="right") - 1  # (T,): the step to count the ancestors at
        rows = np.flatnonzero(target >= 0)
        anc = np.broadcast_to(np.arange(M), (len(rows), M)).copy()
        cur = rows.copy()
        active = cur > target[rows]
        while active.any():  # walk every row back one step until it reaches its target step
            a = np.flatnonzero(active)
            anc[a] = np.take_along_axis(par[cur[a] - 1], anc[a], axis=1)
            cur[a] -= 1
            active[a] = cur[a] > target[rows[a]]
        out[li, rows] = _n_distinct(anc)
    return out


def _n_distinct(a: NDArray[np.intp]) -> NDArray[np.int64]:
    """Number of distinct values in each row of ``a (R, M)``."""
    s = np.sort(a, axis=1)
    return 1 + np.count_nonzero(np.diff(s, axis=1), axis=1)
