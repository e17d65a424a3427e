"""The kit's log: one run of a robot, simulated or real, in one structure.

Every data source (the PyBullet recorder and the loaders of the public data
sets) produces a :class:`Log`; every filter consumes one, step by step,
without knowing where it came from.

A log is a sequence of ``T`` sensing steps. At step ``k`` the robot has moved
by the odometry increment ``u[k] = (rot1, trans, rot2)`` since step ``k-1``
(``u[0]`` moves the initial pose to pose 0 and is normally zero) and then
observed zero or more landmarks as range-bearing pairs. Observations are kept
flat, in compressed-sparse-row form: the observations of step ``k`` are rows
``obs_index[k]:obs_index[k+1]`` of ``obs_z`` and ``obs_id``.

Files are NumPy ``.npz`` archives (no pickles) holding a JSON header with the
schema name and version; :func:`load_log` checks all of it and raises
:class:`LogError` naming the problem.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import dead_reckoning

__all__ = ["Log", "LidarScans", "LogError", "save_log", "load_log", "landmark_slots", "SCHEMA", "SCHEMA_VERSION",
           "HIT_STRUCTURE", "HIT_NOTHING"]

SCHEMA = "fastslam-kit/log"
SCHEMA_VERSION = 1

#: ``obs_id`` of an observation that belongs to no landmark (clutter) or whose
#: landmark is unknown.
UNKNOWN_ID = -1
#: ``LidarScans.hit_id`` of a beam that hit a wall, a box, the ground or another
#: body that is not a landmark.
HIT_STRUCTURE = -2
#: ``LidarScans.hit_id`` of a beam that hit nothing within the lidar's range.
HIT_NOTHING = -3


class LogError(ValueError):
    """A log file or log structure is malformed; the message says what and where."""


@dataclass(frozen=True, eq=False)
class LidarScans:
    """2D lidar scans taken at some of the log's steps.

    Attributes
    ----------
    step : (S,) int
        Log step of each scan, increasing.
    angles : (B,) float, [rad]
        Beam angles in the robot frame (0 straight ahead, counter-clockwise).
    ranges : (S, B) float32, [m]
        Measured range of each beam; ``inf`` where nothing was hit within
        ``max_range``.
    hit_id : (S, B) int32 or None
        Ground truth: landmark id hit by the beam (``>= 0``),
        :data:`HIT_STRUCTURE` for a wall, box or other structure,
        :data:`HIT_NOTHING` for nothing. ``None`` where the truth is not
        known (real data).
    max_range : float, [m]
    min_range : float, [m]
    sigma : float, [m]
        Standard deviation of the range noise.
    intensity : (S, B) float32 or None
        Strength of each beam's return, non-negative, in the sensor's own
        units (a SICK LMS's remission, a simulated reflectivity); ``0`` where
        nothing returned (``ranges`` is ``inf``). ``None`` if the sensor
        reports none.
    """

    step: NDArray[np.int64]
    angles: NDArray[np.float64]
    ranges: NDArray[np.float32]
    hit_id: NDArray[np.int32] | None
    max_range: float
    min_range: float
    sigma: float
    intensity: NDArray[np.float32] | None = None

    def take(self, keep: NDArray[np.bool_]) -> "LidarScans":
        """The scans where ``keep`` (``(S,)`` bool) is true (new scans; per-beam arrays sliced together)."""
        return replace(
            self,
            step=self.step[keep],
            ranges=self.ranges[keep],
            hit_id=None if self.hit_id is None else self.hit_id[keep],
            intensity=None if self.intensity is None else self.intensity[keep],
        )


@dataclass(frozen=True, eq=False)
class Log:
    """One recorded run; see the module docstring for the layout.

    Attributes
    ----------
    source : str
        Where the run comes from, e.g. ``"sim:loop"``, ``"freiburg"``,
        ``"mrclam:MRCLAM_Dataset6/Robot1"``, ``"victoria_park"``.
    t : (T,) float, [s]
        Time of each sensing step, non-decreasing.
    u : (T, 3) float, [rad, m, rad]
        Odometry increments ``(rot1, trans, rot2)``; row ``k`` is the motion
        from step ``k-1`` to step ``k``.
    initial_pose : (3,) float, [m, m, rad]
        The pose at which a filter starts (the true start pose where known,
        which fixes the map frame; otherwise zeros).
    truth : (T, 3) float
        Ground-truth pose at each step; ``nan`` where unknown (a column of
        ``nan`` headings for position-only truth such as GPS).
    obs_index : (T + 1,) int
        Row offsets of each step's observations.
    obs_z : (K, 2) float, [m, rad]
        Range and bearing of each observation.
    obs_id : (K,) int
        True landmark id of each observation, ``-1`` for clutter or unknown.
    landmark_id : (N,) int
        Ids of the true landmarks (may be empty).
    landmark_xy : (N, 2) float, [m]
        True landmark positions in the map frame (may be empty).
    alpha : (4,) float
        Odometry motion noise (Probabilistic Robotics table 5.6): the standard
        deviations of rot1, trans, rot2 are ``sqrt(a1 rot1^2 + a2 trans^2)``,
        ``sqrt(a3 trans^2 + a4 (rot1^2 + rot2^2))``, ``sqrt(a1 rot2^2 + a2 trans^2)``.
    Q : (2, 2) float, [m^2, rad^2]
        Measurement noise covariance of a range-bearing observation.
    max_range : float, [m]
        Landmark sensor range (``inf`` if unlimited).
    fov : float, [rad]
        Landmark sensor field of view, centred straight ahead (``2 pi`` for all round).
    scans : LidarScans or None
    world : dict
        JSON-able description of the world for plotting: ``walls``
        (list of ``[x0, y0, x1, y1]``), ``boxes`` (``[cx, cy, sx, sy, yaw]``),
        ``landmark_radius`` (per landmark or one value), and anything else.
    meta : dict
        JSON-able provenance: scenario name, seed, parameters, citation.
    obs_extra : dict of str to (K,) float
        Optional per-observation attributes beside range and bearing, e.g.
        ``"diameter"`` [m] of each tree detected in Victoria Park; empty for
        most logs. Sliced with the observations by :meth:`head`.
    """

    source: str
    t: NDArray[np.float64]
    u: NDArray[np.float64]
    initial_pose: NDArray[np.float64]
    truth: NDArray[np.float64]
    obs_index: NDArray[np.int64]
    obs_z: NDArray[np.float64]
    obs_id: NDArray[np.int64]
    landmark_id: NDArray[np.int64]
    landmark_xy: NDArray[np.float64]
    alpha: NDArray[np.float64]
    Q: NDArray[np.float64]
    max_range: float = float("inf")
    fov: float = 2.0 * np.pi
    scans: LidarScans | None = None
    world: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    obs_extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(self)

    # ------------------------------------------------------------------ access
    @property
    def n_steps(self) -> int:
        """Number of sensing steps ``T``."""
        return int(self.t.shape[0])

    @property
    def n_observations(self) -> int:
        """Total number of observations ``K``."""
        return int(self.obs_z.shape[0])

    @property
    def has_truth(self) -> bool:
        """Whether any step has a ground-truth position."""
        return bool(np.isfinite(self.truth[:, :2]).any())

    def observations(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Observations of step ``k``: ``z (K_k, 2)`` and true ids ``(K_k,)`` (views)."""
        a, b = self.obs_index[k], self.obs_index[k + 1]
        return self.obs_z[a:b], self.obs_id[a:b]

    def obs_step(self) -> NDArray[np.int64]:
        """The step of every observation, ``(K,)``."""
        return np.repeat(np.arange(self.n_steps), np.diff(self.obs_index))

    def dead_reckoning(self) -> NDArray[np.float64]:
        """Poses obtained by integrating the odometry from ``initial_pose``, ``(T, 3)``."""
        return dead_reckoning(self.initial_pose, self.u)

    def head(self, n_steps: int) -> "Log":
        """The first ``n_steps`` steps of this log (a new log)."""
        if not 0 < n_steps <= self.n_steps:
            raise ValueError(f"n_steps must be in 1..{self.n_steps}, got {n_steps}")
        end = int(self.obs_index[n_steps])
        scans = self.scans
        if scans is not None:
            scans = scans.take(scans.step < n_steps)
        return replace(
            self,
            t=self.t[:n_steps],
            u=self.u[:n_steps],
            truth=self.truth[:n_steps],
            obs_index=self.obs_index[: n_steps + 1],
            obs_z=self.obs_z[:end],
            obs_id=self.obs_id[:end],
            scans=scans,
            meta={**self.meta, "head": n_steps},
            obs_extra={name: a[:end] for name, a in self.obs_extra.items()},
        )

    def select_observations(self, keep: ArrayLike) -> "Log":
        """This log with only the observations where ``keep`` (``(K,)`` bool) is true (a new log).

        The steps, odometry, truth and scans stay as they are; e.g.
        ``log.select_observations(log.obs_id != UNKNOWN_ID)`` is the same run without its clutter.
        """
        keep = np.asarray(keep)
        if keep.dtype != bool or keep.shape != (self.n_observations,):
            raise ValueError(f"keep must be a bool array of shape ({self.n_observations},), got {keep.dtype} {keep.shape}")
        per_step = np.bincount(self.obs_step()[keep], minlength=self.n_steps)
        return replace(
            self,
            obs_index=np.concatenate([[0], np.cumsum(per_step)]).astype(np.int64),
            obs_z=self.obs_z[keep],
            obs_id=self.obs_id[keep],
            meta={**self.meta, "observations_selected": int(keep.sum())},
            obs_extra={name: a[keep] for name, a in self.obs_extra.items()},
        )


# ---------------------------------------------------------------- validation
def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise LogError(msg)


def _shape(name: str, a: np.ndarray, shape: tuple[int | None, ...]) -> None:
    ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
    want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
    _check(ok, f"field '{name}' has shape {a.shape}, expected {want}")


def _numeric(name: str, a: np.ndarray, integer: bool = False) -> None:
    kinds = "iu" if integer else "iuf"
    what = "integers" if integer else "real numbers"
    _check(isinstance(a, np.ndarray) and a.dtype.kind in kinds, f"field '{name}' must hold {what}, got dtype {getattr(a, 'dtype', type(a).__name__)}")


#: Largest plausible magnitude of each float field: seconds (Unix times fit), metres and radians
#: (10 000 km), noise parameters. Beyond these a filter overflows.
_MAGNITUDE = {"t": 1e12, "u": 1e7, "initial_pose": 1e7, "truth": 1e7, "obs_z": 1e7, "landmark_xy": 1e7, "alpha": 1e6, "Q": 1e6}


def _check_world(world: Any, n_landmarks: int) -> None:
    """Check the plotting geometry of ``Log.world``: walls ``(W, 4)``, boxes ``(B, 5)``, landmark radii."""
    _check(isinstance(world, dict), "world must be a dict (JSON object)")
    for key, cols, what in (("walls", 4, "[x0, y0, x1, y1]"), ("boxes", 5, "[cx, cy, sx, sy, yaw]")):
        if key not in world:
            continue
        try:
            a = np.asarray(world[key], dtype=float)
        except (TypeError, ValueError):
            raise LogError(f"world '{key}' must be a list of {what} numbers") from None
        _check(a.size == 0 or (a.ndim == 2 and a.shape[1] == cols), f"world '{key}' must be a list of {what}, got shape {a.shape}")
        _check(bool(np.isfinite(a).all()), f"world '{key}' holds nan or inf values")
    if world.get("landmark_radius") is not None:
        try:
            r = np.asarray(world["landmark_radius"], dtype=float)
        except (TypeError, ValueError):
            raise LogError("world 'landmark_radius' must be a number or a list of numbers") from None
        _check(r.ndim == 0 or r.shape == (n_landmarks,), f"world 'landmark_radius' must be one value or {n_landmarks} values, got shape {r.shape}")
        _check(bool(np.isfinite(r).all() and np.all(r > 0)), "world 'landmark_radius' must be positive and finite")


def validate(log: Log) -> None:
    """Check shapes, dtypes and consistency of a log; raise :class:`LogError`."""
    for name in ("t", "u", "initial_pose", "truth", "obs_z", "landmark_xy", "alpha", "Q"):
        _numeric(name, getattr(log, name))
    for name in ("obs_index", "obs_id", "landmark_id"):
        _numeric(name, getattr(log, name), integer=True)
    T = log.t.shape[0] if log.t.ndim == 1 else -1
    _shape("t", log.t, (None,))
    _check(T >= 1, "a log needs at least one step")
    _shape("u", log.u, (T, 3))
    _shape("initial_pose", log.initial_pose, (3,))
    _shape("truth", log.truth, (T, 3))
    _shape("obs_index", log.obs_index, (T + 1,))
    _shape("obs_z", log.obs_z, (None, 2))
    K = log.obs_z.shape[0]
    _shape("obs_id", log.obs_id, (K,))
    _shape("landmark_id", log.landmark_id, (None,))
    _shape("landmark_xy", log.landmark_xy, (log.landmark_id.shape[0], 2))
    _shape("alpha", log.alpha, (4,))
    _shape("Q", log.Q, (2, 2))
    for name in ("t", "u", "initial_pose", "obs_z", "landmark_xy", "alpha", "Q"):
        _check(np.isfinite(getattr(log, name)).all(), f"field '{name}' holds nan or inf values")
    _check(not np.isinf(log.truth).any(), "field 'truth' holds inf values (unknown truth is nan)")
    for name, bound in _MAGNITUDE.items():
        a = getattr(log, name)
        big = np.abs(a[np.isfinite(a)]) > bound if a.size else np.zeros(0, bool)
        _check(not big.any(), f"field '{name}' holds absurd values (beyond +-{bound:g}), e.g. {float(a[np.isfinite(a)][big][0]):g}" if big.any() else "")
    _check(bool(np.all(np.diff(log.t) >= 0)), "times 't' must be non-decreasing")
    _check(log.obs_index[0] == 0 and log.obs_index[-1] == K, f"obs_index must run from 0 to the number of observations ({K})")
    _check(bool(np.all(np.diff(log.obs_index) >= 0)), "obs_index must be non-decreasing")
    _check(bool(np.all(log.obs_z[:, 0] >= 0)), "observed ranges must be non-negative")
    _check(bool(np.all(log.obs_id >= UNKNOWN_ID)), f"observation ids must be landmark ids (>= 0) or {UNKNOWN_ID} (unknown), found {int(log.obs_id.min()) if K else 0}")
    _check(bool(np.all(log.landmark_id >= 0)), "landmark ids must be non-negative")
    _check(bool(np.all(log.u[:, 1] >= 0)), "odometry translations must be non-negative")
    _check(bool(np.all(log.alpha >= 0)), "motion noise 'alpha' must be non-negative")
    _check(np.allclose(log.Q, log.Q.T) and bool(np.all(np.linalg.eigvalsh(log.Q) > 0)), "Q must be symmetric positive definite")
    _check(len(np.unique(log.landmark_id)) == len(log.landmark_id), "landmark ids must be unique")
    _check(isinstance(log.max_range, (int, float)) and log.max_range > 0, f"max_range must be positive (or inf), got {log.max_range}")
    _check(isinstance(log.fov, (int, float)) and 0 < log.fov <= 2.0 * np.pi + 1e-9, f"fov must be in (0, 2 pi] rad, got {log.fov}")
    _check_world(log.world, log.landmark_id.shape[0])
    _check(isinstance(log.obs_extra, dict), "obs_extra must be a dict of per-observation arrays")
    for name, a in log.obs_extra.items():
        _check(isinstance(name, str) and name != "", "obs_extra names must be non-empty strings")
        _check(isinstance(a, np.ndarray) and a.dtype.kind in "iuf", f"obs_extra '{name}' must be a numeric array")
        _shape(f"obs_extra.{name}", a, (K,))
        _check(bool(np.isfinite(a).all()), f"obs_extra '{name}' holds nan or inf values")
    s = log.scans
    if s is not None:
        _numeric("scans.step", s.step, integer=True)
        _numeric("scans.angles", s.angles)
        _numeric("scans.ranges", s.ranges)
        S, B = s.ranges.shape if s.ranges.ndim == 2 else (-1, -1)
        _shape("scans.ranges", s.ranges, (None, None))
        _shape("scans.step", s.step, (S,))
        _shape("scans.angles", s.angles, (B,))
        if s.hit_id is not None:
            _numeric("scans.hit_id", s.hit_id, integer=True)
            _shape("scans.hit_id", s.hit_id, (S, B))
        if s.intensity is not None:
            _check(isinstance(s.intensity, np.ndarray) and s.intensity.dtype.kind == "f",
                   f"field 'scans.intensity' must hold floats (float32), got dtype {getattr(s.intensity, 'dtype', type(s.intensity).__name__)}")
            _shape("scans.intensity", s.intensity, (S, B))
            _check(bool(np.isfinite(s.intensity).all()) and bool(np.all(s.intensity >= 0)),
                   "scan intensities must be finite and non-negative (0 where nothing returned)")
        _check(bool(np.all((s.step >= 0) & (s.step < T))), "scan steps must index the log's steps")
        _check(bool(np.all(np.diff(s.step) > 0)), "scan steps must be increasing")
        _check(bool(np.isfinite(s.angles).all()), "field 'scans.angles' holds nan or inf values")
        _check(not bool(np.isnan(s.ranges).any()) and bool(np.all(s.ranges >= 0)), "scan ranges must be non-negative (inf where nothing was hit)")
        for name in ("max_range", "min_range", "sigma"):
            v = getattr(s, name)
            _check(isinstance(v, (int, float)) and np.isfinite(v) and v >= 0, f"scans.{name} must be a finite non-negative number, got {v}")


# ---------------------------------------------------------------------- I/O
_ARRAYS = ("t", "u", "initial_pose", "truth", "obs_index", "obs_z", "obs_id", "landmark_id", "landmark_xy", "alpha", "Q")
_SCAN_ARRAYS = ("step", "angles", "ranges")
#: Per-beam scan arrays that a log may lack, with whether a header that does not name them means
#: they are there (logs written before they became optional always hold ``hit_id``).
_SCAN_OPTIONAL = {"hit_id": True, "intensity": False}


#: Upper bounds on what a log file may declare, checked from the array headers
#: before anything is read (a small file can declare arrays of terabytes).
#: The landmark bound is the scenarios' own (:mod:`sim.scenario`), the beam
#: bound the lidar's.
LIMITS = {"steps": 5_000_000, "observations": 50_000_000, "landmarks": 100_000, "scans": 1_000_000, "beams": 16_384}


def memory_available() -> int:
    """Bytes of memory available to a new allocation.

    ``MemAvailable`` of ``/proc/meminfo`` (else the physical memory), or
    less where a control group (a container's memory limit) allows less.
    """
    available = None
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        try:
            available = int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
        except (ValueError, OSError, AttributeError):  # pragma: no cover - not a POSIX system
            available = 8 * 1024**3
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file, encoding="ascii") as f:
                limit = f.read().strip()
            with open(usage_file, encoding="ascii") as f:
                usage = int(f.read().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit():
            available = min(available, max(int(limit) - usage, 0))
        break
    return available


def format_bytes(n: float) -> str:
    """``n`` bytes as a short plain number with a unit (``"1.2 GB"``)."""
    n = float(n)
    for unit in ("bytes", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} PB"  # pragma: no cover


def save_log(log: Log, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write ``log`` to ``path`` (``.npz``); refuse to replace a file unless ``overwrite``.

    The file is written to a temporary name in the same folder first and
    renamed, so an interrupted or failed save never leaves a truncated log
    under the final name, nor the temporary file.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True (or --force) to replace it")
    header = {
        "schema": SCHEMA,
        "version": SCHEMA_VERSION,
        "source": log.source,
        "max_range": log.max_range if np.isfinite(log.max_range) else "inf",
        "fov": log.fov,
        "world": log.world,
        "meta": log.meta,
        "scans": None,
        "obs_extra": sorted(log.obs_extra),
    }
    arrays: dict[str, np.ndarray] = {name: getattr(log, name) for name in _ARRAYS}
    if log.scans is not None:
        header["scans"] = {"max_range": log.scans.max_range, "min_range": log.scans.min_range, "sigma": log.scans.sigma}
        for name in _SCAN_ARRAYS:
            arrays["scans." + name] = getattr(log.scans, name)
        for name, default in _SCAN_OPTIONAL.items():  # the header names an optional array only where it differs from the default
            a = getattr(log.scans, name)
            if (a is not None) != default:
                header["scans"][name] = a is not None
            if a is not None:
                arrays["scans." + name] = a
    for name, a in log.obs_extra.items():
        arrays["obs_extra." + name] = a
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    tmp = path.with_name(f".{path.name}.part-{os.getpid()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        if path.exists() and not overwrite:  # appeared while we wrote
            raise FileExistsError(f"{path} exists; pass overwrite=True (or --force) to replace it")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


def _not_an_archive(path: Path, head: bytes) -> str:
    """Why a file that does not start like a zip archive is not a log (what it looks like instead)."""
    if not head:
        return f"{path} is empty (0 bytes), not a fastslam-kit log"
    if head.startswith(b"\x93NUMPY"):
        return f"{path} is a single NumPy array (.npy), not a fastslam-kit log (an .npz archive)"
    if head.startswith(b"\x1f\x8b"):
        return f"{path} is gzip-compressed, not a fastslam-kit log (an .npz archive)"
    if head.startswith((b"\x80", b"\x89PNG", b"%PDF", b"GIF8")) or b"\x00" in head:
        return f"{path} is not a fastslam-kit log: it is not an .npz archive (binary data of another format)"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return f"{path} is not a fastslam-kit log: it is not an .npz archive (binary data of another format)"
    return f"{path} is not a fastslam-kit log: it is a text file, not an .npz archive"


def _declared_arrays(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shape and dtype of every array of an ``.npz`` file, read from the array headers only."""
    declared: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            if not info.filename.endswith(".npy"):
                raise LogError(f"{path} is not a fastslam-kit log (it holds {info.filename!r}, which is not a NumPy array)")
            with zf.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
            name = info.filename[: -len(".npy")]
            if dtype.hasobject:
                raise LogError(f"{path}: array '{name}' holds Python objects (pickled data), which a fastslam-kit log never does")
            declared[name] = (tuple(int(d) for d in shape), dtype)
    return declared


def _check_declared(path: Path, declared: dict[str, tuple[tuple[int, ...], np.dtype]]) -> None:
    """Refuse a log whose arrays declare more than :data:`LIMITS` or than the memory available."""

    def dim(name: str, axis: int) -> int:
        shape = declared.get(name, ((0,), None))[0]
        return shape[axis] if len(shape) > axis else 0

    counts = {
        "steps": dim("t", 0),
        "observations": dim("obs_z", 0),
        "landmarks": max(dim("landmark_id", 0), dim("landmark_xy", 0)),
        "scans": dim("scans.ranges", 0),
        "beams": dim("scans.ranges", 1),
    }
    for what, n in counts.items():
        if n > LIMITS[what]:
            raise LogError(f"{path} declares {n} {what}; a log may hold at most {LIMITS[what]}")
    total = sum(int(np.prod(shape, dtype=object)) * dtype.itemsize for shape, dtype in declared.values())
    available = memory_available()
    if total > available // 2:
        big = max(declared, key=lambda n: int(np.prod(declared[n][0], dtype=object)) * declared[n][1].itemsize)
        raise LogError(
            f"{path} declares {format_bytes(total)} of arrays ('{big}' has shape {declared[big][0]}); "
            f"reading it needs more than the {format_bytes(available)} of memory available"
        )


def load_log(path: str | Path) -> Log:
    """Read a log written by :func:`save_log`, checking its schema and contents.

    The arrays' declared shapes are checked against :data:`LIMITS` and the
    available memory before any array is read.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    LogError
        If the file is not a kit log (a folder, empty, a text file, another
        kind of file), is truncated or corrupt, has another schema version,
        declares absurd sizes, or its contents are inconsistent.
    """
    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path} is a folder, not a log file")
    if not path.exists():
        raise FileNotFoundError(f"no log file at {path}")
    if not path.is_file():
        raise LogError(f"{path} is not a regular file, not a log file")
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as e:
        raise LogError(f"cannot read {path}: {e.strerror or e}") from None
    if not head.startswith(_ZIP_MAGIC):
        raise LogError(_not_an_archive(path, head))
    try:
        declared = _declared_arrays(path)
        if "__header__" not in declared:
            raise LogError(f"{path} is not a fastslam-kit log (no header)")
        _check_declared(path, declared)
        with np.load(path, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}
    except LogError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zlib.error, NotImplementedError) as e:
        raise LogError(f"{path} is not a readable fastslam-kit log (truncated or corrupt file?): {e}") from None
    try:
        header = json.loads(data.pop("__header__").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise LogError(f"{path}: the log header is not valid JSON: {e}") from None
    if not isinstance(header, dict) or header.get("schema") != SCHEMA:
        schema = header.get("schema") if isinstance(header, dict) else None
        raise LogError(f"{path} is not a fastslam-kit log (schema {json.dumps(schema)}, expected {json.dumps(SCHEMA)})")
    version = header.get("version")
    if version != SCHEMA_VERSION or isinstance(version, bool):
        if isinstance(version, int) and not isinstance(version, bool) and version > SCHEMA_VERSION:
            raise LogError(f"{path} has log schema version {version}, written by a newer kit; this kit reads version {SCHEMA_VERSION}: update the kit")
        raise LogError(f"{path} has log schema version {json.dumps(version)}; this kit reads version {SCHEMA_VERSION}")
    missing = [n for n in _ARRAYS if n not in data]
    if missing:
        raise LogError(f"{path}: the log lacks the fields {', '.join(missing)}")
    try:
        scans = None
        if header.get("scans") is not None:
            sh = header["scans"]
            if not isinstance(sh, dict):
                raise LogError("malformed log header ('scans' must be a JSON object)")
            present = {}
            for name, default in _SCAN_OPTIONAL.items():
                present[name] = sh.get(name, default)
                if not isinstance(present[name], bool):
                    raise LogError(f"malformed log header (scans '{name}' must be true or false, got {json.dumps(present[name])})")
            names = [*_SCAN_ARRAYS, *(n for n in _SCAN_OPTIONAL if present[n])]
            missing = [n for n in names if "scans." + n not in data]
            if missing:
                raise LogError(f"the lidar scans lack the fields {', '.join(missing)}")
            scans = LidarScans(**{n: data["scans." + n] if n in names else None for n in (*_SCAN_ARRAYS, *_SCAN_OPTIONAL)},
                               **{k: float(sh[k]) for k in ("max_range", "min_range", "sigma")})
        extra_names = header.get("obs_extra") or []
        if not isinstance(extra_names, list) or not all(isinstance(n, str) for n in extra_names):
            raise LogError("malformed log header (obs_extra must list names)")
        missing = [n for n in extra_names if "obs_extra." + n not in data]
        if missing:
            raise LogError(f"the log lacks the per-observation fields {', '.join(missing)}")
        for key in ("world", "meta"):
            if not isinstance(header.get(key) or {}, dict):
                raise LogError(f"malformed log header ('{key}' must be a JSON object)")
        if not isinstance(header["source"], str):
            raise LogError("malformed log header ('source' must be a string)")
        for key in ("max_range", "fov"):
            v = header[key]
            if isinstance(v, bool) or not (isinstance(v, (int, float)) or v == "inf"):
                raise LogError(f"malformed log header ('{key}' must be a number, got {json.dumps(v)})")
        max_range = float(header["max_range"])
        fov = float(header["fov"])
        if np.isnan(max_range) or not np.isfinite(fov):
            raise LogError(f"malformed log header (max_range {max_range}, fov {fov})")
        return Log(
            source=header["source"],
            **{n: data[n] for n in _ARRAYS},
            max_range=max_range,
            fov=fov,
            scans=scans,
            world=dict(header.get("world") or {}),
            meta=dict(header.get("meta") or {}),
            obs_extra={n: data["obs_extra." + n] for n in extra_names},
        )
    except LogError as e:
        raise LogError(f"{path}: {e}") from None
    except KeyError as e:
        raise LogError(f"{path}: malformed log header (no {e})") from None
    except (TypeError, ValueError) as e:
        raise LogError(f"{path}: malformed log header ({e})") from None


def make_log(
    *,
    source: str,
    t: Any,
    u: Any,
    initial_pose: Any,
    obs_step: Any,
    obs_z: Any,
    obs_id: Any,
    alpha: Any,
    Q: Any,
    truth: Any = None,
    landmark_id: Any = (),
    landmark_xy: Any = None,
    **kwargs: Any,
) -> Log:
    """Build a :class:`Log` from per-observation step numbers (a convenience for loaders).

    ``obs_step (K,)`` gives the step of every observation and must be
    non-decreasing; the CSR ``obs_index`` is computed from it.
    """
    t = np.asarray(t, dtype=float)
    T = t.shape[0]
    obs_step = np.asarray(obs_step, dtype=np.int64).reshape(-1)
    if obs_step.size and (np.any(np.diff(obs_step) < 0) or obs_step[0] < 0 or obs_step[-1] >= T):
        raise LogError("obs_step must be non-decreasing step numbers in 0..T-1")
    obs_index = np.concatenate([[0], np.cumsum(np.bincount(obs_step, minlength=T))]).astype(np.int64)
    landmark_id = np.asarray(landmark_id, dtype=np.int64).reshape(-1)
    return Log(
        source=source,
        t=t,
        u=np.asarray(u, dtype=float).reshape(T, 3),
        initial_pose=np.asarray(initial_pose, dtype=float),
        truth=np.full((T, 3), np.nan) if truth is None else np.asarray(truth, dtype=float),
        obs_index=obs_index,
        obs_z=np.asarray(obs_z, dtype=float).reshape(-1, 2),
        obs_id=np.asarray(obs_id, dtype=np.int64).reshape(-1),
        landmark_id=landmark_id,
        landmark_xy=np.zeros((0, 2)) if landmark_xy is None else np.asarray(landmark_xy, dtype=float).reshape(-1, 2),
        alpha=np.asarray(alpha, dtype=float),
        Q=np.asarray(Q, dtype=float),
        **kwargs,
    )


__all__ += ["make_log", "validate", "UNKNOWN_ID", "LIMITS", "memory_available", "format_bytes"]


def landmark_slots(log: Log) -> tuple[NDArray[np.intp], NDArray[np.int64]]:
    """Map slots for known data association.

    Slot ``n`` holds the landmark ``ids[n]``; the true landmarks of the log
    (``log.landmark_id``) if it has them, else every non-negative id observed.

    Returns
    -------
    slot : (K,) int
        The slot of every observation of the log, ``-1`` for clutter and
        unknown ids (skip those).
    ids : (N,) int
        The landmark id of every slot.
    """
    ids = np.asarray(log.landmark_id, dtype=np.int64)
    if ids.size == 0:
        ids = np.unique(log.obs_id[log.obs_id >= 0])
    order = np.argsort(ids)
    pos = np.searchsorted(ids[order], log.obs_id)
    pos = np.clip(pos, 0, max(len(ids) - 1, 0))
    found = (len(ids) > 0) & (ids[order][pos] == log.obs_id) if len(ids) else np.zeros(log.n_observations, bool)
    slot = np.where(found, order[pos] if len(ids) else 0, -1).astype(np.intp)
    return slot, ids
