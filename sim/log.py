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
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import dead_reckoning

__all__ = ["Log", "LidarScans", "LogError", "save_log", "load_log", "SCHEMA", "SCHEMA_VERSION"]

SCHEMA = "fastslam-kit/log"
SCHEMA_VERSION = 1

#: ``obs_id`` of an observation that belongs to no landmark (clutter) or whose
#: landmark is unknown.
UNKNOWN_ID = -1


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
    hit_id : (S, B) int32
        Ground truth: landmark id hit by the beam, ``-1`` for a beam that hit
        no landmark, ``-2`` for a wall or box, ``-3`` for nothing.
    max_range : float, [m]
    min_range : float, [m]
    sigma : float, [m]
        Standard deviation of the range noise.
    """

    step: NDArray[np.int64]
    angles: NDArray[np.float64]
    ranges: NDArray[np.float32]
    hit_id: NDArray[np.int32]
    max_range: float
    min_range: float
    sigma: float

    HIT_NOTHING = -3
    HIT_STRUCTURE = -2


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
            keep = scans.step < n_steps
            scans = replace(scans, step=scans.step[keep], ranges=scans.ranges[keep], hit_id=scans.hit_id[keep])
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


def validate(log: Log) -> None:
    """Check shapes, dtypes and consistency of a log; raise :class:`LogError`."""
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
    for name in ("obs_index", "obs_id", "landmark_id"):
        _check(np.issubdtype(getattr(log, name).dtype, np.integer), f"field '{name}' must hold integers")
    for name in ("t", "u", "initial_pose", "obs_z", "landmark_xy", "alpha", "Q"):
        _check(np.isfinite(getattr(log, name)).all(), f"field '{name}' holds nan or inf values")
    _check(bool(np.all(np.diff(log.t) >= 0)), "times 't' must be non-decreasing")
    _check(log.obs_index[0] == 0 and log.obs_index[-1] == K, f"obs_index must run from 0 to the number of observations ({K})")
    _check(bool(np.all(np.diff(log.obs_index) >= 0)), "obs_index must be non-decreasing")
    _check(bool(np.all(log.obs_z[:, 0] >= 0)), "observed ranges must be non-negative")
    _check(bool(np.all(log.u[:, 1] >= 0)), "odometry translations must be non-negative")
    _check(bool(np.all(log.alpha >= 0)), "motion noise 'alpha' must be non-negative")
    _check(np.allclose(log.Q, log.Q.T) and bool(np.all(np.linalg.eigvalsh(log.Q) > 0)), "Q must be symmetric positive definite")
    _check(len(np.unique(log.landmark_id)) == len(log.landmark_id), "landmark ids must be unique")
    _check(log.max_range > 0 and log.fov > 0, "max_range and fov must be positive")
    _check(isinstance(log.obs_extra, dict), "obs_extra must be a dict of per-observation arrays")
    for name, a in log.obs_extra.items():
        _check(isinstance(name, str) and name != "", "obs_extra names must be non-empty strings")
        _check(isinstance(a, np.ndarray) and np.issubdtype(a.dtype, np.number), f"obs_extra '{name}' must be a numeric array")
        _shape(f"obs_extra.{name}", a, (K,))
    s = log.scans
    if s is not None:
        S, B = s.ranges.shape if s.ranges.ndim == 2 else (-1, -1)
        _shape("scans.ranges", s.ranges, (None, None))
        _shape("scans.step", s.step, (S,))
        _shape("scans.angles", s.angles, (B,))
        _shape("scans.hit_id", s.hit_id, (S, B))
        _check(bool(np.all((s.step >= 0) & (s.step < T))), "scan steps must index the log's steps")
        _check(bool(np.all(np.diff(s.step) > 0)), "scan steps must be increasing")


# ---------------------------------------------------------------------- I/O
_ARRAYS = ("t", "u", "initial_pose", "truth", "obs_index", "obs_z", "obs_id", "landmark_id", "landmark_xy", "alpha", "Q")
_SCAN_ARRAYS = ("step", "angles", "ranges", "hit_id")


def save_log(log: Log, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write ``log`` to ``path`` (``.npz``); refuse to replace a file unless ``overwrite``.

    The file is written to a temporary name first and renamed, so an
    interrupted save never leaves a truncated log under the final name.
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
    for name, a in log.obs_extra.items():
        arrays["obs_extra." + name] = a
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".part")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    tmp.replace(path)
    return path


def load_log(path: str | Path) -> Log:
    """Read a log written by :func:`save_log`, checking its schema and contents.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    LogError
        If the file is not a kit log, is truncated or corrupt, has another
        schema version, or its contents are inconsistent.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no log file at {path}")
    try:
        with np.load(path, allow_pickle=False) as npz:
            names = set(npz.files)
            if "__header__" not in names:
                raise LogError(f"{path} is not a fastslam-kit log (no header)")
            data = {name: npz[name] for name in names}
    except LogError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zlib.error) as e:
        raise LogError(f"{path} is not a readable fastslam-kit log (truncated or corrupt file?): {e}") from None
    try:
        header = json.loads(data.pop("__header__").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise LogError(f"{path}: the log header is not valid JSON: {e}") from None
    if not isinstance(header, dict) or header.get("schema") != SCHEMA:
        raise LogError(f"{path} is not a fastslam-kit log (schema {header.get('schema') if isinstance(header, dict) else None!r})")
    if header.get("version") != SCHEMA_VERSION:
        raise LogError(f"{path} has log schema version {header.get('version')!r}; this kit reads version {SCHEMA_VERSION}")
    missing = [n for n in _ARRAYS if n not in data]
    if missing:
        raise LogError(f"{path}: the log lacks the fields {', '.join(missing)}")
    scans = None
    if header.get("scans") is not None:
        missing = [n for n in _SCAN_ARRAYS if "scans." + n not in data]
        if missing:
            raise LogError(f"{path}: the lidar scans lack the fields {', '.join(missing)}")
        sh = header["scans"]
        scans = LidarScans(**{n: data["scans." + n] for n in _SCAN_ARRAYS}, **{k: float(sh[k]) for k in ("max_range", "min_range", "sigma")})
    extra_names = header.get("obs_extra") or []
    if not isinstance(extra_names, list) or not all(isinstance(n, str) for n in extra_names):
        raise LogError(f"{path}: malformed log header (obs_extra must list names)")
    missing = [n for n in extra_names if "obs_extra." + n not in data]
    if missing:
        raise LogError(f"{path}: the log lacks the per-observation fields {', '.join(missing)}")
    try:
        max_range = float(header["max_range"])
        fov = float(header["fov"])
        return Log(
            source=str(header["source"]),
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
    except (KeyError, TypeError, ValueError) as e:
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


__all__ += ["make_log", "validate", "UNKNOWN_ID"]
