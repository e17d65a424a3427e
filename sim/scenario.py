"""Scenarios: TOML files describing a world, a path, a robot and its sensors.

A scenario is parsed and validated into a frozen :class:`Scenario`; every
problem raises :class:`ScenarioError` with a message naming the file, the key
and what is wrong. The world layout (generated landmarks, radius choices) is
fixed by the scenario's own ``landmarks.seed``, so all recordings of one
scenario share one map; the recording seed only drives the noise.

Shipped scenarios live in ``sim/scenarios``: :func:`list_scenarios` names
them and :func:`load_scenario` loads one by name or any ``.toml`` file by path.

File layout (all tables but ``[path]`` are optional; units in the key names
or the comments; angles in degrees where the key ends in ``_deg``). The values
shown are the defaults, unless a comment says otherwise; those of
``[robot]``, ``[odometry]``, ``[landmark_sensor]`` and ``[lidar]`` are the
defaults of :class:`sim.world.PurePursuitConfig`, :class:`sim.world.HuskyConfig`,
:class:`sim.sensors.OdometryConfig`, :class:`sim.sensors.LandmarkSensorConfig`
and :class:`sim.sensors.LidarConfig`, which the parser takes from them::

    name = "loop"                 # default: the file name
    description = "..."

    [run]
    duration = 180.0              # s, upper limit of robot time
    physics_rate = 200.0          # Hz, a multiple of control_rate
    control_rate = 50.0           # Hz (controller and encoders), a multiple of sensing_rate
    sensing_rate = 10.0           # Hz, one log step per sensing step

    [robot]
    speed = 1.0                   # m/s cruise speed
    lookahead = 2.0               # m, pure pursuit
    max_omega = 0.8               # rad/s
    max_accel = 0.5               # m/s^2
    start = [0.0, 0.0, 90.0]      # e.g.: x, y [m], heading [deg]; default: the path start
    friction = 1.0                # tyre model (see sim.world.HuskyConfig)
    slip_velocity = 0.1           # m/s
    max_wheel_torque = 50.0       # N m

    [path]
    closed = true
    loops = 2                     # e.g.: laps of a closed path (default: until duration)
    waypoints = [[x, y], ...]     # or a generated shape:
    shape = "rounded_rectangle"   # center, size, corner_radius
          # "ellipse"             # center, radii
          # "lawnmower"           # region = [xmin, ymin, xmax, ymax], lane_spacing (open path)
    spacing = 0.5                 # m between generated waypoints

    [landmarks]
    height = 2.0                  # m
    radius = 0.15                 # m, or radius_choices = [0.1, 0.2, 0.3] (one drawn per landmark)
    positions = [[x, y], ...]     # explicit landmarks (ids first)
    seed = 0                      # layout seed of the generated landmarks
    clear_of_path = 1.5           # m, generated landmarks whose axis is nearer to the path are dropped
    clear_of_structures = 0.5     # m, gap kept between generated landmarks and walls or boxes
    min_spacing = 0.0             # m between any two generated landmarks (and explicit ones)

    [[landmarks.generate]]        # any number of generation rules, applied in order
    rule = "grid"                 # region, spacing, jitter
         # "uniform"              # region, count, min_spacing
         # "pairs"                # region, count, separation = [min, max], min_spacing
         # "along_path"           # spacing, offset = [min, max], sides = "both"|"alternate"|"left"|"right", jitter

    [walls]
    thickness = 0.2               # m
    height = 1.5                  # m
    segments = [[x0, y0, x1, y1], ...]
    rectangles = [[xmin, ymin, xmax, ymax], ...]   # four walls each

    [boxes]
    height = 1.0                  # m, default height
    items = [[cx, cy, sx, sy, yaw_deg], ...]       # optional 6th value: height

    [odometry]
    track_width = 1.0             # m, effective (skid steering)
    sigma_travel = 0.0            # sqrt(m), random walk on each side's travel
    scale_error = [0.0, 0.0]      # relative error of left/right travel

    [motion_noise]
    alpha = [0.05, 0.05, 0.05, 0.05]   # written to the log (Probabilistic Robotics table 5.6)

    [landmark_sensor]
    max_range = 12.0, min_range = 0.3, fov_deg = 180.0, sigma_range = 0.1,
    sigma_bearing_deg = 1.0, detection_probability = 1.0, clutter_rate = 0.0,
    occlusion = true, height = 0.6

    [lidar]                       # present: the robot carries a lidar
    model = "ideal"               # or "sick_lms2xx": the other keys' defaults (LidarConfig.sick_lms2xx)
    beams = 360, fov_deg = 360.0, min_range = 0.1, max_range = 20.0, sigma = 0.02,
    height = 0.6, rate = 10.0, bias = 0.0, resolution = 0.0, intensity = false,
    reflector_intensity = 0.8, surface_intensity = 0.2, intensity_sigma = 0.08
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from sim.sensors import LandmarkSensorConfig, LidarConfig, OdometryConfig
from sim.world import HuskyConfig, PurePursuitConfig

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "read_scenario",
    "parse_scenario",
    "scenario_from_dict",
    "list_scenarios",
    "scenario_dir",
    "path_points",
]


#: ``[lidar] model``: the configuration the table's other keys start from.
_LIDAR_MODELS = {"ideal": LidarConfig, "sick_lms2xx": LidarConfig.sick_lms2xx}


class ScenarioError(ValueError):
    """A scenario file or dictionary is invalid; the message names the file, the key and the problem."""


def scenario_dir() -> Path:
    """The directory of the shipped scenarios."""
    return Path(__file__).resolve().parent / "scenarios"


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def _ro(a: NDArray[Any]) -> NDArray[Any]:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario (see the module docstring for the file layout).

    Attributes
    ----------
    name, description : str
    text : str
        The TOML source (empty when built from a dictionary).
    source : str
        Where it came from: a file path, ``"<string>"`` or ``"<dict>"``.
    duration : float, [s]
        Upper limit of the recorded robot time.
    physics_rate, control_rate, sensing_rate : float, [Hz]
    robot : sim.world.HuskyConfig
    controller : sim.world.PurePursuitConfig
    start : (3,) float, [m, m, rad]
        Start pose of the robot.
    path : (P, 2) float, [m]
        Waypoints.
    path_closed : bool
    path_loops : float or None
        Laps of a closed path (``None``: drive until ``duration``).
    landmark_xy : (N, 2) float, [m]
    landmark_radius : (N,) float, [m]
    landmark_height : float, [m]
    walls : (W, 4) float, [m]
        Wall centre lines ``(x0, y0, x1, y1)``.
    wall_thickness, wall_height : float, [m]
    boxes : (B, 6) float
        ``(cx, cy, sx, sy, yaw [rad], height)``, sizes are full side lengths [m].
    odometry : sim.sensors.OdometryConfig
    alpha : (4,) float
        Motion noise written to the log.
    landmark_sensor : sim.sensors.LandmarkSensorConfig
    lidar : sim.sensors.LidarConfig or None
    """

    name: str
    description: str
    text: str
    source: str
    duration: float
    physics_rate: float
    control_rate: float
    sensing_rate: float
    robot: HuskyConfig
    controller: PurePursuitConfig
    start: NDArray[np.float64]
    path: NDArray[np.float64]
    path_closed: bool
    path_loops: float | None
    landmark_xy: NDArray[np.float64]
    landmark_radius: NDArray[np.float64]
    landmark_height: float
    walls: NDArray[np.float64]
    wall_thickness: float
    wall_height: float
    boxes: NDArray[np.float64]
    odometry: OdometryConfig
    alpha: NDArray[np.float64]
    landmark_sensor: LandmarkSensorConfig
    lidar: LidarConfig | None

    @property
    def n_landmarks(self) -> int:
        return int(self.landmark_xy.shape[0])

    @property
    def landmark_id(self) -> NDArray[np.int64]:
        """Landmark ids ``0..N-1``."""
        return np.arange(self.n_landmarks, dtype=np.int64)

    def bounds(self, margin: float = 2.0) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` [m] around the path, landmarks, walls and boxes."""
        pts = [self.path, self.landmark_xy, self.walls[:, :2], self.walls[:, 2:], self.boxes[:, :2]]
        allp = np.vstack([q.reshape(-1, 2) for q in pts])
        lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def with_duration(self, duration: float) -> "Scenario":
        """A copy with another duration [s] (e.g. a short run for a test)."""
        if not duration > 0:
            raise ValueError(f"duration must be positive, got {duration}")
        return dataclasses.replace(self, duration=float(duration))


# ------------------------------------------------------------- validation
_MISSING = object()


class _Table:
    """A TOML table being validated: typed getters that remember the keys used."""

    def __init__(self, data: Any, where: str, src: str) -> None:
        self.where, self.src = where, src
        if not isinstance(data, dict):
            raise ScenarioError(f"{src}: {self._name(None)} must be a table, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def _name(self, key: str | None) -> str:
        full = ".".join(k for k in (self.where, key) if k)
        return f"key '{full}'" if key else f"table '[{self.where}]'" if self.where else "the top level"

    def error(self, key: str | None, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.src}: {self._name(key)}: {msg}")

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.error(key, "is required")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
    ) -> float:
        v = self._get(key, default)
        if v is None and default is None:
            return None  # type: ignore[return-value]
        return self._check_number(key, v, lo, hi, lo_open, hi_open)

    def _check_number(
        self, key: str, v: Any, lo: float | None, hi: float | None, lo_open: bool = False, hi_open: bool = False
    ) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v}")
        bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
        bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
        if bad_lo or bad_hi:
            left = "" if lo is None else ("(" if lo_open else "[") + f"{lo:g}"
            right = "" if hi is None else f"{hi:g}" + (")" if hi_open else "]")
            rng = f"in {left or '(-inf'}, {right or 'inf)'}"
            raise self.error(key, f"must be {rng}, got {v:g}")
        return v

    def degrees(self, key: str, default: float, *, lo: float, hi: float, lo_open: bool = False) -> float:
        """An angle given in degrees (a ``*_deg`` key), returned in radians; ``default`` is in radians."""
        if key not in self.data:
            self.used.add(key)
            return default
        return math.radians(self.number(key, lo=lo, hi=hi, lo_open=lo_open))

    def integer(self, key: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None) -> int:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(key, f"must be in [{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}], got {v}")
        return int(v)

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {v!r}")
        return v

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> str:
        v = self._get(key, default)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def vector(
        self, key: str, n: int | tuple[int, ...], default: Any = _MISSING, *, lo: float | None = None, hi: float | None = None
    ) -> tuple[float, ...]:
        v = self._get(key, default)
        ns = (n,) if isinstance(n, int) else n
        if not isinstance(v, (list, tuple)) or len(v) not in ns:
            want = " or ".join(str(k) for k in ns)
            raise self.error(key, f"expected a list of {want} numbers, got {v!r}")
        return tuple(self._check_number(f"{key}[{i}]", x, lo, hi) for i, x in enumerate(v))

    def numbers(
        self, key: str, default: Any = _MISSING, *, lo: float | None = None, hi: float | None = None, max_len: int = 64
    ) -> tuple[float, ...]:
        v = self._get(key, default)
        if not isinstance(v, (list, tuple)) or not 1 <= len(v) <= max_len:
            raise self.error(key, f"expected a list of 1 to {max_len} numbers, got {v!r}")
        return tuple(self._check_number(f"{key}[{i}]", x, lo, hi) for i, x in enumerate(v))

    def rows(self, key: str, n: int | tuple[int, ...], default: Any = _MISSING) -> list[tuple[float, ...]]:
        v = self._get(key, default)
        if not isinstance(v, list):
            raise self.error(key, f"expected a list of rows, got {v!r}")
        ns = (n,) if isinstance(n, int) else n
        out = []
        for i, row in enumerate(v):
            if not isinstance(row, (list, tuple)) or len(row) not in ns:
                want = " or ".join(str(k) for k in ns)
                raise self.error(f"{key}[{i}]", f"expected a list of {want} numbers, got {row!r}")
            out.append(tuple(self._check_number(f"{key}[{i}][{j}]", x, None, None) for j, x in enumerate(row)))
        return out

    def table(self, key: str) -> "_Table":
        v = self._get(key, {})
        return _Table(v, ".".join(k for k in (self.where, key) if k), self.src)

    def tables(self, key: str) -> list["_Table"]:
        v = self._get(key, [])
        if not isinstance(v, list):
            raise self.error(key, "expected an array of tables ([[...]])")
        return [_Table(t, f"{'.'.join(k for k in (self.where, key) if k)}[{i}]", self.src) for i, t in enumerate(v)]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used))
            raise self.error(unknown[0], f"unknown key (known here: {known})")


def _region(t: _Table, key: str = "region") -> tuple[float, float, float, float]:
    r = t.vector(key, 4)
    if not (r[2] > r[0] and r[3] > r[1]):
        raise t.error(key, f"must be [xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin, got {list(r)}")
    return r


def _interval(t: _Table, key: str, lo: float, default: Any = _MISSING) -> tuple[float, float]:
    a, b = t.vector(key, 2, default, lo=lo)
    if b < a:
        raise t.error(key, f"must be [min, max] with max >= min, got {[a, b]}")
    return a, b


# ------------------------------------------------------------------ paths
def _resample(points: NDArray[np.float64], closed: bool, spacing: float) -> NDArray[np.float64]:
    pts = np.vstack([points, points[:1]]) if closed else points
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(math.ceil(s[-1] / spacing)), 2)
    q = np.linspace(0.0, s[-1], n, endpoint=not closed)
    return np.column_stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])])


def _rounded_rectangle(center: tuple[float, ...], size: tuple[float, ...], r: float, spacing: float) -> NDArray[np.float64]:
    cx, cy = center
    hx, hy = 0.5 * size[0] - r, 0.5 * size[1] - r
    pts = []
    # counter-clockwise from the middle of the bottom side, heading +x
    for (ox, oy), a0 in (((hx, -hy), -0.5 * math.pi), ((hx, hy), 0.0), ((-hx, hy), 0.5 * math.pi), ((-hx, -hy), math.pi)):
        a = a0 + np.linspace(0.0, 0.5 * math.pi, 16)
        pts.append(np.column_stack([cx + ox + r * np.cos(a), cy + oy + r * np.sin(a)]))
    ring = np.vstack([[cx, cy - 0.5 * size[1]], *pts])
    return _resample(ring, True, spacing)


def _ellipse(center: tuple[float, ...], radii: tuple[float, ...], spacing: float) -> NDArray[np.float64]:
    a = np.linspace(-0.5 * math.pi, 1.5 * math.pi, 720, endpoint=False)
    ring = np.column_stack([center[0] + radii[0] * np.cos(a), center[1] + radii[1] * np.sin(a)])
    return _resample(ring, True, spacing)


def _lawnmower(region: tuple[float, ...], lane_spacing: float, spacing: float) -> NDArray[np.float64]:
    xmin, ymin, xmax, ymax = region
    r = 0.5 * lane_spacing
    ys = np.arange(ymin + r, ymax - r + 1e-9, lane_spacing)
    pts = []
    for k, y in enumerate(ys):
        x0, x1 = (xmin + r, xmax - r) if k % 2 == 0 else (xmax - r, xmin + r)
        pts.append([[x0, y], [x1, y]])
        if k + 1 < len(ys):  # semicircular turn to the next lane
            a = np.linspace(0.0, math.pi, 24)[1:-1]
            sgn = 1.0 if k % 2 == 0 else -1.0
            pts.append(np.column_stack([x1 + sgn * r * np.sin(a), y + r - r * np.cos(a)]))
    return _resample(np.vstack(pts), False, spacing)


def path_points(path: NDArray[np.float64], closed: bool, spacing: float) -> NDArray[np.float64]:
    """Points along a waypoint path at most ``spacing`` [m] apart, ``(Q, 2)``."""
    return _resample(np.asarray(path, dtype=float), closed, spacing)


def _path_frame(path: NDArray[np.float64], closed: bool, s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points and unit left normals at arc lengths ``s`` along the path."""
    pts = np.vstack([path, path[:1]]) if closed else path
    d = np.diff(pts, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    s0 = np.concatenate([[0.0], np.cumsum(seg)])
    i = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - s0[i]) / np.maximum(seg[i], 1e-12)
    xy = pts[i] + t[:, None] * d[i]
    tangent = d[i] / np.maximum(seg[i], 1e-12)[:, None]
    return xy, np.column_stack([-tangent[:, 1], tangent[:, 0]])


# -------------------------------------------------------------- landmarks
def _accept_spaced(candidates: NDArray[np.float64], existing: NDArray[np.float64], spacing: float, limit: int | None = None) -> NDArray[np.float64]:
    """Keep candidates (in order) at least ``spacing`` from existing and earlier kept points."""
    if spacing <= 0:
        return candidates if limit is None else candidates[:limit]
    cell = spacing
    grid: dict[tuple[int, int], list[tuple[float, float]]] = {}

    def key(x: float, y: float) -> tuple[int, int]:
        return int(math.floor(x / cell)), int(math.floor(y / cell))

    def free(x: float, y: float) -> bool:
        i, j = key(x, y)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for qx, qy in grid.get((i + di, j + dj), ()):
                    if (qx - x) ** 2 + (qy - y) ** 2 < spacing * spacing:
                        return False
        return True

    for x, y in existing:
        grid.setdefault(key(x, y), []).append((float(x), float(y)))
    kept = []
    for x, y in candidates:
        if limit is not None and len(kept) >= limit:
            break
        if free(x, y):
            kept.append((float(x), float(y)))
            grid.setdefault(key(x, y), []).append((float(x), float(y)))
    return np.array(kept, dtype=float).reshape(-1, 2)


def _generate(t: _Table, rng: np.random.Generator, path: NDArray[np.float64], closed: bool) -> Iterator[NDArray[np.float64]]:
    rule = t.string("rule", choices=("grid", "uniform", "pairs", "along_path"))
    if rule == "grid":
        xmin, ymin, xmax, ymax = _region(t)
        spacing = t.number("spacing", lo=0.1, lo_open=False)
        jitter = t.number("jitter", 0.0, lo=0.0)
        t.finish()
        gx, gy = np.meshgrid(np.arange(xmin + 0.5 * spacing, xmax, spacing), np.arange(ymin + 0.5 * spacing, ymax, spacing))
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        pts = pts + rng.uniform(-jitter, jitter, pts.shape)
        yield pts
    elif rule == "uniform":
        xmin, ymin, xmax, ymax = _region(t)
        count = t.integer("count", lo=0, hi=100_000)
        min_spacing = t.number("min_spacing", 0.0, lo=0.0)
        t.finish()
        cand = np.column_stack([rng.uniform(xmin, xmax, 30 * count + 10), rng.uniform(ymin, ymax, 30 * count + 10)])
        pts = _accept_spaced(cand, np.zeros((0, 2)), min_spacing, count)
        if pts.shape[0] < count:
            raise t.error("count", f"could place only {pts.shape[0]} of {count} landmarks with min_spacing {min_spacing:g} m")
        yield pts
    elif rule == "pairs":
        xmin, ymin, xmax, ymax = _region(t)
        count = t.integer("count", lo=0, hi=50_000)
        smin, smax = _interval(t, "separation", 0.0)
        min_spacing = t.number("min_spacing", 4.0, lo=0.0)
        t.finish()
        cand = np.column_stack([rng.uniform(xmin, xmax, 30 * count + 10), rng.uniform(ymin, ymax, 30 * count + 10)])
        centres = _accept_spaced(cand, np.zeros((0, 2)), min_spacing, count)
        if centres.shape[0] < count:
            raise t.error("count", f"could place only {centres.shape[0]} of {count} pairs with min_spacing {min_spacing:g} m")
        sep = rng.uniform(smin, smax, count)
        ang = rng.uniform(0.0, math.pi, count)
        off = 0.5 * sep[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        yield np.stack([centres - off, centres + off], axis=1).reshape(-1, 2)
    else:  # along_path
        spacing = t.number("spacing", lo=0.1)
        omin, omax = _interval(t, "offset", 0.0)
        sides = t.string("sides", "both", choices=("both", "alternate", "left", "right"))
        jitter = t.number("jitter", 0.0, lo=0.0)
        t.finish()
        pts = np.vstack([path, path[:1]]) if closed else path
        length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        s = np.arange(0.5 * spacing, length, spacing)
        s = np.clip(s + rng.uniform(-jitter, jitter, s.shape), 0.0, length)
        xy, normal = _path_frame(path, closed, s)
        n = s.size
        if sides == "both":
            side = np.concatenate([np.ones(n), -np.ones(n)])
            xy, normal = np.vstack([xy, xy]), np.vstack([normal, normal])
        elif sides == "alternate":
            side = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
        else:
            side = np.full(n, 1.0 if sides == "left" else -1.0)
        offset = rng.uniform(omin, omax, side.shape)
        yield xy + (side * offset)[:, None] * normal


def _segment_distance(points: NDArray[np.float64], segments: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance from each point to the nearest segment ``(x0, y0, x1, y1)``, ``(P,)``."""
    if segments.shape[0] == 0 or points.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    a, b = segments[:, :2], segments[:, 2:]
    d = b - a
    ll = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    rel = points[:, None, :] - a[None]
    t = np.clip(np.einsum("pij,ij->pi", rel, d) / ll, 0.0, 1.0)
    q = a[None] + t[..., None] * d[None]
    return np.min(np.hypot(*(points[:, None, :] - q).transpose(2, 0, 1)), axis=1)


def _box_distance(points: NDArray[np.float64], boxes: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance from each point to the nearest box (0 inside), ``(P,)``."""
    if boxes.shape[0] == 0 or points.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    rel = points[:, None, :] - boxes[None, :, :2]
    c, s = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])
    lx = np.abs(c * rel[..., 0] + s * rel[..., 1]) - 0.5 * boxes[:, 2]
    ly = np.abs(-s * rel[..., 0] + c * rel[..., 1]) - 0.5 * boxes[:, 3]
    return np.min(np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0)), axis=1)


# ---------------------------------------------------------------- parsing
def scenario_from_dict(data: dict[str, Any], *, source: str = "<dict>", text: str = "", name: str | None = None) -> Scenario:
    """Validate a scenario given as a (TOML-like) dictionary.

    Parameters
    ----------
    data : dict
        The parsed TOML document.
    source : str
        Shown in error messages (a file name).
    text : str
        The TOML source, kept in the scenario for provenance.
    name : str, optional
        Default name if ``data`` has none.

    Raises
    ------
    ScenarioError
    """
    top = _Table(data, "", source)
    sname = top.string("name", name or Path(source).stem.strip("<>") or "scenario")
    description = top.string("description", "")

    run = top.table("run")
    duration = run.number("duration", 180.0, lo=0.0, lo_open=True, hi=7200.0)
    physics_rate = run.number("physics_rate", 200.0, lo=50.0, hi=2000.0)
    control_rate = run.number("control_rate", 50.0, lo=1.0, hi=physics_rate)
    sensing_rate = run.number("sensing_rate", 10.0, lo=0.1, hi=control_rate)
    if abs(physics_rate / control_rate - round(physics_rate / control_rate)) > 1e-9:
        raise run.error("control_rate", f"must divide physics_rate ({physics_rate:g} Hz), got {control_rate:g} Hz")
    if abs(control_rate / sensing_rate - round(control_rate / sensing_rate)) > 1e-9:
        raise run.error("sensing_rate", f"must divide control_rate ({control_rate:g} Hz), got {sensing_rate:g} Hz")
    run.finish()

    # The defaults of the configuration tables are those of their dataclasses.
    rt = top.table("robot")
    pp = PurePursuitConfig()
    controller = PurePursuitConfig(
        speed=rt.number("speed", pp.speed, lo=0.0, lo_open=True, hi=2.0),
        lookahead=rt.number("lookahead", pp.lookahead, lo=0.2, hi=20.0),
        max_omega=rt.number("max_omega", pp.max_omega, lo=0.0, lo_open=True, hi=3.0),
        max_accel=rt.number("max_accel", pp.max_accel, lo=0.0, lo_open=True, hi=5.0),
    )
    hc = HuskyConfig()
    husky = HuskyConfig(
        friction=rt.number("friction", hc.friction, lo=0.05, hi=2.0),
        slip_velocity=rt.number("slip_velocity", hc.slip_velocity, lo=0.0, lo_open=True, hi=1.0),
        max_wheel_torque=rt.number("max_wheel_torque", hc.max_wheel_torque, lo=1.0, hi=500.0),
    )
    if husky.slip_velocity * physics_rate < 10.0:
        raise rt.error("slip_velocity", f"too stiff for physics_rate {physics_rate:g} Hz (slip_velocity * physics_rate must be >= 10)")
    start = rt.vector("start", 3, None) if rt.has("start") else None
    rt.finish()

    pt = top.table("path")
    if not pt.data:
        raise top.error("path", "is required (waypoints or a shape)")
    closed = pt.boolean("closed", True)
    loops = pt.number("loops", None, lo=0.0, lo_open=True, hi=1000.0) if pt.has("loops") else None
    if loops is not None and not closed:
        raise pt.error("loops", "only a closed path can be driven in loops")
    spacing = pt.number("spacing", 0.5, lo=0.05, hi=10.0)
    if pt.has("waypoints") == pt.has("shape"):
        raise pt.error("waypoints", "give either 'waypoints' or 'shape', not both or neither")
    if pt.has("waypoints"):
        path = np.array(pt.rows("waypoints", 2), dtype=float).reshape(-1, 2)
        if path.shape[0] < 2:
            raise pt.error("waypoints", "needs at least two points")
        if np.any(np.hypot(*np.diff(path, axis=0).T) < 1e-6):
            raise pt.error("waypoints", "has repeated consecutive points")
    else:
        shape = pt.string("shape", choices=("rounded_rectangle", "ellipse", "lawnmower"))
        if shape == "rounded_rectangle":
            center = pt.vector("center", 2, (0.0, 0.0))
            size = pt.vector("size", 2, lo=0.5)
            corner = pt.number("corner_radius", 0.25 * min(size), lo=0.1, hi=0.5 * min(size))
            if not closed:
                raise pt.error("closed", "a rounded rectangle is a closed path")
            path = _rounded_rectangle(center, size, corner, spacing)
        elif shape == "ellipse":
            center = pt.vector("center", 2, (0.0, 0.0))
            radii = pt.vector("radii", 2, lo=0.5)
            if not closed:
                raise pt.error("closed", "an ellipse is a closed path")
            path = _ellipse(center, radii, spacing)
        else:
            region = _region(pt)
            lane = pt.number("lane_spacing", lo=1.0)
            if closed:
                raise pt.error("closed", "a lawnmower path is open: set closed = false")
            if region[3] - region[1] < lane:
                raise pt.error("lane_spacing", "is larger than the region's height")
            path = _lawnmower(region, lane, spacing)
    pt.finish()

    wt = top.table("walls")
    wall_thickness = wt.number("thickness", 0.2, lo=0.01, hi=5.0)
    wall_height = wt.number("height", 1.5, lo=0.05, hi=20.0)
    walls = [tuple(s) for s in wt.rows("segments", 4, [])]
    for i, (x0, y0, x1, y1) in enumerate(walls):
        if math.hypot(x1 - x0, y1 - y0) < 1e-6:
            raise wt.error(f"segments[{i}]", "has two equal end points")
    for i, (x0, y0, x1, y1) in enumerate(wt.rows("rectangles", 4, [])):
        if not (x1 > x0 and y1 > y0):
            raise wt.error(f"rectangles[{i}]", "must be [xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin")
        walls += [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
    wt.finish()
    walls_a = np.array(walls, dtype=float).reshape(-1, 4)

    bt = top.table("boxes")
    box_height = bt.number("height", 1.0, lo=0.05, hi=20.0)
    boxes = []
    for i, row in enumerate(bt.rows("items", (5, 6), [])):
        if min(row[2], row[3]) <= 0 or (len(row) == 6 and row[5] <= 0):
            raise bt.error(f"items[{i}]", "sizes and height must be positive")
        boxes.append((row[0], row[1], row[2], row[3], math.radians(row[4]), row[5] if len(row) == 6 else box_height))
    bt.finish()
    boxes_a = np.array(boxes, dtype=float).reshape(-1, 6)

    lt = top.table("landmarks")
    height = lt.number("height", 2.0, lo=0.1, hi=50.0)
    if lt.has("radius") and lt.has("radius_choices"):
        raise lt.error("radius", "give either 'radius' or 'radius_choices', not both")
    radius_choices = lt.numbers("radius_choices", lo=0.01, hi=5.0) if lt.has("radius_choices") else None
    radius = lt.number("radius", 0.15, lo=0.01, hi=5.0)
    max_radius = max(radius_choices) if radius_choices is not None else radius
    explicit = np.array(lt.rows("positions", 2, []), dtype=float).reshape(-1, 2)
    layout_seed = lt.integer("seed", 0, lo=0)
    clear_of_path = lt.number("clear_of_path", 1.5, lo=0.0)
    clear_of_structures = lt.number("clear_of_structures", 0.5, lo=0.0)
    min_spacing = lt.number("min_spacing", 0.0, lo=0.0)
    rng = np.random.default_rng(layout_seed)
    generated = [pts for g in lt.tables("generate") for pts in _generate(g, rng, path, closed)]
    lt.finish()
    gen = np.vstack(generated) if generated else np.zeros((0, 2))
    if gen.shape[0]:
        from scipy.spatial import cKDTree

        dense = _resample(path, closed, 0.1)
        d_path, _ = cKDTree(dense).query(gen)
        d_walls = _segment_distance(gen, walls_a) - 0.5 * wall_thickness
        d_boxes = _box_distance(gen, boxes_a[:, :5])
        keep = (d_path >= clear_of_path) & (np.minimum(d_walls, d_boxes) >= clear_of_structures + max_radius)
        gen = gen[keep]
        gen = _accept_spaced(gen, explicit, min_spacing)
    landmark_xy = np.vstack([explicit, gen])
    n = landmark_xy.shape[0]
    if n > 100_000:
        raise lt.error("generate", f"makes {n} landmarks; at most 100000 are supported")
    landmark_radius = rng.choice(np.array(radius_choices), n) if radius_choices is not None else np.full(n, radius)

    if start is None:
        d = path[1] - path[0]
        start_pose = np.array([path[0, 0], path[0, 1], math.atan2(d[1], d[0])])
    else:
        start_pose = np.array([start[0], start[1], math.radians(start[2])])

    ot = top.table("odometry")
    oc = OdometryConfig()
    odometry = OdometryConfig(
        track_width=ot.number("track_width", oc.track_width, lo=0.1, hi=10.0),
        sigma_travel=ot.number("sigma_travel", oc.sigma_travel, lo=0.0, hi=1.0),
        scale_error=ot.vector("scale_error", 2, oc.scale_error, lo=-0.5, hi=0.5),  # type: ignore[arg-type]
    )
    ot.finish()

    mt = top.table("motion_noise")
    alpha = np.array(mt.vector("alpha", 4, (0.05, 0.05, 0.05, 0.05), lo=0.0, hi=100.0))
    mt.finish()

    st = top.table("landmark_sensor")
    lsc = LandmarkSensorConfig()
    max_range = st.number("max_range", lsc.max_range, lo=0.0, lo_open=True, hi=1000.0)
    sensor = LandmarkSensorConfig(
        max_range=max_range,
        min_range=st.number("min_range", lsc.min_range, lo=0.0, hi=max_range, hi_open=True),
        fov=st.degrees("fov_deg", lsc.fov, lo=0.0, lo_open=True, hi=360.0),
        sigma_range=st.number("sigma_range", lsc.sigma_range, lo=0.0, lo_open=True, hi=100.0),
        sigma_bearing=st.degrees("sigma_bearing_deg", lsc.sigma_bearing, lo=0.0, lo_open=True, hi=90.0),
        detection_probability=st.number("detection_probability", lsc.detection_probability, lo=0.0, hi=1.0),
        clutter_rate=st.number("clutter_rate", lsc.clutter_rate, lo=0.0, hi=1000.0),
        occlusion=st.boolean("occlusion", lsc.occlusion),
        height=st.number("height", lsc.height, lo=0.05, hi=10.0),
    )
    st.finish()
    if sensor.occlusion and sensor.height >= height:
        raise st.error("height", f"must be below the landmark height ({height:g} m) for the line of sight to see them")

    lidar = None
    if top.has("lidar"):
        ld = top.table("lidar")
        model = ld.string("model", "ideal", choices=tuple(_LIDAR_MODELS))
        lc = _LIDAR_MODELS[model]()
        lmax = ld.number("max_range", lc.max_range, lo=0.0, lo_open=True, hi=1000.0)
        lidar = LidarConfig(
            beams=ld.integer("beams", lc.beams, lo=1, hi=16384),
            fov=ld.degrees("fov_deg", lc.fov, lo=0.0, lo_open=True, hi=360.0),
            min_range=ld.number("min_range", lc.min_range, lo=0.0, hi=lmax, hi_open=True),
            max_range=lmax,
            sigma=ld.number("sigma", lc.sigma, lo=0.0, hi=10.0),
            height=ld.number("height", lc.height, lo=0.05, hi=10.0),
            rate=ld.number("rate", lc.rate, lo=0.0, lo_open=True, hi=sensing_rate),
            bias=ld.number("bias", lc.bias, lo=-10.0, hi=10.0),
            resolution=ld.number("resolution", lc.resolution, lo=0.0, hi=10.0),
            intensity=ld.boolean("intensity", lc.intensity),
            reflector_intensity=ld.number("reflector_intensity", lc.reflector_intensity, lo=0.0, hi=1e6),
            surface_intensity=ld.number("surface_intensity", lc.surface_intensity, lo=0.0, hi=1e6),
            intensity_sigma=ld.number("intensity_sigma", lc.intensity_sigma, lo=0.0, hi=1e6),
        )
        if abs(sensing_rate / lidar.rate - round(sensing_rate / lidar.rate)) > 1e-9:
            raise ld.error("rate", f"must divide sensing_rate ({sensing_rate:g} Hz), got {lidar.rate:g} Hz")
        ld.finish()
    top.finish()

    return Scenario(
        name=sname,
        description=description,
        text=text,
        source=source,
        duration=duration,
        physics_rate=physics_rate,
        control_rate=control_rate,
        sensing_rate=sensing_rate,
        robot=husky,
        controller=controller,
        start=_ro(start_pose),
        path=_ro(path),
        path_closed=closed,
        path_loops=loops,
        landmark_xy=_ro(landmark_xy),
        landmark_radius=_ro(landmark_radius),
        landmark_height=height,
        walls=_ro(walls_a),
        wall_thickness=wall_thickness,
        wall_height=wall_height,
        boxes=_ro(boxes_a),
        odometry=odometry,
        alpha=_ro(alpha),
        landmark_sensor=sensor,
        lidar=lidar,
    )


def parse_scenario(text: str, *, source: str = "<string>", name: str | None = None) -> Scenario:
    """Parse and validate a scenario from TOML text.

    Raises
    ------
    ScenarioError
        For malformed TOML and for every invalid key.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: malformed TOML: {e}") from None
    return scenario_from_dict(data, source=source, text=text, name=name)


#: Largest scenario file read [bytes] (the shipped ones have 2-4 kB).
MAX_SCENARIO_BYTES = 1_000_000


def read_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Raises
    ------
    ScenarioError
        If the file is missing, unreadable or invalid.
    """
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():
        raise ScenarioError(f"{path}: not a regular file (a scenario is a .toml text file)")
    if path.is_file() and path.stat().st_size > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{path}: {path.stat().st_size} bytes; a scenario file has at most {MAX_SCENARIO_BYTES}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read the scenario file ({e})") from None
    return parse_scenario(text, source=str(path), name=path.stem)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``"loop"``) or a scenario file by path.

    A string that is the name of a shipped scenario (:func:`list_scenarios`)
    loads that one; anything else (a :class:`~pathlib.Path`, or a string
    ending in ``.toml`` or naming an existing file) is read as a file.

    Raises
    ------
    ScenarioError
        For an unknown name and for any invalid file.
    """
    if isinstance(name_or_path, str) and name_or_path in list_scenarios():
        return read_scenario(scenario_dir() / f"{name_or_path}.toml")
    p = Path(name_or_path)
    if isinstance(name_or_path, Path) or p.suffix == ".toml" or p.exists():
        return read_scenario(p)
    raise ScenarioError(
        f"unknown scenario {str(name_or_path)!r}: shipped scenarios are {', '.join(list_scenarios()) or '(none)'}, "
        "or give the path of a .toml file"
    )
