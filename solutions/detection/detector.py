"""The post detector: a scan's segments, their circles, the rules, the measurements (steps 4 and 5).

:func:`detect` finds the posts in one scan with a loop over its segments (the
function lesson 4 provides, where it chains the students' functions); :func:`detect_scans` does the same for a
stack of scans in one vectorised pass over all their segments (what
:func:`~solutions.detection.logs.detect_log` uses), with the same functions on
padded batches. :func:`explain_segments` tells for every segment which rule
rejected it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincc

from solutions.detection.config import DetectorConfig
from solutions.detection.fits import CircleFit, circle_measurement, fit_circle, reflector_centre
from solutions.detection.rules import REJECTIONS, classify_segment, rejection_codes, screen_segments
from solutions.detection.segments import gather_segments, is_full_turn, scan_points, segment_scan, segment_scans

__all__ = ["Detections", "SegmentReport", "fit_segment", "detect", "detect_scans", "explain_segments"]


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
        :func:`~solutions.detection.segments.segment_scan`).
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
        ``[start, stop)`` beam indices (see :func:`~solutions.detection.segments.segment_scan`).
    n_points : (K,) ndarray of int
    reason : tuple of str, length K
        ``""`` for a detection, else the first rule of
        :data:`~solutions.detection.rules.REJECTIONS` it failed.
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


def fit_segment(points: ArrayLike, config: DetectorConfig, sigma: float, mask: ArrayLike | None = None) -> CircleFit:
    """The circle of a segment as the detector fits it: :func:`~solutions.detection.fits.fit_circle` with ``config``'s settings.

    Parameters
    ----------
    points : (n, 2) array_like, [m], robot frame
        One segment's points, or a padded batch ``(K, L, 2)`` with ``mask``.
    config : DetectorConfig
        ``radius_prior``, ``iterations``, ``algebraic`` and ``cos2_floor``.
    sigma : float, [m]
        The lidar's range noise.
    mask : (K, L) array_like of bool or None

    Returns
    -------
    CircleFit
    """
    return fit_circle(points, mask, sigma=sigma, radius_prior=config.radius_prior, iterations=config.iterations,
                      algebraic=config.algebraic, cos2_floor=config.cos2_floor)


def detect(
    angles: ArrayLike, ranges: ArrayLike, config: DetectorConfig = DetectorConfig(), *, sigma: float = 0.02
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Find posts in one scan: segment it, screen the segments, fit a circle to each other one, keep the posts, measure them.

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
        ``[start, stop)`` beams of each post's segment (as from ``segment_scan``).
    """
    r = np.asarray(ranges, dtype=float)
    B = r.size
    points = scan_points(angles, r)
    segments = segment_scan(r, config, circular=is_full_turn(angles))
    screened = screen_segments(angles, r, segments, config)  # too few points, too large, hidden: no circle needed
    found = []
    for (start, stop), rejected in zip(segments, screened):
        if rejected:
            continue
        p = points[np.arange(start, stop) % B]
        fit = fit_segment(p, config, sigma)
        if classify_segment(p, fit.centre, fit.radius, fit.rss, config, sigma) == "":
            z, Q = circle_measurement(fit.centre, fit.cov)
            found.append((z, Q, fit.radius, (start, stop)))
    if not found:
        return np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros((0, 2), dtype=np.int64)
    z, Q, radius, seg = zip(*found)
    return np.array(z), np.array(Q), np.array(radius, dtype=float), np.array(seg, dtype=np.int64)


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


def _evaluate(a: NDArray[np.float64], r: NDArray[np.float64], config: DetectorConfig, sigma: float,
              bright: NDArray[np.bool_] | None = None) -> dict[str, NDArray]:
    """Segment a stack of scans and apply every rule; arrays over all K segments.

    With ``bright`` (S, B), only segments with a bright beam are posts, a
    post may have a single beam, and nothing is hidden; one whose circle the
    rules reject, or that has too few beams for one, is measured by
    :func:`~solutions.detection.fits.reflector_centre` instead.
    """
    min_points = config.min_points
    if bright is not None:
        config = replace(config, reject_hidden=False)
    pts = scan_points(a, r)
    seg = segment_scans(r, config, circular=is_full_turn(a))
    K = seg.shape[0]
    n = seg[:, 2] - seg[:, 1]
    reason = rejection_codes(screen_segments(a, r, seg, config))
    if bright is not None:  # one or two reflector returns are a post too; no reflector return, no post
        ring = np.concatenate([np.zeros((bright.shape[0], 1)), np.cumsum(np.tile(bright, 2), axis=1)], axis=1)
        dull = ring[seg[:, 0], seg[:, 2]] == ring[seg[:, 0], seg[:, 1]]  # no bright beam in [start, stop)
        reason[reason == REJECTIONS.index("too_few_points")] = -1
        reason[dull] = REJECTIONS.index("dull")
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
    fit_idx = cand if bright is None else cand[n[cand] >= min_points]  # bright runs too short for a circle: below
    # Batches of similar length, so that padding costs little (one batch if small).
    if fit_idx.size == 0:
        groups = []
    elif fit_idx.size * int(n[fit_idx].max()) <= _BATCH_POINTS:
        groups = [fit_idx]
    else:
        size = np.maximum(4, 2 ** np.ceil(np.log2(n[fit_idx]))).astype(np.int64)
        groups = [fit_idx[size == L] for L in np.unique(size)]
    for idx in groups:
        P, mask = gather_segments(pts, seg[idx])
        fit = fit_segment(P, config, sigma, mask)
        reason[idx] = rejection_codes(classify_segment(P, fit.centre, fit.radius, fit.rss, config, sigma, mask))
        out["centre"][idx] = fit.centre
        out["radius"][idx] = fit.radius
        out["cov"][idx] = fit.cov
        out["rss"][idx] = fit.rss
        out["dof"][idx] = fit.dof
    if bright is not None and cand.size:
        _measure_reflectors(a, pts, seg, config, sigma, cand, out, min_points)
    return out


def _measure_reflectors(a, pts, seg, config, sigma, cand, out, min_points) -> None:
    """Measure the bright runs without an accepted circle from their beams (in place, see :func:`_evaluate`)."""
    n = seg[:, 2] - seg[:, 1]
    shape_rules = rejection_codes(["straight", "corner", "poor_fit", "radius", "in_front"])
    redo = cand[(n[cand] < min_points) | np.isin(out["reason"][cand], shape_rules)]
    if redo.size == 0:
        return
    prior = config.radius_prior
    if prior is None:
        prior = (0.5 * (config.min_radius + config.max_radius), 0.25 * (config.max_radius - config.min_radius))
    step = float(abs(a[-1] - a[0]) / max(a.size - 1, 1))
    P, mask = gather_segments(pts, seg[redo])
    near = np.nanmin(np.where(mask, np.hypot(P[..., 0], P[..., 1]), np.nan), axis=1)
    order = np.argsort(near)  # chunks of similar range: the model's cost grows with the beams a post can take
    for part in np.array_split(order, max(1, order.size // 64)):
        idx = redo[part]
        centre, cov, radius = reflector_centre(P[part], mask[part], sigma=sigma, radius_prior=prior, beam_step=step)
        far = np.hypot(centre[:, 0], centre[:, 1]) > config.max_range
        out["reason"][idx] = np.where(far, REJECTIONS.index("too_far"), -1)
        out["centre"][idx] = centre
        out["radius"][idx] = radius
        out["cov"][idx] = cov
        out["rss"][idx] = 0.0
        out["dof"][idx] = 0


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
    angles: ArrayLike,
    ranges: ArrayLike,
    config: DetectorConfig = DetectorConfig(),
    *,
    sigma: float = 0.02,
    chunk: int = 256,
    intensity: ArrayLike | None = None,
) -> list[Detections]:
    """Find posts in a stack of scans, vectorised over all their segments.

    The same posts as :func:`detect` on every scan (the same functions, on
    padded batches of segments), with more about each.

    1. Segment the scans (:func:`~solutions.detection.segments.segment_scan`).
    2. Screen the segments (:func:`~solutions.detection.rules.screen_segments`:
       at least ``min_points`` beams, end points at most ``max_diameter``
       apart, with ``reject_hidden`` a free edge).
    3. Fit a circle to each of the others (:func:`fit_segment`) and keep the
       posts (:func:`~solutions.detection.rules.classify_segment`).
    4. Measure them (:func:`~solutions.detection.fits.circle_measurement`).

    With ``intensity`` and ``config.min_intensity``, posts are reflectors:
    a segment without a beam at least that bright is rejected as ``"dull"``
    (before the other rules), one with such a beam may have fewer than
    ``min_points`` beams, and no segment is hidden (a reflector seen between
    nearer things is still one). A segment of at least ``min_points`` beams
    whose circle passes the rules is measured by that circle; the others (one
    or two beams, or a circle that the shape rules reject) by
    :func:`~solutions.detection.fits.reflector_centre` with the radius prior
    (the middle of ``[min_radius, max_radius]`` without one), quality 1.

    Parameters
    ----------
    angles : (B,) array_like, [rad]
        Beam angles in the robot frame, evenly spaced; a full turn is a ring.
    ranges : (S, B) array_like, [m]
        ``inf`` for no return.
    config : DetectorConfig
    sigma : float, [m]
        Standard deviation of the range noise (``LidarScans.sigma``; 2 cm in
        the lidar world).
    chunk : int
        Scans processed together (bounds the memory).
    intensity : (S, B) array_like or None
        Strength of each return (``LidarScans.intensity``); used only with
        ``config.min_intensity``.

    Returns
    -------
    list of S :class:`Detections`
        Each sorted by the segments' first beam.
    """
    a, r = _check_scans(angles, ranges, sigma)
    bright = None
    if intensity is not None and config.min_intensity is not None:
        bright = np.asarray(intensity, dtype=float) >= config.min_intensity
        if bright.shape != r.shape:
            raise ValueError(f"intensity must have the shape of ranges {r.shape}, got {bright.shape}")
    result: list[Detections] = []
    for lo in range(0, r.shape[0], max(int(chunk), 1)):
        part = r[lo : lo + chunk]
        ev = _evaluate(a, part, config, sigma, None if bright is None else bright[lo : lo + chunk])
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
        ``reason[k]`` is ``""`` exactly for the segments :func:`detect_scans` returns.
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
