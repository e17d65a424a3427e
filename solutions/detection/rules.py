"""Which segments are posts: the rejection rules (step 3 of the detector).

A segment is rejected by the first rule of :data:`REJECTIONS` it fails. The
first three are decided from the scan alone (:func:`screen_segments`), so that
no circle is fitted to them; the others need the segment's circle
(:func:`classify_segment`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solutions.detection.config import DetectorConfig
from solutions.detection.fits import fit_corner, fit_line
from solutions.detection.segments import is_full_turn, scan_points, with_scan_index

__all__ = ["REJECTIONS", "screen_segments", "classify_segment", "rejection_codes"]

#: Why a segment was rejected, in the order the rules are applied.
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
    "dull",  # with intensity: no beam at least min_intensity bright (screened first; last to keep the codes)
)


def rejection_codes(verdicts: ArrayLike) -> NDArray[np.int64]:
    """Verdicts (``""`` or a rule of :data:`REJECTIONS`) as indices into :data:`REJECTIONS`, ``-1`` for ``""``."""
    v = np.asarray(verdicts, dtype=str)
    return np.select([v == name for name in REJECTIONS], list(range(len(REJECTIONS))), -1).astype(np.int64)


def screen_segments(angles: ArrayLike, ranges: ArrayLike, segments: ArrayLike, config: DetectorConfig) -> tuple[str, ...]:
    """The rules decided before any circle is fitted: too few points, too large, hidden.

    Parameters
    ----------
    angles : (B,) array_like, [rad]
    ranges : (B,) or (S, B) array_like, [m]
        One scan or a stack.
    segments : (K, 2) or (K, 3) array_like of int
        ``[start, stop)`` of one scan's segments, or ``[scan, start, stop)``
        of a stack's (see :mod:`solutions.detection.segments`).
    config : DetectorConfig
        ``min_points``, ``max_diameter`` and ``reject_hidden``.

    Returns
    -------
    tuple of K str
        ``""`` for a segment worth fitting, else the first rule it fails:
        ``"too_few_points"`` (fewer than ``min_points`` beams),
        ``"too_large"`` (end points farther apart than ``max_diameter``: a
        wall, a box face) or ``"hidden"`` (with ``reject_hidden``: next to
        nearer beams at both ends, so something stands in front of it on both
        sides, as for a piece of wall seen between two posts; a post stands in
        front of its background, so at least one of its edges is free). A
        missing return is farther than anything.
    """
    a = np.asarray(angles, dtype=float)
    r, seg = with_scan_index(ranges, segments)
    B = r.shape[1]
    circular = is_full_turn(a)
    row, start, stop = seg[:, 0], seg[:, 1], seg[:, 2]
    first, last = start, (stop - 1) % B
    chord = np.hypot(*(scan_points(a[last], r[row, last]) - scan_points(a[first], r[row, first])).T)
    r = np.where(np.isfinite(r), r, np.inf)
    hidden_before = r[row, (start - 1) % B] < r[row, first]
    hidden_after = r[row, stop % B] < r[row, last]
    if not circular:
        hidden_before &= start > 0
        hidden_after &= stop < B
    failed = [
        ("too_few_points", stop - start < config.min_points),
        ("too_large", chord > config.max_diameter),
        ("hidden", hidden_before & hidden_after & bool(config.reject_hidden)),
    ]
    return tuple(np.select([f for _, f in failed], [name for name, _ in failed], "").tolist())


def classify_segment(
    points: ArrayLike,
    centre: ArrayLike,
    radius: ArrayLike,
    rss: ArrayLike,
    config: DetectorConfig,
    sigma: float,
    mask: ArrayLike | None = None,
) -> str | NDArray[np.str_]:
    """Whether a segment is a post, from its circle; if not, the first rule it fails.

    Parameters
    ----------
    points : (n, 2) array_like, [m], robot frame, in beam order
        One segment's points; or a padded batch ``(K, L, 2)`` with ``mask``.
    centre : (2,) array_like, radius : float, rss : float
        The segment's circle (``fit_segment``), ``nan`` if none was fitted;
        ``(K, 2)``, ``(K,)``, ``(K,)`` for a batch.
    config : DetectorConfig
    sigma : float, [m], the range noise
    mask : (K, L) array_like of bool or None
        Which points are real (a padded batch); ``None``: all.

    Returns
    -------
    str, or (K,) ndarray of str for a batch
        ``""`` for a post, else ``"straight"`` (no circle, or a line fits
        about as well: ``line_rss - rss < straight_chi2 sigma^2``), ``"corner"``
        (two lines fit much better: ``rss - corner_rss > corner_chi2
        sigma^2``, where both pieces have at least 2 points), ``"poor_fit"``
        (``rss > max_fit_rms^2 sigma^2 n``), ``"radius"`` (outside
        ``[min_radius, max_radius]``), ``"in_front"`` (the centre is not
        farther than the points' mean range: a post's visible arc faces the
        sensor) or ``"too_far"`` (centre beyond ``max_range``).
    """
    p = np.asarray(points, dtype=float)
    m = np.ones(p.shape[:-1], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    K = p.shape[:-2]  # () for one segment
    c = np.asarray(centre, dtype=float).reshape(K + (2,))
    radius = np.asarray(radius, dtype=float).reshape(K)
    rss = np.asarray(rss, dtype=float).reshape(K)
    n = m.sum(axis=-1)
    s2 = sigma**2
    rss_line = fit_line(p, m)[1]
    rss_corner, n_min = fit_corner(p, m)
    distance = np.hypot(c[..., 0], c[..., 1])
    mean_range = np.sum(np.hypot(p[..., 0], p[..., 1]) * m, axis=-1) / n
    failed = [  # in the order of the rules; the first one that fails decides
        ("straight", ~np.isfinite(rss) | (rss_line - rss < config.straight_chi2 * s2)),
        ("corner", (n_min >= 2) & (rss - rss_corner > config.corner_chi2 * s2)),
        ("poor_fit", rss > config.max_fit_rms**2 * s2 * n),
        ("radius", (radius < config.min_radius) | (radius > config.max_radius)),
        ("in_front", distance <= mean_range),
        ("too_far", distance > config.max_range),
    ]
    verdict = np.select([f for _, f in failed], [name for name, _ in failed], "")
    return str(verdict) if verdict.ndim == 0 else verdict
