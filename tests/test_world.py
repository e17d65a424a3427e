"""The PyBullet world (sim.world): clients, geometry, ray attribution, the Husky and pure pursuit."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from sim.geometry import wrap_angle
from sim.log import HIT_NOTHING, HIT_STRUCTURE
from sim.world import (
    MAX_COMPOUND,
    PurePursuit,
    PurePursuitConfig,
    World,
    WorldError,
)


def test_import_and_use_print_nothing() -> None:
    code = (
        "from sim.world import World\n"
        "with World() as w:\n"
        "    w.add_ground(); w.add_landmarks([[3, 0]], 0.2, 2.0); r = w.add_husky([0, 0, 0]); w.step(10)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == ""


def test_each_world_has_its_own_client_and_disconnects() -> None:
    with World() as a, World() as b:
        assert a.client != b.client and a.connected and b.connected
        a.add_ground()
        b.add_ground()
        a.add_landmarks([[2.0, 0.0]], 0.3, 2.0)
        # the landmark exists in a only
        assert a.cast_rays([0, 0, 0.5], [[5, 0, 0.5]]).hit_id[0] == 0
        assert b.cast_rays([0, 0, 0.5], [[5, 0, 0.5]]).hit_id[0] == HIT_NOTHING
    assert not a.connected and not b.connected
    a.close()  # idempotent


def test_gui_without_a_display_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("display detection is for Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(WorldError, match="display"):
        World(gui=True)


def test_rays_hit_cylinders_and_walls_at_analytic_distances() -> None:
    with World() as w:
        w.add_ground()
        w.add_landmarks([[3.0, 0.0], [0.0, 4.0]], [0.15, 0.3], 2.0)
        wall = w.add_wall((-6.0, -5.0), (-6.0, 5.0), thickness=0.2, height=1.5)
        assert wall in w.structures
        o = np.array([[0, 0, 0.6]] * 4 + [[0, 0.1, 0.6]])
        ends = np.array([[10, 0, 0.6], [0, 10, 0.6], [-10, 0, 0.6], [0, -10, 0.6], [10, 0.1, 0.6]])
        h = w.cast_rays(o, ends)
        d = h.fraction * np.linalg.norm(ends - o, axis=1)
        np.testing.assert_allclose(d[:3], [2.85, 3.7, 5.9], atol=1e-6)
        assert d[4] == pytest.approx(3.0 - math.sqrt(0.15**2 - 0.1**2), abs=1e-4)  # off-centre: Bullet is within 1e-5 m
        assert list(h.hit_id) == [0, 1, HIT_STRUCTURE, HIT_NOTHING, 0]
        assert list(h.landmark_index) == [0, 1, -1, -1, 0]
        # above a wall of height 1.5 nothing is hit
        assert w.cast_rays([0, 0, 2.0], [[-10, 0, 2.0]]).hit_id[0] == HIT_NOTHING


def test_hits_are_attributed_to_the_right_cylinder_of_a_compound() -> None:
    rng = np.random.default_rng(0)
    n = 3 * MAX_COMPOUND + 5  # several compound bodies
    xy = np.column_stack([np.arange(n) * 2.0, rng.uniform(-0.5, 0.5, n)])
    radius = rng.uniform(0.1, 0.3, n)
    ids = 1000 + np.arange(n)[::-1]
    with World() as w:
        w.add_ground()
        w.add_landmarks(xy, radius, 2.0, ids=ids)
        # a vertical fan of rays from below each cylinder's side, aimed at its axis
        o = np.column_stack([xy[:, 0], xy[:, 1] - 1.0, np.full(n, 1.0)])
        h = w.cast_rays(o, np.column_stack([xy, np.full(n, 1.0)]))
        np.testing.assert_array_equal(h.landmark_index, np.arange(n))
        np.testing.assert_array_equal(h.hit_id, ids)
        np.testing.assert_allclose(h.fraction, 1.0 - radius, atol=1e-6)
        # line of sight to every axis from the side is free; along the row it is blocked
        assert w.line_of_sight([xy[10, 0], xy[10, 1] - 3.0], np.arange(n)[10:11], 1.0).all()
        seen = w.line_of_sight([-3.0, xy[0, 1]], [0, 5], 1.0)
        assert seen[0] and not seen[1]


def test_robots_are_transparent_to_rays() -> None:
    with World() as w:
        w.add_ground()
        w.add_landmarks([[4.0, 0.0]], 0.2, 2.0)
        r = w.add_husky([0.0, 0.0, 0.0])
        w.step(50)
        # rays starting inside the chassis pass through it
        h = w.cast_rays([0.0, 0.0, 0.3], [[10, 0, 0.3], [-10, 0, 0.3]])
        assert list(h.hit_id) == [0, HIT_NOTHING]
        assert h.fraction[0] * 10 == pytest.approx(3.8, abs=1e-6)
        assert r.body not in w.structures


def test_husky_pose_is_the_base_frame_and_settles() -> None:
    with World() as w:
        w.add_ground()
        r = w.add_husky([1.0, -2.0, 0.5])
        w.step(100)
        np.testing.assert_allclose(r.pose(), [1.0, -2.0, 0.5], atol=2e-3)
        z, tilt = r.base_height_and_tilt()
        assert abs(z) < 0.01 and tilt < 0.01
        assert r.wheel_angles().shape == (4,)


def test_ground_extends_beyond_100_m() -> None:
    with World() as w:
        w.add_ground()
        r = w.add_husky([140.0, 0.0, 0.0])
        w.step(100)
        assert r.base_height_and_tilt()[0] > -0.01


def _drive(yaw0: float, v: float, omega: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    with World(physics_rate=200.0) as w:
        w.add_ground()
        r = w.add_husky([0.0, 0.0, yaw0])
        w.step(100)
        p0 = r.pose()
        r.drive(v, omega)
        w.step(round(seconds * 200))
        return p0, r.pose()


def test_husky_drives_straight_at_the_commanded_speed() -> None:
    p0, p1 = _drive(0.3, 1.0, 0.0, 3.0)
    d = p1[:2] - p0[:2]
    assert np.hypot(*d) == pytest.approx(3.0, abs=0.15)  # spin-up takes a few tens of ms
    assert abs(wrap_angle(math.atan2(d[1], d[0]) - 0.3)) < 0.01
    assert abs(wrap_angle(p1[2] - 0.3)) < 0.01


def test_skid_steering_is_isotropic_and_slips() -> None:
    # The same turn started at two headings ends at rotated copies of one pose:
    # the tyre model does not depend on the world axes.
    results = []
    for yaw0 in (0.0, math.pi / 4):
        p0, p1 = _drive(yaw0, 0.6, 0.5, 4.0)
        c, s = math.cos(-yaw0), math.sin(-yaw0)
        d = p1[:2] - p0[:2]
        results.append((c * d[0] - s * d[1], s * d[0] + c * d[1], wrap_angle(p1[2] - p0[2])))
    np.testing.assert_allclose(results[0], results[1], atol=0.01)
    # commanded 0.5 rad/s with the command track width (about the effective one)
    assert results[0][2] / 4.0 == pytest.approx(0.5, rel=0.1)


def test_pure_pursuit_drives_the_laps_of_a_closed_path() -> None:
    a = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    path = np.column_stack([10 * np.cos(a), 6 * np.sin(a)])
    pp = PurePursuit(path, closed=True, loops=2, config=PurePursuitConfig(speed=1.0, lookahead=1.5, max_omega=1.0, max_accel=1.0))
    assert pp.total_length == pytest.approx(2 * pp.lap_length)
    pose = np.array([10.0, 0.0, math.pi / 2])
    dt, dev = 0.05, []
    for _ in range(4000):
        v, om = pp.command(pose, dt)
        pose = np.array([pose[0] + v * dt * math.cos(pose[2]), pose[1] + v * dt * math.sin(pose[2]), pose[2] + om * dt])
        dev.append(np.min(np.hypot(*(path - pose[:2]).T)))
        if pp.done:
            break
    assert pp.done
    assert pp.progress == pytest.approx(pp.total_length, abs=0.1)
    assert np.hypot(pose[0] - 10.0, pose[1]) < 0.3  # back at the start
    assert max(dev) < 0.5  # never far from the path (waypoints 0.5 m apart)


def test_pure_pursuit_stops_at_the_end_of_an_open_path() -> None:
    path = np.column_stack([np.linspace(0, 15, 31), np.zeros(31)])
    pp = PurePursuit(path, closed=False, config=PurePursuitConfig(speed=1.0, lookahead=2.0, max_omega=1.0, max_accel=0.5))
    pose = np.array([0.0, 1.0, 0.0])
    for _ in range(2000):
        v, om = pp.command(pose, 0.05)
        assert 0.0 <= v <= 1.0 + 1e-12
        pose = np.array([pose[0] + v * 0.05 * math.cos(pose[2]), pose[1] + v * 0.05 * math.sin(pose[2]), pose[2] + om * 0.05])
        if pp.done:
            break
    assert pp.done
    assert np.hypot(pose[0] - 15.0, pose[1]) < 0.3


def test_pure_pursuit_rejects_a_degenerate_path() -> None:
    with pytest.raises(ValueError):
        PurePursuit([[0.0, 0.0]], closed=False)
