"""Scoring a landmark detector (lesson 4) against the simulator's ground truth.

The simulator's lidar scans record which landmark each beam hit
(``LidarScans.hit_id``); for scans without that record (real data) the beams
are labelled from the true poses and landmark positions instead
(:func:`hit_id_from_geometry`), so scoring always needs ground truth."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import point_from_range_bearing, range_bearing, wrap_angle
from sim.log import HIT_NOTHING, HIT_STRUCTURE, Log
from sim.metrics._common import _frozen, _rmse
from sim.metrics.map import map_error


#: Default range bins [m] of :func:`detection_metrics` (the last bin is open).
DETECTION_RANGE_BINS = (0.0, 2.0, 4.0, 6.0, 8.0)

#: ``DetectionMetrics.match`` of a detection that was not scored (beyond
#: ``max_range``, or at a step without ground truth).
NOT_SCORED = -2


@dataclass(frozen=True, eq=False)
class DetectionMetrics:
    """How well detections found the true landmarks (see :func:`detection_metrics`).

    Counts are over (scan, landmark) pairs and (scan, detection) pairs: a
    landmark seen in 100 scans counts 100 times.

    Attributes
    ----------
    precision : float
        Correct detections / scored detections (``nan`` if none).
    recall : float
        Eligible landmarks found / eligible landmarks (``nan`` if none).
    n_detections : int
        Scored detections: range at most ``max_range``, at a step with truth.
    n_true_positive : int
        Scored detections matched to a true landmark (at most one per landmark
        and scan; a second detection of the same landmark is a false positive).
    n_false_positive : int
    n_eligible : int
        (scan, landmark) pairs the detector should find: the landmark was hit
        by at least ``min_beams`` beams of the scan and its true range is at
        most ``max_range``.
    n_found : int
        Eligible pairs matched by a detection.
    median_error, rmse_error, max_error : float, [m]
        Distance between a true positive's centre (placed with the true pose)
        and its landmark's true position; ``nan`` if there are no true positives.
    errors : (n_true_positive,) ndarray, [m]
    mean_nees : float
        Average of ``nu^T Q^-1 nu`` over the true positives, ``nu`` the
        range-bearing innovation against the truth (bearing wrapped); about 2
        for consistent covariances. ``nan`` if no ``Q`` was given.
    median_radius_error : float, [m]
        Median of ``|radius - true radius|`` over the true positives, if radii
        were given and the log's world records ``landmark_radius``; else ``nan``.
    match : (K,) ndarray of int
        Per detection: the matched landmark id, ``-1`` for a false positive,
        :data:`NOT_SCORED` (``-2``) for a detection that was not scored.
    bins : (nb + 1,) ndarray, [m]
        Range bin edges; the last edge is ``inf``.
    bin_precision, bin_recall, bin_median_error : (nb,) ndarray
        Per bin; detections are binned by their measured range, eligible
        landmarks by their true range. ``nan`` for an empty bin.
    bin_n_detections, bin_n_eligible : (nb,) ndarray of int
    few_beams : int
        The split between poles hit by few beams and by more (see below).
    recall_few, recall_many : float
        Recall over the eligible (scan, landmark) pairs whose landmark was hit
        by at most ``few_beams`` beams of the scan, and by more.
    precision_few, precision_many : float
        Precision of the scored detections whose segment has at most
        ``few_beams`` beams, and more (``nan`` without segments).
    n_eligible_few, n_detections_few : int
        Eligible pairs and scored detections of the few-beam class.
    method : str
        ``"hit_id"`` (detections labelled by the beams of their segments) or
        ``"nearest"`` (optimal assignment to the true landmarks within ``gate``).
    max_range : float, [m]
    min_beams : int
    gate : float, [m]
    """

    precision: float
    recall: float
    n_detections: int
    n_true_positive: int
    n_false_positive: int
    n_eligible: int
    n_found: int
    median_error: float
    rmse_error: float
    max_error: float
    errors: NDArray[np.float64]
    mean_nees: float
    median_radius_error: float
    match: NDArray[np.int64]
    bins: NDArray[np.float64]
    bin_precision: NDArray[np.float64]
    bin_recall: NDArray[np.float64]
    bin_median_error: NDArray[np.float64]
    bin_n_detections: NDArray[np.int64]
    bin_n_eligible: NDArray[np.int64]
    method: str
    max_range: float
    min_beams: int
    gate: float
    few_beams: int = 2
    recall_few: float = float("nan")
    recall_many: float = float("nan")
    precision_few: float = float("nan")
    precision_many: float = float("nan")
    n_eligible_few: int = 0
    n_detections_few: int = 0


def _ratio(a: float, b: float) -> float:
    return float(a) / float(b) if b else float("nan")


def hit_id_from_geometry(log: Log, tolerance: float = 0.1) -> NDArray[np.int32]:
    """What each beam of ``log.scans`` hit, worked out from the ground truth.

    A beam's end point, placed with the true pose of its scan, that lies
    within ``tolerance`` of a true landmark's surface (its centre plus the
    world's ``landmark_radius``, 0 if not recorded) is labelled with that
    landmark (the nearest, if several); any other return is
    :data:`~sim.log.HIT_STRUCTURE`, and a beam without return (``inf``) or of
    a scan without a true pose is :data:`~sim.log.HIT_NOTHING`. This stands in
    for ``LidarScans.hit_id`` where the data has no per-beam truth.

    Parameters
    ----------
    log : Log
        With lidar scans, true landmarks and true poses (with headings) at
        the scans' steps.
    tolerance : float, [m]
        Largest distance of an end point from a landmark's surface; cover the
        range noise and the error of the true poses.

    Returns
    -------
    (S, B) ndarray of int32
        Labels as ``LidarScans.hit_id`` holds them.

    Raises
    ------
    ValueError
        If the log has no scans, no true landmarks, or no true pose with a
        heading at any scan.
    """
    scans = log.scans
    if scans is None:
        raise ValueError("labelling beams needs a log with lidar scans")
    if log.landmark_id.size == 0:
        raise ValueError("labelling beams needs a log with true landmarks (landmark_id, landmark_xy)")
    if not tolerance > 0:
        raise ValueError(f"tolerance must be positive, got {tolerance}")
    pose = log.truth[scans.step]
    known = np.isfinite(pose).all(axis=1)
    if not known.any():
        raise ValueError("labelling beams needs true poses with headings at the scans' steps; this log has none")
    r_world = log.world.get("landmark_radius") if isinstance(log.world, dict) else None
    radius = np.broadcast_to(np.asarray(0.0 if r_world is None else r_world, dtype=float), log.landmark_id.shape)
    S, B = scans.ranges.shape
    N = log.landmark_id.size
    labels = np.full((S, B), HIT_NOTHING, dtype=np.int32)
    rows = np.flatnonzero(known)
    chunk = max(1, 4_000_000 // max(B * N, 1))
    for a in range(0, rows.size, chunk):
        s = rows[a : a + chunk]
        r = scans.ranges[s].astype(float)
        ret = np.isfinite(r)
        end = point_from_range_bearing(pose[s][:, None, :], np.stack([np.where(ret, r, 0.0), np.broadcast_to(scans.angles, r.shape)], axis=-1))
        gap = np.linalg.norm(end[:, :, None, :] - log.landmark_xy[None, None], axis=-1) - radius
        near = np.argmin(np.abs(gap), axis=-1)
        on = ret & (np.take_along_axis(np.abs(gap), near[..., None], axis=-1)[..., 0] <= tolerance)
        labels[s] = np.where(on, log.landmark_id[near], np.where(ret, HIT_STRUCTURE, HIT_NOTHING))
    return labels


def detection_metrics(
    log: Log,
    step: ArrayLike,
    z: ArrayLike,
    *,
    segment: ArrayLike | None = None,
    Q: ArrayLike | None = None,
    radius: ArrayLike | None = None,
    max_range: float = 8.0,
    min_beams: int = 3,
    gate: float = 0.5,
    range_bins: Sequence[float] = DETECTION_RANGE_BINS,
    few_beams: int = 2,
    hit_tolerance: float = 0.1,
) -> DetectionMetrics:
    """Precision, recall and centre error of landmark detections in a log's scans.

    Every detection is scored in the scan it came from, against the landmarks
    that scan actually saw:

    - *Eligible* landmarks of a scan are those hit by at least ``min_beams``
      of its beams (``log.scans.hit_id``, or where the scans have none, beams
      labelled by :func:`hit_id_from_geometry` with ``hit_tolerance``) whose
      true range from the true pose is at most ``max_range``; recall is the
      fraction of them found.
    - A detection is *scored* if its range is at most ``max_range`` (and the
      step has a true pose). With ``segment``, it is labelled with the most
      frequent ``hit_id`` of its segment's beams; a landmark label whose
      centre lies within ``gate`` of that landmark is a candidate match. Without
      ``segment``, detections and true landmarks are paired by optimal
      assignment within ``gate`` (:func:`map_error`). Of several candidates
      for one landmark in one scan the closest is the true positive; all other
      scored detections are false positives. A match with a landmark that is
      not eligible (e.g. hit by fewer beams) still counts as correct for the
      precision.

    Parameters
    ----------
    log : Log
        With lidar scans, ground-truth poses and true landmarks (e.g. a
        recorded simulation).
    step : (K,) array_like of int
        Log step of each detection; each must be a step with a scan.
    z : (K, 2) array_like, ``(range [m], bearing [rad])``
        Detected centres in the robot frame.
    segment : (K, 2) array_like of int or None
        ``[start, stop)`` beam indices of each detection's segment, taken
        modulo the number of beams (``stop`` may exceed it for a segment
        across the seam of a full-turn scan).
    Q : (K, 2, 2) array_like or None, [m^2, m rad, rad^2]
        Covariance of each ``z``, for the NEES.
    radius : (K,) array_like or None, [m]
        Detected radii, for the radius error.
    max_range : float, [m]
    min_beams : int
    gate : float, [m]
        Largest centre error of a match.
    range_bins : sequence of float, [m]
        Increasing bin edges starting at 0; a last bin up to ``inf`` is added.
    hit_tolerance : float, [m]
        Used only for scans without ``hit_id``: see :func:`hit_id_from_geometry`.
    few_beams : int
        Landmarks hit by at most this many beams of a scan (thin or far poles),
        and detections from segments of at most this many beams, are scored
        apart as well (``recall_few``, ``precision_few``; use ``min_beams=1``
        to count them at all).

    Returns
    -------
    DetectionMetrics

    Raises
    ------
    ValueError
        If the log has no scans or no true landmarks, on shape mismatches, or
        if a detection's step has no scan.
    """
    scans = log.scans
    if scans is None:
        raise ValueError("detection_metrics needs a log with lidar scans (the ground truth is in scans.hit_id)")
    if log.landmark_id.size == 0:
        raise ValueError("detection_metrics needs a log with true landmarks")
    if scans.hit_id is None and not np.isfinite(log.truth[scans.step]).all(axis=1).any():
        raise ValueError("detection_metrics needs ground truth: these scans have no hit_id (real data), so their beams are "
                         "labelled from the true poses and landmarks, and the log has no true pose with a heading at any scan")
    hit_id = scans.hit_id if scans.hit_id is not None else hit_id_from_geometry(log, hit_tolerance)
    step = np.asarray(step, dtype=np.int64).reshape(-1)
    K = step.shape[0]
    z = np.asarray(z, dtype=float).reshape(-1, 2) if K else np.zeros((0, 2))
    if z.shape != (K, 2):
        raise ValueError(f"z must have shape ({K}, 2) to match step, got {z.shape}")
    if not np.isfinite(z).all():
        raise ValueError("z holds nan or inf values")
    if segment is not None:
        segment = np.asarray(segment, dtype=np.int64).reshape(-1, 2) if K else np.zeros((0, 2), np.int64)
        if segment.shape != (K, 2) or np.any(segment[:, 1] <= segment[:, 0]):
            raise ValueError(f"segment must have shape ({K}, 2) with start < stop")
    if Q is not None:
        Q = np.asarray(Q, dtype=float).reshape(-1, 2, 2) if K else np.zeros((0, 2, 2))
        if Q.shape != (K, 2, 2):
            raise ValueError(f"Q must have shape ({K}, 2, 2), got {Q.shape}")
    if radius is not None:
        radius = np.asarray(radius, dtype=float).reshape(-1)
        if radius.shape != (K,):
            raise ValueError(f"radius must have shape ({K},), got {radius.shape}")
    edges = np.asarray(range_bins, dtype=float)
    if edges.ndim != 1 or edges.size < 1 or edges[0] != 0 or np.any(np.diff(edges) <= 0):
        raise ValueError("range_bins must be increasing edges starting at 0")
    edges = np.concatenate([edges, [np.inf]])
    if not (max_range > 0 and gate > 0 and int(min_beams) == min_beams and min_beams >= 1):
        raise ValueError("max_range and gate must be positive and min_beams a positive integer")
    if not (int(few_beams) == few_beams and few_beams >= 1):
        raise ValueError(f"few_beams must be a positive integer, got {few_beams!r}")
    scan_of = np.searchsorted(scans.step, step)
    if K and (np.any(scan_of >= scans.step.size) or np.any(scans.step[np.minimum(scan_of, scans.step.size - 1)] != step)):
        raise ValueError("every detection's step must be a step with a lidar scan")

    lm_id, lm_xy = log.landmark_id, log.landmark_xy
    N = lm_id.size
    order = np.argsort(lm_id)
    sorted_id = lm_id[order]

    def row_of(ids: NDArray[np.int64]) -> NDArray[np.int64]:
        """Row in ``landmark_id`` of each id, ``-1`` for ids that are no landmark."""
        pos = np.minimum(np.searchsorted(sorted_id, ids), N - 1)
        return np.where(sorted_id[pos] == ids, order[pos], -1)

    true_radius = None
    r_world = log.world.get("landmark_radius") if isinstance(log.world, dict) else None
    if radius is not None and r_world is not None:
        true_radius = np.broadcast_to(np.asarray(r_world, dtype=float), lm_id.shape)

    S, B = scans.ranges.shape
    nb = edges.size - 1
    # Ground truth per scan: which landmarks were hit by how many beams, and how far they were.
    pose_s = log.truth[scans.step]
    truth_ok = np.isfinite(pose_s[:, :2]).all(axis=1)
    if np.any(truth_ok & ~np.isfinite(pose_s[:, 2])):
        raise ValueError("detection_metrics needs true headings at the scans' steps")
    hit_row = np.where(hit_id >= 0, row_of(hit_id.astype(np.int64)), -1)
    s_idx = np.broadcast_to(np.arange(S)[:, None], hit_row.shape)
    counts = np.bincount((s_idx * N + hit_row)[hit_row >= 0], minlength=S * N).reshape(S, N)
    true_r = np.full((S, N), np.inf)
    true_r[truth_ok] = range_bearing(pose_s[truth_ok][:, None, :], lm_xy[None, :, :])[..., 0]
    eligible = (counts >= min_beams) & (true_r <= max_range) & truth_ok[:, None]

    # Candidate landmark of each scored detection.
    pose_d = pose_s[scan_of] if K else np.zeros((0, 3))
    scored = truth_ok[scan_of] & (z[:, 0] <= max_range) if K else np.zeros(0, bool)
    xy = point_from_range_bearing(np.where(scored[:, None], pose_d, 0.0), z)
    cand = np.full(K, -1, dtype=np.int64)
    if segment is not None and K:
        n = segment[:, 1] - segment[:, 0]
        j = np.arange(int(n.max()))
        inside = j < n[:, None]
        cls = hit_row[scan_of[:, None], (segment[:, :1] + j) % B]
        cls = np.where(cls >= 0, cls, N)  # every beam on something else votes "no landmark"
        votes = np.zeros((K, N + 1), dtype=np.int64)
        np.add.at(votes, (np.broadcast_to(np.arange(K)[:, None], cls.shape)[inside], cls[inside]), 1)
        label = np.argmax(votes, axis=1)
        cand = np.where(label < N, label, -1)
    elif K:
        for s in np.unique(scan_of[scored]):
            d = np.flatnonzero(scored & (scan_of == s))
            m = map_error(xy[d], lm_xy, max_distance=gate)
            cand[d[m.est_index]] = m.truth_index
    dist = np.full(K, np.inf)
    has = scored & (cand >= 0)
    dist[has] = np.hypot(*(xy[has] - lm_xy[cand[has]]).T)
    has &= dist <= gate
    # Of several candidates for one landmark in one scan, the closest is the true positive.
    c_idx = np.flatnonzero(has)
    c_idx = c_idx[np.lexsort((dist[c_idx], cand[c_idx], scan_of[c_idx]))]
    key = scan_of[c_idx] * N + cand[c_idx]
    tp_idx = c_idx[np.concatenate([[True], key[1:] != key[:-1]])] if c_idx.size else c_idx
    match = np.full(K, NOT_SCORED, dtype=np.int64)
    match[scored] = -1
    match[tp_idx] = lm_id[cand[tp_idx]]
    tp = match >= 0
    found = np.zeros((S, N), dtype=bool)
    found[scan_of[tp_idx], cand[tp_idx]] = True
    found &= eligible
    elig_r = true_r[eligible]
    found_r = true_r[found]
    few = eligible & (counts <= few_beams)
    n_seg = segment[:, 1] - segment[:, 0] if segment is not None else np.zeros(K, np.int64)
    det_few = scored & (n_seg <= few_beams)
    det_many = scored & (n_seg > few_beams)

    errors = dist[tp]
    nees_tp = np.full(int(tp.sum()), np.nan)
    if Q is not None and tp.any():
        nu = z[tp] - range_bearing(pose_d[tp], lm_xy[cand[tp]])
        nu[:, 1] = wrap_angle(nu[:, 1])
        nees_tp = np.einsum("ni,ni->n", nu, np.linalg.solve(Q[tp], nu[:, :, None])[:, :, 0])
    rad_tp = np.abs(radius[tp] - true_radius[cand[tp]]) if true_radius is not None else np.zeros(0)
    det_bin = np.clip(np.digitize(z[:, 0], edges) - 1, 0, nb - 1)
    b_det = np.bincount(det_bin[scored], minlength=nb)
    b_tp = np.bincount(det_bin[tp], minlength=nb)
    b_el = np.histogram(elig_r, edges)[0]
    b_fd = np.histogram(found_r, edges)[0]
    b_err = np.array([np.median(dist[tp & (det_bin == b)]) if np.any(tp & (det_bin == b)) else np.nan for b in range(nb)])
    has = errors.size > 0
    return DetectionMetrics(
        precision=_ratio(tp.sum(), scored.sum()),
        recall=_ratio(found_r.size, elig_r.size),
        n_detections=int(scored.sum()),
        n_true_positive=int(tp.sum()),
        n_false_positive=int(scored.sum() - tp.sum()),
        n_eligible=int(elig_r.size),
        n_found=int(found_r.size),
        median_error=float(np.median(errors)) if has else float("nan"),
        rmse_error=_rmse(errors),
        max_error=float(np.max(errors)) if has else float("nan"),
        errors=_frozen(errors),
        mean_nees=float(np.mean(nees_tp)) if Q is not None and has else float("nan"),
        median_radius_error=float(np.median(rad_tp)) if true_radius is not None and has else float("nan"),
        match=_frozen(match, np.int64),
        bins=_frozen(edges),
        bin_precision=_frozen([_ratio(t, d) for t, d in zip(b_tp, b_det)]),
        bin_recall=_frozen([_ratio(f, e) for f, e in zip(b_fd, b_el)]),
        bin_median_error=_frozen(b_err),
        bin_n_detections=_frozen(b_det, np.int64),
        bin_n_eligible=_frozen(b_el, np.int64),
        method="hit_id" if segment is not None else "nearest",
        max_range=float(max_range),
        min_beams=int(min_beams),
        gate=float(gate),
        few_beams=int(few_beams),
        recall_few=_ratio((found & few).sum(), few.sum()),
        recall_many=_ratio((found & ~few).sum(), (eligible & ~few).sum()),
        precision_few=_ratio((tp & det_few).sum(), det_few.sum()) if segment is not None else float("nan"),
        precision_many=_ratio((tp & det_many).sum(), det_many.sum()) if segment is not None else float("nan"),
        n_eligible_few=int(few.sum()),
        n_detections_few=int(det_few.sum()) if segment is not None else 0,
    )


def log_detection_metrics(
    detected: Log,
    *,
    max_range: float = 8.0,
    min_beams: int = 3,
    gate: float = 0.5,
    range_bins: Sequence[float] = DETECTION_RANGE_BINS,
    hit_tolerance: float = 0.1,
    few_beams: int = 2,
) -> DetectionMetrics:
    """:func:`detection_metrics` of a log whose observations are detections.

    Reads the observations' steps and ``z``, and from ``obs_extra`` (as the
    reference detector's ``detect_log`` writes them) the segments (``"beam_start"``,
    ``"beam_stop"``), covariances (``"q_rr"``, ``"q_rb"``, ``"q_bb"``) and
    ``"radius"`` where present. The other parameters are those of
    :func:`detection_metrics`.
    """
    ex = detected.obs_extra
    segment = Q = radius = None
    if "beam_start" in ex and "beam_stop" in ex:
        segment = np.stack([ex["beam_start"], ex["beam_stop"]], axis=-1).astype(np.int64)
    if all(k in ex for k in ("q_rr", "q_rb", "q_bb")):
        rr, rb, bb = ex["q_rr"], ex["q_rb"], ex["q_bb"]
        Q = np.stack([np.stack([rr, rb], axis=-1), np.stack([rb, bb], axis=-1)], axis=-2)
    if "radius" in ex:
        radius = ex["radius"]
    return detection_metrics(
        detected,
        detected.obs_step(),
        detected.obs_z,
        segment=segment,
        Q=Q,
        radius=radius,
        max_range=max_range,
        min_beams=min_beams,
        gate=gate,
        range_bins=range_bins,
        hit_tolerance=hit_tolerance,
        few_beams=few_beams,
    )


def format_detection_table(m: DetectionMetrics, *, title: str | None = None) -> str:
    """Render :class:`DetectionMetrics` as a plain-text table: all ranges, then per range bin.

    Returns
    -------
    str
        Columns: range bin [m], eligible landmarks, recall, detections,
        precision, median centre error [cm]; then the overall RMSE, NEES and
        matching rule.
    """

    def pct(x: float) -> str:
        return "-" if np.isnan(x) else f"{x:.3f}"

    def cm(x: float) -> str:
        return "-" if np.isnan(x) else f"{100 * x:.1f}"

    header = ["range [m]", "eligible", "recall", "detections", "precision", "median err [cm]"]
    body = [["all", str(m.n_eligible), pct(m.recall), str(m.n_detections), pct(m.precision), cm(m.median_error)]]
    for b in range(m.bins.size - 1):
        lo, hi = m.bins[b], m.bins[b + 1]
        name = f"{lo:g}-{hi:g}" if np.isfinite(hi) else f"{lo:g}+"
        body.append(
            [
                name,
                str(m.bin_n_eligible[b]),
                pct(m.bin_recall[b]),
                str(m.bin_n_detections[b]),
                pct(m.bin_precision[b]),
                cm(m.bin_median_error[b]),
            ]
        )
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        return "  ".join([cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]).rstrip()

    out = [] if title is None else [title]
    out += [line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in body]
    extra = f"centre error RMSE {cm(m.rmse_error)} cm, max {cm(m.max_error)} cm"
    if not np.isnan(m.mean_nees):
        extra += f"; mean NEES {m.mean_nees:.2f} (2 dof)"
    if not np.isnan(m.median_radius_error):
        extra += f"; median radius error {cm(m.median_radius_error)} cm"
    out.append(extra)
    if m.n_eligible_few or m.n_detections_few:
        out.append(
            f"hit by at most {m.few_beams} beams: {m.n_eligible_few} eligible, recall {pct(m.recall_few)}; "
            f"{m.n_detections_few} detections, precision {pct(m.precision_few)}. "
            f"More beams: recall {pct(m.recall_many)}, precision {pct(m.precision_many)}"
        )
    out.append(
        f"eligible: hit by >= {m.min_beams} beams within {m.max_range:g} m; "
        f"matched by {'segment hit ids' if m.method == 'hit_id' else 'nearest landmark'} within {m.gate:g} m"
    )
    return "\n".join(out)
