"""Finding cylindrical landmarks (posts, trees) in 2D lidar scans (lesson 4, reference).

The detector is a chain of small pure functions, each of which a student can
write and test on its own:

1. :func:`scan_points`: beams to points in the robot frame.
2. :func:`find_breaks` and :func:`segment_scan`: cut the scan into segments of
   neighbouring beams at range jumps (a threshold that grows with range) and at
   missing returns. A full 360 degree scan is a ring: a segment may run across
   the seam between the last and the first beam.
3. :func:`gather_segments`: the segments' points as one padded batch
   ``(K, L, 2)`` with a mask ``(K, L)``, so that every later step is
   vectorised over all segments. The fitting functions broadcast over leading
   axes, so they work on one arc ``(n, 2)`` just as well.
4. Shape tests and fits: :func:`fit_line` (total least squares: is the segment
   straight?), :func:`fit_corner` (two lines meeting at the point farthest
   from the chord: is it a box corner?), :func:`fit_circle_algebraic`
   (Taubin's algebraic fit) refined by :func:`refine_circle` (Gauss-Newton on
   the geometric distances, with an optional prior on, or a known value of,
   the radius); :func:`fit_circle` chains the two into a :class:`CircleFit`.
5. :func:`circle_measurement`: the centre as a range-bearing measurement with
   its ``2 x 2`` covariance, propagated from the fit with the Jacobian.
6. :func:`detect`: all of the above plus the rejection rules of
   :class:`DetectorConfig`. :func:`detect_scans` does the same for a stack of
   scans in one vectorised pass (what :func:`detect_log` uses), and
   :func:`explain_segments` tells for every segment which rule rejected it.
   :func:`detect_log` turns a :class:`~sim.log.Log` with scans into a log
   whose observations are the detections, ready for FastSLAM with unknown
   data association.

Noise model. The lidar measures ranges with independent Gaussian noise of
standard deviation ``sigma`` along each beam. The circle is fitted to the
points' geometric distances, all weighted alike; a range error ``e`` moves a
point's distance to the circle by ``e cos(alpha)`` (``alpha`` the angle
between the beam and the circle's normal), which the covariance accounts for
(see :func:`fit_circle`).

Why a radius prior. A post far away is hit by three or four beams; with 2 cm
of noise their curvature, and hence the radius, is barely determined, and a
free three-parameter fit then throws the centre far along the beam. A weak
Gaussian prior on the radius (by default 0.2 +- 0.1 m; the lidar world's posts
are 0.1, 0.2 and 0.3 m) keeps those fits sane and enters their covariance;
with many points the data outweigh it. It also makes a straight segment fit a
circle worse than a line, which is the straightness test.

No function here draws anything; see :func:`sim.plotting.plot_scan`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincc

from sim.geometry import wrap_angle
from sim.log import UNKNOWN_ID, Log, make_log

__all__ = [
    "DetectorConfig",
    "CircleFit",
    "Detections",
    "SegmentReport",
    "REJECTIONS",
    "scan_points",
    "is_full_turn",
    "find_breaks",
    "segment_scan",
    "segment_scans",
    "gather_segments",
    "fit_line",
    "fit_corner",
    "fit_circle_algebraic",
    "refine_circle",
    "fit_circle",
    "circle_measurement",
    "detect",
    "detect_scans",
    "explain_segments",
    "detect_log",
    "detection_covariances",
]


# ------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of the post detector; the defaults suit the ``lidar`` scenario.

    That world has posts of radius 0.1, 0.2 and 0.3 m at least 0.6 m from any
    wall or box and 2 m from each other, seen by a 360-beam lidar (1 degree
    between beams) with 2 cm range noise. Chi-square thresholds are in units
    of the range noise variance ``sigma^2``.

    Attributes
    ----------
    jump_abs : float, [m]
        Constant part of the range jump that separates neighbouring beams.
    jump_rel : float, [-]
        Part of the jump threshold proportional to the range: neighbouring
        beams with ranges ``r1, r2`` belong to different segments if
        ``|r1 - r2| > jump_abs + jump_rel * min(r1, r2)``. It grows with range
        because the gap between beams does (1 degree is 1.7 cm per metre), so a
        curved surface makes larger steps far away. In the lidar world
        neighbouring beams on one post differ by at most 0.36 m, a post and the
        structure behind it by at least 0.8 m.
    min_points : int
        Fewest beams in a segment (at least 3: a circle has 3 parameters).
    max_diameter : float, [m]
        Largest distance between a segment's end points; longer segments
        (walls, box faces) are rejected before any fit.
    min_radius, max_radius : float, [m]
        Accepted radii of the fitted circle (the lidar world's largest post
        is 0.3 m; 0.4 leaves room for the noise of short arcs).
    max_range : float, [m]
        Largest range of a detected centre.
    radius_prior : (float, float) or None, [m]
        Mean and standard deviation of a Gaussian prior on the radius (see
        the module docstring); a standard deviation of 0 fixes the radius
        (known-radius fit of the centre only); ``None`` fits the radius freely.
    straight_chi2 : float
        A segment is straight (a wall or box face) unless the circle fits it
        at least this much better than a line: ``(S_line - S_circle) /
        sigma^2 >= straight_chi2``, with ``S`` the residual sums of squares.
        With the radius prior a straight piece fits a circle *worse* than a
        line, so 0 ("no worse than a line") already rejects it. The default
        -1 also accepts circles up to one noise variance worse than the line:
        on three or four beams a small post's curvature is within the noise.
        (Lidar world, seed 0, 125 s, posts within 8 m: recall 0.955 with 0,
        0.988 with -1, at a precision of 0.984 and 0.980.) Larger values
        reject more walls and more small, far posts.
    corner_chi2 : float
        A segment of two straight pieces at an angle (a box corner, a wall's
        end) is rejected if two lines meeting at its vertex fit better than
        the circle by more than this: ``(S_circle - S_corner) / sigma^2 >
        corner_chi2``. Tested where both pieces have at least 2 points.
    max_fit_rms : float
        Largest root mean square geometric residual of the circle fit, in
        units of ``sigma``.
    reject_hidden : bool
        Reject a segment that is next to nearer beams at both ends: something
        stands in front of it on both sides, as for a piece of wall seen
        between two posts. A post stands in front of its background, so at
        least one of its edges is free (even when it is partly occluded).
    iterations : int
        Gauss-Newton iterations of the geometric refinement.
    cos2_floor : float
        See :func:`fit_circle` (the covariance of short, grazing arcs).
    """

    jump_abs: float = 0.25
    jump_rel: float = 0.03
    min_points: int = 3
    max_diameter: float = 0.8
    min_radius: float = 0.04
    max_radius: float = 0.4
    max_range: float = 10.0
    radius_prior: tuple[float, float] | None = (0.2, 0.1)
    straight_chi2: float = -1.0
    corner_chi2: float = 8.0
    max_fit_rms: float = 2.0
    reject_hidden: bool = True
    iterations: int = 4
    cos2_floor: float = 0.1

    def __post_init__(self) -> None:
        for name in ("jump_abs", "max_diameter", "max_radius", "max_range", "max_fit_rms"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"DetectorConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("jump_rel", "min_radius", "cos2_floor"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"DetectorConfig.{name} must be non-negative, got {getattr(self, name)}")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ValueError(f"DetectorConfig.min_points must be an integer >= 3, got {self.min_points}")
        if not self.min_radius < self.max_radius:
            raise ValueError("DetectorConfig.min_radius must be smaller than max_radius")
        if self.radius_prior is not None:
            _check_prior(self.radius_prior)
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(f"DetectorConfig.iterations must be a positive integer, got {self.iterations}")


def _check_prior(prior: tuple[float, float]) -> tuple[float, float]:
    try:
        mean, std = (float(v) for v in prior)
    except (TypeError, ValueError):
        raise ValueError(f"radius_prior must be a pair (mean, std) [m] or None, got {prior!r}") from None
    if not (mean > 0 and std >= 0 and np.isfinite(mean) and np.isfinite(std)):
        raise ValueError(f"radius_prior needs a positive mean and a non-negative std, got {prior!r}")
    return mean, std


# ------------------------------------------------------------------ points and segments
def scan_points(angles: ArrayLike, ranges: ArrayLike) -> NDArray[np.float64]:
    """End points of the beams in the robot frame.

    Parameters
    ----------
    angles : (B,) array_like, [rad]
        Beam angles in the robot frame.
    ranges : (..., B) array_like, [m]
        ``inf`` or ``nan`` for no return.

    Returns
    -------
    (..., B, 2) ndarray, [m]
        ``(x, y)`` of every beam; ``nan`` for the beams without a return, so
        that beam ``i`` is always row ``i``.
    """
    a = np.asarray(angles, dtype=float)
    r = np.asarray(ranges, dtype=float)
    if a.ndim != 1 or r.shape[-1:] != a.shape:
        raise ValueError(f"angles must be (B,) and ranges (..., B), got {a.shape} and {r.shape}")
    r = np.where(np.isfinite(r), r, np.nan)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def is_full_turn(angles: ArrayLike) -> bool:
    """Whether evenly spaced beam ``angles`` (B,) [rad] cover a full turn (the scan is a ring)."""
    a = np.asarray(angles, dtype=float)
    if a.size < 2:
        return False
    step = (a[-1] - a[0]) / (a.size - 1)
    return bool(abs(abs(step) * a.size - 2.0 * np.pi) < 0.5 * abs(step))


def find_breaks(ranges: ArrayLike, config: DetectorConfig, *, circular: bool) -> NDArray[np.bool_]:
    """Where the scan breaks between neighbouring beams.

    Parameters
    ----------
    ranges : (..., B) array_like, [m]
        One scan or a stack; ``inf`` / ``nan`` for no return.
    config : DetectorConfig
        ``jump_abs`` and ``jump_rel`` set the jump threshold.
    circular : bool
        The scan is a full turn: beam ``B - 1`` neighbours beam 0.

    Returns
    -------
    (..., B) bool ndarray
        Element ``i`` is ``True`` if beams ``i`` and ``i + 1`` (modulo ``B``)
        belong to different segments: one of them has no return, or their
        ranges differ by more than ``jump_abs + jump_rel * min(r_i, r_i+1)``.
        For a scan that is not a ring, the last element is always ``True``.
    """
    r = np.asarray(ranges, dtype=float)
    r = np.where(np.isfinite(r), r, np.nan)
    nxt = np.concatenate([r[..., 1:], r[..., :1]], axis=-1)  # the next beam (around the ring)
    with np.errstate(invalid="ignore"):  # nan compares False: a missing beam is a break
        brk = ~(np.abs(nxt - r) <= config.jump_abs + config.jump_rel * np.fmin(r, nxt))
    if not circular:
        brk[..., -1] = True
    return brk


def segment_scans(ranges: ArrayLike, config: DetectorConfig, *, circular: bool) -> NDArray[np.int64]:
    """Segments of a stack of scans (see :func:`segment_scan`), in one vectorised pass.

    Parameters
    ----------
    ranges : (S, B) array_like, [m]
    config : DetectorConfig
    circular : bool

    Returns
    -------
    (K, 3) int64 ndarray
        ``[scan, start, stop)`` of every segment, sorted by scan and start.
    """
    r = np.asarray(ranges, dtype=float)
    if r.ndim != 2:
        raise ValueError(f"ranges must have shape (S, B), got {r.shape}")
    S, B = r.shape
    valid = np.isfinite(r)
    brk = find_breaks(r, config, circular=circular)
    # A run starts at a valid beam after a break and stops at a valid beam before one.
    s_row, s_col = np.nonzero(valid & np.concatenate([brk[:, -1:], brk[:, :-1]], axis=-1))
    t_row, t_col = np.nonzero(valid & brk)
    t_col = t_col + 1
    any_break = brk.any(axis=-1)
    # On a ring without a break at the seam, the row's first stop ends the run that
    # started at the row's last start: move it behind the others, past B.
    crosses = any_break & ~brk[:, -1]
    first_of_row = np.concatenate([[True], t_row[1:] != t_row[:-1]]) if t_row.size else np.zeros(0, bool)
    shift = np.where(first_of_row & crosses[t_row], B, 0)
    t_col = t_col + shift
    order = np.argsort(t_row * (2 * B + 1) + t_col, kind="stable")
    seg = np.stack([s_row, s_col, t_col[order]], axis=-1)
    ring = np.flatnonzero(~any_break)  # all beams valid and no jump anywhere: one segment all round
    if ring.size:
        seg = np.concatenate([seg, np.stack([ring, np.zeros_like(ring), np.full_like(ring, B)], axis=-1)])
        seg = seg[np.lexsort((seg[:, 1], seg[:, 0]))]
    return seg.astype(np.int64)


def segment_scan(ranges: ArrayLike, config: DetectorConfig, *, circular: bool) -> NDArray[np.int64]:
    """Cut a scan into segments: maximal runs of returns without a break.

    Parameters
    ----------
    ranges : (B,) array_like, [m]
        ``inf`` / ``nan`` for no return.
    config : DetectorConfig
    circular : bool
        The scan is a full turn (see :func:`is_full_turn`).

    Returns
    -------
    (K, 2) int64 ndarray
        ``[start, stop)`` of each segment: it holds beams ``start, ...,
        stop - 1`` taken modulo ``B``, with ``0 <= start < B``; ``stop``
        exceeds ``B`` for the one segment of a ring that runs across the seam.
        Sorted by ``start``.
    """
    r = np.asarray(ranges, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"ranges must have shape (B,), got {r.shape}; use segment_scans for a stack")
    return segment_scans(r[None, :], config, circular=circular)[:, 1:]


def gather_segments(points: ArrayLike, segments: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The points of each segment as one padded batch.

    Parameters
    ----------
    points : (B, 2) or (S, B, 2) array_like, [m]
        From :func:`scan_points`: one scan, or a stack.
    segments : (K, 2) or (K, 3) array_like of int
        ``[start, stop)`` from :func:`segment_scan` for one scan, or
        ``[scan, start, stop)`` from :func:`segment_scans` for a stack.

    Returns
    -------
    pts : (K, L, 2) ndarray, [m]
        Row ``k`` holds segment ``k``'s points in beam order, padded with zeros
        to the longest segment's length ``L``.
    mask : (K, L) bool ndarray
        ``True`` for real points.
    """
    p = np.asarray(points, dtype=float)
    seg = np.asarray(segments, dtype=np.int64)
    if p.ndim == 2:
        p = p[None]
        seg = seg.reshape(-1, 2)
        seg = np.concatenate([np.zeros((seg.shape[0], 1), np.int64), seg], axis=1)
    if p.ndim != 3 or p.shape[-1] != 2 or seg.ndim != 2 or seg.shape[1] != 3:
        raise ValueError(f"points (B, 2) with segments (K, 2), or points (S, B, 2) with segments (K, 3); got {p.shape} and {seg.shape}")
    B = p.shape[1]
    n = seg[:, 2] - seg[:, 1]
    L = int(n.max()) if n.size else 0
    j = np.arange(L)
    mask = j < n[:, None]
    flat = p.reshape(-1, 2)
    idx = seg[:, :1] * B + (seg[:, 1:2] + j) % max(B, 1)
    pts = np.where(mask[..., None], flat[idx], 0.0)
    return pts, mask


# ------------------------------------------------------------------ shape tests
def _weights(points: NDArray[np.float64], mask: ArrayLike | None) -> NDArray[np.float64]:
    if mask is None:
        return np.ones(points.shape[:-1])
    m = np.asarray(mask, dtype=bool)
    if m.shape != points.shape[:-1]:
        raise ValueError(f"mask must have shape {points.shape[:-1]} to match points {points.shape}")
    return m.astype(float)


def _gram(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a^T a`` over the point axis: ``(..., n, k) -> (..., k, k)`` (matmul is much faster than einsum here)."""
    return a.swapaxes(-1, -2) @ a


def _centred(points: NDArray[np.float64], w: NDArray[np.float64]):
    """Point count, centroid and masked centred coordinates of point sets."""
    n = w.sum(axis=-1)
    safe_n = np.maximum(n, 1.0)
    c = (w[..., None, :] @ points)[..., 0, :] / safe_n[..., None]
    d = (points - c[..., None, :]) * w[..., None]
    return n, safe_n, c, d


def fit_line(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Total least squares line through each point set.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
    mask : (..., n) array_like of bool or None
        Which points to use (all if ``None``).

    Returns
    -------
    normal : (..., 2) ndarray
        Unit normal of the line (which passes through the centroid).
    rss : (...) ndarray, [m^2]
        Sum of squared perpendicular distances of the points from the line
        (the smaller eigenvalue of the scatter matrix).
    """
    p = np.asarray(points, dtype=float)
    S = _scatter(p, _weights(p, mask))
    sxx, syy, sxy = S[..., 0, 0], S[..., 1, 1], S[..., 0, 1]
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy) + 0.5 * np.pi  # the direction of least spread
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1), _line_rss(S)


def _scatter(p: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Scatter matrices ``(..., 2, 2)`` of masked point sets about their centroids."""
    _, _, _, d = _centred(p, w)
    return _gram(d)


def _line_rss(S: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smaller eigenvalue of scatter matrices: the residual sum of squares of the best line."""
    sxx, syy, sxy = S[..., 0, 0], S[..., 1, 1], S[..., 0, 1]
    return np.maximum(0.5 * (sxx + syy) - np.hypot(0.5 * (sxx - syy), sxy), 0.0)


def fit_corner(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Two lines through each point set, split at the point farthest from its chord.

    For two straight pieces at an angle (a box corner) the point farthest
    from the chord between the first and the last point is the vertex; each
    piece (both include the vertex) gets its own total least squares line.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        In order along the segment (beam order).
    mask : (..., n) array_like of bool or None
        A prefix of each row (as from :func:`gather_segments`).

    Returns
    -------
    rss : (...) ndarray, [m^2]
        Sum of the two lines' residual sums of squares.
    n_min : (...) ndarray of int
        Points of the smaller piece (a piece of 2 points fits its line exactly,
        so the other piece alone decides; :func:`detect` tests corners where
        both pieces have at least 2).
    """
    p = np.asarray(points, dtype=float)
    first, second = _corner_pieces(p, mask)
    rss = _line_rss(_scatter(np.broadcast_to(p, (2,) + p.shape), np.stack([first, second]).astype(float)))
    return rss[0] + rss[1], np.minimum(first.sum(axis=-1), second.sum(axis=-1))


def _corner_pieces(p: NDArray[np.float64], mask: ArrayLike | None) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Masks of the two pieces of :func:`fit_corner` (both include the vertex)."""
    m = np.ones(p.shape[:-1], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    n = m.sum(axis=-1)
    a = p[..., 0, :]
    last = np.maximum(n - 1, 0)
    b = p[np.arange(p.shape[0]), last] if p.ndim == 3 else np.take_along_axis(p, last[..., None, None], axis=-2)[..., 0, :]
    chord = b - a
    normal = np.stack([-chord[..., 1], chord[..., 0]], axis=-1)
    dist = np.abs(((p - a[..., None, :]) @ normal[..., None])[..., 0]) * m
    k = np.argmax(dist, axis=-1)
    j = np.arange(p.shape[-2])
    return m & (j <= k[..., None]), m & (j >= k[..., None])


# ------------------------------------------------------------------ circle fits
def fit_circle_algebraic(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Taubin's algebraic circle fit to each point set (vectorised).

    Taubin's fit minimises the algebraic distance ``x^2 + y^2 + B x + C y + D``
    normalised by its mean squared gradient; unlike Kasa's fit it is not
    biased towards small circles on short arcs. This is the form with Newton's
    method on the characteristic polynomial of N. Chernov, *Circular and
    Linear Regression* (CRC, 2010), ch. 5. Exact for noise-free points.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        At least 3 points per set, not all on one line.
    mask : (..., n) array_like of bool or None

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
        Both ``nan`` where the points are (numerically) on a line or too few.
    """
    p = np.asarray(points, dtype=float)
    w = _weights(p, mask)
    n, safe_n, c, d = _centred(p, w)
    z = np.sum(d * d, axis=-1)
    dz = np.concatenate([d, z[..., None]], axis=-1)
    M = _gram(dz) / safe_n[..., None, None]
    Mxx, Myy, Mxy = M[..., 0, 0], M[..., 1, 1], M[..., 0, 1]
    Mxz, Myz, Mzz = M[..., 0, 2], M[..., 1, 2], M[..., 2, 2]
    Mz = Mxx + Myy
    cov_xy = Mxx * Myy - Mxy * Mxy
    var_z = Mzz - Mz * Mz
    A3 = 4.0 * Mz
    A2 = -3.0 * Mz * Mz - Mzz
    A1 = var_z * Mz + 4.0 * cov_xy * Mz - Mxz * Mxz - Myz * Myz
    A0 = Mxz * (Mxz * Myy - Myz * Mxy) + Myz * (Myz * Mxx - Mxz * Mxy) - var_z * cov_xy
    # Newton's method from 0 for the smallest root of A0 + A1 t + A2 t^2 + A3 t^3; the
    # polynomial is monotone and concave between 0 and that root, so it converges monotonically.
    t = np.zeros_like(Mz)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(4):
            t_new = t - (A0 + t * (A1 + t * (A2 + t * A3))) / (A1 + t * (2.0 * A2 + 3.0 * t * A3))
            t = np.where(np.isfinite(t_new), t_new, t)
        det = t * t - t * Mz + cov_xy
        good = (n >= 3) & (np.abs(det) > 1e-12 * Mz**2) & (Mz > 0)
        xc = (Mxz * (Myy - t) - Myz * Mxy) / (2.0 * det)
        yc = (Myz * (Mxx - t) - Mxz * Mxy) / (2.0 * det)
        radius = np.sqrt(xc * xc + yc * yc + Mz)
    centre = c + np.stack([xc, yc], axis=-1)
    good &= np.isfinite(radius)
    return np.where(good[..., None], centre, np.nan), np.where(good, radius, np.nan)


def refine_circle(
    points: ArrayLike,
    centre: ArrayLike,
    radius: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    sigma: float,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 4,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geometric circle fit by Gauss-Newton, started from an initial circle.

    Minimises ``sum_i (|p_i - c| - R)^2 / sigma^2 + (R - R_0)^2 / s_R^2`` over
    the centre ``c`` and radius ``R`` (the second term only with a prior
    ``(R_0, s_R)``; with ``s_R = 0`` the radius is fixed to ``R_0`` and only the
    centre is fitted). Each step solves the normal equations ``A delta = -b``
    with the residuals ``d_i = |p_i - c| - R``, Jacobian rows
    ``J_i = [-(p_i - c)^T / |p_i - c|, -1]``, ``A = J^T J / sigma^2 + prior``
    and ``b = J^T d / sigma^2 + prior gradient``, plus a tiny Levenberg damping
    so that a degenerate point set never makes ``A`` singular.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
    centre : (..., 2) array_like, [m]
        Initial centres (e.g. from :func:`fit_circle_algebraic`).
    radius : (...) array_like, [m]
        Initial radii (ignored for a fixed radius).
    mask : (..., n) array_like of bool or None
    sigma : float, [m]
        Standard deviation of the geometric residuals.
    radius_prior : (float, float) or None, [m]
        ``(R_0, s_R)``.
    iterations : int

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
    information : (..., k, k) ndarray
        ``A`` at the solution, for the parameters ``(cx, cy, R)`` (``k = 3``)
        or ``(cx, cy)`` for a fixed radius; its inverse is their covariance.
    rss : (...) ndarray, [m^2]
        Sum of squared geometric residuals at the solution (without the prior).
    """
    p = np.asarray(points, dtype=float)
    w = _weights(p, mask)
    c = np.array(centre, dtype=float)
    prior_mean, prior_std = _check_prior(radius_prior) if radius_prior is not None else (0.0, np.inf)
    fixed = prior_std == 0.0
    R = np.full(c.shape[:-1], prior_mean) if fixed else np.array(radius, dtype=float)
    k = 2 if fixed else 3
    prior_info = np.zeros((k, k))
    if not fixed:
        prior_info[2, 2] = 1.0 / prior_std**2 if np.isfinite(prior_std) else 0.0
    inv_s2 = 1.0 / sigma**2
    J = np.empty(p.shape[:-1] + (k,))  # Jacobian rows, masked; the radius column is constant
    if not fixed:
        J[..., 2] = -w
    eye = np.eye(k)
    damp = None
    for it in range(int(iterations) + 1):
        v = p - c[..., None, :]
        dist = np.maximum(np.hypot(v[..., 0], v[..., 1]), 1e-12)
        J[..., :2] = v * (-w / dist)[..., None]
        res = (dist - R[..., None]) * w
        A = _gram(J) * inv_s2 + prior_info
        if it == iterations:
            break
        b = (J.swapaxes(-1, -2) @ res[..., None])[..., 0] * inv_s2
        if not fixed:
            b[..., 2] += prior_info[2, 2] * (R - prior_mean)
        if damp is None:
            damp = (1e-9 * np.trace(A, axis1=-2, axis2=-1) + 1e-12)[..., None, None] * eye
        delta = np.linalg.solve(A + damp, -b[..., None])[..., 0]
        c = c + delta[..., :2]
        if not fixed:
            R = np.abs(R + delta[..., 2])
    return c, R, A, np.sum(res * res, axis=-1)


@dataclass(frozen=True, eq=False)
class CircleFit:
    """Circles fitted to point sets (see :func:`fit_circle`); leading shape ``(...)``.

    Attributes
    ----------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
    cov : (..., 2, 2) ndarray, [m^2]
        Covariance of the centre.
    radius_std : (...) ndarray, [m]
        Standard deviation of the radius (0 for a fixed radius).
    rss : (...) ndarray, [m^2]
        Sum of squared geometric residuals.
    n : (...) ndarray of int
        Number of points of each set.
    dof : (...) ndarray of int
        Degrees of freedom of the residuals, ``n - 3`` (``n - 2`` for a fixed radius).

    All are ``nan`` for sets that could not be fitted (too few points, or
    collinear ones without a prior on the radius).
    """

    centre: NDArray[np.float64]
    radius: NDArray[np.float64]
    cov: NDArray[np.float64]
    radius_std: NDArray[np.float64]
    rss: NDArray[np.float64]
    n: NDArray[np.int64]
    dof: NDArray[np.int64]


def fit_circle(
    points: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    sigma: float,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 4,
    range_noise: bool = True,
    cos2_floor: float = 0.1,
) -> CircleFit:
    """Fit circles to point sets: Taubin's algebraic fit, refined geometrically.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        One arc ``(n, 2)`` or a padded batch ``(K, L, 2)``, in the sensor's
        frame (the sensor at the origin, as from :func:`scan_points`).
    mask : (..., n) array_like of bool or None
        Which points are real (see :func:`gather_segments`).
    sigma : float, [m]
        Standard deviation of the points' distance from the true circle (the
        lidar's range noise is an upper bound).
    radius_prior : (float, float) or None, [m]
        Gaussian prior ``(mean, std)`` on the radius; ``std = 0`` fixes the
        radius (see :func:`refine_circle`).
    iterations : int
        Gauss-Newton iterations.
    range_noise : bool
        The noise is along the beams from the origin (a lidar's range noise),
        not isotropic: a range error ``e`` moves a point's distance to the
        circle by ``e cos(alpha)``, ``alpha`` the angle between the beam and the
        circle's normal at the point. The fit still weights all points alike,
        but its covariance is the sandwich ``A^-1 B A^-1`` with ``B`` the
        information of the residuals of variance ``sigma^2 cos^2(alpha)``.
        ``False``: isotropic noise of standard deviation ``sigma``, covariance
        ``A^-1`` (larger).
    cos2_floor : float
        Lower bound of ``cos^2(alpha)`` in ``B``. Near the post's edges the
        beams graze the surface (``cos(alpha)`` near 0) and the linear model
        credits them with almost exact residuals; the floor (0.1, about 72
        degrees of incidence) stands for what it misses (the curvature of the
        surface within the noise, the bias of a short arc towards the prior).
        In the lidar world it makes the detections' NEES average about 2
        (2 degrees of freedom) for segments of 4 or more beams.

    Returns
    -------
    CircleFit
        The covariance is that of ``range_noise``, multiplied by
        ``max(1, rss / (dof sigma^2))`` where the residuals exceed the noise
        (an imperfect model).

    Notes
    -----
    With a prior, the Gauss-Newton iterations start from the algebraic circle
    if its radius is within three prior standard deviations of the prior mean
    and its centre lies behind the points as seen from the origin; otherwise
    (too few points to see the curvature) from the prior mean radius behind
    the points' centroid.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 2 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (..., n, 2), got {p.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    w = _weights(p, mask)
    n = w.sum(axis=-1).astype(np.int64)
    c0, R0 = fit_circle_algebraic(p, mask)
    usable = np.isfinite(R0)
    if radius_prior is not None:
        mean, std = _check_prior(radius_prior)
        _, safe_n, centroid, _ = _centred(p, w)
        dist = np.hypot(centroid[..., 0], centroid[..., 1])
        with np.errstate(invalid="ignore"):
            usable &= np.abs(R0 - mean) <= 3.0 * std + 1e-9
            usable &= np.hypot(c0[..., 0], c0[..., 1]) > dist
        guess = centroid * (1.0 + mean / np.maximum(dist, 1e-9))[..., None]
        c0 = np.where(usable[..., None], c0, guess)
        R0 = np.where(usable, R0, mean)
        usable = np.ones_like(usable)
    fill_c = np.where(usable[..., None], c0, 0.0)
    fill_R = np.where(usable, R0, 1.0)
    c, R, A, rss = refine_circle(p, fill_c, fill_R, mask, sigma=sigma, radius_prior=radius_prior, iterations=iterations)
    k = A.shape[-1]
    dof = n - k
    scale = np.maximum(1.0, rss / (np.maximum(dof, 1) * sigma**2))
    damp = 1e-12 * np.trace(A, axis1=-2, axis2=-1)[..., None, None] + 1e-15
    A_inv = np.linalg.inv(A + damp * np.eye(k))
    if range_noise:
        Bm = _range_noise_information(p, w, c, A, sigma, radius_prior, cos2_floor)
        A_inv = A_inv @ Bm @ A_inv
    cov = A_inv * scale[..., None, None]
    P = 0.5 * (cov[..., :2, :2] + np.swapaxes(cov[..., :2, :2], -1, -2))
    radius_std = np.sqrt(cov[..., 2, 2]) if k == 3 else np.zeros_like(R)
    bad = ~usable | (n < (k if radius_prior is None else 2)) | ~np.isfinite(R) | ~np.isfinite(c).all(axis=-1)
    nan = np.nan
    return CircleFit(
        centre=np.where(bad[..., None], nan, c),
        radius=np.where(bad, nan, R),
        cov=np.where(bad[..., None, None], nan, P),
        radius_std=np.where(bad, nan, radius_std),
        rss=np.where(bad, nan, rss),
        n=n,
        dof=dof,
    )


def _range_noise_information(p, w, c, A, sigma, radius_prior, floor):
    """``B = sum_i max(cos^2(alpha_i), floor) J_i^T J_i / sigma^2 + prior`` at the solution (see :func:`fit_circle`)."""
    v = p - c[..., None, :]
    normal = v / np.maximum(np.hypot(v[..., 0], v[..., 1]), 1e-12)[..., None]
    beam = p / np.maximum(np.hypot(p[..., 0], p[..., 1]), 1e-12)[..., None]
    cos2 = np.maximum(np.sum(normal * beam, axis=-1) ** 2, floor) * w
    J = -normal
    if A.shape[-1] == 3:
        J = np.concatenate([J, -np.ones(J.shape[:-1] + (1,))], axis=-1)
    Bm = ((J * cos2[..., None]).swapaxes(-1, -2) @ J) / sigma**2
    if A.shape[-1] == 3 and radius_prior is not None and radius_prior[1] > 0:
        Bm[..., 2, 2] += 1.0 / float(radius_prior[1]) ** 2
    return Bm


def circle_measurement(centre: ArrayLike, cov: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A centre and its covariance as a range-bearing measurement.

    Parameters
    ----------
    centre : (..., 2) array_like, [m], robot frame
    cov : (..., 2, 2) array_like, [m^2]

    Returns
    -------
    z : (..., 2) ndarray
        ``(range [m], bearing [rad])``, bearing wrapped to ``[-pi, pi)``.
    Q : (..., 2, 2) ndarray, [m^2, m rad, rad^2]
        ``G cov G^T`` with ``G = d(r, b)/d(x, y) = [[x/r, y/r], [-y/r^2, x/r^2]]``.
    """
    c = np.asarray(centre, dtype=float)
    P = np.asarray(cov, dtype=float)
    x, y = c[..., 0], c[..., 1]
    r = np.hypot(x, y)
    z = np.stack([r, wrap_angle(np.arctan2(y, x))], axis=-1)
    G = np.stack([np.stack([x / r, y / r], axis=-1), np.stack([-y / r**2, x / r**2], axis=-1)], axis=-2)
    Q = G @ P @ np.swapaxes(G, -1, -2)
    return z, 0.5 * (Q + np.swapaxes(Q, -1, -2))


# ------------------------------------------------------------------ detection
#: Why a segment was rejected, in the order the rules are applied (see :func:`explain_segments`).
REJECTIONS = (
    "too_few_points",  # fewer than min_points beams
    "too_large",  # end points farther apart than max_diameter
    "hidden",  # nearer beams on both sides (reject_hidden)
    "straight",  # a line fits as well as the circle (straight_chi2)
    "corner",  # two lines fit much better than the circle (corner_chi2)
    "poor_fit",  # circle residuals above max_fit_rms
    "radius",  # radius outside [min_radius, max_radius]
    "in_front",  # centre not behind the points as seen from the sensor
    "too_far",  # centre beyond max_range
)
_CODE = {name: i for i, name in enumerate(REJECTIONS)}


@dataclass(frozen=True, eq=False)
class Detections:
    """The posts found in one scan; ``K`` detections.

    Attributes
    ----------
    z : (K, 2) ndarray, ``(range [m], bearing [rad])``
        Centre of each post in the robot frame, bearing wrapped.
    Q : (K, 2, 2) ndarray, [m^2, m rad, rad^2]
        Covariance of each ``z`` (symmetric positive definite).
    radius : (K,) ndarray, [m]
        Fitted radius.
    n_points : (K,) ndarray of int
        Beams in the segment.
    segment : (K, 2) ndarray of int
        ``[start, stop)`` beam indices of the segment (modulo ``B``, see
        :func:`segment_scan`).
    quality : (K,) ndarray, in ``[0, 1]``
        Goodness of fit: the chi-square probability of a residual sum at least
        as large as the fit's (with the noise ``sigma`` and ``n - 3``, or
        ``n - 2`` for a fixed radius, degrees of freedom); 1 when no degrees of
        freedom are left.
    centre : (K, 2) ndarray, [m]
        The centres as ``(x, y)`` in the robot frame (the same as ``z``).
    """

    z: NDArray[np.float64]
    Q: NDArray[np.float64]
    radius: NDArray[np.float64]
    n_points: NDArray[np.int64]
    segment: NDArray[np.int64]
    quality: NDArray[np.float64]
    centre: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.z.shape[0])


@dataclass(frozen=True, eq=False)
class SegmentReport:
    """Every segment of one scan and the detector's verdict (see :func:`explain_segments`).

    Attributes
    ----------
    segment : (K, 2) ndarray of int
        ``[start, stop)`` beam indices (see :func:`segment_scan`).
    n_points : (K,) ndarray of int
    reason : tuple of str, length K
        ``""`` for a detection, else the first rule of :data:`REJECTIONS` it failed.
    centre : (K, 2) ndarray, [m]
        Fitted centre in the robot frame, ``nan`` where no circle was fitted
        (rejected by a rule before the fit).
    radius : (K,) ndarray, [m]
        Fitted radius, ``nan`` where none was fitted.
    """

    segment: NDArray[np.int64]
    n_points: NDArray[np.int64]
    reason: tuple[str, ...]
    centre: NDArray[np.float64]
    radius: NDArray[np.float64]

    @property
    def accepted(self) -> NDArray[np.bool_]:
        """``(K,)`` bool: which segments are detections."""
        return np.array([not r for r in self.reason], dtype=bool)


#: Padded batches larger than this many points are split by segment length.
_BATCH_POINTS = 4096


def _check_scans(angles: ArrayLike, ranges: ArrayLike, sigma: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a = np.asarray(angles, dtype=float)
    r = np.asarray(ranges, dtype=float)
    if a.ndim != 1 or r.ndim != 2 or r.shape[1] != a.shape[0]:
        raise ValueError(f"angles must have shape (B,) and ranges (S, B), got {a.shape} and {r.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    return a, r


def _evaluate(a: NDArray[np.float64], r: NDArray[np.float64], config: DetectorConfig, sigma: float) -> dict[str, NDArray]:
    """Segment a stack of scans and apply every rule; arrays over all K segments."""
    S, B = r.shape
    circular = is_full_turn(a)
    pts = scan_points(a, r)
    flat_r = np.where(np.isfinite(r), r, np.inf).reshape(-1)
    flat_p = pts.reshape(-1, 2)
    seg = segment_scans(r, config, circular=circular)
    K = seg.shape[0]
    row, start, stop = seg[:, 0], seg[:, 1], seg[:, 2]
    n = stop - start
    first = row * B + start
    last = row * B + (stop - 1) % B
    reason = np.full(K, -1, dtype=np.int64)
    reason[n < config.min_points] = _CODE["too_few_points"]
    todo = reason < 0
    chord = np.hypot(*(flat_p[last[todo]] - flat_p[first[todo]]).T)
    reason[np.flatnonzero(todo)[chord > config.max_diameter]] = _CODE["too_large"]
    if config.reject_hidden:
        before = row * B + (start - 1) % B
        after = row * B + stop % B
        hidden_before = flat_r[before] < flat_r[first]
        hidden_after = flat_r[after] < flat_r[last]
        if not circular:
            hidden_before &= start > 0
            hidden_after &= stop < B
        reason[(reason < 0) & hidden_before & hidden_after] = _CODE["hidden"]
    out = {
        "segment": seg,
        "n": n,
        "reason": reason,
        "centre": np.full((K, 2), np.nan),
        "radius": np.full(K, np.nan),
        "cov": np.full((K, 2, 2), np.nan),
        "rss": np.full(K, np.nan),
        "dof": np.zeros(K, dtype=np.int64),
    }
    cand = np.flatnonzero(reason < 0)
    if cand.size == 0:
        return out
    # Batches of similar length, so that padding costs little (one batch if small).
    if cand.size * int(n[cand].max()) <= _BATCH_POINTS:
        groups = [cand]
    else:
        size = np.maximum(4, 2 ** np.ceil(np.log2(n[cand]))).astype(np.int64)
        groups = [cand[size == L] for L in np.unique(size)]
    s2 = sigma**2
    for idx in groups:
        P, mask = gather_segments(pts, seg[idx])
        fit = fit_circle(
            P, mask, sigma=sigma, radius_prior=config.radius_prior, iterations=config.iterations, cos2_floor=config.cos2_floor
        )
        # One batched line fit: the whole segment, and the two pieces of the corner test.
        first, second = _corner_pieces(P, mask)
        rss3 = _line_rss(_scatter(np.broadcast_to(P, (3,) + P.shape), np.stack([mask, first, second]).astype(float)))
        rss_line, rss_corner = rss3[0], rss3[1] + rss3[2]
        n_min = np.minimum(first.sum(axis=-1), second.sum(axis=-1))
        k = n[idx]
        mean_range = np.sum(np.hypot(P[..., 0], P[..., 1]) * mask, axis=-1) / k
        fitted = np.isfinite(fit.radius)
        c = np.where(fitted[:, None], fit.centre, 0.0)
        R = np.where(fitted, fit.radius, 0.0)
        rss = np.where(fitted, fit.rss, np.inf)
        with np.errstate(invalid="ignore"):  # inf - inf for unfitted sets: they fail anyway
            tests = [
                ("straight", fitted & (rss_line - rss >= config.straight_chi2 * s2)),
                ("corner", ~((n_min >= 2) & (rss - rss_corner > config.corner_chi2 * s2))),
                ("poor_fit", rss <= config.max_fit_rms**2 * s2 * k),
                ("radius", (R >= config.min_radius) & (R <= config.max_radius)),
                ("in_front", np.hypot(c[:, 0], c[:, 1]) > mean_range),
                ("too_far", np.hypot(c[:, 0], c[:, 1]) <= config.max_range),
            ]
        verdict = np.full(idx.size, -1, dtype=np.int64)
        for name, passed in reversed(tests):  # the first failed rule wins
            verdict[~passed] = _CODE[name]
        reason[idx] = verdict
        out["centre"][idx] = fit.centre
        out["radius"][idx] = fit.radius
        out["cov"][idx] = fit.cov
        out["rss"][idx] = fit.rss
        out["dof"][idx] = fit.dof
    return out


def _no_detections() -> Detections:
    return Detections(
        z=np.zeros((0, 2)),
        Q=np.zeros((0, 2, 2)),
        radius=np.zeros(0),
        n_points=np.zeros(0, np.int64),
        segment=np.zeros((0, 2), np.int64),
        quality=np.zeros(0),
        centre=np.zeros((0, 2)),
    )


def detect_scans(
    angles: ArrayLike, ranges: ArrayLike, config: DetectorConfig = DetectorConfig(), *, sigma: float = 0.02, chunk: int = 256
) -> list[Detections]:
    """Find posts in a stack of scans, vectorised over all their segments.

    The same as ``[detect(angles, r, config, sigma=sigma) for r in ranges]``,
    only faster.

    Parameters
    ----------
    angles : (B,) array_like, [rad]
    ranges : (S, B) array_like, [m]
    config : DetectorConfig
    sigma : float, [m]
        Range noise (``LidarScans.sigma``).
    chunk : int
        Scans processed together (bounds the memory).

    Returns
    -------
    list of S :class:`Detections`
    """
    a, r = _check_scans(angles, ranges, sigma)
    result: list[Detections] = []
    for lo in range(0, r.shape[0], max(int(chunk), 1)):
        part = r[lo : lo + chunk]
        ev = _evaluate(a, part, config, sigma)
        acc = np.flatnonzero(ev["reason"] < 0)
        if acc.size == 0:
            result += [_no_detections() for _ in range(part.shape[0])]
            continue
        z, Q = circle_measurement(ev["centre"][acc], ev["cov"][acc])
        dof = ev["dof"][acc]
        chi = ev["rss"][acc] / sigma**2
        quality = np.where(dof > 0, gammaincc(0.5 * np.maximum(dof, 1), 0.5 * chi), 1.0)
        seg = ev["segment"][acc]
        fields = {
            "z": z,
            "Q": Q,
            "radius": ev["radius"][acc],
            "n_points": ev["n"][acc],
            "segment": seg[:, 1:],
            "quality": quality,
            "centre": ev["centre"][acc],
        }
        bounds = np.searchsorted(seg[:, 0], np.arange(part.shape[0] + 1))
        for i in range(part.shape[0]):
            a0, a1 = bounds[i], bounds[i + 1]
            result.append(Detections(**{k: v[a0:a1] for k, v in fields.items()}) if a1 > a0 else _no_detections())
    return result


def detect(angles: ArrayLike, ranges: ArrayLike, config: DetectorConfig = DetectorConfig(), *, sigma: float = 0.02) -> Detections:
    """Find posts in one scan.

    1. Segment the scan (:func:`segment_scan`).
    2. Keep segments with at least ``min_points`` beams, end points at most
       ``max_diameter`` apart and (``reject_hidden``) a free edge.
    3. Fit a circle (:func:`fit_circle`, with ``radius_prior``), a line
       (:func:`fit_line`) and a corner (:func:`fit_corner`) to each.
    4. Keep the circles that fit at least as well as the line
       (``straight_chi2``) and not much worse than the corner
       (``corner_chi2``), within the noise (``max_fit_rms``), with a radius in
       ``[min_radius, max_radius]``, whose centre lies behind the points as
       seen from the sensor (farther than their mean range: the visible arc
       of a post faces the sensor) and within ``max_range``.

    Parameters
    ----------
    angles : (B,) array_like, [rad]
        Beam angles in the robot frame, evenly spaced; a full turn is a ring.
    ranges : (B,) array_like, [m]
        ``inf`` for no return.
    config : DetectorConfig
    sigma : float, [m]
        Standard deviation of the range noise (``LidarScans.sigma``; 2 cm in
        the lidar world).

    Returns
    -------
    Detections
        Sorted by the segments' first beam.
    """
    r = np.asarray(ranges, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"ranges must have shape (B,), got {r.shape}; use detect_scans for a stack")
    return detect_scans(angles, r[None, :], config, sigma=sigma)[0]


def explain_segments(
    angles: ArrayLike, ranges: ArrayLike, config: DetectorConfig = DetectorConfig(), *, sigma: float = 0.02
) -> SegmentReport:
    """Every segment of one scan with the rule that rejected it (for debugging a detector).

    Parameters
    ----------
    angles : (B,) array_like, [rad]
    ranges : (B,) array_like, [m]
    config : DetectorConfig
    sigma : float, [m]

    Returns
    -------
    SegmentReport
        ``reason[k]`` is ``""`` exactly for the segments :func:`detect` returns.
    """
    r = np.asarray(ranges, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"ranges must have shape (B,), got {r.shape}")
    a, r2 = _check_scans(angles, r[None, :], sigma)
    ev = _evaluate(a, r2, config, sigma)
    return SegmentReport(
        segment=ev["segment"][:, 1:],
        n_points=ev["n"],
        reason=tuple("" if c < 0 else REJECTIONS[c] for c in ev["reason"]),
        centre=ev["centre"],
        radius=ev["radius"],
    )


def detect_log(log: Log, config: DetectorConfig = DetectorConfig()) -> Log:
    """Replace a log's landmark observations by the posts detected in its scans.

    Parameters
    ----------
    log : Log
        A log with lidar scans (``log.scans``); their ``sigma`` is the range
        noise given to the detector.
    config : DetectorConfig

    Returns
    -------
    Log
        The same run (odometry, truth, true landmarks, scans, world) whose
        observations are the detections of each scan, at the scan's step, with
        ``obs_id = -1`` (the association is unknown). ``obs_extra`` holds per
        detection ``"q_rr"``, ``"q_rb"``, ``"q_bb"`` (its covariance ``Q``,
        [m^2, m rad, rad^2]; see :func:`detection_covariances`), ``"radius"``
        [m], ``"n_points"``, ``"quality"``, and ``"beam_start"``,
        ``"beam_stop"`` (its segment, see :func:`segment_scan`). The log's
        ``Q`` is the element-wise median of the detections' covariances (a
        representative one), its ``max_range`` the detector's (at most the
        lidar's) and its ``fov`` the scan's. ``meta["detector"]`` records the
        configuration and ``meta["observations"]`` where the observations come
        from.
    """
    scans = log.scans
    if scans is None:
        raise ValueError("detect_log needs a log with lidar scans (log.scans is None)")
    sigma = float(scans.sigma)
    dets = detect_scans(scans.angles, scans.ranges, config, sigma=sigma)
    counts = np.array([len(d) for d in dets], dtype=np.int64)

    def cat(name: str, empty: tuple[int, ...]) -> NDArray:
        parts = [getattr(d, name) for d in dets if len(d)]
        return np.concatenate(parts) if parts else np.zeros(empty)

    z, Q, seg = cat("z", (0, 2)), cat("Q", (0, 2, 2)), cat("segment", (0, 2))
    if Q.shape[0]:
        Q_rep = np.median(Q, axis=0)
        if not np.all(np.linalg.eigvalsh(Q_rep) > 0):
            Q_rep = np.diag(np.diag(Q_rep))
    else:
        Q_rep = np.diag([sigma**2, (2.0 * np.pi / scans.angles.size) ** 2])
    extra = {
        "q_rr": Q[:, 0, 0].copy(),
        "q_rb": Q[:, 0, 1].copy(),
        "q_bb": Q[:, 1, 1].copy(),
        "radius": cat("radius", (0,)).astype(float),
        "n_points": cat("n_points", (0,)).astype(float),
        "quality": cat("quality", (0,)).astype(float),
        "beam_start": seg[:, 0].astype(float),
        "beam_stop": seg[:, 1].astype(float),
    }
    fov = 2.0 * np.pi if is_full_turn(scans.angles) else float(np.ptp(scans.angles))
    meta = {
        **log.meta,
        "detector": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()},
        "observations": "posts detected in the lidar scans (solutions.detection.detect_log)",
    }
    return make_log(
        source=log.source,
        t=log.t,
        u=log.u,
        initial_pose=log.initial_pose,
        obs_step=np.repeat(scans.step, counts),
        obs_z=z,
        obs_id=np.full(z.shape[0], UNKNOWN_ID, dtype=np.int64),
        alpha=log.alpha,
        Q=Q_rep,
        truth=log.truth,
        landmark_id=log.landmark_id,
        landmark_xy=log.landmark_xy,
        max_range=min(float(config.max_range), float(scans.max_range)),
        fov=fov,
        scans=scans,
        world=log.world,
        meta=meta,
        obs_extra=extra,
    )


def detection_covariances(log: Log) -> NDArray[np.float64]:
    """The per-detection covariances ``(K, 2, 2)`` stored by :func:`detect_log` in ``obs_extra``."""
    missing = [k for k in ("q_rr", "q_rb", "q_bb") if k not in log.obs_extra]
    if missing:
        raise ValueError(f"the log has no per-detection covariances (obs_extra lacks {', '.join(missing)}); use detect_log")
    rr, rb, bb = (log.obs_extra[k] for k in ("q_rr", "q_rb", "q_bb"))
    return np.stack([np.stack([rr, rb], axis=-1), np.stack([rb, bb], axis=-1)], axis=-2)
