"""Helpers shared by the data-set loaders: checked parsing, odometry integration, noise fits.

Nothing here is specific to one data set. The loaders use it to read
whitespace-separated text tables with clear errors (file and line number),
to integrate velocity commands exactly between their records, to turn the
integrated poses into the log's odometry increments, to interpolate ground
truth, and to estimate noise parameters from residuals against truth.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from sim.geometry import relative_motion, wrap_angle
from sim.log import LogError

__all__ = [
    "DatasetError",
    "MissingDataError",
    "require_folder",
    "require_file",
    "read_table",
    "check_time",
    "data_line_numbers",
    "data_line",
    "integrate_unicycle",
    "increments",
    "interpolate_poses",
    "interpolate_points",
    "step_times",
    "nearest_step",
    "robust_std",
    "fit_alpha",
]


class DatasetError(LogError):
    """A data-set file is missing or malformed; the message names the file and line."""


class MissingDataError(DatasetError, FileNotFoundError):
    """A data-set folder or file does not exist (both a :class:`DatasetError` and a :class:`FileNotFoundError`)."""


def require_folder(folder: str | Path, what: str) -> Path:
    """``folder`` as a :class:`~pathlib.Path`, or a :class:`MissingDataError` if it is not a directory."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingDataError(f"{what}: no data-set folder at {folder}")
    return folder


def require_file(folder: Path, name: str, what: str) -> Path:
    """``folder / name``, or a :class:`MissingDataError` saying which file of which data set is missing."""
    path = Path(folder) / name
    if path.is_dir():
        raise DatasetError(f"{what}: {path} is a folder, not a data file")
    if path.exists() and not path.is_file():
        raise DatasetError(f"{what}: {path} is not a regular file")
    if not path.is_file():
        raise MissingDataError(f"{what}: missing file {path}")
    return path


def data_line_numbers(path: Path, comments: str = "#") -> list[int]:
    """1-based line numbers of the data rows of a text table (not blank, not a comment)."""
    numbers = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            text = line.split(comments, 1)[0].strip()
            if text:
                numbers.append(number)
    return numbers


def _first_bad_line(path: Path, ncols: int, comments: str) -> str:
    """Describe the first malformed line of ``path`` (used once a fast parse has failed)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            fields = line.split(comments, 1)[0].split()
            if not fields:
                continue
            if len(fields) != ncols:
                return f"line {number}: expected {ncols} columns, found {len(fields)}: {line.strip()!r}"
            for field_ in fields:
                try:
                    value = float(field_)
                except ValueError:
                    return f"line {number}: {field_!r} is not a number: {line.strip()!r}"
                if not np.isfinite(value):
                    return f"line {number}: {field_!r} is not a finite number: {line.strip()!r}"
    return "could not parse the file (no single malformed line found)"


def read_table(path: Path, ncols: int, *, what: str, min_rows: int = 0, comments: str = "#") -> NDArray[np.float64]:
    """Read a whitespace-separated numeric table with exactly ``ncols`` columns.

    Lines starting with ``comments`` and blank lines are skipped. Parsing uses
    :func:`numpy.loadtxt` (fast); on any failure the file is scanned line by
    line to report the first malformed line.

    Parameters
    ----------
    path : Path
    ncols : int
        Required number of columns on every data line.
    what : str
        Name of the data set, used in error messages.
    min_rows : int
        Minimum number of data rows.

    Returns
    -------
    (n, ncols) ndarray of float

    Raises
    ------
    DatasetError
        Naming the file and line: wrong column count, non-numeric or non-finite
        value, too few rows.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            table = np.loadtxt(path, comments=comments, ndmin=2, dtype=float)
    except (ValueError, IndexError):
        raise DatasetError(f"{what}: {path}, {_first_bad_line(path, ncols, comments)}") from None
    if table.size and table.shape[1] != ncols:
        raise DatasetError(f"{what}: {path}, {_first_bad_line(path, ncols, comments)}")
    if not np.isfinite(table).all():
        raise DatasetError(f"{what}: {path}, {_first_bad_line(path, ncols, comments)}")
    table = table.reshape(-1, ncols)
    if table.shape[0] < min_rows:
        if table.shape[0] == 0:
            raise DatasetError(f"{what}: {path} has no data lines (an empty file?); it needs at least {min_rows}")
        raise DatasetError(f"{what}: {path} has {table.shape[0]} data lines, needs at least {min_rows}")
    return table


def data_line(path: Path, row: int, comments: str = "#") -> int:
    """The 1-based line number of data row ``row`` (0-based) of a text table."""
    return data_line_numbers(path, comments)[int(row)]


def check_time(t: NDArray[np.float64], path: Path, *, what: str, comments: str = "#") -> None:
    """Raise a :class:`DatasetError` naming the line where the times in ``t`` decrease.

    Equal consecutive times are accepted (they occur in the real data); a
    later record then replaces the earlier one.
    """
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        i = int(bad[0]) + 1
        line = data_line_numbers(path, comments)[i]
        raise DatasetError(
            f"{what}: {path}, line {line}: time {float(t[i])!r} is earlier than the previous record's {float(t[i - 1])!r} (times must not decrease)"
        )


def integrate_unicycle(
    t_rec: NDArray[np.float64],
    v: NDArray[np.float64],
    omega: NDArray[np.float64],
    t_query: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Poses at ``t_query`` from velocity records held constant until the next record.

    Record ``i`` commands forward speed ``v[i]`` and turn rate ``omega[i]`` from
    ``t_rec[i]`` until ``t_rec[i + 1]`` (zero-order hold); each such piece is an
    exact circular arc (a straight line when ``omega = 0``). The pose at
    ``t_rec[0]`` is ``(0, 0, 0)``; odometry increments between the returned
    poses do not depend on that choice.

    Parameters
    ----------
    t_rec : (n,) float, [s], non-decreasing
    v : (n,) float, [m/s]
    omega : (n,) float, [rad/s]
    t_query : (q,) float, [s], non-decreasing, within ``[t_rec[0], t_rec[-1]]``
        (later times extrapolate with the last record's command).

    Returns
    -------
    (q, 3) ndarray, [m, m, rad], heading wrapped.
    """
    t_rec = np.asarray(t_rec, float)
    t_query = np.asarray(t_query, float)
    if t_query.size and t_query[0] < t_rec[0]:
        raise ValueError("query times precede the first odometry record")
    knots = np.union1d(t_rec, t_query)
    seg = np.searchsorted(t_rec, knots[:-1], side="right") - 1  # record in force on each piece
    dt = np.diff(knots)
    dtheta = omega[seg] * dt
    theta = np.concatenate([[0.0], np.cumsum(dtheta)])  # unwrapped
    # exact arc: chord length v dt sinc(dtheta / 2), along the mean heading of the piece
    chord = v[seg] * dt * np.sinc(dtheta / (2.0 * np.pi))
    heading = theta[:-1] + 0.5 * dtheta
    x = np.concatenate([[0.0], np.cumsum(chord * np.cos(heading))])
    y = np.concatenate([[0.0], np.cumsum(chord * np.sin(heading))])
    k = np.searchsorted(knots, t_query)
    return np.stack([x[k], y[k], wrap_angle(theta[k])], axis=-1)


def increments(poses: ArrayLike) -> NDArray[np.float64]:
    """Odometry increments between consecutive poses; row 0 is zero.

    Parameters
    ----------
    poses : (T, 3) array_like, [m, m, rad]

    Returns
    -------
    u : (T, 3) ndarray, [rad, m, rad], ``u[k] = relative_motion(poses[k-1], poses[k])``.
    """
    p = np.asarray(poses, float)
    u = np.zeros_like(p)
    u[1:] = relative_motion(p[:-1], p[1:])
    return u


def _bracket(
    t_src: NDArray[np.float64], t_query: NDArray[np.float64], max_gap: float
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_], bool]:
    """Indices ``i`` with ``t_src[i] <= t < t_src[i+1]``, interpolation fractions, and validity."""
    i = np.clip(np.searchsorted(t_src, t_query, side="right") - 1, 0, max(len(t_src) - 2, 0))
    if len(t_src) < 2:
        exact = np.isclose(t_query, t_src[0]) if len(t_src) else np.zeros(t_query.shape, bool)
        return np.zeros(t_query.shape, int), np.zeros(t_query.shape), exact, True
    t0, t1 = t_src[i], t_src[i + 1]
    gap = t1 - t0
    inside = (t_query >= t0) & (t_query <= t1)
    ok = inside & ((gap <= max_gap) | (t_query == t0) | (t_query == t1))  # a sample itself is always valid
    f = np.where(gap > 0, (t_query - t0) / np.where(gap > 0, gap, 1.0), 0.0)
    return i, np.clip(f, 0.0, 1.0), ok, False


def interpolate_poses(
    t_src: NDArray[np.float64], poses: NDArray[np.float64], t_query: NDArray[np.float64], max_gap: float
) -> NDArray[np.float64]:
    """Linearly interpolate poses (heading on the circle); ``nan`` where the samples are too far apart.

    Parameters
    ----------
    t_src : (n,) float, [s], non-decreasing
    poses : (n, 3) float, [m, m, rad]
    t_query : (q,) float, [s]
    max_gap : float, [s]
        A query time gets a pose only if it coincides with a sample or lies
        between two samples at most ``max_gap`` apart.

    Returns
    -------
    (q, 3) ndarray, ``nan`` rows where unknown.
    """
    i, f, ok, single = _bracket(t_src, t_query, max_gap)
    if single:
        out = np.where(ok[:, None], poses[:1], np.nan)
        return out.astype(float)
    p0, p1 = poses[i], poses[i + 1]
    xy = p0[:, :2] + f[:, None] * (p1[:, :2] - p0[:, :2])
    th = wrap_angle(p0[:, 2] + f * wrap_angle(p1[:, 2] - p0[:, 2]))
    out = np.column_stack([xy, th])
    out[~ok] = np.nan
    return out


def interpolate_points(
    t_src: NDArray[np.float64], points: NDArray[np.float64], t_query: NDArray[np.float64], max_gap: float
) -> NDArray[np.float64]:
    """Linearly interpolate 2D positions; ``nan`` where the samples are more than ``max_gap`` apart.

    Parameters
    ----------
    t_src : (n,) float, [s], non-decreasing
    points : (n, 2) float, [m]
    t_query : (q,) float, [s]
    max_gap : float, [s]

    Returns
    -------
    (q, 2) ndarray, ``nan`` rows where unknown.
    """
    i, f, ok, single = _bracket(t_src, t_query, max_gap)
    if single:
        return np.where(ok[:, None], points[:1], np.nan).astype(float)
    xy = points[i] + f[:, None] * (points[i + 1] - points[i])
    xy[~ok] = np.nan
    return xy


def step_times(
    t_start: float, t_end: float, t_events: NDArray[np.float64], *, merge_dt: float, max_gap: float
) -> NDArray[np.float64]:
    """Sensing-step times: the start, the (merged) event times, the end, and fillers in long gaps.

    Event times closer than ``merge_dt`` to the first time of a group join that
    group (one step at the group's first time). Wherever two consecutive steps
    are more than ``max_gap`` apart, evenly spaced steps are inserted so that
    no odometry increment spans more than ``max_gap``.

    Parameters
    ----------
    t_start, t_end : float, [s]
    t_events : (n,) float, [s], sorted, within ``[t_start, t_end]``
    merge_dt, max_gap : float, [s]

    Returns
    -------
    (T,) ndarray, increasing, ``[0] == t_start``.
    """
    cand = np.concatenate([[t_start], np.asarray(t_events, float), [t_end]])
    kept = [cand[0]]
    for t in cand[1:]:
        if t - kept[-1] > merge_dt:
            kept.append(t)
    out = [np.array([kept[0]])]
    for a, b in zip(kept[:-1], kept[1:]):
        n = int(np.ceil((b - a) / max_gap - 1e-9))
        out.append(a + (b - a) * np.arange(1, max(n, 1) + 1) / max(n, 1))
    return np.concatenate(out)


def nearest_step(t_steps: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.int64]:
    """Index of the step whose time is nearest to each of ``t`` (ties to the earlier step)."""
    j = np.clip(np.searchsorted(t_steps, t), 1, len(t_steps) - 1) if len(t_steps) > 1 else np.zeros(len(t), int)
    if len(t_steps) == 1:
        return j.astype(np.int64)
    earlier = (t - t_steps[j - 1]) <= (t_steps[j] - t)
    return np.where(earlier, j - 1, j).astype(np.int64)


def robust_std(x: ArrayLike) -> float:
    """Standard deviation estimated from the median absolute deviation (``1.4826 MAD``)."""
    x = np.asarray(x, float)
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def fit_alpha(u_odo: NDArray[np.float64], u_true: NDArray[np.float64], *, trim: float = 0.0) -> NDArray[np.float64]:
    """Fit the four odometry noise parameters ``alpha`` to increment residuals.

    The Probabilistic-Robotics model gives each increment component a
    variance linear in ``alpha``. The split of a turn into ``rot1`` and
    ``rot2`` is ill-defined for short translations (Vicon jitter makes the
    true direction of a near-zero motion random), so the fit uses the two
    well-defined residuals, with the model's variances:

    - total rotation ``rot1 + rot2``: ``a1 (rot1^2 + rot2^2) + 2 a2 trans^2``
    - translation: ``a3 trans^2 + a4 (rot1^2 + rot2^2)``

    Squared residuals are regressed on these terms by non-negative least
    squares, after dropping the largest ``trim`` fraction of each residual
    (Vicon dropouts and glitches).

    Parameters
    ----------
    u_odo : (T, 3) float
        Increments from odometry.
    u_true : (T, 3) float
        Increments of the ground truth at the same steps (rows with ``nan`` are ignored).
    trim : float
        Fraction of the largest residuals dropped from each fit.

    Returns
    -------
    alpha : (4,) ndarray, ``(a1, a2, a3, a4)``.
    """
    ok = np.isfinite(u_true).all(axis=1)
    uo, ut = u_odo[ok], u_true[ok]
    rot2 = uo[:, 0] ** 2 + uo[:, 2] ** 2
    tr2 = uo[:, 1] ** 2
    e_rot = wrap_angle((uo[:, 0] + uo[:, 2]) - (ut[:, 0] + ut[:, 2]))
    e_tr = uo[:, 1] - ut[:, 1]

    def fit(e: NDArray[np.float64], A: NDArray[np.float64]) -> NDArray[np.float64]:
        keep = np.abs(e) <= np.quantile(np.abs(e), 1.0 - trim)
        # scale columns so that nnls is well conditioned
        s = np.maximum(np.abs(A[keep]).max(axis=0), 1e-12)
        coef, _ = nnls(A[keep] / s, e[keep] ** 2)
        return coef / s

    a1, a2 = fit(e_rot, np.column_stack([rot2, 2.0 * tr2]))
    a3, a4 = fit(e_tr, np.column_stack([tr2, rot2]))
    return np.array([a1, a2, a3, a4])
