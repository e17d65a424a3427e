"""A lidar scan as points, cut into segments at range jumps (steps 1 and 2 of the detector).

One scan is ``ranges (B,)`` over evenly spaced beam ``angles (B,)``; a full
turn is a ring (beam ``B - 1`` neighbours beam 0). A segment ``[start, stop)``
holds beams ``start, ..., stop - 1`` modulo ``B``; on a ring one segment may
run across the seam, with ``stop > B``. A stack of scans has segments
``[scan, start, stop)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solutions.detection.config import DetectorConfig

__all__ = [
    "scan_points",
    "is_full_turn",
    "find_breaks",
    "segment_scan",
    "segment_scans",
    "gather_segments",
    "with_scan_index",
]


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


def segment_scans(ranges: ArrayLike, config: DetectorConfig, *, circular: bool) -> NDArray[np.int64]:
    """The segments of a stack of scans: :func:`segment_scan` of each, with the scan's index.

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
    parts = [np.zeros((0, 3), dtype=np.int64)]
    for i, row in enumerate(r):
        seg = segment_scan(row, config, circular=circular)
        parts.append(np.concatenate([np.full((len(seg), 1), i, dtype=np.int64), seg], axis=1))
    return np.concatenate(parts)


def with_scan_index(data: ArrayLike, segments: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Per-beam ``data`` of a stack ``(S, B, ...)`` and segments ``[scan, start, stop)``; one scan's ``(B, ...)`` and ``(K, 2)`` become a stack of one."""
    data = np.asarray(data, dtype=float)
    seg = np.asarray(segments, dtype=np.int64)
    if seg.ndim == 2 and seg.shape[1] == 2:
        data = data[None]
        seg = np.concatenate([np.zeros((seg.shape[0], 1), np.int64), seg], axis=1)
    return data, seg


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
    if p.ndim == 2:
        p, seg = with_scan_index(p, np.asarray(segments, dtype=np.int64).reshape(-1, 2))
    else:
        seg = np.asarray(segments, dtype=np.int64)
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
