"""Loader of the Victoria Park data set (ASCII export of its tree detections, inputs and GPS).

J. Guivant, E. Nebot, "Optimization of the simultaneous localization and
map-building algorithm for real-time implementation", IEEE Transactions on
Robotics and Automation 17(3), 242-257, 2001; data set by J. Guivant and
E. Nebot, Australian Centre for Field Robotics, University of Sydney.

A utility car drives through Victoria Park (Sydney) with a SICK laser
scanner. ``measurements.dat`` holds the trees detected in the scans
(``time range bearing diameter``; the bearing runs from 0 to pi across the
scan, pi/2 straight ahead), ``inputs.dat`` the rear-wheel encoder speed and
the steering angle (``time speed steering``, 40 Hz), ``gps.dat`` the GPS
fixes (``time x y``; intermittent, the unit was failing).

How the log is made
-------------------
Time
    The export's three files share one time axis. ``gps.dat`` equals
    ``aa3_gpsx.mat`` with ``time = timeGps / 1000 - 20.967`` and
    ``inputs.dat`` equals ``aa3_dr.mat`` with ``time = time / 1000 - 20.967``
    (both checked record by record): the export subtracted the time of the
    first GPS fix (20.967 s on the vehicle's clock) from every stream, which
    is why the GPS axis "starts at its own first fix". No offset is applied.
    The laser time stamps cannot be checked against ``aa3_lsr2.mat`` (not
    included), but trees tracked between consecutive scans agree best with
    the dead reckoning within 0.1 s of no shift, and the GPS fixes agree
    best at no shift as well.
Car model (``info.txt``)
    Wheelbase ``L = 2.83`` m; the laser ``a = 0.95`` m ahead of the front
    axle and ``b = 0.5`` m to the left (``L + a = 3.78`` m ahead of the rear
    axle); the speed encoder on the rear left wheel, ``H = 0.76`` m left of
    the centre line, so the rear-axle centre speed is
    ``v_c = v / (1 - tan(steering) H / L)`` (the inner wheel of a left turn
    is slower). The rear-axle centre moves as a unicycle with speed ``v_c``
    and turn rate ``v_c tan(steering) / L``; each 40 Hz input record is held
    until the next and integrated exactly as an arc.
    Checked with FastSLAM against the GPS: the documented geometry fits
    far better than the laser to the right (``b = -0.5``), the encoder on
    the right wheel (``H = -0.76``) or the laser at the rear axle plus
    ``L - a`` (``a = -0.95``).
    The speed needs no scale: over 77 nearly straight 5 s stretches the GPS
    chord over the dead-reckoned one has a median of 1.003 (quartiles 0.984,
    1.010).
Steering calibration
    The steering readings are not the wheels' angle: the dead reckoning
    turns too little in curves and drifts steadily to the right of the GPS
    course. Both errors are systematic, and the motion noise of a particle
    filter cannot stand in for them: where few trees are in view (the
    northern excursions) the filter follows the odometry's heading, and the
    map it builds there is bent. The wheels' angle is taken as
    ``gain * steering + offset`` (:class:`SteeringCalibration`), fitted by
    :func:`fit_steering` to the GPS course changes of the first
    ``STEERING_FIT_TIME`` seconds only (``STEERING``), so that the rest of
    the run is held out from the fit, over lags of seconds: the turns are
    what the filter has to take from the odometry where it sees few trees,
    while the trees correct a slow drift (lags of minutes fit a smaller gain,
    and FastSLAM's path on the first ``STEERING_FIT_TIME`` seconds came out
    worse with it). ``benchmarks/bench_victoria.py --part odometry`` reports
    the fits and the dead reckoning's drift with and without the
    calibration (``benchmarks/RESULTS.md``, section ``victoria.odometry``).
Pose
    The log's pose is the LASER pose: position of the laser, heading of the
    car. Observations are then plain range-bearing from the pose:
    ``z = (range, bearing - pi/2)``, bearing wrapped.
Steps
    One step per laser scan with detections (unique ``measurements.dat``
    times), plus evenly spaced steps wherever two steps are more than
    ``max_gap`` (0.5 s) apart (scans without trees), plus the start (first
    input record; the one scan before it is dropped and counted) and the
    last input record. Increments are ``relative_motion`` of the integrated
    laser poses.
Start pose
    By default the laser's start pose in the GPS frame of ``gps.dat``, found
    by fitting the first ``gps_align_time`` (30 s) of dead reckoning to the
    GPS fixes (rigid fit, 0.9 m rms; the start pose comes out as
    (-1.2 m, -1.9 m, 4.1 degrees)), so that estimates and the GPS truth share
    a frame.
    ``align_to_gps=False`` starts at ``(0, 0, 0)`` instead; ``gps.dat`` is
    then only roughly aligned with the estimate (the exporter shifted and
    rotated the GPS by hand).
Truth
    GPS positions only (heading ``nan``), linearly interpolated at the steps
    that lie between two fixes at most ``gps_max_gap`` (0.5 s; the GPS runs
    at 5 Hz) apart, ``nan`` elsewhere - better than matching the nearest fix,
    which would misplace the truth by up to 0.1 s of motion (0.6 m at the
    car's top speed). The GPS antenna's position on the car is not
    documented: the truth is the antenna, the pose the laser.
Observations
    Unknown data association: ``obs_id`` all ``-1``, no landmark truth. The
    tree diameters [m] are kept in ``obs_extra["diameter"]``.
Range cut-off
    Detections farther than ``max_range`` (40 m by default; the laser itself
    reaches 80 m) are dropped and counted in ``meta["dropped"]``, and the
    log's ``max_range`` is this cut-off. 10 % of the detections lie beyond
    38.6 m (median 24 m). The log's ``max_range`` is where a filter's
    existence estimate expects to see a landmark, and that matters most:
    with the laser's 80 m a tree 60 m away that the detector (occlusion by
    other trunks, few beams on a far trunk) did not report counts as missed
    in every scan, so mapped trees are removed and mapped again as new
    ones, and the map never closes a loop. Among the cut-offs tried (30, 40,
    50 and 80 m, before the steering calibration) 40 m gave FastSLAM's path
    the smallest error against the GPS. How the kit's filter does on the
    whole run with these defaults: ``benchmarks/bench_victoria.py``
    (``benchmarks/RESULTS.md``, section ``victoria.filter``).
Noise
    No ground truth for the trees or the heading, so:
    ``Q``: trees were tracked from scan to scan (nearest neighbour, 1 m
    gate) in the world frame of the calibrated dead reckoning; the
    detections' range and bearing residuals against each track's mean
    position are short-term errors: what stays constant while a tree is
    passed (the estimated centre of an irregular trunk, which side of it the
    laser sees, the detector's fit) is not in them, and a filter with that
    ``Q`` is overconfident. ``Q_STD`` inflates them (more in range, where
    the trunk's radius enters, than in bearing). It was chosen among
    (0.2 m, 0.01 rad), (0.3 m, 0.015 rad) and (0.5 m, 0.03 rad), with the
    steering calibrated, by FastSLAM's error against the GPS of the first
    ``STEERING_FIT_TIME`` seconds, so that the rest of the run stays held
    out; the tighter
    bearing is what holds the heading where the car explores new ground.
    ``alpha``: calibrated against the GPS with the readings as they are:
    over windows of 30 s, the dead reckoning was rigidly aligned to the GPS
    on the window's first 5 s, and ``alpha`` sampled through the motion
    model (with the GPS's short-term scatter) matches the distribution of
    its distance from the GPS at the end of the window. Most of that drift
    came from the steering's bias, now calibrated; ``alpha`` was kept as an
    upper bound: a smaller heading noise per metre (``a2``) did not improve
    FastSLAM's path in a trial run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.datasets._common import DatasetError, check_time, data_line_numbers, read_table, require_file, require_folder
from sim.datasets.adapter import (
    assign_steps,
    integrate_unicycle,
    interpolate_points,
    landmark_observations,
    odometry_from_poses,
    sensor_poses,
    step_times,
)
from sim.geometry import wrap_angle
from sim.log import UNKNOWN_ID, Log, make_log

__all__ = ["load_victoria_park", "CarGeometry", "SteeringCalibration", "STEERING", "STEERING_FIT_TIME", "car_poses", "fit_steering", "gps_alignment", "CITATION", "ALPHA", "Q_STD", "MAX_RANGE", "LASER_RANGE"]

CITATION = (
    "J. Guivant, E. Nebot, 'Optimization of the simultaneous localization and map-building algorithm "
    "for real-time implementation', IEEE Transactions on Robotics and Automation 17(3):242-257, 2001. "
    "Victoria Park data set, Australian Centre for Field Robotics, University of Sydney."
)

_WHAT = "Victoria Park"

#: Motion noise ``(a1, a2, a3, a4)``, calibrated against the GPS (see the module docstring).
ALPHA = (0.001, 0.0003, 0.0005, 0.0)
#: Standard deviations of range [m] and bearing [rad] (see the module docstring).
Q_STD = (0.3, 0.015)
#: The laser's own maximum range [m] (``info.txt``: ranges above 80 m mean no reflection).
LASER_RANGE = 80.0
#: Default range cut-off of the detections [m] and the log's ``max_range`` (see the module docstring).
MAX_RANGE = 40.0


@dataclass(frozen=True)
class CarGeometry:
    """The car's dimensions (``info.txt``), all in metres.

    Attributes
    ----------
    L : float
        Wheelbase.
    a : float
        Laser ahead of the front axle.
    b : float
        Laser to the left of the centre line.
    H : float
        Speed encoder (rear left wheel) to the left of the centre line.
    """

    L: float = 2.83
    a: float = 0.95
    b: float = 0.5
    H: float = 0.76

    @property
    def laser_offset(self) -> NDArray[np.float64]:
        """Laser position in the rear-axle frame (x forward, y left), ``(2,)`` [m]."""
        return np.array([self.L + self.a, self.b])


@dataclass(frozen=True)
class SteeringCalibration:
    """The steering sensor's scale and zero: the wheels' angle is ``gain * steering + offset``.

    Attributes
    ----------
    gain : float
    offset : float, [rad]
        Positive turns the car to the left.
    """

    gain: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and self.gain > 0 and np.isfinite(self.offset)):
            raise ValueError(f"steering gain must be positive and offset finite, got {self.gain}, {self.offset}")

    def __call__(self, steering: NDArray[np.float64]) -> NDArray[np.float64]:
        """The wheels' steering angle [rad] for sensor readings ``steering`` [rad]."""
        return self.gain * np.asarray(steering, dtype=float) + self.offset


#: The steering calibration of the loader, fitted by :func:`fit_steering` to the GPS of the first
#: ``STEERING_FIT_TIME`` seconds (see the module docstring).
STEERING = SteeringCalibration(gain=1.055, offset=0.0063)
#: The end [s] of the stretch that ``STEERING`` was fitted on; later GPS fixes are held out.
STEERING_FIT_TIME = 750.0


def _ackermann(speed: NDArray[np.float64], steering: NDArray[np.float64], car: CarGeometry) -> tuple[NDArray, NDArray]:
    """Rear-axle centre speed [m/s] and turn rate [rad/s] from the encoder speed and the wheels' angle."""
    tan_s = np.tan(steering)
    v_c = speed / (1.0 - tan_s * car.H / car.L)
    return v_c, v_c * tan_s / car.L


def car_poses(
    t_inputs: NDArray[np.float64],
    speed: NDArray[np.float64],
    steering: NDArray[np.float64],
    t: NDArray[np.float64],
    car: CarGeometry = CarGeometry(),
    calibration: SteeringCalibration = SteeringCalibration(),
) -> NDArray[np.float64]:
    """Laser poses at times ``t`` by integrating the Ackermann model (start at the origin).

    Parameters
    ----------
    t_inputs : (n,) float, [s]
    speed : (n,) float, [m/s]
        Rear left wheel speed.
    steering : (n,) float, [rad]
        Steering sensor readings.
    t : (q,) float, [s], within the inputs' time span.
    car : CarGeometry
    calibration : SteeringCalibration
        Maps the readings to the wheels' angle (default: as read).

    Returns
    -------
    (q, 3) ndarray, laser poses [m, m, rad]; the rear axle starts at ``(0, 0, 0)``.
    """
    v_c, omega = _ackermann(speed, calibration(steering), car)
    return sensor_poses(integrate_unicycle(t_inputs, v_c, omega, t), car.laser_offset)


def fit_steering(
    t_inputs: NDArray[np.float64],
    speed: NDArray[np.float64],
    steering: NDArray[np.float64],
    gps: NDArray[np.float64],
    t_span: tuple[float, float],
    car: CarGeometry = CarGeometry(),
    *,
    chord: float = 2.0,
    min_chord: float = 5.0,
    lags: tuple[float, ...] = (10.0, 20.0),
    dt: float = 0.2,
) -> SteeringCalibration:
    """Fit the steering sensor's gain and offset to the GPS: its course changes against the dead reckoning's.

    The GPS is interpolated every ``dt`` seconds within ``t_span``; its course
    is the direction of each chord of ``chord`` seconds that is at least
    ``min_chord`` long (shorter ones are dominated by the GPS noise). For pairs
    of chords ``lags`` seconds apart, the change of course is the change of
    the car's heading between the chords' midpoints (unwrapped next to the
    dead reckoning's), which near a calibration is linear in a correction of
    it: ``gain * A + offset * B``, with ``A`` the dead reckoning's heading
    change and ``B`` the integral of ``v_c / L``. The
    least-squares correction, refitted without the pairs beyond three robust
    standard deviations (GPS jumps), is applied and the fit repeated until the
    correction is the identity.

    Parameters
    ----------
    t_inputs, speed, steering : (n,) float
        The input records (``inputs.dat``), [s], [m/s], [rad].
    gps : (g, 3) float
        GPS fixes ``(time [s], x [m], y [m])``.
    t_span : (float, float), [s]
        The stretch of time to fit on.
    car : CarGeometry
    chord, min_chord, dt : float, [s], [m], [s]
    lags : tuple of float, [s]
        Lags of seconds fit the turns, where a filter that sees few trees has
        to take its heading from the odometry; lags of minutes fit the slow
        drift better and the turns worse (a smaller gain).

    Returns
    -------
    SteeringCalibration
    """
    t = np.arange(max(t_span[0], t_inputs[0]), min(t_span[1], t_inputs[-1]) - chord, dt)
    n = int(round(chord / dt))
    xy = interpolate_points(gps[:, 0], gps[:, 1:3], t, 0.5)
    d = xy[n:] - xy[:-n]
    ok = np.isfinite(d[:, 0]) & (np.hypot(d[:, 0], d[:, 1]) >= min_chord)
    course = np.arctan2(d[:, 1], d[:, 0])
    mid = np.arange(len(d)) + n // 2
    pairs = []
    for lag in lags:
        m = int(round(lag / dt))
        i = np.flatnonzero(ok[:-m] & ok[m:])
        pairs.append(np.column_stack([i, i + m]))
    first, second = np.concatenate(pairs).T
    if len(first) < 10:
        raise DatasetError(f"{_WHAT}: too few GPS course pairs in {t_span} s to fit the steering")
    turned = wrap_angle(course[second] - course[first])
    held = np.diff(t_inputs)  # each record holds until the next: the heading integrals are piecewise linear
    cal = SteeringCalibration()
    for _ in range(50):
        v_c, omega = _ackermann(speed, cal(steering), car)
        A = np.interp(t, t_inputs, np.concatenate([[0.0], np.cumsum(omega[:-1] * held)]))
        B = np.interp(t, t_inputs, np.concatenate([[0.0], np.cumsum(v_c[:-1] / car.L * held)]))
        X = np.column_stack([A[mid[second]] - A[mid[first]], B[mid[second]] - B[mid[first]]])
        y = X[:, 0] + wrap_angle(turned - X[:, 0])  # the GPS's turn, unwrapped next to the dead reckoning's
        keep = np.ones(len(X), dtype=bool)
        for _ in range(20):
            gain, offset = np.linalg.lstsq(X[keep], y[keep], rcond=None)[0]
            res = np.abs(y - X @ (gain, offset))
            new = res <= 3.0 * 1.4826 * np.median(res[keep])
            if (new == keep).all():
                break
            keep = new
        cal = SteeringCalibration(gain=float(gain * cal.gain), offset=float(gain * cal.offset + offset))
        if abs(gain - 1.0) < 1e-6 and abs(offset) < 1e-8:
            break
    return cal


def _rigid_fit(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """Rotation angle and shift of the rigid motion that best maps points ``a`` onto ``b`` (least squares)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    S = (a - ca).T @ (b - cb)
    angle = float(np.arctan2(S[0, 1] - S[1, 0], S[0, 0] + S[1, 1]))
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    return angle, cb - R @ ca


def gps_alignment(
    poses: NDArray[np.float64], gps_xy: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """The start pose in the GPS frame from dead-reckoned poses matched to GPS positions.

    Parameters
    ----------
    poses : (n, 3) float
        Dead-reckoned poses (any start), [m, m, rad].
    gps_xy : (n, 2) float
        GPS positions at the same times; rows with ``nan`` are ignored.

    Returns
    -------
    start : (3,) ndarray
        ``poses[0]`` mapped into the GPS frame.
    rms : float, [m]
        Residual of the fit.
    """
    ok = np.isfinite(gps_xy).all(axis=1)
    if ok.sum() < 3:
        raise DatasetError(f"{_WHAT}: too few GPS fixes to align the start pose (pass align_to_gps=False)")
    angle, shift = _rigid_fit(poses[ok, :2], gps_xy[ok])
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    fitted = poses[ok, :2] @ R.T + shift
    rms = float(np.sqrt(np.mean(np.sum((fitted - gps_xy[ok]) ** 2, axis=1))))
    start = np.array([*(R @ poses[0, :2] + shift), float(wrap_angle(poses[0, 2] + angle))])
    return start, rms


def load_victoria_park(
    folder: str | Path,
    *,
    max_gap: float = 0.5,
    gps_max_gap: float = 0.5,
    align_to_gps: bool = True,
    gps_align_time: float = 30.0,
    max_range: float = MAX_RANGE,
    car: CarGeometry = CarGeometry(),
    steering: SteeringCalibration = STEERING,
) -> Log:
    """Load the Victoria Park ASCII export (``measurements.dat``, ``inputs.dat``, ``gps.dat``).

    See the module docstring for the model, frames, steps, truth and noise.

    Parameters
    ----------
    folder : str or Path
    max_gap : float, [s]
        Longest interval between steps.
    gps_max_gap : float, [s]
        Longest interval between two GPS fixes across which the truth is interpolated.
    align_to_gps : bool
        Start in the GPS frame (``True``) or at the origin.
    gps_align_time : float, [s]
        Length of the initial stretch fitted to the GPS for the start pose.
    max_range : float, [m]
        Detections farther away are dropped; the log's ``max_range``. At most
        ``LASER_RANGE`` (80 m).
    car : CarGeometry
    steering : SteeringCalibration
        The steering sensor's calibration (default: ``STEERING``, fitted to the
        GPS of the first ``STEERING_FIT_TIME`` seconds);
        ``SteeringCalibration()`` takes the readings as they are.

    Returns
    -------
    Log
        ``source = "victoria_park"``, ``obs_id`` all ``-1``,
        ``obs_extra["diameter"]`` [m], GPS truth (heading ``nan``).

    Raises
    ------
    DatasetError
        Missing file, malformed line (file and line named), decreasing times.
    """
    folder = require_folder(folder, _WHAT)
    if not (max_gap > 0 and gps_max_gap > 0 and gps_align_time > 0):
        raise ValueError("max_gap, gps_max_gap and gps_align_time must be positive")
    if not 0 < max_range <= LASER_RANGE:
        raise ValueError(f"max_range must be in (0, {LASER_RANGE}] m, got {max_range}")
    f_meas = require_file(folder, "measurements.dat", _WHAT)
    f_inp = require_file(folder, "inputs.dat", _WHAT)
    f_gps = require_file(folder, "gps.dat", _WHAT)
    meas = read_table(f_meas, 4, what=_WHAT, min_rows=1)
    inp = read_table(f_inp, 3, what=_WHAT, min_rows=2)
    gps = read_table(f_gps, 3, what=_WHAT)
    for table, path in ((meas, f_meas), (inp, f_inp), (gps, f_gps)):
        check_time(table[:, 0], path, what=_WHAT)
    bad = np.flatnonzero((meas[:, 1] < 0) | (meas[:, 3] < 0))
    if bad.size:
        line = data_line_numbers(f_meas)[int(bad[0])]
        raise DatasetError(f"{_WHAT}: {f_meas}, line {line}: negative range or diameter")

    t_start, t_end = float(inp[0, 0]), float(inp[-1, 0])
    in_span = (meas[:, 0] >= t_start) & (meas[:, 0] <= t_end)
    m = meas[in_span]
    t = step_times(t_start, t_end, np.unique(m[:, 0]), merge_dt=0.0, max_gap=max_gap)
    near = m[:, 1] <= max_range  # steps come from every scan, observations only from near detections
    m = m[near]
    obs_step = assign_steps(t, m[:, 0])
    obs_z = landmark_observations(m[:, 1], m[:, 2], bearing_offset=-np.pi / 2.0)

    poses = car_poses(inp[:, 0], inp[:, 1], inp[:, 2], t, car, steering)
    u = odometry_from_poses(poses)

    truth = np.full((len(t), 3), np.nan)
    if len(gps):
        truth[:, :2] = interpolate_points(gps[:, 0], gps[:, 1:3], t, gps_max_gap)

    meta: dict[str, Any] = {
        "dataset": "victoria_park",
        "citation": CITATION,
        "time": "seconds from the first GPS fix (20.967 s on the vehicle clock), shared by all files",
        "pose": "laser pose (laser position, car heading); truth is the GPS antenna position",
        "car": {"L": car.L, "a": car.a, "b": car.b, "H": car.H},
        "steering": {"gain": steering.gain, "offset": steering.offset},
        "max_gap": max_gap,
        "gps_max_gap": gps_max_gap,
        "n_measurement_records": int(meas.shape[0]),
        "n_input_records": int(inp.shape[0]),
        "n_gps_fixes": int(gps.shape[0]),
        "dropped": {"outside_time_span": int((~in_span).sum()), "beyond_max_range": int((~near).sum())},
        "noise": "Q from scan-to-scan tree tracks, alpha calibrated against GPS; see sim.datasets.victoria",
    }
    initial_pose = np.zeros(3)
    if align_to_gps:
        early = t <= t_start + gps_align_time
        initial_pose, rms = gps_alignment(poses[early], truth[early, :2])
        meta["gps_alignment"] = {"time": gps_align_time, "rms": rms, "start_pose": initial_pose.tolist()}
    return make_log(
        source="victoria_park",
        t=t,
        u=u,
        initial_pose=initial_pose,
        obs_step=obs_step,
        obs_z=obs_z,
        obs_id=np.full(len(obs_z), UNKNOWN_ID),
        alpha=np.array(ALPHA),
        Q=np.diag(np.square(Q_STD)),
        truth=truth,
        max_range=float(max_range),
        fov=np.pi,
        world={"name": "Victoria Park, Sydney"},
        meta=meta,
        obs_extra={"diameter": m[:, 3].copy()},
    )
