"""The PyBullet world: ground, landmarks, walls, boxes, the Husky robot and a path follower.

A :class:`World` owns one PyBullet physics client (``DIRECT`` by default,
``GUI`` on request) and disconnects it on :meth:`World.close` or at the end of
a ``with`` block. Every PyBullet call passes that client's id, so several
worlds can live in one process (only one of them with a GUI). A GUI window
shows the 3D view alone, at the size asked for; PyBullet's console messages
are kept out of the terminal while the GUI is open (Python's output still
shows), and
neither the mouse nor PyBullet's own keyboard shortcuts can change the run
(:mod:`sim.live` draws into the view and reads the keys).

Static geometry is built for fast simulation with thousands of landmarks:
cylinders are grouped into static compound bodies of up to
:data:`MAX_COMPOUND` shapes (PyBullet's limit per compound) with maximal
coordinates, which the physics step skips almost for free. A ray that hits such
a body is attributed to the cylinder of that body whose axis is nearest to the
hit point.

The robot is the Clearpath Husky of ``pybullet_data`` driven by velocity
control of its four wheel joints (skid steering). PyBullet's own wheel-ground
friction is switched off and replaced by an isotropic tyre model
(:class:`HuskyConfig`): PyBullet's multibody friction works along world-fixed
axes, which made the turn rate of a skid-steered robot depend on its heading.
The tyre model is a regularised Coulomb friction,
``F = -mu N s / sqrt(|s|^2 + v_s^2)`` for a slip velocity ``s`` of the wheel's
contact point, with the normal force ``N`` taken from PyBullet's contacts. It
makes the Husky's effective track width larger than its geometric track of
0.571 m, as skid steering does on the real robot (Clearpath's own controller
uses a factor 1.875); ``benchmarks/bench_record.py --rates`` measures it
(``benchmarks/RESULTS.md``).

Rays (sensors) never hit a robot: robots are in their own collision group
:data:`ROBOT_GROUP`, which the rays' collision mask leaves out.
"""

from __future__ import annotations

import bisect
import contextlib
import ctypes
import math
import os
import sys
import weakref
from dataclasses import dataclass
from types import ModuleType
from typing import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import wrap_angle
from sim.log import HIT_NOTHING, HIT_STRUCTURE

__all__ = [
    "World",
    "WorldError",
    "Husky",
    "HuskyConfig",
    "PurePursuit",
    "PurePursuitConfig",
    "RayHits",
    "MAX_COMPOUND",
    "ROBOT_GROUP",
    "DEFAULT_WINDOW",
    "GUI_FOV",
    "check_window",
]

#: PyBullet accepts at most this many shapes in one compound collision shape.
MAX_COMPOUND = 16
#: Collision group bit of robot links; sensor rays exclude it.
ROBOT_GROUP = 4
_RAY_MASK = -1 ^ ROBOT_GROUP
#: PyBullet's rayTestBatch accepts at most this many rays per call.
_MAX_RAYS = 16384
#: Size [px] of the GUI window unless asked otherwise (16:9, as projectors are).
DEFAULT_WINDOW = (1280, 720)
#: Smallest and largest GUI window side [px] accepted.
WINDOW_LIMITS = (200, 8192)
#: Vertical field of view [deg] of PyBullet's GUI camera (fixed by PyBullet; the
#: horizontal one follows from the window's aspect ratio).
GUI_FOV = 90.0


class WorldError(RuntimeError):
    """The PyBullet world cannot be created or used as asked."""


def check_window(window: tuple[int, int]) -> tuple[int, int]:
    """``window = (width, height)`` [px] of a GUI window, checked against :data:`WINDOW_LIMITS`.

    Raises
    ------
    ValueError
        Not two integers within the limits.
    """
    lo, hi = WINDOW_LIMITS
    try:
        width, height = window
    except (TypeError, ValueError):
        raise ValueError(f"a window size is (width, height), got {window!r}") from None
    for side in (width, height):
        if isinstance(side, bool) or not isinstance(side, (int, np.integer)) or not lo <= side <= hi:
            raise ValueError(f"window sides must be integers in {lo}..{hi} px, got {window!r}")
    return int(width), int(height)


# --------------------------------------------------------------- quiet import
@contextlib.contextmanager
def _quiet_fds() -> Iterator[None]:
    """Silence C-level output to file descriptors 1 and 2 within the block.

    PyBullet prints its build line at import and warnings while loading URDF
    files straight from C, past ``sys.stdout``; redirecting the descriptors
    (and flushing the C stdio buffers before restoring them) keeps notebooks,
    tests and command lines clean. If the descriptors cannot be duplicated
    (no console), the block runs unsilenced.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = (os.dup(1), os.dup(2))
    except OSError:
        yield
        return
    try:
        libc = ctypes.CDLL(None)
        fflush = libc.fflush
    except (OSError, AttributeError, TypeError):
        fflush = None
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        if fflush is not None:
            fflush(None)
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _import_pybullet() -> ModuleType:
    """Import and return :mod:`pybullet` without its build-time banner."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with _quiet_fds():
        import pybullet
    return pybullet


def _data_path() -> str:
    import pybullet_data

    return pybullet_data.getDataPath()


class _SilencedConsole:
    """While a GUI is open: C-level output to descriptors 1 and 2 goes nowhere, Python's still shows.

    PyBullet's GUI threads print at any time (a dozen lines when its window is
    closed), so a scoped :func:`_quiet_fds` cannot catch them. Instead the
    descriptors point at ``os.devnull`` until :meth:`restore`, and
    ``sys.stdout`` / ``sys.stderr``, where they are the streams of those
    descriptors, are swapped for streams on duplicates of the originals
    (elsewhere, e.g. under a test runner's capture, they are left alone). If
    the descriptors cannot be duplicated (no console), nothing changes.
    """

    def __init__(self) -> None:
        self.saved: tuple[int, int] | None = None
        self.swapped: dict[str, tuple[object, object]] = {}
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        try:
            self.saved = (os.dup(1), os.dup(2))
        except OSError:
            return
        for name, fd, saved in (("stdout", 1, self.saved[0]), ("stderr", 2, self.saved[1])):
            old = getattr(sys, name)
            try:
                same = old.fileno() == fd
            except (AttributeError, OSError, ValueError):
                same = False
            if same:
                new = open(saved, "w", buffering=1, encoding=old.encoding, errors=old.errors, closefd=False)
                setattr(sys, name, new)
                self.swapped[name] = (old, new)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        os.close(devnull)

    def restore(self) -> None:
        """Point the descriptors and streams back at the console (idempotent)."""
        if self.saved is None:
            return
        for name, (old, new) in self.swapped.items():
            with contextlib.suppress(Exception):
                new.flush()  # type: ignore[attr-defined]
            if getattr(sys, name) is new:
                setattr(sys, name, old)
        with contextlib.suppress(OSError, AttributeError, TypeError):
            ctypes.CDLL(None).fflush(None)
        os.dup2(self.saved[0], 1)
        os.dup2(self.saved[1], 2)
        for fd in self.saved:
            os.close(fd)
        self.saved = None


def _disconnect(p: ModuleType, client: int, console: _SilencedConsole | None = None) -> None:
    try:
        with contextlib.suppress(Exception), _quiet_fds():  # the GUI says goodbye in a dozen lines
            p.disconnect(physicsClientId=client)
    finally:
        if console is not None:
            console.restore()


def _has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


# ------------------------------------------------------------------- robot
@dataclass(frozen=True)
class HuskyConfig:
    """Physical parameters of the simulated Husky.

    Attributes
    ----------
    wheel_radius : float, [m]
    wheel_track : float, [m]
        Geometric distance between the left and right wheels (2 x 0.2854).
    max_wheel_torque : float, [N m]
        Force limit of each wheel's velocity controller.
    max_wheel_speed : float, [rad/s]
        Commanded wheel speeds are clipped to this.
    friction : float
        Coulomb friction coefficient of the tyre model.
    slip_velocity : float, [m/s]
        Regularisation of the tyre model: the slip at which friction reaches
        ``1/sqrt(2)`` of its Coulomb limit. Smaller is stiffer; keep
        ``slip_velocity * physics_rate`` at least 10 for a stable step (a
        scenario must).
    command_track_width : float, [m]
        Track width used to turn ``(v, omega)`` into wheel speeds; close to
        the robot's effective track so that commanded turn rates are met.
    """

    wheel_radius: float = 0.17775
    wheel_track: float = 0.5708
    max_wheel_torque: float = 50.0
    max_wheel_speed: float = 12.0
    friction: float = 1.0
    slip_velocity: float = 0.1
    command_track_width: float = 1.0


class Husky:
    """The Husky of ``pybullet_data`` in a :class:`World` (create it with :meth:`World.add_husky`).

    Wheels are ordered ``front_left, rear_left, front_right, rear_right``
    (:attr:`WHEEL_JOINTS`) in every array of this class.
    """

    WHEEL_JOINTS = ("front_left_wheel", "rear_left_wheel", "front_right_wheel", "rear_right_wheel")

    def __init__(self, world: "World", pose: ArrayLike, config: HuskyConfig = HuskyConfig()) -> None:
        p, cid = world.p, world.client
        x, y, theta = (float(v) for v in np.asarray(pose, dtype=float).reshape(3))
        self.world = world
        self.config = config
        with _quiet_fds():
            self.body = p.loadURDF(
                os.path.join(_data_path(), "husky", "husky.urdf"),
                [x, y, 0.0],
                p.getQuaternionFromEuler([0.0, 0.0, theta]),
                flags=p.URDF_MERGE_FIXED_LINKS,
                physicsClientId=cid,
            )
        names = {
            p.getJointInfo(self.body, j, physicsClientId=cid)[1].decode(): j
            for j in range(p.getNumJoints(self.body, physicsClientId=cid))
        }
        missing = [n for n in self.WHEEL_JOINTS if n not in names]
        if missing:
            raise WorldError(f"husky.urdf lacks the wheel joints {missing}")
        self.wheels = [names[n] for n in self.WHEEL_JOINTS]
        # The base link frame (base_footprint, on the ground between the
        # wheels) relative to the centre of mass frame PyBullet reports.
        info = p.getDynamicsInfo(self.body, -1, physicsClientId=cid)
        self._com_offset = np.asarray(info[3], dtype=float)
        if not np.allclose(info[4], (0.0, 0.0, 0.0, 1.0)):
            raise WorldError("unexpected rotated inertial frame of the Husky base")
        for link in [-1, *range(p.getNumJoints(self.body, physicsClientId=cid))]:
            p.setCollisionFilterGroupMask(self.body, link, ROBOT_GROUP, -1, physicsClientId=cid)
        for j in self.wheels:
            # Wheel-ground friction is the tyre model's job (see the module docstring).
            p.changeDynamics(
                self.body, j, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0, physicsClientId=cid
            )
        self.set_wheel_speeds(0.0, 0.0)

    # ----------------------------------------------------------- state
    def base_height_and_tilt(self) -> tuple[float, float]:
        """Height [m] of the base frame above ``z = 0`` and its tilt [rad] from upright."""
        p, cid = self.world.p, self.world.client
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        R = np.asarray(p.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        origin = np.asarray(pos) - R @ self._com_offset
        return float(origin[2]), float(math.acos(min(max(R[2, 2], -1.0), 1.0)))

    def pose(self) -> NDArray[np.float64]:
        """True planar pose of the base frame, ``(3,)`` ``(x, y, yaw)`` in ``[m, m, rad]``."""
        p, cid = self.world.p, self.world.client
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        R = np.asarray(p.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        origin = np.asarray(pos) - R @ self._com_offset
        yaw = math.atan2(R[1, 0], R[0, 0])
        return np.array([origin[0], origin[1], float(wrap_angle(yaw))])

    def wheel_angles(self) -> NDArray[np.float64]:
        """Wheel joint angles (encoders), ``(4,)`` [rad], in :attr:`WHEEL_JOINTS` order."""
        p, cid = self.world.p, self.world.client
        return np.array([s[0] for s in p.getJointStates(self.body, self.wheels, physicsClientId=cid)])

    def wheel_speeds(self) -> NDArray[np.float64]:
        """Wheel joint speeds, ``(4,)`` [rad/s]."""
        p, cid = self.world.p, self.world.client
        return np.array([s[1] for s in p.getJointStates(self.body, self.wheels, physicsClientId=cid)])

    # -------------------------------------------------------- commands
    def set_wheel_speeds(self, left: float, right: float) -> None:
        """Command the left and right wheel speeds [rad/s] (clipped to ``max_wheel_speed``)."""
        c = self.config
        left = min(max(float(left), -c.max_wheel_speed), c.max_wheel_speed)
        right = min(max(float(right), -c.max_wheel_speed), c.max_wheel_speed)
        self.world.p.setJointMotorControlArray(
            self.body,
            self.wheels,
            self.world.p.VELOCITY_CONTROL,
            targetVelocities=[left, left, right, right],
            forces=[c.max_wheel_torque] * 4,
            physicsClientId=self.world.client,
        )

    def drive(self, v: float, omega: float) -> None:
        """Command a forward speed ``v`` [m/s] and a turn rate ``omega`` [rad/s] (skid steering)."""
        c = self.config
        half = 0.5 * c.command_track_width * omega
        self.set_wheel_speeds((v - half) / c.wheel_radius, (v + half) / c.wheel_radius)

    # ------------------------------------------------------ tyre model
    def _apply_tyre_forces(self) -> None:
        """Apply the tyre friction forces for the coming physics step (called by :meth:`World.step`)."""
        p, cid = self.world.p, self.world.client
        c = self.config
        r = c.wheel_radius
        vs2 = c.slip_velocity * c.slip_velocity
        normal = dict.fromkeys(self.wheels, 0.0)
        for cp in p.getContactPoints(bodyA=self.body, bodyB=self.world.ground, physicsClientId=cid):
            if cp[3] in normal:
                normal[cp[3]] += cp[9]
        states = p.getLinkStates(self.body, self.wheels, computeLinkVelocity=1, physicsClientId=cid)
        for j, s in zip(self.wheels, states):
            n = normal[j]
            if n <= 0.0:
                continue
            (px, py, pz), (vx, vy, _), (wx, wy, _) = s[0], s[6], s[7]
            # velocity of the wheel's material point at the contact (offset (0, 0, -r))
            sx = vx - wy * r
            sy = vy + wx * r
            k = -c.friction * n / math.sqrt(sx * sx + sy * sy + vs2)
            p.applyExternalForce(
                self.body, j, [k * sx, k * sy, 0.0], [px, py, pz - r], p.WORLD_FRAME, physicsClientId=cid
            )


# -------------------------------------------------------------- controller
@dataclass(frozen=True)
class PurePursuitConfig:
    """Pure pursuit path following.

    Attributes
    ----------
    speed : float, [m/s]
        Cruise speed.
    lookahead : float, [m]
        Distance along the path to the pursued point.
    max_omega : float, [rad/s]
        Turn-rate limit; the speed drops to respect it in tight turns.
    max_accel : float, [m/s^2]
        Limit on the change of the commanded speed (also used to stop at the end).
    """

    speed: float = 1.0
    lookahead: float = 2.0
    max_omega: float = 0.8
    max_accel: float = 0.5


class PurePursuit:
    """Follow a waypoint path with pure pursuit, giving ``(v, omega)`` commands.

    Parameters
    ----------
    waypoints : (P, 2) array_like, [m]
    closed : bool
        Whether the path returns from the last waypoint to the first.
    loops : float or None
        For a closed path, the number of laps to drive (``None``: forever).
        Ignored for an open path, which is driven once.
    config : PurePursuitConfig

    Notes
    -----
    The controller keeps its progress ``s`` (arc length along the route) and
    only searches forward from it for the closest path point, so that a path
    which passes the same place twice is followed in order.
    """

    def __init__(
        self, waypoints: ArrayLike, *, closed: bool, loops: float | None = None, config: PurePursuitConfig = PurePursuitConfig()
    ) -> None:
        w = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        if w.shape[0] < 2:
            raise ValueError("a path needs at least two waypoints")
        if closed and np.allclose(w[0], w[-1]):
            w = w[:-1]
        pts = np.vstack([w, w[:1]]) if closed else w
        seg = np.diff(pts, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        keep = seg_len > 1e-9
        self._a = pts[:-1][keep]
        self._d = seg[keep]
        self._len = seg_len[keep]
        self._s0 = np.concatenate([[0.0], np.cumsum(self._len)[:-1]])
        self.lap_length = float(self._len.sum())
        # plain Python copies for the scalar hot path of command()
        self._a_list = [tuple(map(float, q)) for q in self._a]
        self._d_list = [tuple(map(float, q)) for q in self._d]
        self._len_list = [float(v) for v in self._len]
        self._s0_list = [float(v) for v in self._s0]
        self.closed = bool(closed)
        self.config = config
        if closed:
            self.total_length = math.inf if loops is None else float(loops) * self.lap_length
        else:
            self.total_length = self.lap_length
        self.progress = 0.0
        self._v = 0.0

    # ------------------------------------------------------------ path
    def point_at(self, s: ArrayLike) -> NDArray[np.float64]:
        """Path point(s) at arc length ``s`` [m] along the route, ``(..., 2)``."""
        s = np.asarray(s, dtype=float)
        s = np.mod(s, self.lap_length) if self.closed else np.clip(s, 0.0, self.lap_length)
        i = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        t = ((s - self._s0[i]) / self._len[i])[..., None]
        return self._a[i] + t * self._d[i]

    def _point(self, s: float) -> tuple[float, float]:
        """Scalar :meth:`point_at`."""
        s = s % self.lap_length if self.closed else min(max(s, 0.0), self.lap_length)
        i = min(max(bisect.bisect_right(self._s0_list, s) - 1, 0), len(self._s0_list) - 1)
        t = (s - self._s0_list[i]) / self._len_list[i]
        ax, ay = self._a_list[i]
        dx, dy = self._d_list[i]
        return ax + t * dx, ay + t * dy

    def _project(self, x: float, y: float) -> float:
        """Arc length of the path point closest to ``(x, y)`` within a window ahead of the progress."""
        lo = self.progress - 0.5
        hi = self.progress + 2.0 * self.config.lookahead + 2.0
        if not self.closed:
            lo, hi = max(lo, 0.0), min(hi, self.lap_length)
        L, n = self.lap_length, len(self._s0_list)
        lap, rem = divmod(lo, L) if self.closed else (0.0, lo)
        i = min(max(bisect.bisect_right(self._s0_list, rem) - 1, 0), n - 1)
        base = lap * L
        best_s, best_d2 = self.progress, math.inf
        while base + self._s0_list[i] <= hi:
            ax, ay = self._a_list[i]
            dx, dy = self._d_list[i]
            ln = self._len_list[i]
            t = ((x - ax) * dx + (y - ay) * dy) / (ln * ln)
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            qx, qy = ax + t * dx - x, ay + t * dy - y
            d2 = qx * qx + qy * qy
            if d2 < best_d2:
                best_d2, best_s = d2, min(max(base + self._s0_list[i] + t * ln, lo), hi)
            i += 1
            if i == n:
                if not self.closed:
                    break
                i, base = 0, base + L
        return best_s

    @property
    def done(self) -> bool:
        """Whether the route has been driven to its end."""
        return self.progress >= self.total_length - 0.05 and self._v <= 1e-3

    def remaining(self) -> float:
        """Arc length [m] left to drive (``inf`` for an endless loop)."""
        return max(self.total_length - self.progress, 0.0)

    # --------------------------------------------------------- control
    def command(self, pose: ArrayLike, dt: float) -> tuple[float, float]:
        """The command ``(v [m/s], omega [rad/s])`` for the robot at ``pose``, held for ``dt`` [s]."""
        c = self.config
        x, y, theta = (float(v) for v in np.asarray(pose, dtype=float).reshape(3))
        self.progress = max(self.progress, self._project(x, y))
        remaining = self.remaining()
        target_s = self.progress + c.lookahead
        if math.isfinite(self.total_length):
            target_s = min(target_s, self.total_length)
        gx, gy = self._point(target_s)
        dx, dy = gx - x, gy - y
        dist = math.hypot(dx, dy)
        alpha = (math.atan2(dy, dx) - theta + math.pi) % (2.0 * math.pi) - math.pi if dist > 1e-6 else 0.0
        kappa = 2.0 * math.sin(alpha) / max(dist, 0.25 * c.lookahead)
        v_target = c.speed
        if abs(kappa) * v_target > c.max_omega:
            v_target = c.max_omega / abs(kappa)
        if abs(alpha) > 0.5 * math.pi:  # facing away: turn (almost) in place
            v_target = 0.1 * c.speed
        if math.isfinite(remaining):
            v_target = min(v_target, math.sqrt(2.0 * c.max_accel * max(remaining - 0.05, 0.0)))
        dv = c.max_accel * dt
        self._v = min(max(v_target, self._v - dv), self._v + dv)
        omega = min(max(kappa * max(self._v, 0.2 * c.speed), -c.max_omega), c.max_omega)
        if remaining <= 0.05:
            self._v, omega = 0.0, 0.0
        return self._v, omega


# ------------------------------------------------------------------- world
@dataclass(frozen=True)
class RayHits:
    """Result of :meth:`World.cast_rays` for ``R`` rays.

    Attributes
    ----------
    fraction : (R,) float
        Hit distance as a fraction of the ray length, ``1.0`` for no hit.
    hit_id : (R,) int
        Landmark id hit, :data:`sim.log.HIT_STRUCTURE` or :data:`sim.log.HIT_NOTHING`.
    landmark_index : (R,) int
        Index into the world's landmark arrays, ``-1`` where no landmark was hit.
    point : (R, 3) float, [m]
        World hit point (zeros where nothing was hit).
    """

    fraction: NDArray[np.float64]
    hit_id: NDArray[np.int64]
    landmark_index: NDArray[np.int64]
    point: NDArray[np.float64]


class World:
    """A PyBullet world with its own physics client.

    Parameters
    ----------
    gui : bool
        Open PyBullet's GUI instead of the headless ``DIRECT`` mode.
    physics_rate : float, [Hz]
        Rate of the physics steps (the fixed time step is its inverse).
    solver_iterations : int
        Constraint solver iterations per step.
    window : (int, int), [px]
        Width and height of the GUI window (see :func:`check_window`).

    Examples
    --------
    >>> with World() as world:                      # doctest: +SKIP
    ...     world.add_ground()
    ...     world.add_landmarks([[3.0, 0.0]], radius=0.2, height=2.0)
    ...     robot = world.add_husky([0.0, 0.0, 0.0])
    ...     robot.drive(1.0, 0.0)
    ...     world.step(200)
    """

    def __init__(
        self,
        *,
        gui: bool = False,
        physics_rate: float = 200.0,
        solver_iterations: int = 50,
        window: tuple[int, int] = DEFAULT_WINDOW,
    ) -> None:
        if not physics_rate > 0:
            raise ValueError(f"physics_rate must be positive, got {physics_rate}")
        width, height = check_window(window)
        self.p = _import_pybullet()
        self.gui = bool(gui)
        if self.gui and not _has_display():
            raise WorldError("the PyBullet GUI needs a display (DISPLAY is not set); record without --gui")
        console = _SilencedConsole() if self.gui else None
        with _quiet_fds():
            if self.gui:
                self.client = self.p.connect(self.p.GUI, options=f"--width={width} --height={height}")
                if self.client >= 0:
                    self._setup_gui()
            else:
                self.client = self.p.connect(self.p.DIRECT)
        if self.client < 0:
            if console is not None:
                console.restore()
            raise WorldError("could not connect to PyBullet" + (" (is another GUI open?)" if self.gui else ""))
        # disconnect even if the world is dropped without close() (e.g. a re-run notebook cell)
        self._finalizer = weakref.finalize(self, _disconnect, self.p, self.client, console)
        self.physics_rate = float(physics_rate)
        self._window = (width, height)
        self.dt = 1.0 / self.physics_rate
        self.time = 0.0
        self.ground = -1
        self.robots: list[Husky] = []
        self.landmark_id = np.zeros(0, dtype=np.int64)
        self.landmark_xy = np.zeros((0, 2))
        self.landmark_radius = np.zeros(0)
        self._members: dict[int, NDArray[np.int64]] = {}  # landmark body -> landmark indices
        self.structures: list[int] = []
        p, cid = self.p, self.client
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt,
            numSolverIterations=int(solver_iterations),
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )

    def _setup_gui(self) -> None:
        """Set up a new GUI (called while its console output is silenced)."""
        p, cid = self.p, self.client
        # The 3D view fills the window (no side panels, whose previews slow every debug
        # drawing call), and neither the mouse nor PyBullet's own keys can change the run.
        for flag in (p.COV_ENABLE_GUI, p.COV_ENABLE_MOUSE_PICKING, p.COV_ENABLE_KEYBOARD_SHORTCUTS):
            p.configureDebugVisualizer(flag, 0, physicsClientId=cid)
        # The GUI's render thread prints while it renders its first frames; each debug item
        # made and removed waits for one of its frames.
        for _ in range(3):
            p.removeUserDebugItem(p.addUserDebugLine([0, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=cid),
                                  physicsClientId=cid)

    # ----------------------------------------------------------- life
    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self.client >= 0:
            self._finalizer()
            self.client = -1

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self.client >= 0

    # ------------------------------------------------------- building
    def add_ground(self, center: ArrayLike = (0.0, 0.0)) -> int:
        """Add the ground and return its body id.

        The ground is ``plane_implicit.urdf`` of ``pybullet_data``: an infinite
        collision plane (``plane.urdf`` collides only within +-100 m of its
        origin) with the usual 200 m x 200 m chequered picture, centred on
        ``center (2,)`` [m].
        """
        cx, cy = (float(v) for v in np.asarray(center, dtype=float).reshape(2))
        with _quiet_fds():
            self.ground = self.p.loadURDF(
                os.path.join(_data_path(), "plane_implicit.urdf"),
                [cx, cy, 0.0],
                useMaximalCoordinates=True,
                physicsClientId=self.client,
            )
        return self.ground

    def add_landmarks(
        self,
        xy: ArrayLike,
        radius: ArrayLike,
        height: float,
        *,
        ids: ArrayLike | None = None,
        rgba: tuple[float, float, float, float] = (0.55, 0.35, 0.2, 1.0),
    ) -> None:
        """Add vertical cylinders standing on the ground.

        Parameters
        ----------
        xy : (N, 2) array_like, [m]
            Axis positions.
        radius : float or (N,) array_like, [m]
        height : float, [m]
        ids : (N,) array_like of int, optional
            Landmark ids reported by the sensors (default ``0..N-1`` after
            any landmarks already added).
        rgba : colour for the GUI and rendering.
        """
        p, cid = self.p, self.client
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        n = xy.shape[0]
        r = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
        start = self.landmark_xy.shape[0]
        lid = np.arange(start, start + n, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64).reshape(n)
        if n == 0:
            return
        if np.any(r <= 0) or not height > 0:
            raise ValueError("landmark radius and height must be positive")
        # Group neighbours into compounds (snake order over a coarse grid) so
        # that each compound's bounding box stays small.
        cell = max(math.sqrt(MAX_COMPOUND * max(np.ptp(xy[:, 0]) * np.ptp(xy[:, 1]), 1.0) / n), 1.0)
        gx = np.floor((xy[:, 0] - xy[:, 0].min()) / cell).astype(np.int64)
        gy = np.floor((xy[:, 1] - xy[:, 1].min()) / cell).astype(np.int64)
        gy_snake = np.where(gx % 2 == 0, gy, gy.max() - gy)
        order = np.lexsort((xy[:, 1], gy_snake, gx))
        for c in range(0, n, MAX_COMPOUND):
            members = order[c : c + MAX_COMPOUND]
            m = members.size
            frames = [[float(xy[i, 0]), float(xy[i, 1]), 0.5 * float(height)] for i in members]
            col = p.createCollisionShapeArray(
                [p.GEOM_CYLINDER] * m,
                radii=[float(r[i]) for i in members],
                lengths=[float(height)] * m,
                collisionFramePositions=frames,
                physicsClientId=cid,
            )
            body = p.createMultiBody(0.0, col, -1, useMaximalCoordinates=True, physicsClientId=cid)
            p.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=cid)
            self._members[body] = start + members
        self.landmark_xy = np.vstack([self.landmark_xy, xy])
        self.landmark_radius = np.concatenate([self.landmark_radius, r])
        self.landmark_id = np.concatenate([self.landmark_id, lid])

    def add_box(
        self,
        center: ArrayLike,
        size: ArrayLike,
        yaw: float = 0.0,
        height: float = 1.0,
        *,
        rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0),
    ) -> int:
        """Add a static box standing on the ground; return its body id.

        Parameters
        ----------
        center : (2,) array_like, [m]
        size : (2,) array_like, [m]
            Full side lengths along the box's own x and y axes.
        yaw : float, [rad]
        height : float, [m]
        """
        p, cid = self.p, self.client
        cx, cy = (float(v) for v in np.asarray(center, dtype=float).reshape(2))
        sx, sy = (float(v) for v in np.asarray(size, dtype=float).reshape(2))
        if min(sx, sy, height) <= 0:
            raise ValueError("box sizes and height must be positive")
        half = [0.5 * sx, 0.5 * sy, 0.5 * float(height)]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=cid)
        body = p.createMultiBody(
            0.0,
            col,
            vis,
            basePosition=[cx, cy, half[2]],
            baseOrientation=p.getQuaternionFromEuler([0.0, 0.0, float(yaw)]),
            useMaximalCoordinates=True,
            physicsClientId=cid,
        )
        self.structures.append(body)
        return body

    def add_wall(self, start: ArrayLike, end: ArrayLike, thickness: float = 0.2, height: float = 1.5) -> int:
        """Add a straight wall from ``start`` to ``end`` (centre line, [m]); return its body id."""
        a = np.asarray(start, dtype=float).reshape(2)
        b = np.asarray(end, dtype=float).reshape(2)
        d = b - a
        length = float(np.hypot(*d))
        if length <= 0:
            raise ValueError("a wall needs two distinct end points")
        return self.add_box(
            0.5 * (a + b), [length + thickness, thickness], math.atan2(d[1], d[0]), height, rgba=(0.75, 0.72, 0.65, 1.0)
        )

    def add_husky(self, pose: ArrayLike, config: HuskyConfig = HuskyConfig()) -> Husky:
        """Place a Husky at ``pose = (x, y, yaw)`` on the ground and return it."""
        if self.ground < 0:
            raise WorldError("add the ground before the robot")
        robot = Husky(self, pose, config)
        self.robots.append(robot)
        return robot

    # -------------------------------------------------------- stepping
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of ``dt`` seconds."""
        p, cid = self.p, self.client
        for _ in range(int(n)):
            for robot in self.robots:
                robot._apply_tyre_forces()
            p.stepSimulation(physicsClientId=cid)
        self.time += n * self.dt

    # ---------------------------------------------------------- sensing
    def cast_rays(self, origins: ArrayLike, ends: ArrayLike) -> RayHits:
        """Cast rays (robots are transparent) and attribute each hit.

        Parameters
        ----------
        origins, ends : (R, 3) array_like, [m]
            Start and end of each ray (``origins`` may be one ``(3,)`` point).
        """
        ends = np.asarray(ends, dtype=float).reshape(-1, 3)
        origins = np.broadcast_to(np.asarray(origins, dtype=float), ends.shape)
        R = ends.shape[0]
        fraction = np.ones(R)
        body = np.full(R, -1, dtype=np.int64)
        point = np.zeros((R, 3))
        for a in range(0, R, _MAX_RAYS):
            res = self.p.rayTestBatch(
                origins[a : a + _MAX_RAYS].tolist(),
                ends[a : a + _MAX_RAYS].tolist(),
                collisionFilterMask=_RAY_MASK,
                physicsClientId=self.client,
            )
            m = len(res)
            body[a : a + m] = [h[0] for h in res]
            fraction[a : a + m] = [h[2] for h in res]
            point[a : a + m] = [h[3] for h in res]
        index = self._landmark_index(body, point)
        hit_id = np.full(R, HIT_STRUCTURE, dtype=np.int64)
        hit_id[body < 0] = HIT_NOTHING
        on_landmark = index >= 0
        hit_id[on_landmark] = self.landmark_id[index[on_landmark]]
        return RayHits(fraction=fraction, hit_id=hit_id, landmark_index=index, point=point)

    def _landmark_index(self, body: NDArray[np.int64], point: NDArray[np.float64]) -> NDArray[np.int64]:
        """Landmark index of each hit on a landmark body (nearest axis), ``-1`` otherwise."""
        index = np.full(body.shape, -1, dtype=np.int64)
        for b in np.unique(body):
            members = self._members.get(int(b))
            if members is None:
                continue
            rows = np.nonzero(body == b)[0]
            d = np.hypot(
                point[rows, 0, None] - self.landmark_xy[members, 0], point[rows, 1, None] - self.landmark_xy[members, 1]
            )
            index[rows] = members[np.argmin(d - self.landmark_radius[members], axis=1)]
        return index

    def line_of_sight(self, origin: ArrayLike, landmark_index: ArrayLike, height: float) -> NDArray[np.bool_]:
        """Whether each landmark's axis is visible from ``origin`` at ``height``.

        A ray is cast from ``origin (2,)`` at ``height`` [m] to the axis of each
        landmark (same height); the landmark is visible if the first thing the
        ray hits is that landmark.

        Parameters
        ----------
        origin : (2,) array_like, [m]
        landmark_index : (K,) array_like of int
            Indices into the world's landmark arrays.
        height : float, [m]

        Returns
        -------
        (K,) bool
        """
        idx = np.asarray(landmark_index, dtype=np.int64).reshape(-1)
        if idx.size == 0:
            return np.zeros(0, dtype=bool)
        o = np.array([*np.asarray(origin, dtype=float).reshape(2), height])
        ends = np.column_stack([self.landmark_xy[idx], np.full(idx.size, height)])
        hits = self.cast_rays(o, ends)
        return hits.landmark_index == idx

    # -------------------------------------------------------- pictures
    def render(
        self,
        width: int = 640,
        height: int = 480,
        *,
        eye: ArrayLike,
        target: ArrayLike,
        fov: float = 50.0,
        far: float = 1000.0,
    ) -> NDArray[np.uint8]:
        """A picture through a pinhole camera (PyBullet's TinyRenderer, works headless).

        Parameters
        ----------
        width, height : int, [px]
        eye, target : (3,) array_like, [m]
            Camera position and the point it looks at (up is +z).
        fov : float, [deg]
            Vertical field of view.
        far : float, [m]

        Returns
        -------
        (height, width, 3) uint8 RGB image.
        """
        p, cid = self.p, self.client
        view = p.computeViewMatrix(list(map(float, eye)), list(map(float, target)), [0.0, 0.0, 1.0])
        proj = p.computeProjectionMatrixFOV(float(fov), width / height, 0.1, float(far))
        img = p.getCameraImage(
            int(width), int(height), view, proj, renderer=p.ER_TINY_RENDERER, shadow=1, physicsClientId=cid
        )
        rgba = np.asarray(img[2], dtype=np.uint8).reshape(int(height), int(width), 4)
        return rgba[:, :, :3].copy()

    def set_camera(self, target: ArrayLike, distance: float, yaw: float, pitch: float) -> None:
        """Point the GUI camera (no effect without a GUI).

        Parameters
        ----------
        target : (3,) array_like, [m]
            The point the camera looks at.
        distance : float, [m]
            From the camera to ``target``.
        yaw, pitch : float, [deg]
            PyBullet's camera angles: ``yaw = theta - 90`` looks along heading
            ``theta``; ``pitch = -90`` looks straight down.
        """
        if self.gui:
            x, y, z = (float(v) for v in np.asarray(target, dtype=float).reshape(3))
            self.p.resetDebugVisualizerCamera(float(distance), float(yaw), float(pitch), [x, y, z], physicsClientId=self.client)

    def window_size(self) -> tuple[int, int]:
        """Width and height [px] of the GUI's 3D view (the requested window size without a GUI)."""
        if self.gui and self.connected:
            width, height = self.p.getDebugVisualizerCamera(physicsClientId=self.client)[:2]
            return int(width), int(height)
        return self._window

    @property
    def window_open(self) -> bool:
        """Whether the world is connected and, with a GUI, its window has not been closed."""
        return self.connected and bool(self.p.isConnected(physicsClientId=self.client))
