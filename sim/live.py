"""The live view: a filter's state drawn into the PyBullet GUI while the robot drives.

A :class:`LiveView` draws into a :class:`sim.world.World` with PyBullet's debug
lines and texts. It knows nothing of any filter: each step it is given the
true pose, the step's observations and, optionally, the filter's state as plain
arrays (:class:`FilterState`). It draws

- the observation rays of the step, from the robot's sensor to each measured
  range and bearing (unidentified sightings in another colour);
- a subsample of the particle cloud as short heading ticks, floating above the
  robot so that its body does not hide them (darker ticks weigh more);
- the best particle's landmark estimates near the robot: a thin post at each
  mean, taller than the true posts, and its 2-sigma ellipse on the ground;
- the estimated path (the trail of the filter's pose estimate) and the true path;
- a status line (time, N_eff, landmarks, position error, speed) and the keys.

Every debug item is made once, at the start while the GUI does not render
(PyBullet makes a new item only between two frames), and then moved with
``replaceItemUniqueId``; each kind has a fixed capacity (:data:`PARTICLE_TICKS`, :data:`MAX_RAYS`,
:data:`MAX_LANDMARKS`, :data:`TRAIL_POINTS`), so the number of items is
bounded whatever the run. PyBullet's GUI handles debug items in its render
thread, where a call can wait for a frame: an item is only sent again when it
moved by more than :data:`TOLERANCE`, frames are drawn at most ``fps`` times a
second of wall time and the text at most :data:`TEXT_RATE` times (the caller's
filter still runs every step).

The view also paces the run (:class:`Pacer`) and reads the keys pressed in the
PyBullet window (:class:`Controls`): space pauses and resumes, ``+`` / ``-``
(or the arrow keys up / down) change the speed factor, ``c`` switches the camera
between following the robot closely, looking straight down on the robot (where
particles and ellipses are seen best), looking down on the whole world, and free
(the mouse moves it); escape (PyBullet's own key) closes the window and stops
the run. The keys come from an event source, PyBullet's keyboard
by default, so that tests can inject their own. In ``DIRECT`` mode PyBullet
draws nothing, but the view computes and keeps the same geometry.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import point_from_range_bearing, wrap_angle
from sim.plotting import PALETTE
from sim.world import GUI_FOV, World, WorldError

__all__ = [
    "LiveView",
    "FilterState",
    "Controls",
    "Pacer",
    "ray_segments",
    "ellipse_polylines",
    "particle_ticks",
    "polyline_segments",
    "subsample",
    "status_text",
    "CAMERAS",
    "SPEEDS",
]

#: Speed factors the keys step through (``inf``: as fast as the machine goes).
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, math.inf)
#: Camera presets, in the order the ``c`` key cycles through them.
CAMERAS = ("follow", "above", "top", "free")
#: Particles drawn (an evenly spaced subsample of the particle indices).
PARTICLE_TICKS = 50
#: Observation rays drawn per step (the nearest first).
MAX_RAYS = 48
#: Landmark estimates drawn (the nearest to the robot first).
MAX_LANDMARKS = 64
#: Segments of each ellipse polyline.
ELLIPSE_SEGMENTS = 12
#: Points each path trail keeps; when full, every other point is dropped (the
#: trail keeps the whole path, more coarsely).
TRAIL_POINTS = 300
#: Spacing [m] of a trail's points at first.
TRAIL_SPACING = 0.25
#: An item is sent again only if one of its end points moved by more than this [m].
TOLERANCE = 0.02
#: Status text updates per second of wall time, at most.
TEXT_RATE = 4.0
#: The next frame waits at least this many times as long as the last one took to draw.
DRAW_SHARE = 3.0
#: Length [m] of a particle's heading tick, and its height [m] above the ground.
TICK_LENGTH, TICK_HEIGHT = 0.5, 1.2
#: Height [m] of the drawn paths and ellipses above the ground.
TRAIL_HEIGHT = ELLIPSE_HEIGHT = 0.03
#: Height [m] of the posts drawn at the estimated landmark means.
ESTIMATE_POST_HEIGHT = 2.6
#: Follow camera: distance [m] to the robot and pitch [deg].
FOLLOW_DISTANCE, FOLLOW_PITCH = 6.0, -35.0
#: Height [m] of the camera that looks straight down on the robot.
ABOVE_DISTANCE = 9.0
#: Distance [m] in front of the camera at which the status text is placed.
HUD_DEPTH = 1.0
#: Time constant [s of simulated time] with which the follow camera turns after the robot.
FOLLOW_TAU = 1.0
#: Debug items a view makes (lines of each kind, two texts), once, whatever the run.
ITEMS = MAX_RAYS + PARTICLE_TICKS + MAX_LANDMARKS * (ELLIPSE_SEGMENTS + 1) + 2 * TRAIL_POINTS + 2
#: Where unused items wait: a point below the ground, hidden by it.
_HIDDEN = (0.0, 0.0, -50.0)
# PyBullet's key codes and states (pybullet.B3G_SPACE, B3G_UP_ARROW, B3G_DOWN_ARROW, KEY_WAS_TRIGGERED).
KEY_SPACE, KEY_UP, KEY_DOWN, KEY_WAS_TRIGGERED = 32, 65297, 65298, 2


def _rgb(hex_colour: str) -> tuple[float, float, float]:
    h = hex_colour.lstrip("#")
    return tuple(int(h[i : i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]


#: :data:`sim.plotting.PALETTE` as RGB triples in ``[0, 1]`` (PyBullet's colours).
PALETTE_RGB = {name: _rgb(value) for name, value in PALETTE._asdict().items()}


# ------------------------------------------------------------------ state
@dataclass(frozen=True)
class FilterState:
    """A particle filter's state at one step, as the live view draws it.

    Attributes
    ----------
    pose : (M, 3) float, [m, m, rad]
        Particle poses.
    weight : (M,) float
        Their normalised weights.
    landmark_mu : (N, 2) float, [m]
        Landmark means of the particle whose map is shown (usually the best).
    landmark_Sigma : (N, 2, 2) float, [m^2]
        Their covariances.
    estimate : (3,) float, [m, m, rad]
        The filter's pose estimate; the view draws the path of these.
    n_eff : float
        Effective sample size of the step's weights (before any resampling).
    """

    pose: NDArray[np.float64]
    weight: NDArray[np.float64]
    landmark_mu: NDArray[np.float64]
    landmark_Sigma: NDArray[np.float64]
    estimate: NDArray[np.float64]
    n_eff: float


# --------------------------------------------------------------- geometry
def ray_segments(pose: ArrayLike, z: ArrayLike, height: float) -> NDArray[np.float64]:
    """Observation rays from the sensor at ``pose`` to each range and bearing.

    Parameters
    ----------
    pose : (3,) array_like, [m, m, rad]
    z : (K, 2) array_like, ``(range [m], bearing [rad])``
    height : float, [m]
        Height of the sensor (and of the rays) above the ground.

    Returns
    -------
    (K, 2, 3) ndarray, [m]
        Start and end point of each ray.
    """
    pose = np.asarray(pose, dtype=float).reshape(3)
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    seg = np.empty((z.shape[0], 2, 3))
    seg[:, 0, :2] = pose[:2]
    seg[:, 1, :2] = point_from_range_bearing(pose, z)
    seg[:, :, 2] = height
    return seg


def ellipse_polylines(
    mu: ArrayLike, Sigma: ArrayLike, n_sigma: float = 2.0, segments: int = ELLIPSE_SEGMENTS
) -> NDArray[np.float64]:
    """Closed polylines of the ``n_sigma`` ellipses ``(p - mu)^T Sigma^-1 (p - mu) = n_sigma^2``.

    The unit circle is mapped by ``n_sigma V diag(sqrt(l))`` of the
    eigen-decomposition ``Sigma = V diag(l) V^T`` (tiny negative eigenvalues of
    a rounded covariance count as zero).

    Parameters
    ----------
    mu : (N, 2) array_like, [m]
    Sigma : (N, 2, 2) array_like, [m^2], symmetric positive semi-definite
    n_sigma : float
    segments : int

    Returns
    -------
    (N, segments + 1, 2) ndarray, [m]
        The last point of each polyline repeats its first.
    """
    mu = np.asarray(mu, dtype=float).reshape(-1, 2)
    Sigma = np.asarray(Sigma, dtype=float).reshape(-1, 2, 2)
    if mu.shape[0] != Sigma.shape[0]:
        raise ValueError(f"{mu.shape[0]} means but {Sigma.shape[0]} covariances")
    lam, V = np.linalg.eigh(0.5 * (Sigma + np.swapaxes(Sigma, -1, -2)))
    A = n_sigma * V * np.sqrt(np.clip(lam, 0.0, None))[:, None, :]
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    a[-1] = 0.0
    circle = np.stack([np.cos(a), np.sin(a)])  # (2, S + 1)
    return mu[:, None, :] + np.swapaxes(A @ circle, -1, -2)


def particle_ticks(pose: ArrayLike, length: float = TICK_LENGTH, height: float = TICK_HEIGHT) -> NDArray[np.float64]:
    """Heading ticks of particle poses: from each position, ``length`` along its heading.

    Parameters
    ----------
    pose : (M, 3) array_like, [m, m, rad]
    length, height : float, [m]

    Returns
    -------
    (M, 2, 3) ndarray, [m]
    """
    pose = np.asarray(pose, dtype=float).reshape(-1, 3)
    seg = np.empty((pose.shape[0], 2, 3))
    seg[:, 0, :2] = pose[:, :2]
    seg[:, 1, 0] = pose[:, 0] + length * np.cos(pose[:, 2])
    seg[:, 1, 1] = pose[:, 1] + length * np.sin(pose[:, 2])
    seg[:, :, 2] = height
    return seg


def polyline_segments(points: ArrayLike, height: float) -> NDArray[np.float64]:
    """The segments joining consecutive points, ``(P - 1, 2, 3)``, at ``height`` [m].

    ``points`` is ``(P, 2)`` or ``(N, P, 2)`` (then the segments of all
    polylines, ``(N (P - 1), 2, 3)``).
    """
    pts = np.asarray(points, dtype=float)
    pts = pts.reshape((1,) + pts.shape) if pts.ndim == 2 else pts
    n, P = pts.shape[:2]
    seg = np.empty((n, max(P - 1, 0), 2, 3))
    seg[:, :, 0, :2] = pts[:, :-1]
    seg[:, :, 1, :2] = pts[:, 1:]
    seg[..., 2] = height
    return seg.reshape(-1, 2, 3)


def subsample(n_total: int, n: int) -> NDArray[np.intp]:
    """``min(n, n_total)`` evenly spaced indices into ``range(n_total)`` (no randomness)."""
    n = min(int(n), int(n_total))
    if n <= 0:
        return np.zeros(0, dtype=np.intp)
    return np.unique(np.round(np.linspace(0, n_total - 1, n)).astype(np.intp))


def status_text(t: float, truth: ArrayLike, state: FilterState | None, speed: float, paused: bool,
                finished: bool = False) -> str:
    """The status line: time, N_eff, landmarks and position error (with a state), then the speed or pause."""
    parts = [f"t = {t:6.1f} s"]
    if state is not None:
        M = int(np.asarray(state.weight).size)
        error = float(np.hypot(*(np.asarray(state.estimate, dtype=float)[:2] - np.asarray(truth, dtype=float)[:2])))
        parts += [f"N_eff = {state.n_eff:5.1f} / {M}", f"{len(state.landmark_mu)} landmarks", f"error {error:.2f} m"]
    if finished:
        parts.append("FINISHED")
    else:
        parts.append("PAUSED" if paused else ("speed max" if math.isinf(speed) else f"speed {speed:g}x"))
    return "   ".join(parts)


# ---------------------------------------------------------------- controls
class Controls:
    """The live view's speed factor, pause and camera preset, changed by key events.

    Parameters
    ----------
    speed : float
        One of :data:`SPEEDS`.
    camera : str
        One of :data:`CAMERAS`.
    """

    def __init__(self, speed: float = 1.0, camera: str = "follow") -> None:
        if speed not in SPEEDS:
            raise ValueError(f"speed must be one of {', '.join(map(str, SPEEDS))}, got {speed!r}")
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
        self.speed = float(speed)
        self.camera = camera
        self.paused = False

    def handle(self, events: Mapping[int, int]) -> bool:
        """Apply key events ``{key code: PyBullet key state}``; return whether anything changed.

        Only keys that were pressed since the last events count (the
        ``KEY_WAS_TRIGGERED`` bit); other keys are left to PyBullet.
        """
        changed = False
        for key, state in events.items():
            if not state & KEY_WAS_TRIGGERED:
                continue
            i = SPEEDS.index(self.speed)
            if key == KEY_SPACE:
                self.paused = not self.paused
            elif key in (ord("+"), ord("="), KEY_UP):
                self.speed = SPEEDS[min(i + 1, len(SPEEDS) - 1)]
            elif key in (ord("-"), ord("_"), KEY_DOWN):
                self.speed = SPEEDS[max(i - 1, 0)]
            elif key in (ord("c"), ord("C")):
                self.camera = CAMERAS[(CAMERAS.index(self.camera) + 1) % len(CAMERAS)]
            else:
                continue
            changed = True
        return changed


class Pacer:
    """Keeps simulated time in step with the wall clock at a speed factor.

    Parameters
    ----------
    clock : callable() -> float, [s]
    sleep : callable(float)
    max_lag : float, [s]
        When the run falls this far behind (slow drawing), the pacer starts
        anew from there instead of hurrying to catch up.
    """

    def __init__(self, clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep,
                 max_lag: float = 0.5) -> None:
        self.clock, self.sleep, self.max_lag = clock, sleep, max_lag
        self._anchor: tuple[float, float, float] | None = None  # wall time, simulated time, speed

    def restart(self) -> None:
        """Forget the past (after a pause): the next :meth:`wait` starts anew."""
        self._anchor = None

    def wait(self, t_sim: float, speed: float) -> None:
        """Sleep until the wall clock reaches simulated time ``t_sim`` [s] at ``speed``."""
        if math.isinf(speed):
            self._anchor = None
            return
        now = self.clock()
        if self._anchor is None or self._anchor[2] != speed:
            self._anchor = (now, t_sim, speed)
            return
        wall0, sim0, _ = self._anchor
        lag = wall0 + (t_sim - sim0) / speed - now
        if lag > 0:
            self.sleep(lag)
        elif lag < -self.max_lag:
            self._anchor = (now, t_sim, speed)


# ----------------------------------------------------------------- drawing
class _Lines:
    """A fixed number of debug lines, made once (:meth:`create`) and moved in place."""

    def __init__(self, world: World, capacity: int, width: float) -> None:
        self.world, self.capacity, self.width = world, int(capacity), float(width)
        self.ids: list[int] = []
        self.segments = np.zeros((0, 2, 3))  # what is shown now, (n, 2, 3)
        self._sent = np.full((self.capacity, 2, 3), _HIDDEN)  # per item, what was last sent
        self._colour = np.zeros((self.capacity, 3))

    def create(self) -> None:
        """Make the items, hidden (PyBullet returns ``-1`` for an item it does not draw)."""
        p, cid = self.world.p, self.world.client
        self.ids = [p.addUserDebugLine(_HIDDEN, _HIDDEN, [0.0, 0.0, 0.0], lineWidth=self.width, physicsClientId=cid)
                    for _ in range(self.capacity)]

    def draw(self, segments: ArrayLike, colour: ArrayLike) -> int:
        """Show ``segments (n, 2, 3)`` (the first ``capacity``) in ``colour`` (3,) or (n, 3), hide the rest;
        return the number of items sent again (those that moved by more than :data:`TOLERANCE`)."""
        seg = np.asarray(segments, dtype=float).reshape(-1, 2, 3)[: self.capacity]
        n = seg.shape[0]
        self.segments = seg.copy()
        want = np.empty((self.capacity, 2, 3))
        want[:n] = seg
        want[n:] = _HIDDEN
        cols = np.zeros((self.capacity, 3))
        colour = np.asarray(colour, dtype=float)
        cols[:n] = np.broadcast_to(colour[: self.capacity] if colour.ndim == 2 else colour, (n, 3))
        changed = (np.abs(want - self._sent).max(axis=(1, 2)) > TOLERANCE) | (np.abs(cols - self._colour).max(axis=1) > 0.02)
        p, cid = self.world.p, self.world.client
        sent = 0
        for i in np.flatnonzero(changed).tolist():
            self._sent[i], self._colour[i] = want[i], cols[i]
            if i < len(self.ids) and self.ids[i] >= 0:
                a, b = want[i].tolist()
                p.addUserDebugLine(a, b, cols[i].tolist(), lineWidth=self.width, replaceItemUniqueId=self.ids[i],
                                   physicsClientId=cid)
                sent += 1
        return sent


class _Text:
    """One debug text, made once (:meth:`create`) and replaced in place when it changes."""

    def __init__(self, world: World, colour: tuple[float, float, float], size: float) -> None:
        self.world, self.colour, self.size = world, list(colour), float(size)
        self.id = -1
        self.text = ""
        self._sent: tuple[str, tuple[float, ...]] | None = None

    def create(self) -> None:
        self.id = self.world.p.addUserDebugText(" ", list(_HIDDEN), self.colour, textSize=self.size,
                                                physicsClientId=self.world.client)

    def draw(self, text: str, position: ArrayLike) -> None:
        pos = tuple(round(float(v), 2) for v in np.asarray(position, dtype=float).reshape(3))
        self.text = text
        if self._sent == (text, pos):
            return
        self._sent = (text, pos)
        if self.id >= 0:
            self.world.p.addUserDebugText(text, list(pos), self.colour, textSize=self.size,
                                          replaceItemUniqueId=self.id, physicsClientId=self.world.client)


class _Trail:
    """A path as at most :data:`TRAIL_POINTS` points, thinned by half when full."""

    def __init__(self) -> None:
        self.points = np.zeros((0, 2))
        self.spacing = TRAIL_SPACING

    def add(self, xy: NDArray[np.float64]) -> None:
        if len(self.points) and np.hypot(*(xy - self.points[-1])) < self.spacing:
            return
        if len(self.points) >= TRAIL_POINTS:
            self.points = self.points[::2]
            self.spacing *= 2.0
        self.points = np.vstack([self.points, xy[None]])

    def segments(self, head: NDArray[np.float64]) -> NDArray[np.float64]:
        """The trail's segments up to ``head (2,)``, the current point."""
        return polyline_segments(np.vstack([self.points, head[None]]), TRAIL_HEIGHT)


class LiveView:
    """Draws a run and a filter's state into a world's GUI, step by step, and paces the run.

    Parameters
    ----------
    world : World
        Drawn into with PyBullet's debug items (in ``DIRECT`` mode PyBullet
        draws nothing; the geometry is still computed, see :attr:`lines`).
    bounds : (4,) array_like, [m]
        ``(xmin, ymin, xmax, ymax)`` of the world, for the top-down camera.
    ray_height : float, [m]
        Height of the observation rays (the landmark sensor's).
    speed : float
        Speed factor at the start, one of :data:`SPEEDS`.
    camera : str
        Camera preset at the start, one of :data:`CAMERAS`.
    hold : bool
        After the final step, keep showing it until space is pressed or the
        window is closed.
    fps : float, [1/s]
        Frames drawn per second of wall time, at most.
    events : callable() -> mapping, optional
        Key events ``{key code: state}`` since the last call (default:
        PyBullet's keyboard of ``world``).
    clock, sleep : callables
        The wall clock [s] and how to wait on it.

    Attributes
    ----------
    controls : Controls
    lines : dict of str to _Lines
        The drawn line items by kind (``"rays"``, ``"particles"``,
        ``"ellipses"``, ``"posts"``, ``"truth"``, ``"estimate"``); each has
        ``segments (n, 2, 3)``, what it shows now.
    """

    def __init__(
        self,
        world: World,
        bounds: ArrayLike,
        *,
        ray_height: float = 0.6,
        speed: float = 1.0,
        camera: str = "follow",
        hold: bool = False,
        fps: float = 20.0,
        events: Callable[[], Mapping[int, int]] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.world = world
        self.bounds = np.asarray(bounds, dtype=float).reshape(4)
        self.ray_height = float(ray_height)
        self.controls = Controls(speed, camera)
        self.hold = bool(hold)
        self.frame_interval = 1.0 / float(fps)
        self.events = events if events is not None else (lambda: world.p.getKeyboardEvents(physicsClientId=world.client))
        self.clock, self.sleep = clock, sleep
        self.pacer = Pacer(clock, sleep)
        self.lines = {
            "rays": _Lines(world, MAX_RAYS, 2.0),
            "particles": _Lines(world, PARTICLE_TICKS, 3.0),
            "ellipses": _Lines(world, MAX_LANDMARKS * ELLIPSE_SEGMENTS, 2.0),
            "posts": _Lines(world, MAX_LANDMARKS, 3.0),
            "truth": _Lines(world, TRAIL_POINTS, 2.0),
            "estimate": _Lines(world, TRAIL_POINTS, 3.0),
        }
        self.texts = {"status": _Text(world, (0.0, 0.0, 0.0), 1.4), "keys": _Text(world, (0.25, 0.25, 0.25), 1.1)}
        self._trails = {"truth": _Trail(), "estimate": _Trail()}
        self._create_items()
        self._next_frame = -math.inf  # wall time [s] from which the next frame may be drawn
        self._next_text = -math.inf
        self._camera_yaw: float | None = None
        self._t = 0.0
        self._last: tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], FilterState | None] | None = None
        self._holding = False
        self._size: tuple[float, tuple[int, int]] | None = None  # when asked, the window's size

    def _create_items(self) -> None:
        """Make every item at once, hidden: PyBullet's GUI makes a new item only between two frames,
        which is quick while it does not render."""
        p, cid = self.world.p, self.world.client
        p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
        try:
            for item in (*self.lines.values(), *self.texts.values()):
                item.create()
        finally:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)

    # ------------------------------------------------------------ public
    @property
    def items(self) -> int:
        """Debug items the view has made: :data:`ITEMS`, whatever the run."""
        return sum(len(lines.ids) for lines in self.lines.values()) + len(self.texts)

    def show(self, t: float, truth: ArrayLike, z: ArrayLike, ids: ArrayLike, state: FilterState | None = None,
             *, final: bool = False) -> None:
        """Show one step (drawn if a frame is due), then wait as the speed factor and pause say.

        Parameters
        ----------
        t : float, [s]
            Time of the step.
        truth : (3,) array_like, [m, m, rad]
            The robot's true pose.
        z : (K, 2) array_like, ``(range [m], bearing [rad])``
            The step's observations.
        ids : (K,) array_like of int
            Their landmark ids (negative: unidentified).
        state : FilterState, optional
            The filter's state after the step.
        final : bool
            The last step of the run: always drawn; with ``hold``, kept on
            screen until space is pressed or the window is closed.

        Raises
        ------
        WorldError
            The window was closed before the final step.
        """
        if not self.world.window_open:
            raise WorldError("the PyBullet window was closed; the recording was stopped")
        truth = np.asarray(truth, dtype=float).reshape(3)
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        self._follow_yaw(t, truth[2])
        self._trails["truth"].add(truth[:2])
        if state is not None:
            self._trails["estimate"].add(np.asarray(state.estimate, dtype=float)[:2])
        self._last = (t, truth, z, ids, state)
        self.controls.handle(self.events())
        if final or self.clock() >= self._next_frame:
            self._frame()
        self._wait(t)
        if final and self.hold:
            self._hold()

    # ------------------------------------------------------------ frames
    def _frame(self, force_text: bool = False) -> None:
        """Draw the last step's geometry, camera and (if due) text.

        The next frame (and text) is due after ``1 / fps`` (:data:`TEXT_RATE`)
        or after :data:`DRAW_SHARE` times what this one took, whichever is
        longer: on a slow GUI the view draws less often instead of slowing
        the run down.
        """
        assert self._last is not None
        t, truth, z, ids, state = self._last
        start = self.clock()
        rays = ray_segments(truth, z, self.ray_height)
        order = np.argsort(z[:, 0], kind="stable")
        known, clutter = np.array(PALETTE_RGB["observations"]), np.array(PALETTE_RGB["dead_reckoning"])
        self.lines["rays"].draw(rays[order], np.where((ids[order] >= 0)[:, None], known, clutter))
        self._draw_state(truth, state)
        for name, trail in self._trails.items():
            head = truth[:2] if name == "truth" else (np.asarray(state.estimate)[:2] if state is not None else None)
            if head is not None:
                self.lines[name].draw(trail.segments(head), PALETTE_RGB[name])
        self._camera(truth)
        drawn = self.clock()
        if force_text or drawn >= self._next_text:
            self._text(t, truth, state)
            end = self.clock()
            self._next_text = end + max(1.0 / TEXT_RATE, DRAW_SHARE * (end - drawn))
        end = self.clock()
        self._next_frame = end + max(self.frame_interval, DRAW_SHARE * (drawn - start))

    def _draw_state(self, truth: NDArray[np.float64], state: FilterState | None) -> None:
        if state is None:
            return
        pose = np.asarray(state.pose, dtype=float).reshape(-1, 3)
        w = np.asarray(state.weight, dtype=float).reshape(-1)
        idx = subsample(len(pose), PARTICLE_TICKS)
        # darker ticks weigh more: from the palette's particle colour (light) to the estimate colour
        share = w[idx] / max(float(w.max(initial=0.0)), 1e-300)
        light, dark = np.array(PALETTE_RGB["particles"]), np.array(PALETTE_RGB["estimate"])
        self.lines["particles"].draw(particle_ticks(pose[idx]), light + share[:, None] * (dark - light))
        mu = np.asarray(state.landmark_mu, dtype=float).reshape(-1, 2)
        Sigma = np.asarray(state.landmark_Sigma, dtype=float).reshape(-1, 2, 2)
        near = np.argsort(np.hypot(mu[:, 0] - truth[0], mu[:, 1] - truth[1]), kind="stable")[:MAX_LANDMARKS]
        mu, Sigma = mu[near], Sigma[near]
        colour = PALETTE_RGB["landmarks"]
        self.lines["ellipses"].draw(polyline_segments(ellipse_polylines(mu, Sigma), ELLIPSE_HEIGHT), colour)
        posts = np.zeros((len(mu), 2, 3))
        posts[:, :, :2] = mu[:, None, :]
        posts[:, 1, 2] = ESTIMATE_POST_HEIGHT
        self.lines["posts"].draw(posts, colour)

    def _text(self, t: float, truth: NDArray[np.float64], state: FilterState | None) -> None:
        c = self.controls
        self.texts["status"].draw(status_text(t, truth, state, c.speed, c.paused, self._holding), self.hud_position(truth, 0))
        if self._holding:
            keys = f"the run has finished: space closes the window   c camera ({c.camera})"
        else:
            keys = f"space {'resume' if c.paused else 'pause'}   +/- speed   c camera ({c.camera})"
        self.texts["keys"].draw(keys, self.hud_position(truth, 1))

    def hud_position(self, truth: ArrayLike, line: int) -> NDArray[np.float64]:
        """Where text ``line`` (0, 1, ...) goes: at the top left of the view, just in front of the camera.

        PyBullet places debug text in the world; the point is taken at
        :data:`HUD_DEPTH` in front of the camera, so the text stays put on the
        screen however the camera moves. Without a known camera (free, and
        no GUI to ask), the text floats above the robot.
        """
        frame = self.camera_frame(truth)
        if frame is None:
            x, y = np.asarray(truth, dtype=float)[:2]
            return np.array([x, y, 2.4 - 0.3 * line])
        eye, right, up, forward = frame
        width, height = self._window_size()
        half_h = HUD_DEPTH * math.tan(math.radians(GUI_FOV) / 2.0)
        return eye + HUD_DEPTH * forward - 0.95 * half_h * width / height * right + (0.86 - 0.09 * line) * half_h * up

    def camera_frame(self, truth: ArrayLike) -> tuple[NDArray[np.float64], ...] | None:
        """The camera's eye (3,) [m] and its right, up and forward unit vectors (3,), or ``None`` if unknown."""
        pose = self.camera_pose(truth)
        if pose is None:
            if not self.world.gui:
                return None
            cam = self.world.p.getDebugVisualizerCamera(physicsClientId=self.world.client)
            pose = (np.asarray(cam[11], dtype=float), cam[10], cam[8], cam[9])
        target, distance, yaw, pitch = pose
        a, b = math.radians(yaw), math.radians(pitch)
        forward = np.array([-math.cos(b) * math.sin(a), math.cos(b) * math.cos(a), math.sin(b)])
        right = np.array([math.cos(a), math.sin(a), 0.0])
        return np.asarray(target, dtype=float) - distance * forward, right, np.cross(right, forward), forward

    # ------------------------------------------------------------ camera
    def _follow_yaw(self, t: float, theta: float) -> None:
        """Turn the follow camera's heading towards ``theta`` with time constant :data:`FOLLOW_TAU`."""
        if self._camera_yaw is None:
            self._camera_yaw = float(theta)
        else:
            a = 1.0 - math.exp(-max(t - self._t, 0.0) / FOLLOW_TAU)
            self._camera_yaw = float(wrap_angle(self._camera_yaw + a * wrap_angle(theta - self._camera_yaw)))
        self._t = t

    def _window_size(self) -> tuple[int, int]:
        """The window's size [px], asked of the GUI at most once a second (the user may resize it)."""
        now = self.clock()
        if self._size is None or now - self._size[0] > 1.0:
            self._size = (now, self.world.window_size())
        return self._size[1]

    def camera_pose(self, truth: ArrayLike) -> tuple[NDArray[np.float64], float, float, float] | None:
        """The preset's camera ``(target (3,), distance [m], yaw [deg], pitch [deg])``; ``None`` for free."""
        c = self.controls.camera
        if c == "free":
            return None
        if c in ("follow", "above"):
            x, y = np.asarray(truth, dtype=float)[:2]
            yaw = self._camera_yaw if self._camera_yaw is not None else float(np.asarray(truth)[2])
            if c == "above":  # heading up the screen
                return np.array([x, y, 0.0]), ABOVE_DISTANCE, math.degrees(yaw) - 90.0, -89.9
            return np.array([x, y, 0.5]), FOLLOW_DISTANCE, math.degrees(yaw) - 90.0, FOLLOW_PITCH
        xmin, ymin, xmax, ymax = self.bounds
        width, height = self._window_size()
        half_tan = math.tan(math.radians(GUI_FOV) / 2.0)
        # fit the world (plus a margin for the text) into the view from straight above
        half = max(0.5 * (ymax - ymin) * 1.25, 0.5 * (xmax - xmin) * 1.05 * height / width)
        target = np.array([0.5 * (xmin + xmax), 0.5 * (ymin + ymax) + 0.05 * (ymax - ymin), 0.0])
        return target, half / half_tan, 0.0, -89.9

    def _camera(self, truth: NDArray[np.float64]) -> None:
        pose = self.camera_pose(truth)
        if pose is not None:
            self.world.set_camera(*pose)

    # ------------------------------------------------------------ pacing
    def _wait(self, t: float) -> None:
        c = self.controls
        if c.paused:
            self._frame(force_text=True)
            while c.paused:
                if not self._poll():
                    raise WorldError("the PyBullet window was closed; the recording was stopped")
            self.pacer.restart()
        self.pacer.wait(t, c.speed)

    def _poll(self) -> bool:
        """Read the keys once while paused (redraw on a change, else wait a little); ``False`` if the window was closed."""
        if not self.world.window_open:
            return False
        if self.controls.handle(self.events()):
            self._frame(force_text=True)
        else:
            self.sleep(0.05)
        return True

    def _hold(self) -> None:
        """Keep the final step on screen until space is pressed or the window is closed (both end the run)."""
        self._holding = True
        self.controls.paused = True
        self._frame(force_text=True)
        while self.controls.paused and self._poll():
            pass
