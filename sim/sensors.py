"""The robot's sensors: wheel odometry, a range-bearing landmark sensor and a 2D lidar.

Each sensor has a frozen dataclass configuration and functions (or a small
class) that compute its readings; all noise comes from a
``numpy.random.Generator`` passed in by the caller. The parts that need the
PyBullet world (line of sight, lidar rays) take a :class:`sim.world.World`;
everything else is plain NumPy and can be used and tested without one.

Sensors sit at the robot's base frame origin (the pose logged as ground
truth) at a height ``height`` above the ground, looking along the robot's
heading; bearings and beam angles are counter-clockwise from straight ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import range_bearing, wrap_angle
from sim.log import HIT_NOTHING, UNKNOWN_ID
from sim.world import HuskyConfig, RayHits, World

__all__ = [
    "OdometryConfig",
    "WheelOdometry",
    "integrate_diff_drive",
    "wheel_travel",
    "LandmarkSensorConfig",
    "landmark_candidates",
    "measure_landmarks",
    "observe_landmarks",
    "LidarConfig",
    "beam_angles",
    "lidar_intensity",
    "lidar_scan",
]


# ------------------------------------------------------------------ odometry
@dataclass(frozen=True)
class OdometryConfig:
    """Wheel odometry of a skid-steered robot.

    Attributes
    ----------
    track_width : float, [m]
        Effective track width of the differential-drive model. For skid
        steering it is larger than the geometric track (0.571 m for the
        Husky) because the wheels slip sideways in turns.
    wheel_radius : float, [m]
        Nominal wheel radius that turns encoder angles into travel (default:
        the Husky's, :class:`sim.world.HuskyConfig`).
    sigma_travel : float, [sqrt(m)]
        Extra random-walk noise of each side's wheel travel: a travel ``d``
        is read as ``d + sigma_travel * sqrt(|d|) * n``, ``n ~ N(0, 1)``, so the
        error variance grows with the distance driven, independently of the
        update rate.
    scale_error : (float, float)
        Systematic relative error of the left and right travel (a wheel
        radius calibration error), e.g. ``(0.003, -0.002)``.
    """

    track_width: float = 1.0
    wheel_radius: float = HuskyConfig.wheel_radius
    sigma_travel: float = 0.0
    scale_error: tuple[float, float] = (0.0, 0.0)


def wheel_travel(d_angle: ArrayLike, wheel_radius: float) -> NDArray[np.float64]:
    """Left and right travel from wheel angle changes.

    Parameters
    ----------
    d_angle : (..., 4) array_like, [rad]
        Angle changes of the ``front_left, rear_left, front_right, rear_right`` wheels.
    wheel_radius : float, [m]

    Returns
    -------
    (..., 2) ndarray, [m]
        ``(left, right)``: radius times the mean angle change of each side.
    """
    d = np.asarray(d_angle, dtype=float)
    return wheel_radius * np.stack([0.5 * (d[..., 0] + d[..., 1]), 0.5 * (d[..., 2] + d[..., 3])], axis=-1)


def integrate_diff_drive(pose: ArrayLike, d_left: ArrayLike, d_right: ArrayLike, track_width: float) -> NDArray[np.float64]:
    """Move ``pose`` by the wheel travels of a differential drive (exact circular arc).

    Parameters
    ----------
    pose : (..., 3) array_like, [m, m, rad]
    d_left, d_right : (...) array_like, [m]
        Travel of the left and right wheels.
    track_width : float, [m]

    Returns
    -------
    (..., 3) ndarray, heading wrapped.
    """
    p = np.asarray(pose, dtype=float)
    dl = np.asarray(d_left, dtype=float)
    dr = np.asarray(d_right, dtype=float)
    ds = 0.5 * (dl + dr)
    dth = (dr - dl) / track_width
    # chord of the arc: length ds * sinc(dth / 2), direction theta + dth / 2
    chord = ds * np.sinc(dth / (2.0 * np.pi))
    heading = p[..., 2] + 0.5 * dth
    x = p[..., 0] + chord * np.cos(heading)
    y = p[..., 1] + chord * np.sin(heading)
    return np.stack(np.broadcast_arrays(x, y, wrap_angle(p[..., 2] + dth)), axis=-1)


class WheelOdometry:
    """Integrate wheel encoder readings into an odometry pose.

    Parameters
    ----------
    config : OdometryConfig
    pose : (3,) array_like
        Odometry pose at the first reading (usually the true start pose).
    wheel_angles : (4,) array_like, [rad]
        First encoder reading.

    Call :meth:`update` with every new encoder reading (at any rate).
    """

    def __init__(self, config: OdometryConfig, pose: ArrayLike, wheel_angles: ArrayLike) -> None:
        self.config = config
        self.pose = np.asarray(pose, dtype=float).reshape(3).copy()
        self._angles = np.asarray(wheel_angles, dtype=float).reshape(4).copy()

    def update(self, wheel_angles: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        """Read the encoders, integrate, and return the new odometry pose ``(3,)``."""
        # Scalar arithmetic: this runs at the control rate, thousands of times per run;
        # it equals wheel_travel() followed by integrate_diff_drive().
        c = self.config
        a = [float(v) for v in np.asarray(wheel_angles, dtype=float).reshape(4)]
        p = self._angles
        dl = c.wheel_radius * 0.5 * ((a[0] - p[0]) + (a[1] - p[1])) * (1.0 + c.scale_error[0])
        dr = c.wheel_radius * 0.5 * ((a[2] - p[2]) + (a[3] - p[3])) * (1.0 + c.scale_error[1])
        self._angles = np.array(a)
        if c.sigma_travel > 0:
            n = rng.standard_normal(2)
            dl += c.sigma_travel * math.sqrt(abs(dl)) * float(n[0])
            dr += c.sigma_travel * math.sqrt(abs(dr)) * float(n[1])
        ds = 0.5 * (dl + dr)
        dth = (dr - dl) / c.track_width
        half = 0.5 * dth
        chord = ds * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
        x, y, th = (float(v) for v in self.pose)
        heading = th + half
        th_new = (th + dth + math.pi) % (2.0 * math.pi) - math.pi
        self.pose = np.array([x + chord * math.cos(heading), y + chord * math.sin(heading), th_new])
        return self.pose.copy()


# ----------------------------------------------------------- landmark sensor
@dataclass(frozen=True)
class LandmarkSensorConfig:
    """A range-bearing landmark detector.

    Attributes
    ----------
    max_range, min_range : float, [m]
        Landmarks whose axis is outside ``[min_range, max_range]`` are not seen.
    fov : float, [rad]
        Field of view centred straight ahead (``2 pi`` for all round).
    sigma_range : float, [m]
    sigma_bearing : float, [rad]
        Standard deviations of the Gaussian measurement noise.
    detection_probability : float
        Probability that a visible landmark is reported.
    clutter_rate : float
        Mean number of false detections per scan (Poisson), uniform in the
        field of view and in ``[min_range, max_range]``, with id
        :data:`sim.log.UNKNOWN_ID`.
    occlusion : bool
        Whether a landmark hidden behind another body is unseen.
    height : float, [m]
        Height of the sensor above the ground (for the line of sight).
    """

    max_range: float = 12.0
    min_range: float = 0.3
    fov: float = math.pi
    sigma_range: float = 0.1
    sigma_bearing: float = math.radians(1.0)
    detection_probability: float = 1.0
    clutter_rate: float = 0.0
    occlusion: bool = True
    height: float = 0.6

    @property
    def Q(self) -> NDArray[np.float64]:
        """Measurement noise covariance ``diag(sigma_range^2, sigma_bearing^2)``, ``(2, 2)``."""
        return np.diag([self.sigma_range**2, self.sigma_bearing**2])


def landmark_candidates(
    pose: ArrayLike, landmark_xy: ArrayLike, config: LandmarkSensorConfig
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Landmarks within range and field of view (no ray cast).

    Parameters
    ----------
    pose : (3,) array_like, [m, m, rad]
    landmark_xy : (N, 2) array_like, [m]
    config : LandmarkSensorConfig

    Returns
    -------
    index : (K,) int
        Indices of the candidate landmarks, increasing.
    z : (K, 2) float
        Their true range and bearing.
    """
    xy = np.asarray(landmark_xy, dtype=float).reshape(-1, 2)
    pose = np.asarray(pose, dtype=float)
    # cheap box test first, so that thousands of landmarks stay fast
    near = np.nonzero(
        (np.abs(xy[:, 0] - pose[0]) <= config.max_range) & (np.abs(xy[:, 1] - pose[1]) <= config.max_range)
    )[0]
    z = range_bearing(pose, xy[near])
    keep = (z[:, 0] <= config.max_range) & (z[:, 0] >= config.min_range)
    if config.fov < 2.0 * math.pi:
        keep &= np.abs(z[:, 1]) <= 0.5 * config.fov
    return near[keep], z[keep]


def measure_landmarks(
    z_true: ArrayLike, ids: ArrayLike, config: LandmarkSensorConfig, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Turn the true measurements of visible landmarks into a noisy scan.

    Applies, in this order: missed detections, Gaussian noise, clutter, and a
    random order of the reported measurements (so that clutter is not always last).

    Parameters
    ----------
    z_true : (K, 2) array_like, [m, rad]
        True range and bearing of the visible landmarks.
    ids : (K,) array_like of int
    config : LandmarkSensorConfig
    rng : numpy.random.Generator

    Returns
    -------
    z : (J, 2) float, [m, rad]
        Ranges are non-negative, bearings wrapped.
    ids : (J,) int
        True landmark id, :data:`sim.log.UNKNOWN_ID` for false detections.
    """
    z_true = np.asarray(z_true, dtype=float).reshape(-1, 2)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    detected = rng.random(z_true.shape[0]) < config.detection_probability
    z = z_true[detected] + rng.standard_normal((int(detected.sum()), 2)) * [config.sigma_range, config.sigma_bearing]
    out_ids = ids[detected]
    n_clutter = int(rng.poisson(config.clutter_rate)) if config.clutter_rate > 0 else 0
    if n_clutter:
        half = 0.5 * min(config.fov, 2.0 * math.pi)
        zc = np.column_stack(
            [rng.uniform(config.min_range, config.max_range, n_clutter), rng.uniform(-half, half, n_clutter)]
        )
        z = np.vstack([z, zc])
        out_ids = np.concatenate([out_ids, np.full(n_clutter, UNKNOWN_ID, dtype=np.int64)])
    order = rng.permutation(z.shape[0])
    z, out_ids = z[order], out_ids[order]
    z[:, 0] = np.maximum(z[:, 0], 0.0)
    z[:, 1] = wrap_angle(z[:, 1])
    return z, out_ids


def observe_landmarks(
    world: World, pose: ArrayLike, config: LandmarkSensorConfig, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """One scan of the landmark sensor in ``world`` from ``pose``.

    Candidates are selected analytically (:func:`landmark_candidates`), then,
    if ``config.occlusion``, checked for a line of sight with one ray each,
    then measured (:func:`measure_landmarks`).

    Returns
    -------
    z : (J, 2) float, [m, rad]
    ids : (J,) int
    """
    idx, z_true = landmark_candidates(pose, world.landmark_xy, config)
    if config.occlusion and idx.size:
        seen = world.line_of_sight(np.asarray(pose, dtype=float)[:2], idx, config.height)
        idx, z_true = idx[seen], z_true[seen]
    return measure_landmarks(z_true, world.landmark_id[idx], config, rng)


# --------------------------------------------------------------------- lidar
@dataclass(frozen=True)
class LidarConfig:
    """A planar scanning lidar.

    The defaults are the kit's idealised lidar (1 degree between beams, 2 cm
    of noise, no bias, no intensity) that the lessons and the ``lidar``
    scenario use; :meth:`sick_lms2xx` is a realistic one (the ``sick``
    scenario).

    Attributes
    ----------
    beams : int
    fov : float, [rad]
        Angular span of the beams, centred straight ahead; ``2 pi`` for a full turn.
    min_range, max_range : float, [m]
        Returns outside this interval are reported as ``inf``.
    sigma : float, [m]
        Standard deviation of the Gaussian range noise.
    height : float, [m]
        Height of the scan plane above the ground.
    rate : float, [Hz]
        Scans per second (a divisor of the sensing rate).
    bias : float, [m]
        Systematic range error added to every return (a calibration offset
        of the time of flight).
    resolution : float, [m]
        Ranges are reported as multiples of this (the sensor's range unit);
        0 for continuous ranges.
    intensity : bool
        The sensor reports the strength of each return
        (:func:`lidar_intensity`); ``False``: it reports none.
    reflector_intensity, surface_intensity : float, [-]
        Mean intensity of a return from a landmark (a pole wrapped in
        retro-reflective foil) and from anything else (walls, boxes: diffuse
        surfaces), in the sensor's own units (see :func:`lidar_intensity`).
    intensity_sigma : float, [-]
        Standard deviation of the Gaussian intensity noise of one return.
    """

    beams: int = 360
    fov: float = 2.0 * math.pi
    min_range: float = 0.1
    max_range: float = 20.0
    sigma: float = 0.02
    height: float = 0.6
    rate: float = 10.0
    bias: float = 0.0
    resolution: float = 0.0
    intensity: bool = False
    reflector_intensity: float = 0.8
    surface_intensity: float = 0.2
    intensity_sigma: float = 0.08

    def __post_init__(self) -> None:
        if int(self.beams) != self.beams or self.beams < 1:
            raise ValueError(f"LidarConfig.beams must be a positive integer, got {self.beams}")
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(f"LidarConfig needs 0 <= min_range < max_range, got {self.min_range} and {self.max_range}")
        for name in ("sigma", "resolution", "intensity_sigma", "reflector_intensity", "surface_intensity"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"LidarConfig.{name} must be non-negative, got {getattr(self, name)}")
        if not (self.fov > 0 and self.rate > 0 and math.isfinite(self.bias)):
            raise ValueError("LidarConfig.fov and rate must be positive and bias finite")

    @classmethod
    def sick_lms2xx(cls, **overrides: object) -> "LidarConfig":
        """A SICK LMS 2xx (LMS 200 / 291) in its 80 m mode at 0.5 degree resolution.

        From SICK's technical description of the LMS 200/211/221/291 laser
        measurement systems: a 180 degree scan at 0.25, 0.5 or 1 degree
        angular resolution (0.5 degree: 361 beams), 80 m maximum range in the
        "cm" measuring mode with a range unit of 10 mm, a systematic error of
        typically +-4 cm and a statistical error (1 sigma) of typically 1 cm
        for ranges of 1 to 20 m; in its reflectivity modes it reports per beam
        the energy returned, in which retro-reflective targets stand out.
        Here ``bias`` is +3 cm (within the systematic error), ``sigma`` 1 cm,
        ``resolution`` 1 cm, a scan every 0.2 s (about what a 38.4 kBd serial
        link carries at this resolution), the scan plane 0.6 m above the ground,
        and the intensity channel on (its figures are a model, see
        :func:`lidar_intensity`, not datasheet values).

        Parameters
        ----------
        **overrides
            Fields to change (as for :func:`dataclasses.replace`).
        """
        base = dict(beams=361, fov=math.pi, min_range=0.1, max_range=80.0, sigma=0.01, height=0.6, rate=5.0,
                    bias=0.03, resolution=0.01, intensity=True)
        return cls(**{**base, **overrides})


def beam_angles(config: LidarConfig) -> NDArray[np.float64]:
    """Beam angles in the robot frame, ``(beams,)`` [rad], counter-clockwise.

    A full turn has ``beams`` evenly spaced beams starting at ``-pi``; a
    smaller field of view has beams from ``-fov/2`` to ``+fov/2`` inclusive.
    """
    if config.fov >= 2.0 * math.pi - 1e-12:
        return -math.pi + 2.0 * math.pi * np.arange(config.beams) / config.beams
    return np.linspace(-0.5 * config.fov, 0.5 * config.fov, config.beams)


def lidar_intensity(
    hits: RayHits, origin: ArrayLike, world: World, config: LidarConfig, rng: np.random.Generator
) -> NDArray[np.float32]:
    """The intensity (strength) of each return of one scan.

    A model of what a SICK LMS reports in its reflectivity modes: returns from
    retro-reflective foil are several times stronger than those from diffuse
    surfaces and barely depend on the angle of incidence, except where a beam
    grazes the edge of a pole and only part of its spot falls on the foil.
    So a landmark return has the mean ``reflector_intensity * sqrt(cos(a))``
    (``a`` the angle between the beam and the pole's surface normal at the
    hit), any other return ``surface_intensity``; both get Gaussian noise of
    standard deviation ``intensity_sigma`` and are clipped at 0.

    Parameters
    ----------
    hits : sim.world.RayHits
        The scan's rays (:meth:`sim.world.World.cast_rays`).
    origin : (3,) array_like, [m]
        The sensor's position.
    world : sim.world.World
        For the landmarks' axes and radii.
    config : LidarConfig
    rng : numpy.random.Generator

    Returns
    -------
    (R,) float32
        Non-negative; 0 where nothing was hit.
    """
    o = np.asarray(origin, dtype=float)[:2]
    p = hits.point[:, :2]
    on = hits.landmark_index >= 0
    mean = np.where(hits.hit_id == HIT_NOTHING, 0.0, config.surface_intensity)
    if on.any():
        normal = p[on] - world.landmark_xy[hits.landmark_index[on]]
        beam = p[on] - o
        cos = np.abs(np.sum(normal * beam, axis=1)) / np.maximum(np.hypot(*normal.T) * np.hypot(*beam.T), 1e-12)
        mean[on] = config.reflector_intensity * np.sqrt(np.clip(cos, 0.0, 1.0))
    noisy = np.maximum(mean + config.intensity_sigma * rng.standard_normal(mean.shape), 0.0)
    return np.where(hits.hit_id == HIT_NOTHING, 0.0, noisy).astype(np.float32)


def lidar_scan(
    world: World, pose: ArrayLike, config: LidarConfig, rng: np.random.Generator, angles: ArrayLike | None = None
) -> tuple[NDArray[np.float32], NDArray[np.int32], NDArray[np.float32] | None]:
    """One lidar scan in ``world`` from ``pose`` (robots are transparent to the beams).

    Parameters
    ----------
    world : sim.world.World
    pose : (3,) array_like, [m, m, rad]
    config : LidarConfig
    rng : numpy.random.Generator
    angles : (B,) array_like, optional
        Beam angles (default :func:`beam_angles`).

    Returns
    -------
    ranges : (B,) float32, [m]
        True range plus ``bias`` and Gaussian noise, rounded to multiples of
        ``resolution`` (if positive), clipped to ``[min_range, max_range]``;
        ``inf`` for no return (nothing within ``max_range``, or closer than
        ``min_range``).
    hit_id : (B,) int32
        Landmark id, :data:`sim.log.HIT_STRUCTURE` for a wall, box or other
        structure, :data:`sim.log.HIT_NOTHING` for no return.
    intensity : (B,) float32 or None
        :func:`lidar_intensity` (0 for no return) if ``config.intensity``, else ``None``.
        Its noise is drawn after the range noise, so a sensor without
        intensity draws the same ranges.
    """
    pose = np.asarray(pose, dtype=float)
    a = beam_angles(config) if angles is None else np.asarray(angles, dtype=float)
    heading = pose[2] + a
    origin = np.array([pose[0], pose[1], config.height])
    ends = np.column_stack(
        [
            pose[0] + config.max_range * np.cos(heading),
            pose[1] + config.max_range * np.sin(heading),
            np.full(a.shape, config.height),
        ]
    )
    hits = world.cast_rays(origin, ends)
    true_range = hits.fraction * config.max_range
    valid = (hits.hit_id != HIT_NOTHING) & (true_range >= config.min_range)
    noisy = true_range + config.sigma * rng.standard_normal(a.shape)
    if config.bias:
        noisy = noisy + config.bias
    if config.resolution > 0:
        noisy = np.round(noisy / config.resolution) * config.resolution
    ranges = np.where(valid, np.clip(noisy, config.min_range, config.max_range), np.inf).astype(np.float32)
    hit_id = np.where(valid, hits.hit_id, HIT_NOTHING).astype(np.int32)
    intensity = None
    if config.intensity:
        intensity = np.where(valid, lidar_intensity(hits, origin, world, config, rng), 0.0).astype(np.float32)
    return ranges, hit_id, intensity
