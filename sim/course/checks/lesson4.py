"""Public self-checks of lesson 4 (landmark detection), in the style of :mod:`sim.course.checks`.

A student calls, right after implementing a function::

    from sim.course.checks import lesson4 as checks4
    checks.run(checks4.check_find_breaks, find_breaks, config=DetectorConfig())

Each check tests a few hand-made scans and arcs and says what is wrong, never
how to copy an answer. The scans come from :func:`cast_scan`, a small exact
ray caster (circles and line segments seen from the origin), also used by the
lesson's pictures and the instructor's hidden checks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.course.checks.base import _array, _fail, _tuple, call

__all__ = [
    "ANGLES",
    "SIGMA",
    "cast_scan",
    "box_sides",
    "wall_segment",
    "arc_points",
    "check_find_breaks",
    "check_fit_circle_kasa",
    "check_classify_segment",
    "check_circle_measurement",
    "check_detect",
]

#: The lidar world's beams: 360 beams, one degree apart, a full turn starting behind the robot.
ANGLES = -np.pi + 2.0 * np.pi * np.arange(360) / 360
#: The lidar world's range noise [m].
SIGMA = 0.02


def cast_scan(
    circles: Sequence[Sequence[float]] = (),
    segments: Sequence[Sequence[float]] = (),
    angles: NDArray[np.float64] = ANGLES,
    max_range: float = 20.0,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Exact ranges of a scan from the origin, and what each beam hit.

    Parameters
    ----------
    circles : sequence of (cx, cy, R), [m]
    segments : sequence of (x0, y0, x1, y1), [m]
    angles : (B,) ndarray, [rad]
    max_range : float, [m]

    Returns
    -------
    ranges : (B,) ndarray, [m]
        ``inf`` where nothing is hit within ``max_range``.
    hit : (B,) int ndarray
        Index of the circle hit, ``-2`` a segment, ``-3`` nothing.
    """
    u = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    best = np.full(angles.shape, np.inf)
    label = np.full(angles.shape, -3)
    for i, (cx, cy, R) in enumerate(circles):
        b = u @ np.array([cx, cy])
        disc = b**2 - (cx**2 + cy**2 - R**2)
        t = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        t = np.where(t > 0, t, np.inf)
        closer = t < best
        best[closer], label[closer] = t[closer], i
    for x0, y0, x1, y1 in segments:
        dx, dy = x1 - x0, y1 - y0
        den = -u[:, 0] * dy + u[:, 1] * dx
        safe = np.where(np.abs(den) > 1e-12, den, 1.0)
        t = (-x0 * dy + y0 * dx) / safe
        s = (u[:, 0] * y0 - u[:, 1] * x0) / safe
        t = np.where((np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1), t, np.inf)
        closer = t < best
        best[closer], label[closer] = t[closer], -2
    best[best > max_range] = np.inf
    label[~np.isfinite(best)] = -3
    return best, label


def box_sides(cx: float, cy: float, sx: float, sy: float, yaw: float) -> list[tuple[float, float, float, float]]:
    """The four sides of a box (centre, size, yaw [rad]) as segments for :func:`cast_scan`."""
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2.0 @ np.array([[c, s], [-s, c]]) + [cx, cy]
    return [tuple(corners[i]) + tuple(corners[(i + 1) % 4]) for i in range(4)]


def wall_segment(distance: float, normal_angle: float, half_length: float = 10.0) -> tuple[float, float, float, float]:
    """A straight wall at ``distance`` [m] from the origin, facing it, its normal at ``normal_angle`` [rad]."""
    c, s = np.cos(normal_angle), np.sin(normal_angle)
    return (distance * c - half_length * s, distance * s + half_length * c,
            distance * c + half_length * s, distance * s - half_length * c)


def arc_points(centre: Sequence[float], radius: float, half_span: float, n: int) -> NDArray[np.float64]:
    """``n`` points of the arc of a circle that faces the origin, ``half_span`` [rad] to each side."""
    c = np.asarray(centre, dtype=float)
    mid = np.arctan2(-c[1], -c[0])
    t = np.linspace(mid - half_span, mid + half_span, n)
    return c + radius * np.stack([np.cos(t), np.sin(t)], axis=-1)


def _points(ranges: NDArray, angles: NDArray = ANGLES) -> NDArray[np.float64]:
    return np.stack([ranges * np.cos(angles), ranges * np.sin(angles)], axis=-1)


def _breaks(f: Callable, ranges, config, circular: bool) -> NDArray[np.bool_]:
    r = np.array(ranges, dtype=float)
    out = np.asarray(call(f, r, config, circular=circular, name="find_breaks",
                          pure="find_breaks changed the ranges it was given"))
    if out.shape != r.shape or out.dtype != bool:
        _fail(f"find_breaks should return a bool array of shape {r.shape}, got {out.shape} {out.dtype}")
    return out


def breaks_at_jumps(find_breaks: Callable, config: Any) -> None:
    """Jumps between beams with returns: the threshold ``jump_abs + jump_rel * min(r_i, r_i+1)``, growing with range."""
    thr = lambda r: config.jump_abs + config.jump_rel * r  # noqa: E731
    step = 0.5 * (thr(2.0) + thr(9.0))  # a break at 2 m, none at 9 m
    small = 0.5 * config.jump_abs  # no break anywhere
    near = thr(5.0) + 0.25 * config.jump_rel  # a break between 5 m and 5 m + near, by the smaller range only
    r = np.array([2.0, 2.0 + step, 9.0, 9.0 + step, 9.0 + step + small, 3.0, 3.0, 3.0, 5.0 + near, 5.0, 5.0 + near, 3.0])
    for circular in (True, False):
        out = _breaks(find_breaks, r, config, circular)
        if not out[4] or out[3]:
            _fail("find_breaks: element i is the break between beam i and beam i + 1: here between beams 4 and 5, "
                  "from 9.6 m down to 3 m (compare each beam with the next one, i with i + 1)")
        if not (out[0] and out[1]):
            _fail("find_breaks: a step larger than jump_abs + jump_rel * min(r_i, r_i+1) between beams i and i + 1 is "
                  "a break (2 m to 2 m + step here)")
        if out[2]:
            _fail("find_breaks: the threshold grows with range: a step that breaks the scan at 2 m is no break at 9 m "
                  "(the threshold is jump_abs + jump_rel * min(r_i, r_i+1))")
        if out[3] or out[5] or out[6]:
            _fail("find_breaks: neighbouring beams whose ranges differ by less than the threshold are no break "
                  "(a break is a step larger than the threshold, up or down)")
        if not (out[8] and out[9]):
            _fail("find_breaks: the threshold takes the smaller of the two ranges, min(r_i, r_i+1), whichever beam "
                  "is nearer: a step just above the threshold at 5 m between 5 m and a bit more is a break, "
                  "up and down")


def breaks_at_missing_returns(find_breaks: Callable, config: Any) -> None:
    """A beam without a return (``inf`` or ``nan``) breaks the scan on both of its sides."""
    for missing in (np.inf, np.nan):
        r = np.array([3.0, 3.0, missing, 3.0, 3.0, 3.0])
        for circular in (True, False):
            out = _breaks(find_breaks, r, config, circular)
            if not (out[1] and out[2]) or out[0] or out[3]:
                _fail(f"find_breaks: a beam without a return ({missing}) breaks the scan on both of its sides, "
                      "and only there (beams 1 | 2 | 3 here)")


def breaks_at_the_seam(find_breaks: Callable, config: Any) -> None:
    """The last element: the seam of a full turn (beam ``B - 1`` and beam 0), always a break otherwise."""
    ring = np.full(6, 4.0)
    if _breaks(find_breaks, ring, config, True)[-1]:
        _fail("find_breaks: on a full turn the last beam neighbours the first one: equal ranges across the seam are "
              "no break (the last element compares beam B - 1 with beam 0)")
    if not _breaks(find_breaks, ring, config, False)[-1]:
        _fail("find_breaks: a scan that is not a full turn always ends with a break (its last element is True)")
    r = np.array([4.0, 4.0, 4.0, 4.0, 4.0, 2.0])
    if not _breaks(find_breaks, r, config, True)[-1]:
        _fail("find_breaks: on a full turn the last element is the break between the last and the first beam "
              "(2 m and 4 m here: a jump)")


def check_find_breaks(find_breaks: Callable, config: Any) -> None:
    """Jumps, the threshold growing with range, missing returns and the seam."""
    breaks_at_jumps(find_breaks, config)
    breaks_at_missing_returns(find_breaks, config)
    breaks_at_the_seam(find_breaks, config)


# ------------------------------------------------------------------ circle fits
def _fit(f: Callable, points) -> tuple[NDArray, NDArray]:
    out = _tuple(call(f, np.array(points, dtype=float), name="fit_circle_kasa",
                      pure="fit_circle_kasa changed the points it was given"), 2, "fit_circle_kasa")
    lead = np.shape(points)[:-2]
    return _array(out[0], "fit_circle_kasa's centre", lead + (2,)), _array(out[1], "fit_circle_kasa's radius", lead)


def check_fit_circle_kasa(fit_circle_kasa: Callable) -> None:
    """Exact on noise-free arcs (long and short), a stack of arcs at once, inputs unchanged."""
    for centre, R, span in (((3.0, 1.0), 0.5, 1.2), ((-4.0, 6.0), 0.2, 0.5), ((0.0, -2.0), 1.5, 3.0)):
        p = arc_points(centre, R, span, 9)
        c, r = _fit(fit_circle_kasa, p)
        if np.allclose(c, p.mean(axis=0), atol=1e-3):
            _fail("fit_circle_kasa returned the points' centroid: the centre of a circle through an arc lies "
                  "behind the arc")
        if not (np.allclose(c, centre, atol=1e-6) and np.isclose(r, R, atol=1e-6)):
            _fail(f"fit_circle_kasa: points exactly on the circle with centre {centre} and radius {R} should "
                  f"give exactly that circle, got centre {np.round(c, 4).tolist()} and radius {float(r):.4f}")
    stack = np.stack([arc_points((5.0, 0.0), 0.3, 1.0, 7), arc_points((2.0, -3.0), 0.1, 0.8, 7)])
    c, r = _fit(fit_circle_kasa, stack)
    if not (np.allclose(c, [[5.0, 0.0], [2.0, -3.0]], atol=1e-6) and np.allclose(r, [0.3, 0.1], atol=1e-6)):
        _fail("fit_circle_kasa: a stack of arcs (2, n, 2) should give one circle per arc (use axis=-2 for the "
              "points, and operations that broadcast over leading axes)")


# ------------------------------------------------------------------ rejection rules
def _verdict(classify_segment: Callable, config: Any, fit: Callable, p, circle=None) -> str:
    if circle is None:
        f = call(fit, p, name="fit_segment")
        circle = (np.asarray(f.centre, dtype=float).reshape(2), float(f.radius), float(f.rss))
    v = call(classify_segment, p, *circle, config, SIGMA, name="classify_segment")
    if not isinstance(v, str):
        _fail(f"classify_segment should return a str for one segment ('' or the name of a rule), got "
              f"{type(v).__name__} (np.select gives an array: str(...) of it)")
    return v


def posts_are_accepted(classify_segment: Callable, config: Any, fit: Callable) -> None:
    """Posts of radius 0.1 to 0.3 m, near and far, return ``""``."""
    rng = np.random.default_rng(40)
    for centre, R, span, n, noise in (((4.0, 0.5), 0.2, 1.2, 12, 0.0), ((2.0, -1.5), 0.3, 1.3, 20, 0.0),
                                      ((6.0, 2.0), 0.1, 0.9, 4, 0.0), ((2.0, 1.0), 0.3, 1.3, 24, SIGMA)):
        p = arc_points(centre, R, span, n)
        p = p * (1.0 + noise * rng.standard_normal(n) / np.hypot(p[:, 0], p[:, 1]))[:, None]  # range noise
        v = _verdict(classify_segment, config, fit, p)
        if v != "":
            what = f"with {n} points" + (f" and {100 * noise:g} cm of range noise" if noise else " (no noise)")
            _fail(f"classify_segment rejected a post of radius {R} m at {np.hypot(*centre):.1f} m {what} "
                  f"({v!r}); a post returns '' (check that rule's condition and threshold)")


def walls_are_straight(classify_segment: Callable, config: Any, fit: Callable) -> None:
    """A straight piece of wall, and a segment without a circle, are ``"straight"``."""
    for d, n in ((3.0, 6), (6.0, 4)):
        line = np.stack([np.full(n, d), np.linspace(-0.05 * n, 0.05 * n, n)], axis=-1)
        v = _verdict(classify_segment, config, fit, line)
        if v != "straight":
            _fail(f"classify_segment: a straight piece of wall {0.1 * n:.1f} m long at {d:g} m should be 'straight' "
                  f"(a line fits it about as well as the circle), got {v!r}")
    post = arc_points((4.0, 0.5), 0.2, 1.2, 12)
    if _verdict(classify_segment, config, fit, post, (np.full(2, np.nan), np.nan, np.nan)) != "straight":
        _fail("classify_segment: a segment without a circle (nan) is no post: 'straight', the first rule")


def corners_are_rejected(classify_segment: Callable, config: Any, fit: Callable) -> None:
    """The corner of a box (two straight pieces at a right angle) is no post."""
    corner = np.concatenate([np.stack([np.linspace(4.3, 4.0, 7), np.linspace(-0.3, 0.0, 7)], -1),
                             np.stack([np.linspace(4.0, 4.3, 7)[1:], np.linspace(0.0, 0.3, 7)[1:]], -1)])
    v = _verdict(classify_segment, config, fit, corner)
    if v != "corner":
        _fail(f"classify_segment: the corner of a box (two straight pieces at a right angle, seen from outside) "
              f"should be 'corner' (two lines fit it much better than the circle), got {v!r}")


def check_classify_segment(classify_segment: Callable, config: Any, fit: Callable) -> None:
    """A post, a wall, a box corner and a segment without a circle; the circles from ``fit(points)`` (a ``CircleFit``)."""
    posts_are_accepted(classify_segment, config, fit)
    walls_are_straight(classify_segment, config, fit)
    corners_are_rejected(classify_segment, config, fit)


def _measurement(f: Callable, c, cov):
    out = _tuple(call(f, np.array(c, dtype=float), np.array(cov, dtype=float), name="circle_measurement",
                      pure="circle_measurement changed the centres or covariances it was given"), 2, "circle_measurement")
    lead = np.shape(c)[:-1]
    return _array(out[0], "circle_measurement's z", lead + (2,)), _array(out[1], "circle_measurement's Q", lead + (2, 2))


_CENTRES = np.array([[3.0, 4.0], [-3.0, 4.0], [-3.0, -4.0], [0.5, -2.0]])


def measurement_values(circle_measurement: Callable) -> None:
    """Range and bearing of centres in all four quadrants."""
    c = _CENTRES
    z, _ = _measurement(circle_measurement, c, np.tile(np.diag([0.01**2, 0.02**2]), (4, 1, 1)))
    if not np.allclose(z[:, 0], np.hypot(c[:, 0], c[:, 1])):
        _fail("circle_measurement: the range of a centre (x, y) is its distance from the sensor")
    if not np.allclose(np.angle(np.exp(1j * (z[:, 1] - np.arctan2(c[:, 1], c[:, 0])))), 0.0, atol=1e-9):
        _fail("circle_measurement: the bearing of a centre (x, y) is the angle of the direction to it, measured "
              "from the x axis (straight ahead), counter-clockwise, in all four quadrants")
    if not np.all((z[:, 1] >= -np.pi) & (z[:, 1] < np.pi)):
        _fail("circle_measurement: bearings should be wrapped to [-pi, pi)")


def measurement_covariance(circle_measurement: Callable) -> None:
    """The centre's covariance propagated to range and bearing: ``G cov G^T``."""
    c = _CENTRES
    r = np.hypot(c[:, 0], c[:, 1])
    _, Qi = _measurement(circle_measurement, c, np.tile(np.eye(2) * 0.01**2, (4, 1, 1)))
    if not (np.allclose(Qi[:, 0, 0], 0.01**2) and np.allclose(Qi[:, 1, 1], 0.01**2 / r**2)):
        _fail("circle_measurement: with a round centre covariance s^2 I the range variance is s^2 and the bearing "
              "variance s^2 / r^2 (propagate with the Jacobian G of (r, b) with respect to (x, y): G cov G^T)")
    A = np.array([[[0.02, 0.0], [0.015, 0.01]]])
    cov = np.tile(A @ np.swapaxes(A, -1, -2), (4, 1, 1))
    _, Q = _measurement(circle_measurement, c, cov)
    if not (np.allclose(Q, np.swapaxes(Q, -1, -2)) and np.all(np.linalg.eigvalsh(0.5 * (Q + np.swapaxes(Q, -1, -2))) > 0)):
        _fail("circle_measurement: Q should be symmetric positive definite")
    h = lambda p: np.stack([np.hypot(p[:, 0], p[:, 1]), np.arctan2(p[:, 1], p[:, 0])], axis=-1)  # noqa: E731
    eps = 1e-6
    G = np.stack([(h(c + eps * e) - h(c - eps * e)) / (2 * eps) for e in np.eye(2)], axis=-1)  # finite differences
    if not np.allclose(Q, G @ cov @ np.swapaxes(G, -1, -2), rtol=1e-5, atol=1e-12):
        _fail("circle_measurement: Q is not G cov G^T for a centre covariance with correlations (checked with a "
              "numerical Jacobian G of (r, b) with respect to (x, y)): check the signs and the order of G's entries, "
              "and G cov G^T (not G^T cov G)")


def check_circle_measurement(circle_measurement: Callable) -> None:
    """Range and bearing of centres in all four quadrants, and the covariance propagated to them."""
    measurement_values(circle_measurement)
    measurement_covariance(circle_measurement)


# ------------------------------------------------------------------ the detector
def _detect(f: Callable, ranges, config):
    out = _tuple(call(f, ANGLES, np.array(ranges, dtype=float), config, sigma=SIGMA, name="detect"), 4, "detect")
    z = np.asarray(out[0], dtype=float).reshape(-1, 2) if np.size(out[0]) else np.zeros((0, 2))
    K = len(z)
    Q = _array(np.asarray(out[1], dtype=float).reshape(-1, 2, 2) if K else np.zeros((0, 2, 2)), "detect's Q", (K, 2, 2))
    radius = _array(np.asarray(out[2], dtype=float).reshape(-1), "detect's radius", (K,))
    seg = np.asarray(out[3]).reshape(-1, 2) if K else np.zeros((0, 2), np.int64)
    if seg.shape != (K, 2):
        _fail(f"detect's segments should have shape ({K}, 2), got {seg.shape}")
    return z, Q, radius, seg


def check_detect(detect: Callable, config: Any) -> None:
    """Three posts in front of a wall and a box, without noise: found where they are, nothing else."""
    posts = [(3.0, 1.0, 0.2), (-2.0, 4.0, 0.3), (2.0, -2.0, 0.1)]
    walls = [wall_segment(9.0, 0.3), wall_segment(8.0, 0.3 + np.pi)] + box_sides(-3.0, -3.0, 1.0, 1.0, 0.4)
    r, _ = cast_scan(posts, walls)
    z, Q, radius, seg = _detect(detect, r, config)
    xy = _points(z[:, 0], z[:, 1]) if len(z) else np.zeros((0, 2))
    for cx, cy, R in posts:
        if not np.any(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) < 0.02):
            _fail(f"detect did not find the post at ({cx}, {cy}) (radius {R}) in a noise-free scan")
    if len(z) != len(posts):
        _fail(f"detect found {len(z)} posts in a scan with 3 posts, two walls and a box")
    k = int(np.argmin(np.hypot(xy[:, 0] - 3.0, xy[:, 1] - 1.0)))
    if abs(radius[k] - 0.2) > 0.01:
        _fail("detect: the radius of each detection is its fitted circle's radius")
