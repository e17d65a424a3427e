"""The post detector: a scan's segments, their circles, the rules, the measurements (steps 4 and 5).

:func:`detect` finds the posts in one scan with a loop over its segments (the
function lesson 4 provides, where it chains the students' functions); :func:`detect_scans` does the same for a
stack of scans in one vectorised pass over all their segments (what
:func:`~solutions.detection.logs.detect_log` uses), with the same functions on
padded batches. :func:`explain_segments` tells for every segment which rule
rejected it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincc

from solutions.detection.config import DetectorConfig
from solutions.detection.fits import CircleFit, circle_measurement, fit_circle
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


def _evaluate(a: NDArray[np.float64], r: NDArray[np.float64], config: DetectorConfig, sigma: float) -> dict[str, NDArray]:
    """Segment a stack of scans and apply every rule; arrays over all K segments."""
    pts = scan_points(a, r)
    seg = segment_scans(r, config, circular=is_full_turn(a))
    K = seg.shape[0]
    n = seg[:, 2] - seg[:, 1]
    reason = rejection_codes(screen_segments(a, r, seg, config))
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
    for idx in groups:
        P, mask = gather_segments(pts, seg[idx])
        fit = fit_segment(P, config, sigma, mask)
        reason[idx] = rejection_codes(classify_segment(P, fit.centre, fit.radius, fit.rss, config, sigma, mask))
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

    The same posts as :func:`detect` on every scan (the same functions, on
    padded batches of segments), with more about each.

    1. Segment the scans (:func:`~solutions.detection.segments.segment_scan`).
    2. Screen the segments (:func:`~solutions.detection.rules.screen_segments`:
       at least ``min_points`` beams, end points at most ``max_diameter``
       apart, with ``reject_hidden`` a free edge).
    3. Fit a circle to each of the others (:func:`fit_segment`) and keep the
       posts (:func:`~solutions.detection.rules.classify_segment`).
    4. Measure them (:func:`~solutions.detection.fits.circle_measurement`).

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

    Returns
    -------
    list of S :class:`Detections`
        Each sorted by the segments' first beam.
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
