"""Properties of the planar geometry helpers (sim.geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.geometry import (
    MIN_TRANSLATION,
    apply_motion,
    circular_mean,
    dead_reckoning,
    point_from_range_bearing,
    range_bearing,
    relative_motion,
    to_local,
    to_world,
    wrap_angle,
)

PI = math.pi


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(-PI, PI, n)])


def angle_diff(a, b):
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b)))


# ------------------------------------------------------------- wrap_angle
@pytest.mark.parametrize(
    "angle, expected",
    [
        (0.0, 0.0),
        (PI, -PI),  # the interval is [-pi, pi)
        (-PI, -PI),
        (PI - 1e-9, PI - 1e-9),
        (PI + 0.1, -PI + 0.1),
        (-PI - 0.1, PI - 0.1),
        (3 * PI, -PI),
        (2 * PI, 0.0),
        (-7.5 * PI, 0.5 * PI),
    ],
)
def test_wrap_angle_known_values(angle: float, expected: float) -> None:
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_range_and_equivalence() -> None:
    a = np.random.default_rng(0).uniform(-50, 50, 10_000)
    w = wrap_angle(a)
    assert np.all(w >= -PI) and np.all(w < PI)
    k = (a - w) / (2 * PI)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    np.testing.assert_allclose(wrap_angle(w), w)  # idempotent


def test_wrap_angle_crossing_the_seam_gives_small_differences() -> None:
    # just left and just right of +-pi: the wrapped difference is small
    assert wrap_angle((-PI + 0.05) - (PI - 0.05)) == pytest.approx(0.1)
    assert wrap_angle((PI - 0.05) - (-PI + 0.05)) == pytest.approx(-0.1)


# ----------------------------------------------------------- circular_mean
def test_circular_mean_across_the_pi_seam() -> None:
    m = circular_mean([PI - 0.1, -PI + 0.1])
    assert abs(abs(m) - PI) < 1e-12  # not 0, as the arithmetic mean would say
    m = circular_mean([PI - 0.2, -PI + 0.1])
    assert angle_diff(m, PI - 0.05) < 1e-12


def test_circular_mean_weights_and_axis() -> None:
    assert circular_mean([0.1, 0.5], weights=[1.0, 0.0]) == pytest.approx(0.1)
    assert circular_mean([0.2, 0.4], weights=[3.0, 3.0]) == pytest.approx(0.3)
    a = np.array([[PI - 0.1, -PI + 0.1], [0.1, 0.3]])
    m = circular_mean(a, axis=1)
    assert m.shape == (2,)
    assert abs(abs(m[0]) - PI) < 1e-12 and m[1] == pytest.approx(0.2)


def test_circular_mean_is_rotation_equivariant() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(0.0, 0.3, 50)
    w = rng.uniform(0, 1, 50)
    for shift in (1.0, 3.0, -2.5):
        assert angle_diff(circular_mean(a + shift, w), circular_mean(a, w) + shift) < 1e-9


# ------------------------------------------- relative_motion / apply_motion
def test_relative_motion_apply_motion_round_trip() -> None:
    rng = np.random.default_rng(2)
    a, b = random_poses(rng, 1000), random_poses(rng, 1000)
    u = relative_motion(a, b)
    assert np.all(u[:, 1] >= 0)
    assert np.all(np.abs(u[:, [0, 2]]) <= PI)
    b2 = apply_motion(a, u)
    np.testing.assert_allclose(b2[:, :2], b[:, :2], atol=1e-9)
    assert np.all(angle_diff(b2[:, 2], b[:, 2]) < 1e-9)


def test_relative_motion_known_case() -> None:
    # from the origin facing +x to (0, 2) facing -x: turn left 90, go 2, turn left 90
    u = relative_motion([0.0, 0.0, 0.0], [0.0, 2.0, PI - 1e-12])
    np.testing.assert_allclose(u, [PI / 2, 2.0, PI / 2], atol=1e-9)


def test_relative_motion_pure_rotation_has_no_rot1() -> None:
    u = relative_motion([1.0, 1.0, 0.3], [1.0 + 0.3 * MIN_TRANSLATION, 1.0, 0.3 + 0.5])
    assert u[0] == 0.0 and u[2] == pytest.approx(0.5)


def test_apply_motion_broadcasts_particles() -> None:
    rng = np.random.default_rng(3)
    poses = random_poses(rng, 7)
    u = np.array([0.1, 1.0, -0.2])
    out = apply_motion(poses, u)
    assert out.shape == (7, 3)
    for p, q in zip(poses, out):
        np.testing.assert_allclose(q, apply_motion(p, u))


def test_dead_reckoning_matches_a_loop_of_apply_motion() -> None:
    rng = np.random.default_rng(4)
    T = 500
    u = np.column_stack([rng.normal(0, 0.3, T), rng.uniform(0, 0.5, T), rng.normal(0, 0.3, T)])
    u[0] = 0.0
    p0 = np.array([2.0, -1.0, 3.0])
    dr = dead_reckoning(p0, u)
    pose = p0.copy()
    loop = []
    for k in range(T):
        pose = apply_motion(pose, u[k])
        loop.append(pose)
    loop = np.array(loop)
    np.testing.assert_allclose(dr[:, :2], loop[:, :2], atol=1e-8)
    assert np.all(angle_diff(dr[:, 2], loop[:, 2]) < 1e-9)
    assert np.all(dr[:, 2] >= -PI) and np.all(dr[:, 2] < PI)


def test_dead_reckoning_of_relative_motions_reproduces_the_poses() -> None:
    rng = np.random.default_rng(5)
    poses = np.cumsum(rng.normal(0, 0.2, (200, 3)), axis=0)
    poses[:, 2] = wrap_angle(poses[:, 2])
    u = np.vstack([[0.0, 0.0, 0.0], relative_motion(poses[:-1], poses[1:])])
    dr = dead_reckoning(poses[0], u)
    np.testing.assert_allclose(dr[:, :2], poses[:, :2], atol=1e-8)
    assert np.all(angle_diff(dr[:, 2], poses[:, 2]) < 1e-8)


# --------------------------------------------------------- range / bearing
@pytest.mark.parametrize(
    "pose, point, z",
    [
        ([0, 0, 0], [3, 4], [5.0, math.atan2(4, 3)]),
        ([1, 2, PI / 2], [1, 5], [3.0, 0.0]),
        ([1, 2, PI / 2], [0, 2], [1.0, PI / 2]),
        ([0, 0, 0], [-2, 0], [2.0, -PI]),  # straight behind: bearing -pi (wrapped)
        ([0, 0, 3.0], [1, 0], [1.0, wrap_angle(-3.0)]),
    ],
)
def test_range_bearing_known_cases(pose, point, z) -> None:
    np.testing.assert_allclose(range_bearing(pose, point), z, atol=1e-12)


def test_range_bearing_and_its_inverse() -> None:
    rng = np.random.default_rng(6)
    poses = random_poses(rng, 1000)
    pts = rng.uniform(-30, 30, (1000, 2))
    z = range_bearing(poses, pts)
    np.testing.assert_allclose(point_from_range_bearing(poses, z), pts, atol=1e-9)
    z2 = np.column_stack([rng.uniform(0.1, 20, 1000), rng.uniform(-PI, PI, 1000)])
    back = range_bearing(poses, point_from_range_bearing(poses, z2))
    np.testing.assert_allclose(back[:, 0], z2[:, 0], atol=1e-9)
    assert np.all(angle_diff(back[:, 1], z2[:, 1]) < 1e-9)


def test_range_bearing_broadcasts_one_landmark_over_particles() -> None:
    rng = np.random.default_rng(7)
    poses = random_poses(rng, 5)
    z = range_bearing(poses, np.array([1.0, 2.0]))
    assert z.shape == (5, 2)


def test_to_world_and_to_local_are_inverse() -> None:
    rng = np.random.default_rng(8)
    pose = np.array([1.5, -2.0, 0.7])
    pts = rng.uniform(-5, 5, (100, 2))
    np.testing.assert_allclose(to_local(pose, to_world(pose, pts)), pts, atol=1e-12)
    np.testing.assert_allclose(to_world(pose, [[1.0, 0.0]]), [[1.5 + math.cos(0.7), -2.0 + math.sin(0.7)]])
