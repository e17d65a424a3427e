"""A log whose landmark observations are the posts detected in its lidar scans."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import range_bearing, wrap_angle
from sim.log import UNKNOWN_ID, Log, make_log
from sim.metrics import log_detection_metrics
from solutions.detection.config import DetectorConfig
from solutions.detection.detector import detect_scans
from solutions.detection.segments import is_full_turn

__all__ = ["detect_log", "detection_covariances", "detection_noise"]


def detect_log(
    log: Log,
    config: DetectorConfig = DetectorConfig(),
    *,
    detector: Callable | None = None,
    Q: ArrayLike | None = None,
    view_range: float | None = None,
) -> Log:
    """Replace a log's landmark observations by the posts detected in its scans.

    Parameters
    ----------
    log : Log
        A log with lidar scans (``log.scans``); their ``sigma`` is the range
        noise given to the detector.
    config : DetectorConfig
    detector : callable or None
        ``detector(angles, ranges, config, sigma=...)`` for one scan, returning
        ``z (K, 2), Q (K, 2, 2), radius (K,), segments (K, 2)`` as
        :func:`~solutions.detection.detector.detect` does (e.g. a student's
        ``detect`` in lesson 4), run on every scan. ``None``: the kit's
        vectorised :func:`~solutions.detection.detector.detect_scans`, which
        also gives each detection's quality and uses the scans' intensities
        (with ``config.min_intensity``).
    Q : (2, 2) array_like or None, [m^2, m rad, rad^2]
        The log's measurement noise, for the filter: e.g. the error of the
        detections measured against the truth of another recording
        (:func:`detection_noise`). The fits' own covariances only know the
        range noise of the beams, not the lidar's bias, a pose's timing or a
        post that is not round. ``None``: the element-wise median of the
        detections' covariances.
    view_range : float or None, [m]
        The log's ``max_range``, the range within which the filter expects
        every mapped post to be observed: FastSLAM counts a miss against a
        mapped landmark within ``range_fraction`` of it that no observation
        matched, and looks for the landmark of an observation up to
        ``search_margin`` beyond it. Set it to where the detector still finds
        nearly every post, so that far posts it sometimes misses are not
        deleted. ``None``: the detector's ``max_range`` (at most the lidar's).

    Returns
    -------
    Log
        The same run (odometry, truth, true landmarks, scans, world) whose
        observations are the detections of each scan, at the scan's step, with
        ``obs_id = -1`` (the association is unknown). ``obs_extra`` holds per
        detection ``"q_rr"``, ``"q_rb"``, ``"q_bb"`` (its covariance ``Q``,
        [m^2, m rad, rad^2]; see :func:`detection_covariances`), ``"radius"``
        [m], ``"n_points"``, ``"beam_start"``, ``"beam_stop"`` (its segment, see
        :func:`~solutions.detection.segments.segment_scan`) and, from
        ``detect_scans``, ``"quality"``. The log's ``Q`` and ``max_range`` are
        as above, its ``fov`` the scan's. ``meta["detector"]`` records the
        configuration and ``meta["observations"]`` where the observations
        come from.
    """
    scans = log.scans
    if scans is None:
        raise ValueError("detect_log needs a log with lidar scans (log.scans is None)")
    if Q is not None:
        Q = np.asarray(Q, dtype=float)
        if Q.shape != (2, 2) or not np.isfinite(Q).all() or not np.allclose(Q, Q.T) or not np.all(np.linalg.eigvalsh(Q) > 0):
            raise ValueError(f"Q must be a symmetric positive definite (2, 2) matrix, got {Q.tolist()}")
    if view_range is not None and not float(view_range) > 0:
        raise ValueError(f"view_range must be positive, got {view_range!r}")
    sigma = float(scans.sigma)
    if detector is None:
        dets = detect_scans(scans.angles, scans.ranges, config, sigma=sigma, intensity=scans.intensity)
        found = [(d.z, d.Q, d.radius, d.segment) for d in dets]
        quality = [d.quality for d in dets]
    else:
        found = []
        for row in scans.ranges:
            z_k, Q_k, radius_k, seg_k = detector(scans.angles, row, config, sigma=sigma)
            found.append((np.asarray(z_k, dtype=float).reshape(-1, 2), np.asarray(Q_k, dtype=float).reshape(-1, 2, 2),
                          np.asarray(radius_k, dtype=float).reshape(-1), np.asarray(seg_k, dtype=np.int64).reshape(-1, 2)))
        quality = None
    counts = np.array([len(f[0]) for f in found], dtype=np.int64)

    def cat(parts: list[NDArray], empty: tuple[int, ...]) -> NDArray:
        parts = [p for p, k in zip(parts, counts) if k]
        return np.concatenate(parts) if parts else np.zeros(empty)

    z, Q_det, radius, seg = (cat([f[i] for f in found], e) for i, e in enumerate(((0, 2), (0, 2, 2), (0,), (0, 2))))
    if Q is not None:
        Q_rep = Q
    elif Q_det.shape[0]:
        Q_rep = np.median(Q_det, axis=0)
        if not np.all(np.linalg.eigvalsh(Q_rep) > 0):
            Q_rep = np.diag(np.diag(Q_rep))
    else:
        Q_rep = np.diag([sigma**2, (2.0 * np.pi / scans.angles.size) ** 2])
    extra = {
        "q_rr": Q_det[:, 0, 0].copy(),
        "q_rb": Q_det[:, 0, 1].copy(),
        "q_bb": Q_det[:, 1, 1].copy(),
        "radius": radius.astype(float),
        "n_points": (seg[:, 1] - seg[:, 0]).astype(float),
        "beam_start": seg[:, 0].astype(float),
        "beam_stop": seg[:, 1].astype(float),
    }
    if quality is not None:
        extra["quality"] = cat(quality, (0,)).astype(float)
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
        max_range=min(float(config.max_range), float(scans.max_range)) if view_range is None else float(view_range),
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


def detection_noise(detected: Log, *, max_range: float = 10.0, min_beams: int = 1, gate: float = 0.5) -> NDArray[np.float64]:
    """The measurement noise of a detector, measured against the truth of a recording.

    The second moment ``mean(nu nu^T)`` of the innovations ``nu = z - h(x,
    m)`` (bearing wrapped) of the detections that
    :func:`~sim.metrics.detection.log_detection_metrics` matches to a true
    landmark, from the true pose: it includes what the fits' covariances miss
    (the lidar's bias, the radius prior's error on thin posts). Measure it on
    a recording other than the one the filter runs on, and give it to
    :func:`detect_log` as ``Q``.

    Parameters
    ----------
    detected : Log
        From :func:`detect_log` on a log with ground truth.
    max_range, min_beams, gate
        As for :func:`~sim.metrics.detection.detection_metrics`.

    Returns
    -------
    (2, 2) ndarray, [m^2, m rad, rad^2]
    """
    m = log_detection_metrics(detected, max_range=max_range, min_beams=min_beams, gate=gate)
    tp = np.flatnonzero(m.match >= 0)
    if tp.size < 10:
        raise ValueError(f"detection_noise needs at least 10 detections matched to true landmarks, got {tp.size}")
    order = np.argsort(detected.landmark_id)
    xy = detected.landmark_xy[order[np.searchsorted(detected.landmark_id[order], m.match[tp])]]
    nu = detected.obs_z[tp] - range_bearing(detected.truth[detected.obs_step()[tp]], xy)
    nu[:, 1] = wrap_angle(nu[:, 1])
    return nu.T @ nu / tp.size
