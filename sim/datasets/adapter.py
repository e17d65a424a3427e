"""Bringing your own data set into a :class:`~sim.log.Log`: the adapter API.

Every loader of the kit (:mod:`sim.datasets.freiburg`, :mod:`~sim.datasets.mrclam`,
:mod:`~sim.datasets.victoria`, :mod:`~sim.datasets.carmen`) is built from these
functions, and so can yours; ``docs/bring-your-own-data.md`` walks through one
end to end.

Frames and units (those of the whole kit)
-----------------------------------------
- Poses ``(x, y, theta)`` in metres and radians in a fixed map frame; the robot
  frame has ``x`` forward, ``y`` to the left, angles counter-clockwise.
- The log's pose is the pose of the SENSOR: its position, the vehicle's
  heading. A sensor mounted elsewhere on the vehicle is handled by moving the
  poses to it (:func:`sensor_poses`) and turning its beams or bearings by its
  mounting yaw (``bearing_offset``, ``mount_yaw``).
- Observations are ``(range [m], bearing [rad])`` from the sensor, bearing 0
  straight ahead, counter-clockwise positive, wrapped to ``[-pi, pi)``.
- Odometry is a sequence of increments ``u[k] = (rot1, trans, rot2)`` between
  the poses of consecutive steps (``u[0] = 0``), ``trans >= 0``.

The steps
---------
1. Choose the sensing steps' times: one per scan or sighting, plus fillers
   where the sensor is silent (:func:`step_times`); assign observations to
   steps (:func:`assign_steps`).
2. Odometry at the steps: from poses (:func:`odometry_from_poses`), velocity
   records (:func:`integrate_unicycle`), wheel speeds
   (:func:`unicycle_from_wheels`); moved to the sensor (:func:`sensor_poses`).
3. Observations: landmark sightings (:func:`landmark_observations`), lidar
   scans (:func:`lidar_scans`: no-return values, range limits, beams that hit
   the vehicle).
4. Ground truth at the steps (:func:`interpolate_poses`,
   :func:`interpolate_points`), ``nan`` where unknown.
5. Noise: ``alpha`` and ``Q`` chosen for the data, e.g. fitted to truth held
   apart (:func:`fit_alpha`, :func:`robust_std`).
6. :func:`sim.log.make_log` checks everything and returns the :class:`~sim.log.Log`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from sim.geometry import relative_motion, to_world, wrap_angle
from sim.log import LidarScans

__all__ = [
    "step_times",
    "assign_steps",
    "integrate_unicycle",
    "unicycle_from_wheels",
    "odometry_from_poses",
    "sensor_poses",
    "landmark_observations",
    "lidar_scans",
    "interpolate_poses",
    "interpolate_points",
    "robust_std",
    "fit_alpha",
]


# ------------------------------------------------------------------ steps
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


def assign_steps(t_steps: ArrayLike, t: ArrayLike, *, rule: str = "at_or_before") -> NDArray[np.int64]:
    """The step of each observation time.

    Parameters
    ----------
    t_steps : (T,) array_like, [s], non-decreasing
    t : (K,) array_like, [s], at or after ``t_steps[0]``
    rule : {"at_or_before", "nearest"}
        ``"at_or_before"``: the last step at or before each time (exact where
        the step times include the observation times, as :func:`step_times`
        makes them); ``"nearest"``: the step nearest in time (ties to the
        earlier), which misplaces an observation by up to half a step of motion.

    Returns
    -------
    (K,) ndarray of int
    """
    t_steps = np.asarray(t_steps, dtype=float)
    t = np.asarray(t, dtype=float)
    if t.size and t.min() < t_steps[0]:
        raise ValueError(f"an observation time ({float(t.min())!r}) precedes the first step ({float(t_steps[0])!r})")
    if rule == "at_or_before":
        return (np.searchsorted(t_steps, t, side="right") - 1).astype(np.int64)
    if rule != "nearest":
        raise ValueError(f"rule must be 'at_or_before' or 'nearest', got {rule!r}")
    if len(t_steps) == 1:
        return np.zeros(len(t), np.int64)
    j = np.clip(np.searchsorted(t_steps, t), 1, len(t_steps) - 1)
    earlier = (t - t_steps[j - 1]) <= (t_steps[j] - t)
    return np.where(earlier, j - 1, j).astype(np.int64)


# --------------------------------------------------------------- odometry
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


def unicycle_from_wheels(v_left: ArrayLike, v_right: ArrayLike, track: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Forward speed and turn rate of a differential drive from its wheel speeds.

    Parameters
    ----------
    v_left, v_right : (n,) array_like, [m/s]
        Ground speeds of the left and right wheels (wheel radius times angular speed).
    track : float, [m]
        Distance between the wheels' contact points.

    Returns
    -------
    v : (n,) ndarray, [m/s]
        Speed of the point midway between the wheels.
    omega : (n,) ndarray, [rad/s]
        Counter-clockwise turn rate.
    """
    if not (np.isfinite(track) and track > 0):
        raise ValueError(f"track must be a positive distance, got {track!r}")
    vl, vr = np.asarray(v_left, float), np.asarray(v_right, float)
    return 0.5 * (vl + vr), (vr - vl) / track


def odometry_from_poses(poses: ArrayLike) -> NDArray[np.float64]:
    """Odometry increments between consecutive poses; row 0 is zero.

    Parameters
    ----------
    poses : (T, 3) array_like, [m, m, rad]
        Odometry poses at the steps (any start, any frame).

    Returns
    -------
    u : (T, 3) ndarray, [rad, m, rad], ``u[k] = relative_motion(poses[k-1], poses[k])``.
    """
    p = np.asarray(poses, float)
    u = np.zeros_like(p)
    u[1:] = relative_motion(p[:-1], p[1:])
    return u


def sensor_poses(poses: ArrayLike, offset: ArrayLike) -> NDArray[np.float64]:
    """Poses moved from the vehicle's reference point to a sensor mounted at ``offset``.

    The log's pose is the sensor's position with the vehicle's heading, so a
    filter's range-bearing model holds without knowing the mounting; a
    mounting yaw turns the beams instead (``mount_yaw`` of :func:`lidar_scans`,
    ``bearing_offset`` of :func:`landmark_observations`).

    Parameters
    ----------
    poses : (T, 3) array_like, [m, m, rad]
        Poses of the vehicle's reference point (``nan`` rows stay ``nan``).
    offset : (2,) array_like, [m]
        The sensor's position in the vehicle frame (x forward, y left).

    Returns
    -------
    (T, 3) ndarray
    """
    p = np.asarray(poses, float)
    return np.column_stack([to_world(p, np.asarray(offset, float)), p[:, 2]])


# ----------------------------------------------------------- observations
def landmark_observations(ranges: ArrayLike, bearings: ArrayLike, *, bearing_offset: float = 0.0) -> NDArray[np.float64]:
    """Landmark sightings as the log's ``obs_z``: range and wrapped bearing.

    Parameters
    ----------
    ranges : (K,) array_like, [m], finite and non-negative
    bearings : (K,) array_like, [rad]
        In the sensor's own convention.
    bearing_offset : float, [rad]
        Added to every bearing to make 0 straight ahead of the vehicle,
        counter-clockwise positive: ``-pi/2`` for a scanner whose bearings run
        from 0 (right) to pi (left), the mounting yaw for a sensor turned on
        the vehicle.

    Returns
    -------
    (K, 2) ndarray, [m, rad]
    """
    r = np.asarray(ranges, float).reshape(-1)
    b = np.asarray(bearings, float).reshape(-1)
    if r.shape != b.shape:
        raise ValueError(f"ranges and bearings must have the same length, got {r.size} and {b.size}")
    if not (np.isfinite(r).all() and np.isfinite(b).all()):
        raise ValueError("landmark ranges and bearings must be finite numbers")
    if np.any(r < 0):
        raise ValueError(f"landmark ranges must be non-negative, found {float(r.min())!r}")
    return np.column_stack([r, wrap_angle(b + bearing_offset)])


def lidar_scans(
    step: ArrayLike,
    ranges: ArrayLike,
    angles: ArrayLike,
    *,
    max_range: float,
    min_range: float = 0.0,
    no_return: Sequence[float] = (),
    vehicle_angles: Sequence[tuple[float, float]] = (),
    sigma: float = 0.0,
    intensity: ArrayLike | None = None,
    mount_yaw: float = 0.0,
) -> LidarScans:
    """Raw lidar ranges as the log's :class:`~sim.log.LidarScans` (no per-beam truth: ``hit_id`` is ``None``).

    Every beam that has no usable return becomes ``inf`` (what the kit's
    detectors and plots read as "nothing hit"): a range in ``no_return`` (the
    sensor's code for no echo, e.g. 81.83 m in CARMEN logs of a SICK LMS, or
    0), a range beyond ``max_range`` or a non-finite one, a range shorter than
    ``min_range`` (dust, the sensor's own housing), and every beam within the
    ``vehicle_angles`` intervals (beams that hit the vehicle itself).

    Parameters
    ----------
    step : (S,) array_like of int
        Log step of each scan, increasing.
    ranges : (S, B) array_like, [m]
        Non-negative (or ``inf``/``nan`` for no return).
    angles : (B,) array_like, [rad]
        Beam angles in the sensor's frame, counter-clockwise, 0 ahead.
    max_range : float, [m]
        The sensor's usable range.
    min_range : float, [m]
    no_return : sequence of float, [m]
        Range values that mean "no echo".
    vehicle_angles : sequence of (lo, hi), [rad]
        Beam-angle intervals (in the vehicle frame, after ``mount_yaw``) that
        the vehicle blocks.
    sigma : float, [m]
        Standard deviation of the range noise, as far as known.
    intensity : (S, B) array_like or None
        Return strength per beam (non-negative); set to 0 on beams without return.
    mount_yaw : float, [rad]
        The sensor's yaw on the vehicle, added to the beam angles.

    Returns
    -------
    LidarScans
        Ranges as float32; the beam angles in the vehicle frame
        (``angles + mount_yaw``, not wrapped).
    """
    r = np.array(ranges, dtype=float, ndmin=2)
    a = np.asarray(angles, float).reshape(-1) + mount_yaw
    if r.ndim != 2 or r.shape[1] != a.size:
        raise ValueError(f"ranges must have shape (S, {a.size}) to match the {a.size} beam angles, got {r.shape}")
    if not (max_range > 0 and 0 <= min_range < max_range):
        raise ValueError(f"need 0 <= min_range < max_range, got {min_range!r} and {max_range!r}")
    if np.any(r < 0):
        raise ValueError(f"lidar ranges must be non-negative, found {float(np.nanmin(r))!r}")
    gone = ~np.isfinite(r) | (r > max_range) | (r < min_range)
    for value in no_return:
        gone |= r == value
    for lo, hi in vehicle_angles:
        if not lo < hi:
            raise ValueError(f"a vehicle-angle interval must have lo < hi, got ({lo!r}, {hi!r})")
        gone[:, (a >= lo) & (a <= hi)] = True
    level = None
    if intensity is not None:
        level = np.array(intensity, dtype=np.float32, ndmin=2)
        if level.shape != r.shape:
            raise ValueError(f"intensity must have the shape of the ranges {r.shape}, got {level.shape}")
        level[gone] = 0.0
    return LidarScans(
        step=np.asarray(step, dtype=np.int64).reshape(-1),
        angles=a,
        ranges=np.where(gone, np.inf, r).astype(np.float32),
        hit_id=None,
        max_range=float(max_range),
        min_range=float(min_range),
        sigma=float(sigma),
        intensity=level,
    )


# ------------------------------------------------------------ ground truth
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
    """Linearly interpolate 2D positions (e.g. GPS); ``nan`` where the samples are more than ``max_gap`` apart.

    For a position-only truth, use ``np.column_stack([interpolate_points(...), np.full(T, np.nan)])``.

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


# ------------------------------------------------------------------ noise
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
    (Vicon dropouts and glitches). Fit it on truth held apart from the run a
    filter is scored on (another robot, the first minutes).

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
