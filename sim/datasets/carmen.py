"""Reader of CARMEN log files: laser scans and odometry, plain text or gzip-compressed.

CARMEN (the Carnegie Mellon Robot Navigation Toolkit) writes one message per
line, a keyword and numbers separated by blanks, ending with the IPC time
stamp, the host name and the logger's time stamp. This module reads

- ``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta t host t_log``:
  a front laser scan (``n`` ranges in metres) with the laser's pose and the
  robot's odometry pose (metres, radians). The beam angles are not stored:
  ``n`` beams over ``flaser_fov`` (180 degrees) from ``flaser_start``
  (-90 degrees, the right), counter-clockwise, ``flaser_fov / n`` apart.
- ``ROBOTLASER1 type start fov resolution max_range accuracy remission_mode
  n r_1 .. r_n m e_1 .. e_m laser_x laser_y laser_theta x y theta tv rv
  forward_safety side_safety turn_axis t host t_log``: a scan with its own
  beam geometry and, where ``m = n``, a remission (intensity) per beam.
- ``ODOM x y theta tv rv accel t host t_log``: an odometry pose.
- ``PARAM name value ...``: kept as text in ``CarmenRecords.params``.

Other messages (``NEFF``, ``SYNC``, ``TRUEPOS``, ``RLASER``, ...) and ``#``
comments are skipped and counted. A malformed laser or odometry line raises
a :class:`~sim.datasets.DatasetError` naming the file and the line.

How a log is made (:func:`load_carmen`)
---------------------------------------
Steps
    One step per scan of the chosen laser message, in file order; times are
    the scans' IPC time stamps made non-decreasing (a stamp earlier than the
    one before takes that one's value; the count is
    ``meta["times_backwards"]``).
Pose
    The laser's pose (its position, the robot's heading), as everywhere in
    the kit (:func:`sim.datasets.adapter.sensor_poses`).
Odometry (``odometry=``)
    ``"laser"``: the odometry pose stored with each scan (``odom_*`` of
    FLASER, the robot pose of ROBOTLASER1), moved to the laser by
    ``laser_offset``; what a raw CARMEN log holds.
    ``"gmapping"``: a log corrected by GMapping stores the CORRECTED pose in
    both pose fields of a scan, and its ODOM stream restarts at each scan's
    corrected pose and is then advanced by the wheel odometry until the next
    scan. The motion from scan ``k - 1`` to scan ``k`` is therefore the motion
    from the first to the last ODOM line between the two scans.
Truth (``truth=``)
    ``"none"``, or ``"laser_pose"``: the laser pose of each scan is ground
    truth (a corrected log); the start pose is then the first scan's.
Scans
    :func:`sim.datasets.adapter.lidar_scans`: no per-beam truth
    (``hit_id = None``), ranges beyond ``max_range`` (CARMEN writes the SICK
    LMS's no-echo code, 81.83 m, as a range) or below ``min_range`` are no
    return (``inf``), remissions become ``intensity`` where present.
Observations
    None: a CARMEN log holds no landmark sightings. A landmark detector
    (:func:`solutions.detection.detect_log`) makes them from the scans.
"""

from __future__ import annotations

import gzip
import zlib
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.datasets._common import DatasetError, MissingDataError
from sim.datasets.adapter import lidar_scans, odometry_from_poses, sensor_poses
from sim.geometry import relative_motion
from sim.log import Log, make_log

__all__ = ["CarmenLaser", "CarmenOdometry", "CarmenRecords", "read_carmen", "load_carmen", "load_intel_lab", "INTEL_LOG", "INTEL_CITATION"]

_WHAT = "CARMEN"
LASER_MESSAGES = ("FLASER", "ROBOTLASER1")

#: The Intel Research Lab log under the data root's ``intel_lab`` folder.
INTEL_LOG = "intel-corrected.log.gz"
INTEL_CITATION = (
    "Intel Research Lab (Seattle) data set, courtesy of Dirk Haehnel, distributed through Radish "
    "(A. Howard, N. Roy, The Robotics Data Set Repository, 2003); corrected log: G. Grisetti, C. Stachniss, "
    "W. Burgard, 'Improved Techniques for Grid Mapping with Rao-Blackwellized Particle Filters', "
    "IEEE Transactions on Robotics 23(1), 2007."
)


@dataclass(frozen=True, eq=False)
class CarmenLaser:
    """The scans of one laser message type, in file order.

    Attributes
    ----------
    message : str
        ``"FLASER"`` or ``"ROBOTLASER1"``.
    t : (S,) float, [s]
        IPC time stamps, as written (not necessarily increasing).
    line : (S,) int
        1-based line numbers.
    angles : (B,) float, [rad]
        Beam angles in the laser's frame, counter-clockwise, 0 ahead.
    ranges : (S, B) float, [m]
        As written (no-echo codes included).
    remission : (S, B) float or None
    fov : float, [rad]
        Field of view (FLASER: ``flaser_fov``).
    max_range : float, [m]
        ROBOTLASER1's ``max_range`` (the first scan's); ``nan`` for FLASER,
        which does not store it.
    laser_pose : (S, 3) float, [m, m, rad]
    robot_pose : (S, 3) float, [m, m, rad]
        FLASER's ``odom_*`` pose, ROBOTLASER1's robot pose.
    """

    message: str
    t: NDArray[np.float64]
    line: NDArray[np.int64]
    angles: NDArray[np.float64]
    ranges: NDArray[np.float64]
    remission: NDArray[np.float64] | None
    fov: float
    max_range: float
    laser_pose: NDArray[np.float64]
    robot_pose: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CarmenOdometry:
    """The ``ODOM`` lines, in file order.

    Attributes
    ----------
    t : (n,) float, [s]
        IPC time stamps, as written.
    line : (n,) int
    pose : (n, 3) float, [m, m, rad]
    tv, rv : (n,) float, [m/s], [rad/s]
    after_scan : (n,) int
        Index of the last scan before each line (``-1`` before the first scan).
    """

    t: NDArray[np.float64]
    line: NDArray[np.int64]
    pose: NDArray[np.float64]
    tv: NDArray[np.float64]
    rv: NDArray[np.float64]
    after_scan: NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class CarmenRecords:
    """What :func:`read_carmen` found in a file.

    Attributes
    ----------
    path : Path
    laser : CarmenLaser
    odometry : CarmenOdometry
    params : dict of str to str
        ``PARAM name value`` lines.
    skipped : dict of str to int
        Count of the lines of every other message type (and ``"#"`` comments).
    """

    path: Path
    laser: CarmenLaser
    odometry: CarmenOdometry
    params: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)


def _lines(path: Path) -> Iterator[tuple[int, str]]:
    """Numbered lines of a plain or gzip-compressed text file (told apart by its first bytes)."""
    with open(path, "rb") as f:
        magic = f.read(2)
    opener = gzip.open if magic == b"\x1f\x8b" else open
    number = 0
    try:
        with opener(path, "rt", encoding="utf-8", errors="replace") as f:
            for number, line in enumerate(f, start=1):
                yield number, line
    except (EOFError, OSError, zlib.error) as e:
        if opener is open:
            raise DatasetError(f"{_WHAT}: cannot read {path} after line {number}: {e}") from None
        raise DatasetError(f"{_WHAT}: {path}: the compressed file is truncated or corrupt after line {number} ({e})") from None


def _numbers(fields: Sequence[str], where: str, text: str) -> NDArray[np.float64]:
    try:
        values = np.array([float(x) for x in fields])
    except ValueError:
        bad = next(x for x in fields if not _is_number(x))
        raise DatasetError(f"{where}: {bad!r} is not a number: {text[:120]!r}") from None
    if not np.isfinite(values).all():
        raise DatasetError(f"{where}: not a finite number in {text[:120]!r}")
    return values


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _count(fields: list[str], i: int, where: str, text: str, what: str) -> int:
    """The count at ``fields[i]``, a non-negative integer."""
    if len(fields) <= i or not fields[i].isdigit():
        raise DatasetError(f"{where}: expected the number of {what}, found {fields[i] if len(fields) > i else 'the end of the line'!r}: {text[:120]!r}")
    return int(fields[i])


def read_carmen(
    path: str | Path,
    *,
    laser: str = "FLASER",
    flaser_fov: float = np.pi,
    flaser_start: float = -0.5 * np.pi,
) -> CarmenRecords:
    """Read the laser scans, odometry and parameters of a CARMEN log (plain or gzip).

    Parameters
    ----------
    path : str or Path
    laser : {"FLASER", "ROBOTLASER1"}
        The laser message to read (a log may hold both; the other is skipped).
    flaser_fov, flaser_start : float, [rad]
        FLASER's beam geometry, which the file does not store.

    Returns
    -------
    CarmenRecords

    Raises
    ------
    MissingDataError
        No file at ``path``.
    DatasetError
        Naming the file and line: a laser or odometry line with too few or
        too many fields, a non-number, a beam count that differs from the
        first scan's; a file without any scan of ``laser``.
    """
    path = Path(path)
    if laser not in LASER_MESSAGES:
        raise ValueError(f"laser must be one of {', '.join(LASER_MESSAGES)}, got {laser!r}")
    if path.is_dir():
        raise DatasetError(f"{_WHAT}: {path} is a folder, not a log file")
    if not path.is_file():
        raise MissingDataError(f"{_WHAT}: no log file at {path}")
    scans: list[tuple[int, NDArray, NDArray | None, NDArray, tuple[float, float, float, float]]] = []
    odom: list[tuple[int, NDArray, int]] = []
    params: dict[str, str] = {}
    skipped: Counter[str] = Counter()
    n_beams = None
    for number, text in _lines(path):
        fields = text.split()
        if not fields:
            continue
        tag = fields[0]
        where = f"{_WHAT}: {path}, line {number}"
        if tag.startswith("#"):
            skipped["#"] += 1
        elif tag == "PARAM" and len(fields) >= 3:
            params[fields[1]] = fields[2]
        elif tag == "ODOM":
            if len(fields) != 10:
                raise DatasetError(f"{where}: an ODOM line has 9 fields after the keyword, found {len(fields) - 1}: {text.strip()[:120]!r}")
            v = _numbers(fields[1:8], where, text)
            odom.append((number, v, len(scans) - 1))
        elif tag == laser:
            if tag == "FLASER":
                n = _count(fields, 1, where, text, "readings")
                rest = fields[2 + n :]
                if len(rest) != 9:
                    raise DatasetError(f"{where}: a FLASER line with {n} readings has {n + 11} fields, found {len(fields)}: {text.strip()[:120]!r}")
                r = _numbers(fields[2 : 2 + n], where, text)
                v = _numbers(rest[:7], where, text)
                geometry = (flaser_start, flaser_fov / max(n, 1), flaser_fov, float("nan"), float(v[6]))
                poses, remission = v[:6], None
            else:
                n = _count(fields, 8, where, text, "readings")
                m = _count(fields, 9 + n, where, text, "remissions")
                rest = fields[10 + n + m :]
                if len(rest) != 14:
                    raise DatasetError(f"{where}: a ROBOTLASER1 line with {n} readings and {m} remissions has {n + m + 24} fields, found {len(fields)}: {text.strip()[:120]!r}")
                head = _numbers(fields[1:8], where, text)
                r = _numbers(fields[9 : 9 + n], where, text)
                e = _numbers(fields[10 + n : 10 + n + m], where, text)
                v = _numbers(rest[:6] + rest[11:12], where, text)
                geometry = (float(head[1]), float(head[3]), float(head[2]), float(head[4]), float(v[6]))
                poses = v[:6]
                remission = e if m == n and n > 0 else None
            if n_beams is None:
                n_beams = n
            elif n != n_beams:
                raise DatasetError(f"{where}: {n} readings, but the first {laser} line has {n_beams}")
            if np.any(r < 0):
                raise DatasetError(f"{where}: negative range {float(r.min())!r}")
            scans.append((number, r, remission, poses, geometry))
        else:
            skipped[tag] += 1
    if not scans:
        raise DatasetError(f"{_WHAT}: {path} holds no {laser} line" + (f" (it has {', '.join(sorted(skipped))})" if skipped else ""))
    start, resolution, fov, max_range, _ = scans[0][4]
    angles = start + resolution * np.arange(n_beams)
    remissions = [s[2] for s in scans]
    laser_data = CarmenLaser(
        message=laser,
        t=np.array([s[4][4] for s in scans]),
        line=np.array([s[0] for s in scans], dtype=np.int64),
        angles=angles,
        ranges=np.array([s[1] for s in scans], dtype=float).reshape(len(scans), n_beams),
        remission=np.array(remissions, dtype=float) if all(e is not None for e in remissions) else None,
        fov=fov,
        max_range=max_range,
        laser_pose=np.array([s[3][:3] for s in scans]),
        robot_pose=np.array([s[3][3:6] for s in scans]),
    )
    o = np.array([row[1] for row in odom]).reshape(-1, 7)
    odometry = CarmenOdometry(
        t=o[:, 6],
        line=np.array([row[0] for row in odom], dtype=np.int64),
        pose=o[:, :3],
        tv=o[:, 3],
        rv=o[:, 4],
        after_scan=np.array([row[2] for row in odom], dtype=np.int64),
    )
    return CarmenRecords(path=path, laser=laser_data, odometry=odometry, params=params, skipped=dict(skipped))


def _gmapping_odometry(rec: CarmenRecords) -> NDArray[np.float64]:
    """Increments between scans from an ODOM stream that restarts at every scan's corrected pose."""
    S = rec.laser.t.size
    o = rec.odometry
    u = np.zeros((S, 3))
    for k in range(1, S):
        block = np.flatnonzero(o.after_scan == k - 1)
        if block.size == 0:
            raise DatasetError(
                f"{_WHAT}: {rec.path}: no ODOM line between the scans of lines {rec.laser.line[k - 1]} and {rec.laser.line[k]}; "
                "odometry='gmapping' needs the ODOM stream of a GMapping-corrected log"
            )
        u[k] = relative_motion(o.pose[block[0]], o.pose[block[-1]])
    return u


def load_carmen(
    path: str | Path,
    *,
    laser: str = "FLASER",
    odometry: str = "laser",
    truth: str = "none",
    max_range: float | None = None,
    min_range: float = 0.0,
    vehicle_angles: Sequence[tuple[float, float]] = (),
    laser_offset: ArrayLike | None = None,
    sigma: float = 0.01,
    alpha: ArrayLike = (0.05, 0.001, 0.05, 0.001),
    Q: ArrayLike = ((0.1**2, 0.0), (0.0, 0.02**2)),
    source: str | None = None,
    flaser_fov: float = np.pi,
    flaser_start: float = -0.5 * np.pi,
) -> Log:
    """Load a CARMEN log as a :class:`~sim.log.Log` (see the module docstring for how).

    Parameters
    ----------
    path : str or Path
        A CARMEN log, plain or gzip-compressed.
    laser : {"FLASER", "ROBOTLASER1"}
    odometry : {"laser", "gmapping"}
        Where the odometry comes from (module docstring).
    truth : {"none", "laser_pose"}
        ``"laser_pose"``: the scans' laser poses are ground truth (a corrected log).
    max_range : float or None, [m]
        Ranges beyond are no return; ``None``: ROBOTLASER1's own maximum range
        (FLASER stores none: give it).
    min_range : float, [m]
    vehicle_angles : sequence of (lo, hi), [rad]
        Beam-angle intervals that hit the robot itself (no return).
    laser_offset : (2,) array_like or None, [m]
        The laser's position on the robot for ``odometry="laser"``; ``None``:
        ``PARAM robot_frontlaser_offset`` (ahead) if the file has it, else 0.
    sigma : float, [m]
        Range noise of the scans (CARMEN does not store it).
    alpha : (4,) array_like
        Motion noise of the odometry; the default is a generic setting, not a fit.
    Q : (2, 2) array_like, [m^2, rad^2]
        Measurement noise of landmark observations; the log has none until a
        detector adds them (which sets its own ``Q``).
    source : str or None
        ``Log.source``; default ``"carmen:<file name>"``.
    flaser_fov, flaser_start : float, [rad]
        FLASER's beam geometry (:func:`read_carmen`).

    Returns
    -------
    Log
        Steps at the scans, ``scans.hit_id`` ``None``, no observations.

    Raises
    ------
    DatasetError
        Malformed files (file and line named), and options the file cannot serve.
    """
    if odometry not in ("laser", "gmapping"):
        raise ValueError(f"odometry must be 'laser' or 'gmapping', got {odometry!r}")
    if truth not in ("none", "laser_pose"):
        raise ValueError(f"truth must be 'none' or 'laser_pose', got {truth!r}")
    rec = read_carmen(path, laser=laser, flaser_fov=flaser_fov, flaser_start=flaser_start)
    las = rec.laser
    if max_range is None:
        if not np.isfinite(las.max_range):
            raise ValueError(f"{laser} lines do not store the laser's maximum range: pass max_range")
        max_range = las.max_range
    if laser_offset is None:
        offset = rec.params.get("robot_frontlaser_offset", "0")
        try:
            laser_offset = (float(offset), 0.0)
        except ValueError:
            raise DatasetError(f"{_WHAT}: {rec.path}: PARAM robot_frontlaser_offset {offset!r} is not a number") from None
    S = las.t.size
    t = np.maximum.accumulate(las.t)
    if odometry == "laser":
        u = odometry_from_poses(sensor_poses(las.robot_pose, laser_offset))
    else:
        u = _gmapping_odometry(rec)
    true_pose = las.laser_pose if truth == "laser_pose" else None
    scans = lidar_scans(
        np.arange(S),
        las.ranges,
        las.angles,
        max_range=float(max_range),
        min_range=min_range,
        vehicle_angles=vehicle_angles,
        sigma=sigma,
        intensity=las.remission,
    )
    meta: dict[str, Any] = {
        "dataset": "carmen",
        "file": rec.path.name,
        "laser": laser,
        "odometry": odometry,
        "truth": truth,
        "times_backwards": int(np.sum(np.diff(las.t) < 0)),
        "no_return_beams": int(np.isinf(scans.ranges).sum()),
        "n_odometry_records": int(rec.odometry.t.size),
        "params": rec.params,
        "skipped": rec.skipped,
    }
    return make_log(
        source=source or f"carmen:{rec.path.name}",
        t=t,
        u=u,
        initial_pose=np.zeros(3) if true_pose is None else true_pose[0],
        obs_step=np.zeros(0, np.int64),
        obs_z=np.zeros((0, 2)),
        obs_id=np.zeros(0, np.int64),
        alpha=np.asarray(alpha, dtype=float),
        Q=np.asarray(Q, dtype=float),
        truth=true_pose,
        max_range=float(max_range),
        fov=float(min(las.fov, 2.0 * np.pi)) if las.fov > 0 else 2.0 * np.pi,
        scans=scans,
        world={"name": rec.path.name},
        meta=meta,
    )


def load_intel_lab(folder: str | Path) -> Log:
    """The Intel Research Lab log corrected by GMapping (``intel-corrected.log.gz`` in ``folder``).

    :func:`load_carmen` with ``odometry="gmapping"``, ``truth="laser_pose"``
    (the corrected poses) and ``max_range=80`` m (the SICK LMS's range: its
    no-echo code 81.83 m becomes no return). Its 180 beams are read as the
    front half-turn, right to left, one degree apart (:func:`read_carmen`'s
    FLASER default): of the readings tried, this one makes consecutive
    scans, placed with the corrected poses, overlap best.

    Raises
    ------
    MissingDataError
        No such folder or file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingDataError(f"Intel lab: no data-set folder at {folder}")
    path = folder / INTEL_LOG
    if not path.is_file():
        raise MissingDataError(f"Intel lab: missing file {path}")
    log = load_carmen(path, odometry="gmapping", truth="laser_pose", max_range=80.0, source="intel_lab")
    return replace(log, meta={**log.meta, "dataset": "intel_lab", "citation": INTEL_CITATION})
