"""Record a run of a scenario in the PyBullet world into a :class:`sim.log.Log`.

The robot follows the scenario's path with pure pursuit (the controller uses
the true pose, so every run drives the same route). At every control step the
wheel encoders are read and integrated by the odometry; at every sensing step
the true pose, the odometry pose, the landmark observations and (at the
lidar's rate) a lidar scan are stored. The log's odometry increments are
``u[k] = relative_motion(odometry[k-1], odometry[k])`` with ``u[0] = 0``, and its
``initial_pose`` is the true start pose, so ``log.dead_reckoning()``
reproduces the odometry poses.

The noise of the odometry, the landmark sensor and the lidar come from three
independent streams spawned from ``seed``: the same scenario and seed give an
identical log, and switching the lidar on or off does not change the other
streams.

A live consumer (a filter run as the robot drives, a view of the run) is
given each step as it is recorded (:class:`RecordedStep`, read-only arrays);
it draws no random numbers of the recording's streams, so the log is the same
with or without it, in ``DIRECT`` mode as in the GUI. With the GUI and no
consumer of its own, the run is shown by a :class:`sim.live.LiveView`
(observation rays, the true path, pause, speed and camera keys).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np
from numpy.typing import NDArray

import sim
from sim.geometry import relative_motion
from sim.log import LidarScans, Log, make_log
from sim.scenario import Scenario
from sim.sensors import WheelOdometry, beam_angles, lidar_scan, observe_landmarks
from sim.world import DEFAULT_WINDOW, Husky, PurePursuit, World, WorldError

__all__ = ["record", "recording_memory", "build_world", "render_scenario", "RecordedStep", "SETTLE_TIME"]

#: Time [s] the robot stands still after being placed, before the first step.
SETTLE_TIME = 0.5


@dataclasses.dataclass(frozen=True)
class RecordedStep:
    """One sensing step of a recording, as it is recorded (the arrays are read-only).

    Attributes
    ----------
    k : int
        Step index.
    t : float, [s]
    truth : (3,) float, [m, m, rad]
        True pose.
    u : (3,) float, [rad, m, rad]
        Odometry increments since the previous step (zeros at step 0): the
        log's ``u[k]``.
    z : (K, 2) float, ``(range [m], bearing [rad])``
        Landmark observations.
    ids : (K,) int
        Their landmark ids (negative: clutter).
    final : bool
        The last step of the run (the route is driven or the time is up).
    """

    k: int
    t: float
    truth: NDArray[np.float64]
    u: NDArray[np.float64]
    z: NDArray[np.float64]
    ids: NDArray[np.int64]
    final: bool


#: What :func:`record` calls with the world once it is built; it returns the
#: callable that is given each :class:`RecordedStep`.
LiveConsumer = Callable[[World], Callable[[RecordedStep], None]]


def _read_only(a: NDArray) -> NDArray:
    view = a.view()
    view.flags.writeable = False
    return view


def build_world(scenario: Scenario, *, gui: bool = False, window: tuple[int, int] = DEFAULT_WINDOW) -> tuple[World, Husky]:
    """Build the scenario's world with the robot at its start pose, settled on the ground.

    The caller owns the world: close it (or use it in a ``with`` block).
    ``window`` is the GUI window's size [px].
    """
    world = World(gui=gui, physics_rate=scenario.physics_rate, window=window)
    try:
        xmin, ymin, xmax, ymax = scenario.bounds()
        world.add_ground((0.5 * (xmin + xmax), 0.5 * (ymin + ymax)))
        world.add_landmarks(scenario.landmark_xy, scenario.landmark_radius, scenario.landmark_height)
        for x0, y0, x1, y1 in scenario.walls:
            world.add_wall((x0, y0), (x1, y1), scenario.wall_thickness, scenario.wall_height)
        for cx, cy, sx, sy, yaw, h in scenario.boxes:
            world.add_box((cx, cy), (sx, sy), yaw, h)
        robot = world.add_husky(scenario.start, scenario.robot)
        world.step(round(SETTLE_TIME * scenario.physics_rate))
    except BaseException:
        world.close()
        raise
    return world, robot


#: The recording stops with an error if the route progress stalls this long [s].
STUCK_TIME = 20.0


def _check_robot(robot: Husky, controller: PurePursuit, t: float, history: list[tuple[float, float]]) -> None:
    """Raise :class:`WorldError` if the robot fell, tipped over or is stuck (called about once a second)."""
    z, tilt = robot.base_height_and_tilt()
    x, y, _ = robot.pose()
    if z < -0.3 or tilt > math.radians(60.0):
        raise WorldError(f"the robot fell or tipped over at t = {t:.1f} s near ({x:.1f}, {y:.1f}) m")
    history.append((t, controller.progress))
    while history and history[0][0] < t - STUCK_TIME:
        history.pop(0)
    if t >= STUCK_TIME and controller.remaining() > 0.5 and history[-1][1] - history[0][1] < 0.5:
        raise WorldError(
            f"the robot is stuck at t = {t:.1f} s near ({x:.1f}, {y:.1f}) m "
            f"(no progress along the path for {STUCK_TIME:g} s; is an obstacle on the path?)"
        )


def _json(cfg: Any) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()}


def _pybullet_version() -> str:
    try:
        return version("pybullet")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def world_description(scenario: Scenario) -> dict[str, Any]:
    """The JSON-able ``log.world`` of a scenario (geometry for plotting)."""
    r = scenario.landmark_radius
    same = r.size > 0 and bool(np.all(r == r[0]))
    return {
        "walls": scenario.walls.tolist(),
        "wall_thickness": scenario.wall_thickness,
        "wall_height": scenario.wall_height,
        "boxes": scenario.boxes[:, :5].tolist(),
        "box_height": scenario.boxes[:, 5].tolist(),
        "landmark_radius": float(r[0]) if same else r.tolist(),
        "landmark_height": scenario.landmark_height,
        "path": scenario.path.tolist(),
        "path_closed": scenario.path_closed,
        "bounds": list(scenario.bounds()),
    }


def recording_memory(scenario: Scenario, duration: float | None = None) -> int:
    """An upper estimate of the memory [bytes] that :func:`record` needs for ``scenario``.

    Counts the per-step arrays and lists (truth, odometry, observations of at
    most every landmark in range, about 200 bytes of list overhead a step),
    the lidar scans twice (the list and the stacked arrays) and the log made
    from them; used to refuse a recording that cannot fit before it starts.
    """
    duration = scenario.duration if duration is None else float(duration)
    T = int(math.floor(duration * scenario.sensing_rate + 1e-9)) + 1
    per_obs = 2 * 8 + 8 + 8  # z, id, step
    seen = min(scenario.n_landmarks, 200)  # at most every landmark, and the sensor sees a neighbourhood
    per_step = 3 * 3 * 8 + 200 + seen * per_obs * 2
    lidar = scenario.lidar
    scans = 0
    if lidar is not None:
        n_scans = T // max(1, round(scenario.sensing_rate / lidar.rate)) + 1
        scans = 2 * n_scans * lidar.beams * (4 + 4)
    return int(2 * T * per_step + scans)


def record(
    scenario: Scenario,
    seed: int,
    *,
    duration: float | None = None,
    progress: bool = False,
    gui: bool = False,
    window: tuple[int, int] = DEFAULT_WINDOW,
    live: LiveConsumer | None = None,
) -> Log:
    """Simulate ``scenario`` and return the log of the run.

    Parameters
    ----------
    scenario : Scenario
    seed : int
        Seed of the sensor noise (non-negative).
    duration : float, optional, [s]
        Override of the scenario's duration (e.g. a short run).
    progress : bool
        Show a progress bar (tqdm, on stderr).
    gui : bool
        Show the run in PyBullet's GUI. Without ``live``, a
        :class:`sim.live.LiveView` shows it, paced to real time.
    window : (int, int), [px]
        Size of the GUI window.
    live : callable(world) -> callable(step), optional
        Called with the world once it is built; the callable it returns is
        given every :class:`RecordedStep` as soon as it is recorded (it draws,
        paces and runs filters as it likes; the log does not depend on it).

    Returns
    -------
    Log
        ``T`` steps at the scenario's sensing rate: until the path is driven or
        the duration is over, whichever comes first.

    Raises
    ------
    WorldError
        The robot fell, tipped over or got stuck, or the GUI window was closed.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if duration is not None:
        scenario = scenario.with_duration(duration)
    rng_odo, rng_obs, rng_lidar = (np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(3))
    n_ctrl = round(scenario.physics_rate / scenario.control_rate)
    n_sense = round(scenario.control_rate / scenario.sensing_rate)
    dt_ctrl = 1.0 / scenario.control_rate
    T_max = int(math.floor(scenario.duration * scenario.sensing_rate + 1e-9)) + 1
    sensor, lidar = scenario.landmark_sensor, scenario.lidar
    lidar_every = round(scenario.sensing_rate / lidar.rate) if lidar is not None else 0
    angles = beam_angles(lidar) if lidar is not None else None

    truth = np.zeros((T_max, 3))
    odo_pose = np.zeros((T_max, 3))
    obs_step: list[NDArray[np.int64]] = []
    obs_z: list[NDArray[np.float64]] = []
    obs_id: list[NDArray[np.int64]] = []
    scan_step: list[int] = []
    scan_ranges: list[NDArray[np.float32]] = []
    scan_hits: list[NDArray[np.int32]] = []
    scan_intensity: list[NDArray[np.float32]] = []

    from tqdm.auto import tqdm

    world, robot = build_world(scenario, gui=gui, window=window)
    with world, tqdm(total=T_max, disable=not progress, unit="step", desc=f"recording {scenario.name}") as bar:
        controller = PurePursuit(
            scenario.path, closed=scenario.path_closed, loops=scenario.path_loops, config=scenario.controller
        )
        odometry = WheelOdometry(scenario.odometry, robot.pose(), robot.wheel_angles())
        if live is None and gui:
            live = _show_run(scenario)
        on_step = live(world) if live is not None else None
        progress_log: list[tuple[float, float]] = []
        check_every = max(1, round(scenario.sensing_rate))
        T = T_max
        try:
            for k in range(T_max):
                if k > 0:
                    for _ in range(n_sense):
                        v, omega = controller.command(robot.pose(), dt_ctrl)
                        robot.drive(v, omega)
                        world.step(n_ctrl)
                        odometry.update(robot.wheel_angles(), rng_odo)
                pose = robot.pose()
                if k % check_every == 0:
                    _check_robot(robot, controller, k / scenario.sensing_rate, progress_log)
                truth[k] = pose
                odo_pose[k] = odometry.pose
                z, ids = observe_landmarks(world, pose, sensor, rng_obs)
                obs_step.append(np.full(ids.shape[0], k, dtype=np.int64))
                obs_z.append(z)
                obs_id.append(ids)
                if lidar is not None and k % lidar_every == 0:
                    ranges, hit_id, intensity = lidar_scan(world, pose, lidar, rng_lidar, angles)
                    scan_step.append(k)
                    scan_ranges.append(ranges)
                    scan_hits.append(hit_id)
                    if intensity is not None:
                        scan_intensity.append(intensity)
                bar.update(1)
                if on_step is not None:
                    u_k = relative_motion(odo_pose[k - 1], odo_pose[k]) if k > 0 else np.zeros(3)
                    on_step(RecordedStep(
                        k=k, t=k / scenario.sensing_rate, truth=_read_only(truth[k].copy()), u=_read_only(u_k),
                        z=_read_only(z), ids=_read_only(ids), final=controller.done or k == T_max - 1,
                    ))
                if controller.done:
                    T = k + 1
                    bar.total = T  # the route ended before the time limit: the bar ends full
                    bar.refresh()
                    break
        except world.p.error:
            if gui and not world.window_open:
                raise WorldError("the PyBullet window was closed; the recording was stopped") from None
            raise
        path_done = controller.done

    truth, odo_pose = truth[:T], odo_pose[:T]
    u = np.zeros((T, 3))
    if T > 1:
        u[1:] = relative_motion(odo_pose[:-1], odo_pose[1:])
    scans = None
    if lidar is not None:
        scans = LidarScans(
            step=np.asarray(scan_step, dtype=np.int64),
            angles=np.asarray(angles, dtype=float),
            ranges=np.vstack(scan_ranges).astype(np.float32),
            hit_id=np.vstack(scan_hits).astype(np.int32),
            max_range=float(lidar.max_range),
            min_range=float(lidar.min_range),
            sigma=float(lidar.sigma),
            intensity=np.vstack(scan_intensity).astype(np.float32) if lidar.intensity else None,
        )
    meta = {
        "scenario": scenario.name,
        "scenario_source": scenario.source,
        "scenario_toml": scenario.text,
        "description": scenario.description,
        "seed": int(seed),
        "kit_version": sim.__version__,
        "pybullet_version": _pybullet_version(),
        "duration": (T - 1) / scenario.sensing_rate,
        "duration_limit": scenario.duration,
        "path_done": bool(path_done),
        "rates": {
            "physics": scenario.physics_rate,
            "control": scenario.control_rate,
            "sensing": scenario.sensing_rate,
            "lidar": lidar.rate if lidar is not None else None,
        },
        "robot": _json(scenario.robot),
        "controller": _json(scenario.controller),
        "odometry": _json(scenario.odometry),
        "landmark_sensor": _json(sensor),
        "lidar": _json(lidar) if lidar is not None else None,
    }
    return make_log(
        source=f"sim:{scenario.name}",
        t=np.arange(T) / scenario.sensing_rate,
        u=u,
        initial_pose=truth[0],
        obs_step=np.concatenate(obs_step[:T]),
        obs_z=np.vstack(obs_z[:T]),
        obs_id=np.concatenate(obs_id[:T]),
        alpha=scenario.alpha,
        Q=sensor.Q,
        truth=truth,
        landmark_id=scenario.landmark_id,
        landmark_xy=scenario.landmark_xy,
        max_range=float(sensor.max_range),
        fov=float(sensor.fov),
        scans=scans,
        world=world_description(scenario),
        meta=meta,
    )


def _show_run(scenario: Scenario) -> LiveConsumer:
    """The GUI of a recording without a consumer of its own: a live view of the truth and the observations."""

    def start(world: World) -> Callable[[RecordedStep], None]:
        from sim.live import LiveView

        view = LiveView(world, scenario.bounds(), ray_height=scenario.landmark_sensor.height)
        return lambda step: view.show(step.t, step.truth, step.z, step.ids, final=step.final)

    return start


def render_scenario(scenario: Scenario, width: int = 960, height: int = 640) -> NDArray[np.uint8]:
    """A picture of the scenario's world from an oblique bird's-eye view.

    Returns
    -------
    (height, width, 3) uint8 RGB image.
    """
    xmin, ymin, xmax, ymax = scenario.bounds(margin=1.0)
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    extent = max(xmax - xmin, (ymax - ymin) * width / height)
    world, _ = build_world(scenario)
    with world:
        return world.render(
            width,
            height,
            eye=(cx, cy - 0.75 * extent, 0.8 * extent),
            target=(cx, cy, 0.0),
            fov=50.0,
            far=5.0 * extent,
        )
