"""The live GUI demo: what sim.live draws, its keys and pacing, and the live filter of ``fastslam demo --gui``.

PyBullet draws no debug items in ``DIRECT`` mode, so these tests check the
geometry the view computes, the items it makes and moves (through a stand-in
for PyBullet's debug-drawing calls), and that a recording with a live filter
gives the same log as one without. Under Xvfb (when installed) a real
``fastslam demo --gui`` runs to its end.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.geometry import range_bearing
from sim.live import (
    CAMERAS,
    ELLIPSE_SEGMENTS,
    ITEMS,
    KEY_DOWN,
    KEY_SPACE,
    KEY_UP,
    KEY_WAS_TRIGGERED,
    MAX_LANDMARKS,
    MAX_RAYS,
    PARTICLE_TICKS,
    SPEEDS,
    TEXT_RATE,
    TRAIL_POINTS,
    Controls,
    FilterState,
    LiveView,
    Pacer,
    ellipse_polylines,
    particle_ticks,
    polyline_segments,
    ray_segments,
    status_text,
    subsample,
)
from sim.log import save_log
from sim.record import record
from sim.scenario import load_scenario
from sim.world import GUI_FOV, World, WorldError, check_window
from solutions.cli import main
from solutions.demo import DemoOptions, filter_config, live_filter
from solutions.fastslam import run_fastslam

PRESSED = KEY_WAS_TRIGGERED | 1  # pressed since the last poll, and still down


# ---------------------------------------------------------------- geometry
def test_rays_end_at_the_observed_points():
    pose = np.array([1.0, 2.0, 0.7])
    landmarks = np.array([[4.0, 6.0], [-2.0, 1.5], [1.0, -3.0]])
    z = range_bearing(pose, landmarks)
    seg = ray_segments(pose, z, 0.6)
    assert seg.shape == (3, 2, 3)
    np.testing.assert_allclose(seg[:, 0, :2], np.broadcast_to(pose[:2], (3, 2)))
    np.testing.assert_allclose(seg[:, 1, :2], landmarks, atol=1e-12)
    assert np.all(seg[..., 2] == 0.6)
    assert ray_segments(pose, np.zeros((0, 2)), 0.6).shape == (0, 2, 3)


def test_ellipse_polylines_lie_on_the_two_sigma_contour_and_close():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(5, 2, 2))
    Sigma = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(2)
    mu = rng.normal(size=(5, 2)) * 10
    poly = ellipse_polylines(mu, Sigma)
    assert poly.shape == (5, ELLIPSE_SEGMENTS + 1, 2)
    np.testing.assert_array_equal(poly[:, 0], poly[:, -1])
    d = poly - mu[:, None]
    m2 = np.einsum("npi,nij,npj->np", d, np.linalg.inv(Sigma), d)
    np.testing.assert_allclose(m2, 4.0, rtol=1e-9)
    # a degenerate (rank-one, slightly rounded) covariance gives a flat ellipse, never nan
    flat = ellipse_polylines([[0.0, 0.0]], [[[1.0, 1.0], [1.0, 1.0 - 1e-17]]])
    assert np.isfinite(flat).all() and np.allclose(flat[0, :, 0], flat[0, :, 1], atol=1e-6)


def test_particle_ticks_point_along_each_heading():
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, np.pi / 2], [2.0, -1.0, -3.0]])
    seg = particle_ticks(pose, length=0.5, height=1.2)
    np.testing.assert_allclose(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1), 0.5)
    d = seg[:, 1, :2] - seg[:, 0, :2]
    np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0]), pose[:, 2], atol=1e-12)
    assert np.all(seg[..., 2] == 1.2)


def test_polylines_become_joined_segments():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    seg = polyline_segments(pts, 0.1)
    np.testing.assert_array_equal(seg[:, 1, :2], seg[:, 0, :2] + [[1, 0], [0, 2]])
    assert polyline_segments(np.stack([pts, pts]), 0.1).shape == (4, 2, 3)
    assert polyline_segments(pts[:1], 0.1).shape == (0, 2, 3)


def test_the_particle_subsample_is_spread_and_deterministic():
    idx = subsample(100, 50)
    assert len(idx) == 50 and idx[0] == 0 and idx[-1] == 99 and np.all(np.diff(idx) > 0)
    np.testing.assert_array_equal(subsample(30, 50), np.arange(30))
    assert subsample(0, 50).size == 0


def test_the_status_line_says_time_neff_landmarks_error_and_speed():
    state = FilterState(pose=np.zeros((20, 3)), weight=np.full(20, 0.05), landmark_mu=np.zeros((7, 2)),
                        landmark_Sigma=np.tile(np.eye(2), (7, 1, 1)), estimate=np.array([3.0, 4.0, 0.0]), n_eff=12.5)
    text = status_text(42.0, [0.0, 0.0, 0.0], state, 2.0, paused=False)
    for part in ("t =   42.0 s", "N_eff =  12.5 / 20", "7 landmarks", "error 5.00 m", "speed 2x"):
        assert part in text
    assert status_text(1.0, [0, 0, 0], None, math.inf, paused=False).endswith("speed max")
    assert "PAUSED" in status_text(1.0, [0, 0, 0], None, 1.0, paused=True)
    assert "FINISHED" in status_text(1.0, [0, 0, 0], None, 1.0, paused=True, finished=True)


# ---------------------------------------------------------------- controls
def test_key_codes_are_the_ones_of_pybullet():
    import pybullet as p

    assert (KEY_SPACE, KEY_UP, KEY_DOWN, KEY_WAS_TRIGGERED) == (p.B3G_SPACE, p.B3G_UP_ARROW, p.B3G_DOWN_ARROW,
                                                               p.KEY_WAS_TRIGGERED)


def test_keys_pause_change_the_speed_and_cycle_the_camera():
    c = Controls(1.0, "follow")
    assert not c.handle({ord("c"): 1})  # held down, not newly pressed: nothing happens
    assert not c.handle({ord("x"): PRESSED})  # not one of the view's keys
    assert c.handle({KEY_SPACE: PRESSED}) and c.paused
    assert c.handle({KEY_SPACE: PRESSED}) and not c.paused
    c.handle({ord("+"): PRESSED})
    assert c.speed == 2.0
    c.handle({KEY_UP: PRESSED})
    c.handle({ord("="): PRESSED})
    assert c.speed == 8.0
    for _ in range(10):
        c.handle({ord("-"): PRESSED})
    assert c.speed == SPEEDS[0]
    for _ in range(20):
        c.handle({KEY_UP: PRESSED})
    assert math.isinf(c.speed)
    seen = []
    for _ in range(len(CAMERAS)):
        c.handle({ord("c"): PRESSED})
        seen.append(c.camera)
    assert seen == [*CAMERAS[1:], CAMERAS[0]]
    with pytest.raises(ValueError, match="speed"):
        Controls(3.0)
    with pytest.raises(ValueError, match="camera"):
        Controls(1.0, "orbit")


class FakeClock:
    def __init__(self):
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.now += dt


def test_the_pacer_keeps_simulated_time_at_the_speed_factor():
    clock = FakeClock()
    pacer = Pacer(clock, clock.sleep)
    for k in range(11):
        pacer.wait(0.1 * k, 2.0)
    assert clock.now == pytest.approx(100.5)  # 1 s of simulated time at 2x
    pacer.wait(1.1, math.inf)
    assert clock.now == pytest.approx(100.5)  # max speed never waits
    # falling behind (a slow frame) starts anew instead of hurrying
    pacer.wait(2.0, 1.0)
    clock.now += 5.0
    pacer.wait(2.1, 1.0)
    before = clock.now
    pacer.wait(2.2, 1.0)
    assert clock.now - before == pytest.approx(0.1)


# ------------------------------------------------------------ the live view
class DebugDrawing:
    """Stands in for PyBullet's debug-drawing calls as the GUI answers them (ids, replacing in place)."""

    def __init__(self, p):
        self._p = p
        self.items: dict[int, tuple] = {}
        self.adds = 0
        self.replaces = 0
        self.texts = 0  # status lines sent
        self.rendering: list[int] = []

    def __getattr__(self, name):
        return getattr(self._p, name)

    def _item(self, replace: int, value: tuple) -> int:
        if replace >= 0:
            assert replace in self.items, "replaced an item that does not exist"
            self.replaces += 1
            self.items[replace] = value
            return replace
        self.adds += 1
        self.items[len(self.items)] = value
        return len(self.items) - 1

    def addUserDebugLine(self, a, b, colour, lineWidth=1.0, replaceItemUniqueId=-1, physicsClientId=0):
        return self._item(replaceItemUniqueId, ("line", tuple(a), tuple(b)))

    def addUserDebugText(self, text, pos, colour, textSize=1.0, replaceItemUniqueId=-1, physicsClientId=0):
        self.texts += "N_eff" in text
        return self._item(replaceItemUniqueId, ("text", text, tuple(pos)))

    def configureDebugVisualizer(self, flag, value, physicsClientId=0):
        if flag == self._p.COV_ENABLE_RENDERING:
            self.rendering.append(value)


@pytest.fixture
def world():
    with World() as w:
        w.add_ground()
        yield w


def make_state(rng, M=80, N=100, near=(0.0, 0.0)):
    pose = np.column_stack([rng.normal(near[0], 0.3, M), rng.normal(near[1], 0.3, M), rng.normal(0, 0.1, M)])
    w = rng.random(M)
    mu = rng.uniform(-30, 30, (N, 2))
    A = rng.normal(scale=0.2, size=(N, 2, 2))
    Sigma = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(2)
    return FilterState(pose=pose, weight=w / w.sum(), landmark_mu=mu, landmark_Sigma=Sigma,
                       estimate=pose.mean(axis=0), n_eff=float(1 / np.sum((w / w.sum()) ** 2)))


def view_for(world, events=None, **kw):
    clock = FakeClock()
    queue = list(events or [])
    view = LiveView(world, (-20, -15, 20, 15), speed=kw.pop("speed", math.inf), events=lambda: queue.pop(0) if queue else {},
                    clock=clock, sleep=clock.sleep, **kw)
    return view, clock, queue


def test_the_view_draws_the_rays_particles_and_nearest_landmarks_of_a_step(world):
    rng = np.random.default_rng(2)
    view, _, _ = view_for(world)
    truth = np.array([1.0, -2.0, 0.3])
    landmarks = rng.uniform(-10, 10, (70, 2))
    z = range_bearing(truth, landmarks)
    ids = np.arange(70)
    ids[::7] = -1  # unidentified sightings
    state = make_state(rng, near=truth[:2])
    view.show(0.0, truth, z, ids, state)
    rays = view.lines["rays"].segments
    assert len(rays) == MAX_RAYS  # the nearest ones
    nearest = np.sort(z[:, 0])[:MAX_RAYS]
    np.testing.assert_allclose(np.linalg.norm(rays[:, 1, :2] - truth[:2], axis=1), nearest)
    assert view.lines["particles"].segments.shape == (PARTICLE_TICKS, 2, 3)
    ellipses = view.lines["ellipses"].segments
    assert ellipses.shape == (MAX_LANDMARKS * ELLIPSE_SEGMENTS, 2, 3)
    centres = ellipses.reshape(MAX_LANDMARKS, ELLIPSE_SEGMENTS, 2, 3)[:, :, 0, :2].mean(axis=1)
    dist = np.hypot(*(state.landmark_mu - truth[:2]).T)
    np.testing.assert_allclose(np.sort(np.hypot(*(centres - truth[:2]).T)), np.sort(dist)[:MAX_LANDMARKS], atol=1e-9)
    posts = view.lines["posts"].segments
    assert posts.shape == (MAX_LANDMARKS, 2, 3) and np.all(posts[:, 1, 2] > posts[:, 0, 2])
    # the paths start at the first poses
    assert view.lines["truth"].segments.shape[0] == 1
    assert "N_eff" in view.texts["status"].text and "error" in view.texts["status"].text


def test_a_view_without_a_filter_state_shows_the_run_only(world):
    view, _, _ = view_for(world)
    view.show(0.0, [0.0, 0.0, 0.0], [[5.0, 0.1]], [3])
    assert len(view.lines["rays"].segments) == 1
    assert len(view.lines["particles"].segments) == 0 and len(view.lines["estimate"].segments) == 0
    assert "N_eff" not in view.texts["status"].text


def test_items_are_made_once_and_moved_in_place(world):
    drawing = DebugDrawing(world.p)
    world.p = drawing
    rng = np.random.default_rng(3)
    view, clock, _ = view_for(world)
    assert drawing.adds == ITEMS == view.items and drawing.rendering == [0, 1]  # made at once, not rendering
    truth = np.zeros(3)
    for k in range(700):  # a long run: 280 m of path, thinned into the trails' capacity
        truth = truth + [0.4 * np.cos(k / 50), 0.4 * np.sin(k / 50), 0.0]
        z = np.column_stack([rng.uniform(1, 10, 60), rng.uniform(-1.5, 1.5, 60)])
        view.show(0.1 * k, truth, z, np.arange(60), make_state(rng, near=truth[:2]))
        clock.now += 0.1  # every step is a frame
        assert view.lines["truth"].segments[-1, 1, :2] == pytest.approx(truth[:2])
    assert drawing.adds == ITEMS and view.items == ITEMS and len(drawing.items) == ITEMS
    assert len(view.lines["truth"].segments) <= TRAIL_POINTS
    # the trail still starts where the run started
    np.testing.assert_allclose(view.lines["truth"].segments[0, 0, :2], [0.4, 0.0])
    # the status text changes every step, but is sent at most TEXT_RATE times a second of wall time
    assert 0.5 * 70 * TEXT_RATE < drawing.texts <= 70 * TEXT_RATE + 1  # 70 s of wall time
    # drawing the same step again sends nothing (once the throttled text is out)
    view._frame(force_text=True)
    replaces = drawing.replaces
    view._frame(force_text=True)
    assert drawing.replaces == replaces


def test_space_pauses_the_run_until_pressed_again(world):
    events = [{}, {KEY_SPACE: PRESSED}, {}, {}, {ord("c"): PRESSED}, {}, {KEY_SPACE: PRESSED}]
    view, clock, queue = view_for(world, events)
    view.show(0.0, [0.0, 0.0, 0.0], np.zeros((0, 2)), [])
    assert not view.controls.paused
    view.show(0.1, [0.1, 0.0, 0.0], np.zeros((0, 2)), [])  # space: paused inside, until space again
    assert not queue and not view.controls.paused and view.controls.camera == CAMERAS[1]
    assert len(clock.slept) == 3  # the three polls without a key


def test_the_final_view_is_held_until_space(world):
    view, clock, queue = view_for(world, [{}, {}, {KEY_SPACE: PRESSED}], hold=True)
    view.show(0.0, [0.0, 0.0, 0.0], np.zeros((0, 2)), [], final=True)
    assert not queue and "FINISHED" in view.texts["status"].text


def test_a_closed_window_stops_the_run(world):
    view, _, _ = view_for(world)
    world.close()
    with pytest.raises(WorldError, match="window was closed"):
        view.show(0.0, [0.0, 0.0, 0.0], np.zeros((0, 2)), [])


def test_the_top_down_camera_sees_the_whole_world(world):
    view, _, _ = view_for(world, camera="top")
    target, distance, yaw, pitch = view.camera_pose([0.0, 0.0, 0.0])
    assert pitch < -89 and yaw == 0.0
    w, h = world.window_size()
    # with a 90 degree vertical field of view, the view's half height at the ground is the distance
    assert distance >= 15.0 - abs(target[1]) and distance * w / h >= 20.0
    follow, _, _ = view_for(world, camera="follow")
    target, distance, yaw, pitch = follow.camera_pose([3.0, 4.0, np.pi / 2])
    np.testing.assert_allclose(target[:2], [3.0, 4.0])
    assert yaw == pytest.approx(0.0) and -60 < pitch < -20  # behind the robot, looking along its heading
    above, _, _ = view_for(world, camera="above")
    target, distance, yaw, pitch = above.camera_pose([3.0, 4.0, np.pi / 2])
    np.testing.assert_allclose(target[:2], [3.0, 4.0])
    assert pitch < -89 and yaw == pytest.approx(0.0) and distance < 15.0  # heading up the screen, close
    assert view_for(world, camera="free")[0].camera_pose([0.0, 0.0, 0.0]) is None


@pytest.mark.parametrize("camera", ["follow", "above", "top"])
def test_the_status_text_stays_at_the_top_left_of_the_view(world, camera):
    """Checked with PyBullet's own camera of the GUI (yaw, pitch, distance, target) and its 90 degree lens."""
    view, _, _ = view_for(world, camera=camera)
    w, h = world.window_size()
    proj = np.array(world.p.computeProjectionMatrixFOV(GUI_FOV, w / h, 0.01, 1000.0)).reshape(4, 4).T
    for truth in ([3.0, -2.0, 0.4], [-10.0, 5.0, 2.5]):
        view._follow_yaw(0.0, truth[2])
        target, distance, yaw, pitch = view.camera_pose(truth)
        camera_view = world.p.computeViewMatrixFromYawPitchRoll(list(target), distance, yaw, pitch, 0.0, 2)
        camera_view = np.array(camera_view).reshape(4, 4).T
        ndc = []
        for line in (0, 1):
            clip = proj @ camera_view @ np.append(view.hud_position(truth, line), 1.0)
            ndc.append(clip[:3] / clip[3])
        for x, y, _ in ndc:
            assert -1.0 < x < -0.85 and 0.6 < y < 1.0
        assert ndc[1][1] < ndc[0][1]  # the keys below the status line
        # and the robot is in view: the follow camera looks at it
        clip = proj @ camera_view @ np.array([truth[0], truth[1], 0.5, 1.0])
        assert np.all(np.abs(clip[:2] / clip[3]) < 1.0)


def test_the_gui_console_chatter_is_silenced_while_python_output_shows(capfd):
    from sim.world import _SilencedConsole

    console = _SilencedConsole()
    os.write(1, b"startThreads creating 1 threads.\n")  # as PyBullet's C code writes
    os.write(2, b"b3Printf: warning\n")
    print("python says hello")
    console.restore()
    console.restore()  # idempotent
    os.write(1, b"after\n")
    out, err = capfd.readouterr()
    assert "python says hello" in out and "after" in out
    assert "startThreads" not in out + err and "b3Printf" not in out + err


def test_window_sizes_are_checked():
    assert check_window((1920, 1080)) == (1920, 1080)
    for bad in ((10, 10), (1280,), "1280x720", (1280.0, 720), (True, 720)):
        with pytest.raises(ValueError):
            check_window(bad)


# ------------------------------------------------------------ live recording
SHORT = 5.0


@pytest.fixture(scope="module")
def short_loop():
    return load_scenario("loop").with_duration(SHORT)


@pytest.mark.slow
def test_a_live_filter_sees_the_recording_as_it_is_made_and_changes_nothing(short_loop, tmp_path):
    opts = DemoOptions(particles=20, speed=math.inf, hold=False)
    config = filter_config(opts, real=False)
    made = []
    steps = []

    def consumer(world):
        live = live_filter(short_loop, config, opts)(world)
        made.append(live)

        def on_step(step):
            steps.append(step)
            with pytest.raises(ValueError):
                step.z[...] = 0.0  # read-only: a consumer cannot change the log
            live(step)

        return on_step

    live_log = record(short_loop, 4, live=consumer)
    plain_log = record(short_loop, 4)
    a, b = save_log(live_log, tmp_path / "live.npz"), save_log(plain_log, tmp_path / "plain.npz")
    assert Path(a).read_bytes() == Path(b).read_bytes()
    assert [s.k for s in steps] == list(range(plain_log.n_steps))
    assert [s.final for s in steps] == [False] * (plain_log.n_steps - 1) + [True]
    np.testing.assert_array_equal(np.array([s.u for s in steps]), plain_log.u)
    np.testing.assert_array_equal(np.array([s.truth for s in steps]), plain_log.truth)
    # the live filter went through the states of the run on the finished log
    result = run_fastslam(plain_log, config, rng=opts.seed)
    live = made[0]
    np.testing.assert_array_equal(live.n_eff, result.n_eff)
    np.testing.assert_array_equal(live.slam.landmarks(live.slam.best())[1], result.landmark_mu)
    assert live.view.items == ITEMS and len(live.view.lines["ellipses"].segments) > 0


def test_the_gui_options_need_gui(capsys):
    for args in (["--window", "800x600"], ["--speed", "2"], ["--camera", "top"], ["--no-hold"]):
        with pytest.raises(SystemExit) as e:
            main(["demo", *args])
        assert e.value.code == 2 and "does nothing without --gui" in capsys.readouterr().err
    for args, message in ((["--window", "800x6"], "window sides"), (["--window", "big"], "WIDTHxHEIGHT"),
                          (["--speed", "3"], "max")):
        with pytest.raises(SystemExit) as e:
            main(["demo", "--gui", *args])
        assert e.value.code == 2 and message in capsys.readouterr().err


def test_the_gui_is_refused_without_a_display(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["demo", "--gui", "--out", str(tmp_path / "o")]) == 1
    assert "needs a display" in capsys.readouterr().err and not (tmp_path / "o").exists()


XVFB = shutil.which("xvfb-run")
CHATTER = ("argv[", "startThreads", "ven =", "GL_VENDOR", "X11 functions", "numActiveThreads", "b3Printf", "destroy semaphore")


@pytest.mark.slow
@pytest.mark.skipif(XVFB is None, reason="xvfb-run is not installed (Debian: apt-get install xvfb)")
def test_the_gui_demo_runs_live_under_xvfb(tmp_path, short_loop):
    toml = tmp_path / "short.toml"
    toml.write_text(short_loop.text.replace("duration = 200.0", f"duration = {SHORT}"))
    out = tmp_path / "demo"
    cmd = [XVFB, "-a", "-s", "-screen 0 1024x600x24", sys.executable, "-m", "solutions.cli", "demo", "--gui",
           "--scenario", str(toml), "--no-hold", "--speed", "max", "--window", "960x540", "-M", "20",
           "--no-animation", "--no-progress", "--seed", "4", "--out", str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    assert "trajectory RMSE" in run.stdout
    for line in CHATTER:
        assert line not in run.stdout and line not in run.stderr, line
    # the GUI's recording is the DIRECT one
    plain = save_log(record(load_scenario(str(toml)), 4), tmp_path / "plain.npz")
    assert (out / "log.npz").read_bytes() == Path(plain).read_bytes()
