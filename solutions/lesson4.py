"""Reference of lesson 4 (landmark detection): the functions students write, and the helpers they are given.

The kit's detector is :mod:`solutions.detection` (vectorised over all segments
of many scans, Taubin's fit, a range-noise covariance, more rejection rules).
Lesson 4's notebook takes its solution cells from here and, where the kit's
function is already the one a student writes, from :mod:`solutions.detection`:

- :func:`solutions.detection.find_breaks`: where the scan breaks between
  neighbouring beams (a range jump that grows with range, or a missing
  return), used as it is;
- :func:`segment_scan`: one scan cut into segments ``[start, stop)``, with the
  segment that runs across the seam of a full turn kept whole (the kit's
  :func:`solutions.detection.segment_scan` gives the same for one scan, a test
  checks that; it goes through the vectorised stack version);
- :func:`fit_circle_algebraic`: Kasa's algebraic circle fit (linear least
  squares on the circle equation) for one arc or a stack of arcs;
- :func:`refine_circle`: the geometric fit by Gauss-Newton with a Gaussian
  prior on the radius, with the centre's covariance;
- :func:`classify_segment`: the rejection rules (too few points, too large,
  straight, a corner, a poor fit, an implausible radius or centre);
- :func:`solutions.detection.circle_measurement`: the centre as range and
  bearing with the propagated covariance, used as it is;
- :func:`detect`: all of the above over one scan.

:func:`line_rss`, :func:`corner_rss`, :func:`fit_segment` and
:func:`detections_log` are given to the students (the notebook's provided
cells), with :class:`solutions.detection.DetectorConfig`.

Unlike the kit's detector, the teaching one loops over the segments of a scan
in Python (a few milliseconds per scan) and uses the isotropic covariance of
the geometric fit (a little larger than the range-noise one).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.log import UNKNOWN_ID, Log, make_log
from solutions.detection import DetectorConfig, circle_measurement, find_breaks, is_full_turn, scan_points

__all__ = [
    "DetectorConfig",
    "find_breaks",
    "segment_scan",
    "fit_circle_algebraic",
    "refine_circle",
    "line_rss",
    "corner_rss",
    "fit_segment",
    "classify_segment",
    "circle_measurement",
    "detect",
    "detections_log",
    "is_full_turn",
    "scan_points",
]


def segment_scan(ranges: ArrayLike, config: DetectorConfig, *, circular: bool) -> NDArray[np.int64]:
    """Cut one scan into segments: maximal runs of neighbouring returns without a break.

    Parameters
    ----------
    ranges : (B,) array_like, [m]
        ``inf`` / ``nan`` for no return.
    config : DetectorConfig
        ``jump_abs`` and ``jump_rel`` (see :func:`find_breaks`).
    circular : bool
        The scan is a full turn: beam ``B - 1`` neighbours beam 0.

    Returns
    -------
    (K, 2) int64 ndarray
        ``[start, stop)`` of each segment: beams ``start, ..., stop - 1``
        modulo ``B``, ``0 <= start < B``; ``stop > B`` for the one segment of a
        ring that runs across the seam. Sorted by ``start``.
    """
    r = np.asarray(ranges, dtype=float)
    B = r.size
    valid = np.isfinite(r)
    brk = find_breaks(r, config, circular=circular)
    if not brk.any():  # a ring without any break (every beam valid): one segment all round
        return np.array([[0, B]], dtype=np.int64)
    # Walk the ring from the beam after the last break: every segment then ends at a break.
    first = int(np.flatnonzero(brk)[-1]) + 1
    order = (first + np.arange(B)) % B
    stops = np.flatnonzero(brk[order]) + 1  # positions along the walk
    starts = np.concatenate([[0], stops[:-1]])
    seg = np.stack([order[starts], order[starts] + (stops - starts)], axis=-1)
    seg = seg[valid[seg[:, 0]]]  # a missing return is a segment of its own: drop it
    return seg[np.argsort(seg[:, 0], kind="stable")].astype(np.int64)


def fit_circle_algebraic(points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kasa's algebraic circle fit: linear least squares on the circle equation.

    A point on the circle with centre ``(a, b)`` and radius ``R`` satisfies
    ``x^2 + y^2 = 2 a x + 2 b y + (R^2 - a^2 - b^2)``: linear in the unknowns
    ``(2a, 2b, k)``. The fit solves that system in the least squares sense, in
    coordinates relative to the points' centroid (better conditioned).

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        At least 3 points per set, not all on one line.

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
    """
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=-2, keepdims=True)
    d = p - c
    x, y = d[..., 0], d[..., 1]
    A = np.stack([x, y, np.ones_like(x)], axis=-1)  # (..., n, 3)
    rhs = x**2 + y**2
    theta = (np.linalg.pinv(A) @ rhs[..., None])[..., 0]  # (2a, 2b, k) relative to the centroid
    ab = 0.5 * theta[..., :2]
    centre = c[..., 0, :] + ab
    radius = np.sqrt(np.maximum(theta[..., 2] + np.sum(ab**2, axis=-1), 0.0))
    return centre, radius


def refine_circle(
    points: ArrayLike,
    centre: ArrayLike,
    radius: ArrayLike,
    *,
    sigma: float,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 5,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geometric circle fit of one point set by Gauss-Newton, started from ``centre``, ``radius``.

    Minimises ``sum_i (|p_i - c| - R)^2 / sigma^2 + (R - R_0)^2 / s_R^2`` over
    ``theta = (c_x, c_y, R)``; the second term only with a prior
    ``(R_0, s_R)``. With residuals ``d_i = |p_i - c| - R`` and Jacobian rows
    ``J_i = [-(p_i - c)^T / |p_i - c|, -1]``, each step solves
    ``A delta = -g`` with ``A = J^T J / sigma^2 + P`` (``P`` the prior's
    information ``1 / s_R^2`` on ``R``) and ``g = J^T d / sigma^2 + P (R - R_0)``.

    Parameters
    ----------
    points : (n, 2) array_like, [m]
    centre : (2,) array_like, [m], radius : float, [m]
        The start (e.g. from :func:`fit_circle_algebraic`).
    sigma : float, [m]
        Standard deviation of the points' distance from the circle.
    radius_prior : (float, float) or None, [m]
        ``(R_0, s_R)``; ``s_R > 0``.
    iterations : int

    Returns
    -------
    centre : (2,) ndarray, [m]
    radius : float
    cov : (2, 2) ndarray, [m^2]
        Covariance of the centre: the ``(c_x, c_y)`` block of ``A^-1`` at the solution.
    rss : float, [m^2]
        Sum of the squared geometric residuals (without the prior).
    """
    p = np.asarray(points, dtype=float)
    c = np.array(centre, dtype=float)
    R = float(radius)
    info = 0.0 if radius_prior is None else 1.0 / float(radius_prior[1]) ** 2
    R0 = 0.0 if radius_prior is None else float(radius_prior[0])
    J = np.full((len(p), 3), -1.0)  # Jacobian rows; the radius column stays -1
    for it in range(iterations + 1):
        v = p - c
        dist = np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-12)
        res = dist - R
        J[:, :2] = -v / dist[:, None]
        A = J.T @ J / sigma**2
        A[2, 2] += info
        if it == iterations:
            break
        g = J.T @ res / sigma**2
        g[2] += info * (R - R0)
        delta = np.linalg.solve(A + 1e-12 * np.trace(A) * np.eye(3), -g)
        c = c + delta[:2]
        R = abs(R + delta[2])
    cov = np.linalg.inv(A)[:2, :2]
    return c, R, 0.5 * (cov + cov.T), float(np.sum(res**2))


def line_rss(points: ArrayLike) -> float:
    """Sum of squared perpendicular distances of ``points (n, 2)`` from their total least squares line [m^2].

    The smaller eigenvalue of the scatter matrix about the centroid.
    """
    d = np.asarray(points, dtype=float)
    d = d - d.mean(axis=0)
    return float(np.linalg.eigvalsh(d.T @ d)[0])


def corner_rss(points: ArrayLike) -> tuple[float, int]:
    """Two lines through ``points (n, 2)`` (in beam order), split at the point farthest from the chord.

    Returns the sum of both lines' :func:`line_rss` [m^2] (both pieces include
    the vertex) and the number of points of the smaller piece.
    """
    p = np.asarray(points, dtype=float)
    chord = p[-1] - p[0]
    normal = np.array([-chord[1], chord[0]])
    k = int(np.argmax(np.abs((p - p[0]) @ normal)))
    return line_rss(p[: k + 1]) + line_rss(p[k:]), min(k + 1, len(p) - k)


def fit_segment(
    points: ArrayLike,
    config: DetectorConfig,
    sigma: float,
    fit_algebraic: Callable | None = None,
    refine: Callable | None = None,
) -> tuple[NDArray[np.float64], float, NDArray[np.float64], float]:
    """The circle of one segment: the algebraic fit, refined geometrically with the radius prior.

    If the algebraic circle is implausible (too few points to see the
    curvature: a radius more than three prior standard deviations from the
    prior mean, or a centre in front of the points), the refinement starts from
    the prior mean radius behind the points' centroid instead.

    Parameters
    ----------
    points : (n, 2) array_like, [m], robot frame; ``n >= 3``
    config : DetectorConfig
        ``radius_prior`` and ``iterations``.
    sigma : float, [m]
    fit_algebraic, refine : callable or None
        The algebraic fit and the refinement (default: the ones named
        ``fit_circle_algebraic`` and ``refine_circle`` where this function is
        defined: in the notebook, yours).

    Returns
    -------
    centre : (2,) ndarray, radius : float, cov : (2, 2) ndarray, rss : float
    """
    fit_algebraic = fit_algebraic or fit_circle_algebraic
    refine = refine or refine_circle
    p = np.asarray(points, dtype=float)
    c0, R0 = fit_algebraic(p)
    c0, R0 = np.asarray(c0, dtype=float), float(R0)
    centroid = p.mean(axis=0)
    mean, std = config.radius_prior if config.radius_prior is not None else (0.2, np.inf)
    plausible = np.all(np.isfinite(c0)) and abs(R0 - mean) <= 3 * std and np.hypot(*c0) > np.hypot(*centroid)
    if not plausible:
        c0 = centroid * (1.0 + mean / max(np.hypot(*centroid), 1e-9))
        R0 = mean
    c, R, cov, rss = refine(p, c0, R0, sigma=sigma, radius_prior=config.radius_prior, iterations=config.iterations)
    return np.asarray(c, dtype=float), float(R), np.asarray(cov, dtype=float), float(rss)


def classify_segment(
    points: ArrayLike,
    centre: ArrayLike,
    radius: float,
    rss: float,
    config: DetectorConfig,
    sigma: float,
) -> str:
    """Whether a segment is a post; if not, the first rule it fails.

    Parameters
    ----------
    points : (n, 2) array_like, [m], robot frame, in beam order
    centre : (2,) array_like, radius : float, rss : float
        The segment's circle (:func:`fit_segment`); ``nan`` if none was fitted.
    config : DetectorConfig
    sigma : float, [m], the range noise

    Returns
    -------
    str
        ``""`` for a post, else ``"too_few_points"`` (fewer than
        ``min_points``), ``"too_large"`` (end points farther apart than
        ``max_diameter``), ``"straight"`` (a line fits about as well:
        ``line_rss - rss < straight_chi2 sigma^2``), ``"corner"`` (two lines
        fit much better: ``rss - corner_rss > corner_chi2 sigma^2``, where both
        pieces have at least 2 points), ``"poor_fit"`` (``rss > max_fit_rms^2
        sigma^2 n``), ``"radius"`` (outside ``[min_radius, max_radius]``),
        ``"in_front"`` (the centre is not farther than the points' mean range:
        a post's visible arc faces the sensor) or ``"too_far"`` (centre beyond
        ``max_range``).
    """
    p = np.asarray(points, dtype=float)
    n = len(p)
    s2 = sigma**2
    if n < config.min_points:
        return "too_few_points"
    if np.hypot(*(p[-1] - p[0])) > config.max_diameter:
        return "too_large"
    if not np.isfinite(rss) or line_rss(p) - rss < config.straight_chi2 * s2:
        return "straight"
    rss_corner, n_min = corner_rss(p)
    if n_min >= 2 and rss - rss_corner > config.corner_chi2 * s2:
        return "corner"
    if rss > config.max_fit_rms**2 * s2 * n:
        return "poor_fit"
    if not config.min_radius <= radius <= config.max_radius:
        return "radius"
    distance = np.hypot(*np.asarray(centre, dtype=float))
    if distance <= np.mean(np.hypot(p[:, 0], p[:, 1])):
        return "in_front"
    if distance > config.max_range:
        return "too_far"
    return ""


def detect(
    angles: ArrayLike, ranges: ArrayLike, config: DetectorConfig = DetectorConfig(), *, sigma: float = 0.02
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Find posts in one scan: segment, fit a circle to each segment, keep the posts, measure them.

    Parameters
    ----------
    angles : (B,) array_like, [rad]
        Beam angles in the robot frame, evenly spaced (a full turn is a ring).
    ranges : (B,) array_like, [m]
        ``inf`` for no return.
    config : DetectorConfig
    sigma : float, [m]
        Range noise of the lidar.

    Returns
    -------
    z : (K, 2) ndarray
        ``(range, bearing)`` of each post's centre.
    Q : (K, 2, 2) ndarray
        Covariance of each ``z``.
    radius : (K,) ndarray, [m]
    segments : (K, 2) int ndarray
        ``[start, stop)`` beams of each post's segment (as from :func:`segment_scan`).
    """
    r = np.asarray(ranges, dtype=float)
    B = r.size
    points = scan_points(angles, r)
    segments = segment_scan(r, config, circular=is_full_turn(angles))
    found = []
    for start, stop in segments:
        p = points[np.arange(start, stop) % B]
        centre, radius, cov, rss = np.full(2, np.nan), np.nan, np.full((2, 2), np.nan), np.nan
        # No circle for what the first rules reject anyway (a circle needs 3 points; walls are long).
        if len(p) >= max(config.min_points, 3) and np.hypot(*(p[-1] - p[0])) <= config.max_diameter:
            centre, radius, cov, rss = fit_segment(p, config, sigma)
        if classify_segment(p, centre, radius, rss, config, sigma) == "":
            z, Q = circle_measurement(centre, cov)
            found.append((z, Q, radius, (start, stop)))
    if not found:
        return np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros((0, 2), dtype=np.int64)
    z, Q, radius, seg = zip(*found)
    return np.array(z), np.array(Q), np.array(radius, dtype=float), np.array(seg, dtype=np.int64)


def detections_log(log: Log, detector: Callable, config: DetectorConfig = DetectorConfig()) -> Log:
    """A log whose observations are the posts that ``detector`` finds in ``log``'s lidar scans.

    ``detector(angles, ranges, config, sigma=...)`` returns ``z, Q, radius,
    segments`` for one scan (as :func:`detect`). The new log keeps the run
    (odometry, truth, true landmarks, scans); its observations have unknown
    ids (``-1``), their covariances, radii and segments in ``obs_extra`` (the
    keys of :func:`solutions.detection.detect_log`, so that
    :func:`sim.metrics.log_detection_metrics` scores them), and its ``Q`` is
    the element-wise median of the detections' covariances.
    """
    scans = log.scans
    if scans is None:
        raise ValueError("the log has no lidar scans")
    steps, zs, Qs, radii, segs = [], [], [], [], []
    for step, row in zip(scans.step, scans.ranges):
        z, Q, radius, seg = detector(scans.angles, row, config, sigma=float(scans.sigma))
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        steps.append(np.full(len(z), step, dtype=np.int64))
        zs.append(z)
        Qs.append(np.asarray(Q, dtype=float).reshape(-1, 2, 2))
        radii.append(np.asarray(radius, dtype=float).reshape(-1))
        segs.append(np.asarray(seg, dtype=np.int64).reshape(-1, 2))
    z, Q, seg = np.concatenate(zs), np.concatenate(Qs), np.concatenate(segs)
    Q_rep = np.median(Q, axis=0) if len(Q) else np.diag([scans.sigma**2, (2 * np.pi / scans.angles.size) ** 2])
    if not np.all(np.linalg.eigvalsh(Q_rep) > 0):
        Q_rep = np.diag(np.diag(Q_rep))
    extra = {"q_rr": Q[:, 0, 0], "q_rb": Q[:, 0, 1], "q_bb": Q[:, 1, 1], "radius": np.concatenate(radii),
             "beam_start": seg[:, 0].astype(float), "beam_stop": seg[:, 1].astype(float)}
    return make_log(
        source=log.source, t=log.t, u=log.u, initial_pose=log.initial_pose,
        obs_step=np.concatenate(steps), obs_z=z, obs_id=np.full(len(z), UNKNOWN_ID, dtype=np.int64),
        alpha=log.alpha, Q=Q_rep, truth=log.truth, landmark_id=log.landmark_id, landmark_xy=log.landmark_xy,
        max_range=min(float(config.max_range), float(scans.max_range)),
        fov=2 * np.pi if is_full_turn(scans.angles) else float(np.ptp(scans.angles)),
        scans=scans, world=log.world, meta={**log.meta, "observations": "posts detected in the lidar scans"},
        obs_extra=extra,
    )
