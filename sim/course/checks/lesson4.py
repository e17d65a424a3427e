"""Public self-checks of lesson 4 (landmark detection), in the style of :mod:`sim.course.checks`.

A student calls, right after implementing a function::

    from sim.course.checks import lesson4 as checks4
    checks.run(checks4.check_segment_scan, segment_scan, config=DetectorConfig())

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
    "check_segment_scan",
    "check_fit_circle_kasa",
    "check_refine_circle",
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


def _segments(f: Callable, ranges, config, circular: bool) -> NDArray[np.int64]:
    out = call(f, np.array(ranges, dtype=float), config, circular=circular, name="segment_scan")
    seg = np.asarray(out)
    if seg.ndim != 2 or seg.shape[1] != 2 or (seg.size and seg.dtype.kind not in "iu"):
        _fail(f"segment_scan should return an integer array of shape (K, 2), got shape {seg.shape} and dtype {seg.dtype}")
    return seg.astype(np.int64)


# ------------------------------------------------------------------ segmentation
def check_find_breaks(find_breaks: Callable, config: Any) -> None:
    """Jumps, the threshold growing with range, missing returns and the seam."""
    thr = lambda r: config.jump_abs + config.jump_rel * r  # noqa: E731
    step = 0.5 * (thr(2.0) + thr(9.0))  # a break at 2 m, none at 9 m
    r = np.array([2.0, 2.0 + step, 9.0, 9.0 + step, np.inf, 3.0, 3.0, 3.0])
    for circular in (True, False):
        out = np.asarray(call(find_breaks, r, config, circular=circular, name="find_breaks",
                              pure="find_breaks changed the ranges it was given"))
        if out.shape != r.shape or out.dtype != bool:
            _fail(f"find_breaks should return a bool array of shape {r.shape}, got {out.shape} {out.dtype}")
        if not (out[0] and out[1]):
            _fail("find_breaks: a step larger than jump_abs + jump_rel * range between two beams is a break")
        if out[2]:
            _fail("find_breaks: the threshold grows with range: a step that breaks the scan at 2 m is no break at 9 m")
        if out[5] or out[6]:
            _fail("find_breaks: neighbouring beams with equal ranges are no break")
        if not (out[3] and out[4]):
            _fail("find_breaks: a beam without a return (inf) breaks the scan on both of its sides")
        if not out[7]:
            _fail("find_breaks: the last element is the break between the last and the first beam (3 m and 2 m here)")
    ring = np.full(6, 4.0)
    if call(find_breaks, ring, config, circular=True)[-1] or not call(find_breaks, ring, config, circular=False)[-1]:
        _fail("find_breaks: on a full turn the last beam neighbours the first one (compare them); a scan that is not "
              "a full turn always ends with a break")


def check_segment_scan(segment_scan: Callable, config: Any) -> None:
    """Segments of a hand-made ring, across the seam, and around missing returns."""
    r = np.full(360, 5.0)
    r[100:110] = 2.0  # a post in front of a circular wall
    r[200] = np.inf
    seg = _segments(segment_scan, r, config, circular=True)
    got = {tuple(s) for s in seg}
    if (100, 110) not in got:
        _fail("segment_scan: ten neighbouring beams at 2 m in front of beams at 5 m should be one segment [100, 110)")
    if any(s[0] <= 200 < s[1] for s in seg):
        _fail("segment_scan: a beam without a return (inf) belongs to no segment")
    if len(seg) != 3 or (201, 460) not in got:
        _fail("segment_scan: on a full turn the segment from beam 201 runs across the seam to beam 99 ([201, 460)); "
              f"got {sorted(got)}")
    if not np.all(np.diff(seg[:, 0]) > 0) or not np.all((seg[:, 0] >= 0) & (seg[:, 0] < 360)):
        _fail("segment_scan: the segments should be sorted by start, with 0 <= start < B")
    seg = _segments(segment_scan, r, config, circular=False)
    if {tuple(s) for s in seg} != {(0, 100), (100, 110), (110, 200), (201, 360)}:
        _fail("segment_scan: a scan that is not a full turn has no seam: its first and last segments end there")
    ring = _segments(segment_scan, np.full(360, 4.0), config, circular=True)
    if [tuple(s) for s in ring] != [(0, 360)]:
        _fail("segment_scan: a full turn without any break is one segment [0, B)")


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


def _refine(f: Callable, p, c0, R0, sigma, prior, iterations=5):
    out = _tuple(call(f, np.array(p, dtype=float), np.array(c0, dtype=float), float(R0), sigma=sigma,
                      radius_prior=prior, iterations=iterations, name="refine_circle"), 4, "refine_circle")
    c = _array(out[0], "refine_circle's centre", (2,))
    R = float(_array(out[1], "refine_circle's radius", ()))
    A = _array(out[2], "refine_circle's A", (3, 3))
    rss = float(_array(out[3], "refine_circle's rss", ()))
    return c, R, A, rss


def check_refine_circle(refine_circle: Callable) -> None:
    """Converges onto an exact circle from a poor start, lowers the geometric cost, the information A."""
    p = arc_points((4.0, 1.0), 0.25, 1.0, 8)
    c, R, A, rss = _refine(refine_circle, p, (4.1, 1.05), 0.2, SIGMA, None)
    if not (np.allclose(c, (4.0, 1.0), atol=1e-6) and abs(R - 0.25) < 1e-6):
        _fail("refine_circle: from a start 10 cm off, points exactly on a circle should converge onto it "
              f"(centre (4, 1), radius 0.25), got centre {np.round(c, 4).tolist()}, radius {R:.4f}")
    if not rss < 1e-12:
        _fail("refine_circle: rss is the sum of squared distances |p - c| - R, which is 0 on the exact circle")
    v = p - np.array([4.0, 1.0])
    J = np.concatenate([-v / np.hypot(v[:, 0], v[:, 1])[:, None], -np.ones((len(p), 1))], axis=1)
    if not np.allclose(A, J.T @ J / SIGMA**2, rtol=1e-4):
        _fail("refine_circle: A at the solution should be J^T J / sigma^2 (plus the prior's information on the "
              "radius), with the Jacobian rows J_i = [-(p_i - c) / |p_i - c|, -1]")
    A2 = _refine(refine_circle, p, (4.1, 1.05), 0.2, 2 * SIGMA, None)[2]
    if not np.allclose(A2, A / 4, rtol=1e-3):
        _fail("refine_circle: A = J^T J / sigma^2 should shrink with sigma^2")
    rng = np.random.default_rng(4)
    q = p + rng.normal(0, SIGMA, p.shape)
    c0, R0 = np.array([3.95, 1.1]), 0.3
    before = float(np.sum((np.hypot(*(q - c0).T) - R0) ** 2))
    after = _refine(refine_circle, q, c0, R0, SIGMA, None)[3]
    if not after < before:
        _fail("refine_circle: the geometric cost (rss) should be lower after the refinement than at the start")


# ------------------------------------------------------------------ rejection rules
def check_classify_segment(classify_segment: Callable, config: Any, fit: Callable) -> None:
    """A post, a wall, a box corner and a segment without a circle; the circles from ``fit(points)`` (a ``CircleFit``)."""

    def verdict(p, circle=None):
        if circle is None:
            f = call(fit, p, name="fit_segment (with your refine_circle)")
            circle = (np.asarray(f.centre, dtype=float).reshape(2), float(f.radius), float(f.rss))
        v = call(classify_segment, p, *circle, config, SIGMA, name="classify_segment")
        if not isinstance(v, str):
            _fail(f"classify_segment should return a str for one segment ('' or the name of a rule), got {type(v).__name__}")
        return v

    post = arc_points((4.0, 0.5), 0.2, 1.2, 12)
    if verdict(post) != "":
        _fail(f"classify_segment rejected a post of radius 0.2 m at 4 m ({verdict(post)!r}); a post returns ''")
    line = np.stack([np.full(6, 3.0), np.linspace(-0.3, 0.3, 6)], axis=-1)
    if verdict(line) != "straight":
        _fail(f"classify_segment: a straight piece of wall 0.6 m long should be 'straight', got {verdict(line)!r}")
    if verdict(post, (np.full(2, np.nan), np.nan, np.nan)) != "straight":
        _fail("classify_segment: a segment without a circle (nan) is no post: 'straight', the first rule")
    corner = np.concatenate([np.stack([np.linspace(4.3, 4.0, 7), np.linspace(-0.3, 0.0, 7)], -1),
                             np.stack([np.linspace(4.0, 4.3, 7)[1:], np.linspace(0.0, 0.3, 7)[1:]], -1)])
    if verdict(corner) not in ("corner", "poor_fit", "in_front"):
        _fail(f"classify_segment: the corner of a box (two straight pieces at a right angle) is no post, got "
              f"{verdict(corner)!r}")


def check_circle_measurement(circle_measurement: Callable) -> None:
    """Range and bearing of centres in all four quadrants, and the covariance propagated to them."""
    c = np.array([[3.0, 4.0], [-3.0, 4.0], [-3.0, -4.0], [0.5, -2.0]])
    cov = np.tile(np.diag([0.01**2, 0.02**2]), (4, 1, 1))
    out = _tuple(call(circle_measurement, c.copy(), cov.copy(), name="circle_measurement"), 2, "circle_measurement")
    z = _array(out[0], "circle_measurement's z", (4, 2))
    Q = _array(out[1], "circle_measurement's Q", (4, 2, 2))
    want = np.stack([np.hypot(c[:, 0], c[:, 1]), np.arctan2(c[:, 1], c[:, 0])], axis=-1)
    if not np.allclose(z[:, 0], want[:, 0]):
        _fail("circle_measurement: the range of a centre (x, y) is its distance from the sensor")
    if not np.allclose(np.angle(np.exp(1j * (z[:, 1] - want[:, 1]))), 0.0, atol=1e-9):
        _fail("circle_measurement: the bearing of a centre (x, y) is the angle of the direction to it, measured "
              "from the x axis (straight ahead), counter-clockwise, in all four quadrants")
    if not np.all((z[:, 1] >= -np.pi) & (z[:, 1] < np.pi)):
        _fail("circle_measurement: bearings should be wrapped to [-pi, pi)")
    if not (np.allclose(Q, np.swapaxes(Q, -1, -2)) and np.all(np.linalg.eigvalsh(Q) > 0)):
        _fail("circle_measurement: Q should be symmetric positive definite")
    iso = np.tile(np.eye(2) * 0.01**2, (4, 1, 1))
    Qi = np.asarray(call(circle_measurement, c, iso)[1])
    r = want[:, 0]
    if not (np.allclose(Qi[:, 0, 0], 0.01**2) and np.allclose(Qi[:, 1, 1], 0.01**2 / r**2)):
        _fail("circle_measurement: with a round centre covariance s^2 I the range variance is s^2 and the bearing "
              "variance s^2 / r^2 (propagate with the Jacobian G of (r, b) with respect to (x, y): G cov G^T)")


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
