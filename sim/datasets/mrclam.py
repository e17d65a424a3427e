"""Loader of the UTIAS Multi-Robot Cooperative Localization and Mapping data set (MR.CLAM).

K. Y. K. Leung, Y. Halpern, T. D. Barfoot, H. H. T. Liu, "The UTIAS
multi-robot cooperative localization and mapping dataset", International
Journal of Robotics Research 30(8), 969-974, 2011.

Five robots drive among 15 barcoded cylindrical landmarks; each robot logs
commanded velocities (``RobotN_Odometry.dat``, ``time v omega``, about
67 Hz) and camera range-bearing sightings of barcodes
(``RobotN_Measurement.dat``, ``time barcode range bearing``); a Vicon system
gives the robots' true poses (``RobotN_Groundtruth.dat``, ``time x y theta``)
and the landmarks' true positions (``Landmark_Groundtruth.dat``,
``subject x y sx sy``). ``Barcodes.dat`` maps subject numbers to barcodes:
subjects 1-5 are the robots, 6-20 the landmarks.

How the log is made
-------------------
Time span
    From the first time at which both odometry and Vicon truth exist to the
    last such time (Robot1 of Dataset6: Vicon stops after 772 s while its
    odometry runs on to 900 s). ``Log.t`` is in seconds from that start; the
    Unix time of the start is ``meta["time_origin_unix"]``.
Sensing steps (default, ``step_dt=None``)
    One step at each measurement time, so that a sighting is used at the pose
    where it was taken and nothing has to be corrected. Sightings logged
    within ``merge_dt`` (10 ms) of the first sighting of a group share one
    step: the camera reports the barcodes of one frame with time stamps a
    millisecond or two apart, and over 10 ms the robot moves at most 1 mm
    and turns at most 6 mrad. Where two steps are more than ``max_gap``
    (0.5 s) apart, evenly spaced steps without observations are inserted, so
    that no odometry increment spans a long, curved stretch of path (the
    measurement gaps reach 50 s). A step is also placed at the start and the
    end of the time span.
Sensing steps with ``step_dt``
    A fixed-rate grid; each sighting is assigned to its nearest step and used
    uncorrected, which misplaces it by up to ``step_dt / 2`` of motion (at
    0.4 rad/s and ``step_dt = 0.2`` s, up to 0.04 rad of bearing). Offered
    for lessons that want a regular clock; the default is more faithful.
Odometry
    Each velocity record holds until the next one (the robots execute the
    last command); the pieces are integrated exactly as circular arcs
    (:func:`sim.datasets.adapter.integrate_unicycle`) and the increments are
    :func:`sim.geometry.relative_motion` of the integrated poses at the steps.
Truth
    Vicon poses interpolated linearly at each step (heading on the circle),
    ``nan`` where the two bracketing Vicon samples are more than
    ``truth_max_gap`` (0.5 s) apart. ``initial_pose`` is the truth at step 0,
    so the estimate lives in the Vicon frame and the landmark truth applies.
Observations
    Barcodes are mapped to subjects; sightings of the other robots (subjects
    1-5) and of barcodes that map to no subject (misreads) are dropped and
    counted in ``meta["dropped"]``, as are sightings outside the time span.
    Landmark ids are the subject numbers (6-20). Bearings are wrapped.
Noise (``alpha=None``, ``Q=None``: estimated from this robot's own data)
    ``Q``: the residuals of the kept sightings against the range and bearing
    predicted from the Vicon pose and the landmark truth are heavy-tailed
    (mostly ranges that are too short); ``Q = diag(s_r^2, s_b^2)`` with the
    robust (median absolute deviation) standard deviations of the range and
    bearing residuals. ``alpha``: non-negative least-squares fit of the
    squared residuals of the odometry increments against the Vicon
    increments at the same steps to the model's variances
    (:func:`sim.datasets.adapter.fit_alpha`). Both, with the residual
    statistics, are recorded in ``meta["noise"]``. Pass ``alpha`` or ``Q`` to
    override. The values depend on the step scheme (``alpha`` is per step).
    Dataset6 Robot1 with the default steps: ``Q`` standard deviations
    0.079 m and 0.011 rad (plain standard deviations 0.12 m and 0.019 rad;
    18 % of the sightings lie beyond three robust standard deviations, so a
    filter may want a larger ``Q`` or outlier gating), and
    ``alpha = (0.12, 0.26, 0.013, 0.015)``. Over 2 s windows the robots
    drive 5-9 % less far and turn 5-30 % less than commanded (Robot1: 5 %
    and 5 %), and the commands act about 0.2 s after their time stamps
    (see ``command_delay``; with 0.2 s the fit gives
    ``alpha = (0.040, 0.11, 0.0064, 0.015)``).
Calibration held apart
    The noise estimates above, and the corrections ``command_delay``,
    ``odometry_scale``, ``range_is_depth`` and ``range_scale``, fitted to the
    truth of the run that a filter is then scored on, are fitted to the
    answer. :func:`calibrate_mrclam` fits all of them to the truth of other
    robots; ``load_mrclam(folder, r, **calibrate_mrclam(folder, others).loader_options())``
    loads robot ``r`` with them (``benchmarks/bench_fastslam.py real`` reports
    both, in sample and held apart).
Drift
    Dead reckoning of Dataset6 Robot1 ends 8.3 m from the Vicon truth after
    760 s (Robot2: 3.6 m, Robot3: 4.9 m, Robot4: 3.2 m, Robot5: 2.2 m after
    about 885 s).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.datasets._common import DatasetError, check_time, data_line, read_table, require_file, require_folder
from sim.datasets.adapter import (
    assign_steps,
    fit_alpha,
    integrate_unicycle,
    interpolate_poses,
    landmark_observations,
    odometry_from_poses,
    robust_std,
    step_times,
)
from sim.geometry import range_bearing, wrap_angle
from sim.log import Log, make_log

__all__ = ["load_mrclam", "calibrate_mrclam", "MrclamCalibration", "CITATION", "ROBOT_SUBJECTS"]

CITATION = (
    "K. Y. K. Leung, Y. Halpern, T. D. Barfoot, H. H. T. Liu, 'The UTIAS multi-robot cooperative "
    "localization and mapping dataset', International Journal of Robotics Research 30(8):969-974, 2011. "
    "http://asrl.utias.utoronto.ca/datasets/mrclam/"
)

#: Subject numbers of the five robots; the other subjects are landmarks.
ROBOT_SUBJECTS = (1, 2, 3, 4, 5)

_WHAT = "MR.CLAM"


def load_mrclam(
    folder: str | Path,
    robot: int = 1,
    *,
    step_dt: float | None = None,
    max_gap: float = 0.5,
    merge_dt: float = 0.01,
    truth_max_gap: float = 0.5,
    command_delay: float = 0.0,
    odometry_scale: tuple[float, float] = (1.0, 1.0),
    range_is_depth: bool = False,
    range_scale: float = 1.0,
    alpha: ArrayLike | None = None,
    Q: ArrayLike | None = None,
) -> Log:
    """Load one robot of one MR.CLAM data set as a :class:`~sim.log.Log`.

    See the module docstring for how steps, increments, truth and noise are made.

    Parameters
    ----------
    folder : str or Path
        An ``MRCLAM_DatasetN`` folder.
    robot : int
        Robot number, 1..5.
    step_dt : float or None, [s]
        ``None``: a step at every measurement time (plus fillers); otherwise a
        fixed step period, measurements assigned to the nearest step.
    max_gap : float, [s]
        Longest interval between steps when ``step_dt`` is ``None``.
    merge_dt : float, [s]
        Sightings this close to the first of a group share a step.
    truth_max_gap : float, [s]
        Longest Vicon gap across which the truth is interpolated.
    command_delay : float, [s]
        Delay between a velocity command's time stamp and its execution:
        record ``i`` is taken to act from ``t_i + command_delay``. The default
        uses the records as logged. On Dataset6 the increments agree best
        with Vicon at about 0.2 s for all five robots (the RMS error of the
        rotation per 0.25 s step drops by 35-50%, e.g. Robot1 from 0.019 to
        0.012 rad), while the sightings agree best with Vicon at no time shift.
    odometry_scale : (2,) float
        Factors ``(k_v, k_omega)`` applied to the commanded forward speed and
        turn rate. The default uses the records as logged. On Dataset6 the
        robots drive and turn about 5-6 % less than commanded (robust fits
        over 1-4 s windows, each of the five robots: ``k_v`` 0.92-0.97,
        ``k_omega`` 0.92-0.97).
    range_is_depth : bool
        Read each logged range as the landmark's depth along the camera's
        optical axis (what a camera that measures distance from the apparent
        size of a barcode reports) and convert it to the range
        ``depth / cos(bearing)``. The default uses the ranges as logged. On
        Dataset6 the logged ranges are 3-5 % too long straight ahead and
        8-10 % too short at the edges of the image (bearing +-0.5 rad), the
        same pattern on all five robots, which ``cos(bearing)`` explains: with
        the conversion and ``range_scale`` the relative range error drops from
        3-5 % to about 1 % (robust standard deviation) and the sightings
        beyond 8 % vanish.
    range_scale : float
        The logged ranges are divided by this factor (after the depth
        conversion, if any). Dataset6: 1.039 (fitted on robots 2-5 with
        ``range_is_depth``; the robots' own values are 1.02-1.06).
    alpha : (4,) array_like or None
        Motion noise; ``None`` estimates it against this robot's Vicon truth
        (in sample; :func:`calibrate_mrclam` fits it on other robots).
    Q : (2, 2) array_like or None, [m^2, rad^2]
        Measurement noise; ``None`` estimates it against this robot's truth.

    Returns
    -------
    Log
        ``source = "mrclam:MRCLAM_DatasetN/RobotR"``.

    Raises
    ------
    DatasetError
        Missing files, malformed lines (file and line named), decreasing times,
        no time span where both odometry and truth exist.
    """
    folder = Path(folder)
    if robot not in ROBOT_SUBJECTS:
        raise ValueError(f"robot must be one of {ROBOT_SUBJECTS}, got {robot!r}")
    folder = require_folder(folder, _WHAT)
    if step_dt is not None and not step_dt > 0:
        raise ValueError(f"step_dt must be positive, got {step_dt!r}")
    if not np.isfinite(command_delay):
        raise ValueError(f"command_delay must be finite, got {command_delay!r}")
    if not (np.isfinite(range_scale) and range_scale > 0):
        raise ValueError(f"range_scale must be positive, got {range_scale!r}")
    k_v, k_omega = (float(k) for k in odometry_scale)
    if not (np.isfinite(k_v) and np.isfinite(k_omega) and k_v > 0 and k_omega > 0):
        raise ValueError(f"odometry_scale must be two positive factors, got {odometry_scale!r}")
    if not (max_gap > 0 and merge_dt >= 0 and truth_max_gap > 0):
        raise ValueError("max_gap and truth_max_gap must be positive and merge_dt non-negative")

    f_bar = require_file(folder, "Barcodes.dat", _WHAT)
    f_lm = require_file(folder, "Landmark_Groundtruth.dat", _WHAT)
    f_odo = require_file(folder, f"Robot{robot}_Odometry.dat", _WHAT)
    f_meas = require_file(folder, f"Robot{robot}_Measurement.dat", _WHAT)
    f_gt = require_file(folder, f"Robot{robot}_Groundtruth.dat", _WHAT)

    barcodes = read_table(f_bar, 2, what=_WHAT, min_rows=1)
    lm = read_table(f_lm, 5, what=_WHAT, min_rows=1)
    odo = read_table(f_odo, 3, what=_WHAT, min_rows=2)
    meas = read_table(f_meas, 4, what=_WHAT, min_rows=1)
    gt = read_table(f_gt, 4, what=_WHAT, min_rows=1)
    for table, path in ((odo, f_odo), (meas, f_meas), (gt, f_gt)):
        check_time(table[:, 0], path, what=_WHAT)

    # barcode -> subject
    for table, path, cols in ((barcodes, f_bar, (0, 1)), (lm, f_lm, (0,)), (meas, f_meas, (1,))):
        v = table[:, cols]
        frac = np.flatnonzero(((v != np.round(v)) | (np.abs(v) >= 2**31)).any(axis=1))
        if frac.size:
            raise DatasetError(f"{_WHAT}: {path}, line {data_line(path, frac[0])}: subject and barcode numbers must be integers (below 2^31)")
    code_to_subject: dict[int, int] = {}
    for row, (subject, code) in enumerate(barcodes.astype(np.int64)):
        if int(code) in code_to_subject:
            raise DatasetError(f"{_WHAT}: {f_bar}, line {data_line(f_bar, row)}: barcode {int(code)} is listed twice")
        code_to_subject[int(code)] = int(subject)
    landmark_id = lm[:, 0].astype(np.int64)
    _, first = np.unique(landmark_id, return_index=True)
    if len(first) != len(landmark_id):
        row = int(np.setdiff1d(np.arange(len(landmark_id)), first)[0])
        raise DatasetError(f"{_WHAT}: {f_lm}, line {data_line(f_lm, row)}: landmark subject {int(landmark_id[row])} is listed twice")

    odo[:, 0] += command_delay
    odo[:, 1] *= k_v
    odo[:, 2] *= k_omega
    # time span where both odometry and truth exist
    t_start = max(odo[0, 0], gt[0, 0])
    t_end = min(odo[-1, 0], gt[-1, 0])
    if not t_end > t_start:
        raise DatasetError(f"{_WHAT}: the odometry ({f_odo}) and the ground truth ({f_gt}) do not overlap in time")

    # classify the sightings
    codes = meas[:, 1].astype(np.int64)
    subject = np.array([code_to_subject.get(int(c), -1) for c in codes], dtype=np.int64)
    in_span = (meas[:, 0] >= t_start) & (meas[:, 0] <= t_end)
    is_robot = np.isin(subject, ROBOT_SUBJECTS)
    misread = subject < 0
    keep = in_span & ~is_robot & ~misread
    dropped = {
        "robot_sightings": int(np.sum(is_robot & in_span)),
        "misreads": int(np.sum(misread & in_span)),
        "outside_time_span": int(np.sum(~in_span)),
    }
    tm = meas[keep, 0]
    if np.any(meas[keep, 2] < 0):
        i = int(np.flatnonzero(keep)[np.flatnonzero(meas[keep, 2] < 0)[0]])
        raise DatasetError(f"{_WHAT}: {f_meas}, line {data_line(f_meas, i)}: negative range {float(meas[i, 2])}")
    obs_z = landmark_observations(meas[keep, 2], meas[keep, 3])
    obs_id = subject[keep]
    if range_is_depth:
        behind = np.abs(obs_z[:, 1]) >= 0.5 * np.pi
        if behind.any():
            i = int(np.flatnonzero(keep)[np.flatnonzero(behind)[0]])
            raise DatasetError(f"{_WHAT}: {f_meas}, line {data_line(f_meas, i)}: bearing beyond +-pi/2; a depth needs the landmark in front of the camera")
        obs_z[:, 0] /= np.cos(obs_z[:, 1])
    obs_z[:, 0] /= range_scale

    # sensing steps
    if step_dt is None:
        t = step_times(t_start, t_end, tm, merge_dt=merge_dt, max_gap=max_gap)
        obs_step = assign_steps(t, tm)  # the group each sighting joined
    else:
        t = t_start + step_dt * np.arange(int(np.floor((t_end - t_start) / step_dt + 1e-9)) + 1)
        obs_step = assign_steps(t, tm, rule="nearest")
    order = np.argsort(obs_step, kind="stable")
    obs_step, obs_z, obs_id, tm = obs_step[order], obs_z[order], obs_id[order], tm[order]

    # odometry and truth at the steps
    poses = integrate_unicycle(odo[:, 0], odo[:, 1], odo[:, 2], t)
    u = odometry_from_poses(poses)
    truth = interpolate_poses(gt[:, 0], gt[:, 1:4], t, truth_max_gap)
    if not np.isfinite(truth[0]).all():
        raise DatasetError(f"{_WHAT}: {f_gt}: no ground truth at the start of the log (t = {t_start:.3f})")

    # noise: estimated against the truth unless given
    lm_xy = {int(i): xy for i, xy in zip(landmark_id, lm[:, 1:3])}
    noise = _estimate_noise(u, truth, obs_step, obs_z, obs_id, lm_xy)
    alpha_v = np.asarray(noise["alpha"] if alpha is None else alpha, dtype=float)
    Q_v = np.asarray(np.diag(np.square(noise["Q_std"])) if Q is None else Q, dtype=float)
    noise["alpha_source"] = "estimated" if alpha is None else "given"
    noise["Q_source"] = "estimated" if Q is None else "given"

    dataset = folder.resolve().name
    meta: dict[str, Any] = {
        "dataset": "mrclam",
        "citation": CITATION,
        "folder": dataset,
        "robot": robot,
        "time_origin_unix": float(t_start),
        "t_end_unix": float(t_end),
        "steps": "measurement times" if step_dt is None else f"fixed rate {step_dt} s",
        "step_dt": step_dt,
        "max_gap": max_gap,
        "merge_dt": merge_dt,
        "truth_max_gap": truth_max_gap,
        "command_delay": command_delay,
        "odometry_scale": [k_v, k_omega],
        "range_is_depth": bool(range_is_depth),
        "range_scale": float(range_scale),
        "n_measurement_records": int(meas.shape[0]),
        "n_odometry_records": int(odo.shape[0]),
        "dropped": dropped,
        "noise": noise,
    }
    return make_log(
        source=f"mrclam:{dataset}/Robot{robot}",
        t=t - t_start,
        u=u,
        initial_pose=truth[0],
        obs_step=obs_step,
        obs_z=obs_z,
        obs_id=obs_id,
        alpha=alpha_v,
        Q=Q_v,
        truth=truth,
        landmark_id=landmark_id,
        landmark_xy=lm[:, 1:3],
        max_range=float("inf"),
        fov=2.0 * np.pi,
        world={"name": f"UTIAS MR.CLAM {dataset}"},
        meta=meta,
    )


def _estimate_noise(
    u: NDArray[np.float64],
    truth: NDArray[np.float64],
    obs_step: NDArray[np.int64],
    obs_z: NDArray[np.float64],
    obs_id: NDArray[np.int64],
    lm_xy: dict[int, NDArray[np.float64]],
) -> dict[str, Any]:
    """Noise estimates and residual statistics of sightings and increments against the truth (JSON-able).

    Parameters
    ----------
    u : (T, 3) float
        Odometry increments of the log.
    truth : (T, 3) float
        Interpolated Vicon poses (``nan`` where unknown).
    obs_step : (K,) int
    obs_z : (K, 2) float, [m, rad]
    obs_id : (K,) int
    lm_xy : dict of int to (2,) float
        True landmark positions by subject.

    Returns
    -------
    dict
        ``Q_std`` (range [m], bearing [rad]), ``alpha``, the methods used and
        residual statistics (medians, plain standard deviations, fraction of
        sightings beyond 3 robust standard deviations).
    """
    out: dict[str, Any] = {}
    has = np.array([int(i) in lm_xy for i in obs_id], dtype=bool)
    pose = truth[obs_step]
    ok = has & np.isfinite(pose).all(axis=1)
    if ok.sum() >= 10:
        xy = np.array([lm_xy[int(i)] for i in obs_id[ok]])
        zhat = range_bearing(pose[ok], xy)
        er = obs_z[ok, 0] - zhat[:, 0]
        eb = wrap_angle(obs_z[ok, 1] - zhat[:, 1])
        s = [max(robust_std(er), _MIN_Q_STD[0]), max(robust_std(eb), _MIN_Q_STD[1])]
        out["Q_std"] = s
        out["Q_method"] = "1.4826 x median absolute deviation of the residuals against Vicon pose + landmark truth"
        out["residual_median"] = [float(np.median(er)), float(np.median(eb))]
        out["residual_median_abs"] = [float(np.median(np.abs(er))), float(np.median(np.abs(eb)))]
        out["residual_std"] = [float(np.std(er)), float(np.std(eb))]
        out["fraction_beyond_3_sigma"] = float(np.mean((np.abs(er) > 3 * s[0]) | (np.abs(eb) > 3 * s[1])))
        out["n_residuals"] = int(ok.sum())
    else:  # too little truth to estimate: fall back to the values measured on Dataset6 Robot1
        out["Q_std"] = list(_FALLBACK_Q_STD)
        out["Q_method"] = "fallback (fewer than 10 sightings with truth): the estimate of Dataset6 Robot1"
        out["n_residuals"] = int(ok.sum())
    u_true = np.full_like(u, np.nan)
    valid = np.isfinite(truth).all(axis=1)
    both = valid[1:] & valid[:-1]
    u_true[1:][both] = odometry_from_poses(truth)[1:][both]
    if both.sum() >= 20:
        out["alpha"] = [float(a) for a in fit_alpha(u[1:], u_true[1:])]
        out["alpha_method"] = "non-negative least squares of squared increment residuals against Vicon increments"
    else:
        out["alpha"] = list(_FALLBACK_ALPHA)
        out["alpha_method"] = "fallback (fewer than 20 increments with truth): the estimate of Dataset6 Robot1"
    return out


#: Used only when a robot has too little ground truth to estimate from: the
#: estimates for Dataset6 Robot1 with the default steps.
_FALLBACK_Q_STD = (0.079, 0.011)
_FALLBACK_ALPHA = (0.12, 0.26, 0.013, 0.015)
#: Floors of the estimated standard deviations (keep Q positive definite on noise-free input).
_MIN_Q_STD = (1e-3, 1e-4)



# ------------------------------------------------------------------ calibration
@dataclass(frozen=True)
class MrclamCalibration:
    """Loader settings fitted to the Vicon truth of some robots, to load *other* robots with.

    Attributes
    ----------
    command_delay : float, [s]
    odometry_scale : (k_v, k_omega)
    range_is_depth : bool
    range_scale : float
    alpha : (4,) float
    Q : ((2, 2)) float, [m^2, rad^2]
    fitted_on : str
        The data set and robots whose truth was used, e.g. ``"MRCLAM_Dataset6 robots 2, 3, 4, 5"``.
    """

    command_delay: float
    odometry_scale: tuple[float, float]
    range_is_depth: bool
    range_scale: float
    alpha: tuple[float, float, float, float]
    Q: tuple[tuple[float, float], tuple[float, float]]
    fitted_on: str

    def loader_options(self) -> dict[str, Any]:
        """Keyword arguments of :func:`load_mrclam` that apply this calibration."""
        return dict(command_delay=self.command_delay, odometry_scale=self.odometry_scale, range_is_depth=self.range_is_depth,
                    range_scale=self.range_scale, alpha=self.alpha, Q=self.Q)


def calibrate_mrclam(
    folder: str | Path,
    robots: Sequence[int],
    *,
    delays: ArrayLike = tuple(0.05 * np.arange(9)),
    window: float = 2.0,
    trim: float = 0.05,
) -> MrclamCalibration:
    """Fit the loader's corrections and noise to the Vicon truth of ``robots``.

    Score a filter on a robot that is *not* among ``robots`` (leave one out):
    settings fitted to the truth of the run being scored are fitted to the
    answer. Each quantity is pooled over the robots, in this order:

    1. ``command_delay``: the candidate of ``delays`` that minimises the squared
       residuals of the true heading change over ``window`` against the
       commanded one (with its least-squares scale).
    2. ``odometry_scale``: least-squares slopes (through zero) of the true
       heading change and distance travelled over ``window`` on the commanded
       ones, after dropping the ``trim`` fraction of largest residuals (Vicon
       dropouts and glitches).
    3. ``range_is_depth`` and ``range_scale``: the reading of the logged ranges
       (as ranges or as camera depths) whose relative residuals against the
       range predicted from Vicon and the landmark truth have the smaller robust
       spread; the scale is the median ratio of logged to predicted range.
    4. ``alpha`` and ``Q``: the loader's own estimates (see the module
       docstring) with these settings, averaged over the robots (``Q`` as root
       mean square standard deviations).

    Parameters
    ----------
    folder : str or Path
        An ``MRCLAM_DatasetN`` folder.
    robots : sequence of int
        The robots whose truth is used (1..5, at least one).
    delays : (n,) array_like, [s]
        Candidate command delays.
    window : float, [s]
        Length of the windows over which motion is compared.
    trim : float
        Fraction of the largest residuals dropped in the scale fits.

    Returns
    -------
    MrclamCalibration
    """
    folder = Path(folder)
    robots = tuple(int(r) for r in robots)
    if not robots or any(r not in ROBOT_SUBJECTS for r in robots) or len(set(robots)) != len(robots):
        raise ValueError(f"robots must be distinct robot numbers from {ROBOT_SUBJECTS}, got {robots!r}")
    cand = np.asarray(delays, dtype=float).reshape(-1)
    if not cand.size or not np.isfinite(cand).all():
        raise ValueError(f"delays must be finite candidate delays, got {delays!r}")
    if not window > 0 or not 0.0 <= trim < 0.5:
        raise ValueError(f"window must be positive and trim in [0, 0.5), got {window!r} and {trim!r}")

    def windows(d: float) -> list[NDArray[np.float64]]:
        """Per robot, ``(n, 4)``: commanded and true heading change and distance over each window."""
        out = []
        for r in robots:
            log = load_mrclam(folder, r, command_delay=d)
            out.append(_window_motion(log.t, log.dead_reckoning(), log.truth, window))
        return out

    def slope(c: NDArray[np.float64], g: NDArray[np.float64]) -> tuple[float, float]:
        """Least-squares slope of ``g`` on ``c`` through zero, refitted without the largest residuals; and the residual sum."""
        k = float(c @ g / max(c @ c, 1e-12))
        e = np.abs(g - k * c)
        keep = e <= np.quantile(e, 1.0 - trim) if len(e) else e.astype(bool)
        k = float(c[keep] @ g[keep] / max(c[keep] @ c[keep], 1e-12))
        return k, float(np.sum((g[keep] - k * c[keep]) ** 2))

    cost = []
    for d in cand:
        w = np.concatenate(windows(float(d)))
        cost.append(slope(w[:, 0], w[:, 1])[1])
    delay = float(cand[int(np.argmin(cost))])
    w = np.concatenate(windows(delay))
    k_omega = slope(w[:, 0], w[:, 1])[0]
    k_v = slope(w[:, 2], w[:, 3])[0]

    # range reading: ratios of logged to predicted ranges, as logged and as depths
    spread, scale = {}, {}
    for as_depth in (False, True):
        ratios = []
        for r in robots:
            log = load_mrclam(folder, r, command_delay=delay, odometry_scale=(k_v, k_omega), range_is_depth=as_depth)
            ratios.append(_range_ratios(log))
        q = np.concatenate(ratios)
        scale[as_depth] = float(np.median(q))
        spread[as_depth] = robust_std(q / scale[as_depth])
    depth = bool(spread[True] < spread[False])

    alphas, q_std = [], []
    for r in robots:
        log = load_mrclam(folder, r, command_delay=delay, odometry_scale=(k_v, k_omega), range_is_depth=depth, range_scale=scale[depth])
        alphas.append(log.meta["noise"]["alpha"])
        q_std.append(log.meta["noise"]["Q_std"])
    a1, a2, a3, a4 = (float(a) for a in np.mean(alphas, axis=0))
    s_r, s_b = (float(s) for s in np.sqrt(np.mean(np.square(q_std), axis=0)))
    return MrclamCalibration(
        command_delay=delay, odometry_scale=(float(k_v), float(k_omega)), range_is_depth=depth, range_scale=scale[depth],
        alpha=(a1, a2, a3, a4), Q=((s_r**2, 0.0), (0.0, s_b**2)),
        fitted_on=f"{folder.resolve().name} robot{'s' if len(robots) > 1 else ''} {', '.join(map(str, robots))}",
    )


def _window_motion(t: NDArray[np.float64], odo: NDArray[np.float64], truth: NDArray[np.float64], window: float) -> NDArray[np.float64]:
    """Commanded and true heading change and distance over consecutive windows, ``(n, 4)``.

    Columns: commanded heading change [rad], true heading change [rad],
    commanded distance [m], true distance [m] (straight-line displacement over
    the window). Windows whose ends have no truth are left out.
    """
    k = np.searchsorted(t, np.arange(t[0], t[-1], window))
    a, b = k[:-1], k[1:]
    ok = np.isfinite(truth[a]).all(axis=1) & np.isfinite(truth[b]).all(axis=1) & (b > a)
    a, b = a[ok], b[ok]
    return np.column_stack([
        wrap_angle(odo[b, 2] - odo[a, 2]), wrap_angle(truth[b, 2] - truth[a, 2]),
        np.hypot(*(odo[b, :2] - odo[a, :2]).T), np.hypot(*(truth[b, :2] - truth[a, :2]).T),
    ])


def _range_ratios(log: Log) -> NDArray[np.float64]:
    """Logged range over the range predicted from the truth at the sighting's step, for the sightings with truth."""
    xy = dict(zip(log.landmark_id.tolist(), log.landmark_xy))
    pose = log.truth[log.obs_step()]
    ok = np.isfinite(pose).all(axis=1) & np.isin(log.obs_id, log.landmark_id)
    if not ok.any():
        return np.zeros(0)
    r_hat = range_bearing(pose[ok], np.array([xy[int(i)] for i in log.obs_id[ok]]))[:, 0]
    return log.obs_z[ok, 0] / np.maximum(r_hat, 1e-6)
