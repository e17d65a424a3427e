"""The sensors (sim.sensors): odometry, landmark sensor and lidar, against hand-computed cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.geometry import range_bearing, wrap_angle
from sim.log import HIT_NOTHING, HIT_STRUCTURE, UNKNOWN_ID
from sim.sensors import (
    LandmarkSensorConfig,
    LidarConfig,
    OdometryConfig,
    WheelOdometry,
    beam_angles,
    integrate_diff_drive,
    landmark_candidates,
    lidar_intensity,
    lidar_scan,
    measure_landmarks,
    observe_landmarks,
    wheel_travel,
)
from sim.world import PurePursuit, PurePursuitConfig, World

PI = math.pi
EXACT = LandmarkSensorConfig(
    max_range=10.0, min_range=0.3, fov=PI, sigma_range=1e-9, sigma_bearing=1e-9, detection_probability=1.0, clutter_rate=0.0
)


# ------------------------------------------------------------------ odometry
def test_wheel_travel_averages_front_and_rear() -> None:
    d = wheel_travel([1.0, 3.0, -2.0, 0.0], 0.5)
    np.testing.assert_allclose(d, [1.0, -0.5])
    assert wheel_travel(np.ones((7, 4)), 0.2).shape == (7, 2)


def test_integrate_diff_drive_hand_cases() -> None:
    B = 1.0
    # straight
    np.testing.assert_allclose(integrate_diff_drive([1, 2, PI / 2], 3.0, 3.0, B), [1, 5, PI / 2], atol=1e-12)
    # turn on the spot by (dr - dl) / B
    np.testing.assert_allclose(integrate_diff_drive([0, 0, 0], -0.25, 0.25, B), [0, 0, 0.5], atol=1e-12)
    # a quarter circle of radius R to the left: R = B/2 (dr + dl)/(dr - dl)
    R = 2.0
    th = PI / 2
    dl, dr = (R - B / 2) * th, (R + B / 2) * th
    np.testing.assert_allclose(integrate_diff_drive([0, 0, 0], dl, dr, B), [R, R, th], atol=1e-12)


def test_integrate_diff_drive_broadcasts_and_composes() -> None:
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.normal(size=(50, 2)), rng.uniform(-PI, PI, 50)])
    dl, dr = rng.uniform(-0.2, 0.5, 50), rng.uniform(-0.2, 0.5, 50)
    out = integrate_diff_drive(poses, dl, dr, 1.03)
    assert out.shape == (50, 3)
    # a constant-curvature arc split in two halves ends at the same place
    half = integrate_diff_drive(integrate_diff_drive(poses, dl / 2, dr / 2, 1.03), dl / 2, dr / 2, 1.03)
    np.testing.assert_allclose(half[:, :2], out[:, :2], atol=1e-12)
    assert np.all(np.abs(wrap_angle(half[:, 2] - out[:, 2])) < 1e-12)


def test_wheel_odometry_update_equals_the_vectorised_model() -> None:
    cfg = OdometryConfig(track_width=1.03, wheel_radius=0.17775, sigma_travel=0.0, scale_error=(0.01, -0.02))
    rng = np.random.default_rng(1)
    angles = np.zeros(4)
    odo = WheelOdometry(cfg, [1.0, 2.0, 3.0], angles)
    pose = np.array([1.0, 2.0, 3.0])
    for _ in range(100):
        step = rng.uniform(-0.5, 2.0, 4)
        angles = angles + step
        out = odo.update(angles, rng)
        d = wheel_travel(step, cfg.wheel_radius) * (1 + np.array(cfg.scale_error))
        pose = integrate_diff_drive(pose, d[0], d[1], cfg.track_width)
        np.testing.assert_allclose(out[:2], pose[:2], atol=1e-9)
        assert abs(wrap_angle(out[2] - pose[2])) < 1e-9


def test_wheel_odometry_noise_grows_with_distance_not_rate() -> None:
    cfg = OdometryConfig(track_width=1.0, sigma_travel=0.05)
    rng = np.random.default_rng(2)
    finals = {}
    for n_updates in (10, 100):
        ends = []
        for _ in range(300):
            odo = WheelOdometry(cfg, [0, 0, 0], np.zeros(4))
            for k in range(1, n_updates + 1):
                odo.update(np.full(4, k * (1.0 / 0.17775) / n_updates), rng)  # 1 m in total
            ends.append(odo.pose[2])
        finals[n_updates] = np.std(ends)
    # heading std = sqrt(2) * sigma * sqrt(1 m) / B, independent of the update count
    for std in finals.values():
        assert std == pytest.approx(math.sqrt(2) * 0.05, rel=0.15)


def test_odometry_integrates_close_to_truth_over_a_short_drive() -> None:
    """Noise off, calibrated track: within 2 % of the distance and 2 degrees after an S-curve."""
    with World(physics_rate=200.0) as w:
        w.add_ground()
        r = w.add_husky([0.0, 0.0, 0.4])
        w.step(100)
        s = np.linspace(0.0, 1.0, 60)
        c, sn = math.cos(0.4), math.sin(0.4)
        path = np.column_stack([20 * s, 3 * np.sin(2 * PI * s)]) @ np.array([[c, sn], [-sn, c]])
        pp = PurePursuit(path, closed=False, config=PurePursuitConfig(speed=1.0, lookahead=2.0, max_omega=0.8, max_accel=1.0))
        odo = WheelOdometry(OdometryConfig(track_width=1.03), r.pose(), r.wheel_angles())
        geo = WheelOdometry(OdometryConfig(track_width=0.5708), r.pose(), r.wheel_angles())
        rng = np.random.default_rng(0)
        dist, prev, geo_err = 0.0, r.pose(), 0.0
        for _ in range(1500):
            v, om = pp.command(r.pose(), 0.02)
            r.drive(v, om)
            w.step(4)
            odo.update(r.wheel_angles(), rng)
            geo.update(r.wheel_angles(), rng)
            p = r.pose()
            geo_err = max(geo_err, abs(float(wrap_angle(geo.pose[2] - p[2]))))
            dist += float(np.hypot(*(p[:2] - prev[:2])))
            prev = p
            if pp.done:
                break
        assert pp.done and dist > 20.0
        truth = r.pose()
        assert np.hypot(*(odo.pose[:2] - truth[:2])) < 0.02 * dist
        assert abs(wrap_angle(odo.pose[2] - truth[2])) < math.radians(2.0)
        # the skid-steer slip is real: with the geometric track the heading is far off
        assert geo_err > math.radians(20.0)


# ----------------------------------------------------------- landmark sensor
def test_landmark_at_a_known_spot_gives_the_expected_range_and_bearing() -> None:
    idx, z = landmark_candidates([1.0, 1.0, PI / 2], [[4.0, 5.0], [1.0, 3.0]], EXACT)
    np.testing.assert_array_equal(idx, [0, 1])
    np.testing.assert_allclose(z, [[5.0, math.atan2(4, 3) - PI / 2], [2.0, 0.0]], atol=1e-12)


def test_field_of_view_and_range_limits() -> None:
    pose = [0.0, 0.0, 0.0]
    pts = np.array(
        [
            [5.0, 0.0],  # ahead
            [0.1, 4.9],  # almost 90 deg left: inside a 180 deg FOV
            [-3.0, 0.5],  # behind
            [10.5, 0.0],  # beyond max range
            [0.2, 0.0],  # closer than min range
            [9.9, 0.0],  # just inside
        ]
    )
    idx, z = landmark_candidates(pose, pts, EXACT)
    np.testing.assert_array_equal(idx, [0, 1, 5])
    narrow = LandmarkSensorConfig(max_range=10.0, min_range=0.3, fov=math.radians(60))
    idx, z = landmark_candidates(pose, pts, narrow)
    np.testing.assert_array_equal(idx, [0, 5])
    all_round = LandmarkSensorConfig(max_range=10.0, min_range=0.3, fov=2 * PI)
    idx, _ = landmark_candidates(pose, pts, all_round)
    np.testing.assert_array_equal(idx, [0, 1, 2, 5])


def test_candidates_of_thousands_of_landmarks_match_brute_force() -> None:
    rng = np.random.default_rng(3)
    xy = rng.uniform(-100, 100, (5000, 2))
    pose = np.array([3.0, -4.0, 1.0])
    idx, z = landmark_candidates(pose, xy, EXACT)
    zz = range_bearing(pose, xy)
    want = np.nonzero((zz[:, 0] <= 10) & (zz[:, 0] >= 0.3) & (np.abs(zz[:, 1]) <= PI / 2))[0]
    np.testing.assert_array_equal(idx, want)
    np.testing.assert_allclose(z, zz[want])


def test_measurement_noise_statistics() -> None:
    cfg = LandmarkSensorConfig(sigma_range=0.2, sigma_bearing=0.05)
    rng = np.random.default_rng(4)
    z_true = np.tile([[5.0, 0.3]], (20000, 1))
    z, ids = measure_landmarks(z_true, np.arange(20000), cfg, rng)
    order = np.argsort(ids)
    err = z[order] - z_true
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=0.01)
    np.testing.assert_allclose(err.std(axis=0), [0.2, 0.05], rtol=0.03)
    np.testing.assert_allclose(cfg.Q, np.diag([0.04, 0.0025]))


def test_detection_probability_and_clutter() -> None:
    cfg = LandmarkSensorConfig(max_range=8.0, min_range=0.5, fov=math.radians(120), detection_probability=0.7, clutter_rate=2.5)
    rng = np.random.default_rng(5)
    n_true, n_scans = 10, 2000
    z_true = np.column_stack([np.linspace(1, 7, n_true), np.linspace(-0.5, 0.5, n_true)])
    detected, clutter = [], []
    for _ in range(n_scans):
        z, ids = measure_landmarks(z_true, np.arange(n_true), cfg, rng)
        detected.append(np.sum(ids >= 0))
        c = z[ids == UNKNOWN_ID]
        clutter.append(c)
        assert np.all(z[:, 0] >= 0) and np.all(np.abs(z[:, 1]) <= PI)
    p_hat = np.sum(detected) / (n_true * n_scans)
    assert abs(p_hat - 0.7) < 4 * math.sqrt(0.7 * 0.3 / (n_true * n_scans))
    counts = np.array([c.shape[0] for c in clutter])
    assert counts.mean() == pytest.approx(2.5, abs=4 * math.sqrt(2.5 / n_scans))
    assert counts.var() == pytest.approx(2.5, rel=0.15)  # Poisson
    allc = np.vstack(clutter)
    assert allc[:, 0].min() >= 0.5 and allc[:, 0].max() <= 8.0
    assert np.abs(allc[:, 1]).max() <= math.radians(60)
    # clutter is not always reported last
    z, ids = measure_landmarks(z_true, np.arange(n_true), LandmarkSensorConfig(clutter_rate=30.0), rng)
    assert ids[-1] >= 0 or ids[0] == UNKNOWN_ID


def _world_with(landmarks, radius=0.2, boxes=()):
    w = World()
    w.add_ground()
    w.add_landmarks(landmarks, radius, 2.0)
    for center, size, height in boxes:
        w.add_box(center, size, 0.0, height)
    return w


def test_a_landmark_behind_a_box_is_not_seen() -> None:
    cfg = LandmarkSensorConfig(max_range=15, fov=2 * PI, sigma_range=1e-9, sigma_bearing=1e-9, height=0.6)
    rng = np.random.default_rng(6)
    with _world_with([[6.0, 0.0], [0.0, 6.0]], boxes=[((3.0, 0.0), (0.5, 1.0), 1.0)]) as w:
        z, ids = observe_landmarks(w, [0.0, 0.0, 0.0], cfg, rng)
        assert list(ids) == [1]
        np.testing.assert_allclose(z, [[6.0, PI / 2]], atol=1e-6)
        # from the side, both are seen
        z, ids = observe_landmarks(w, [3.0, -5.0, PI / 2], cfg, rng)
        assert sorted(ids) == [0, 1]
        # without occlusion checks the hidden one is reported as well
        z, ids = observe_landmarks(w, [0.0, 0.0, 0.0], LandmarkSensorConfig(max_range=15, fov=2 * PI, occlusion=False), rng)
        assert sorted(ids) == [0, 1]
    # a box lower than the sensor does not occlude
    with _world_with([[6.0, 0.0]], boxes=[((3.0, 0.0), (0.5, 1.0), 0.4)]) as w:
        _, ids = observe_landmarks(w, [0.0, 0.0, 0.0], cfg, rng)
        assert list(ids) == [0]


def test_a_landmark_behind_another_landmark_is_not_seen() -> None:
    cfg = LandmarkSensorConfig(max_range=15, fov=PI)
    with _world_with([[3.0, 0.0], [6.0, 0.0], [6.0, 1.0]], radius=0.3) as w:
        _, ids = observe_landmarks(w, [0.0, 0.0, 0.0], cfg, np.random.default_rng(7))
        assert sorted(ids) == [0, 2]


# --------------------------------------------------------------------- lidar
def test_beam_angles() -> None:
    a = beam_angles(LidarConfig(beams=360))
    assert a.shape == (360,) and a[0] == pytest.approx(-PI) and np.allclose(np.diff(a), 2 * PI / 360)
    a = beam_angles(LidarConfig(beams=181, fov=PI))
    assert a[0] == pytest.approx(-PI / 2) and a[-1] == pytest.approx(PI / 2) and a[90] == pytest.approx(0.0)


def test_lidar_hits_a_wall_at_the_analytic_distance_and_reports_cylinder_ids() -> None:
    cfg = LidarConfig(beams=360, fov=2 * PI, min_range=0.1, max_range=20.0, sigma=0.0, height=0.6)
    with World() as w:
        w.add_ground()
        w.add_wall((8.0, -10.0), (8.0, 10.0), thickness=0.2, height=1.5)  # face at x = 7.9
        w.add_landmarks([[0.0, 5.0], [-4.0, 0.0]], [0.3, 0.1], 2.0, ids=[7, 9])
        robot = w.add_husky([0.0, 0.0, 0.0])
        w.step(20)
        pose = np.array([0.0, 0.0, 0.0])
        ranges, hit, intensity = lidar_scan(w, pose, cfg, np.random.default_rng(8))
        assert intensity is None  # the default lidar reports none
        a = beam_angles(cfg)
        assert ranges.dtype == np.float32 and hit.dtype == np.int32
        ahead = np.abs(a) < math.radians(30)
        np.testing.assert_allclose(ranges[ahead], 7.9 / np.cos(a[ahead]), rtol=1e-5)
        assert np.all(hit[ahead] == HIT_STRUCTURE)
        left = np.argmin(np.abs(a - PI / 2))
        back = np.argmin(np.abs(wrap_angle(a - PI)))
        assert hit[left] == 7 and ranges[left] == pytest.approx(4.7, abs=1e-4)
        assert hit[back] == 9 and ranges[back] == pytest.approx(3.9, abs=1e-4)
        # beams to the lower right hit nothing within 20 m; the robot itself is never hit
        down = np.abs(a + 2.0) < 0.1
        assert np.all(np.isinf(ranges[down])) and np.all(hit[down] == HIT_NOTHING)
        assert robot.body not in set(hit.tolist())
        # noise: sigma 2 cm on the wall beams
        noisy, _, _ = lidar_scan(w, pose, LidarConfig(sigma=0.02, max_range=20.0), np.random.default_rng(9))
        err = noisy[ahead] - ranges[ahead]
        assert 0.01 < err.std() < 0.03


def test_lidar_min_range() -> None:
    cfg = LidarConfig(beams=4, fov=2 * PI, min_range=1.0, max_range=10.0, sigma=0.0)
    with _world_with([[0.5, 0.0], [0.0, 3.0]], radius=0.1) as w:
        ranges, hit, _ = lidar_scan(w, [0.0, 0.0, 0.0], cfg, np.random.default_rng(0))
        a = beam_angles(cfg)  # -pi, -pi/2, 0, pi/2
        assert np.isinf(ranges[2]) and hit[2] == HIT_NOTHING  # 0.4 m: closer than min_range
        assert ranges[3] == pytest.approx(2.9, abs=1e-4) and hit[3] == 1
        assert a.shape == (4,)


def test_sick_lms2xx_preset_and_validation() -> None:
    cfg = LidarConfig.sick_lms2xx()
    a = beam_angles(cfg)
    assert a.shape == (361,) and np.allclose(np.diff(a), math.radians(0.5))
    assert cfg.max_range == 80.0 and cfg.intensity and cfg.bias != 0 and cfg.resolution > 0
    assert LidarConfig.sick_lms2xx(rate=10.0).rate == 10.0
    assert not LidarConfig().intensity and LidarConfig().bias == 0.0 and LidarConfig().resolution == 0.0
    for bad in ({"beams": 0}, {"min_range": 5.0, "max_range": 4.0}, {"sigma": -0.1}, {"intensity_sigma": -1.0}):
        with pytest.raises(ValueError):
            LidarConfig(**bad)


def test_lidar_bias_resolution_and_intensity() -> None:
    """Bias and range unit shift and round the ranges; the intensity noise comes after the range noise;
    reflector poles are bright, walls dull, no return 0."""
    plain = LidarConfig(beams=720, fov=2 * PI, sigma=0.01, max_range=20.0)
    sick = replace(plain, bias=0.03, resolution=0.01, intensity=True)
    with World() as w:
        w.add_wall((8.0, -10.0), (8.0, 10.0), thickness=0.2, height=1.5)
        w.add_landmarks([[0.0, 5.0], [-4.0, 0.0]], [0.3, 0.1], 2.0, ids=[7, 9])
        pose = np.array([0.0, 0.0, 0.0])
        r0, hit0, i0 = lidar_scan(w, pose, plain, np.random.default_rng(3))
        r1, hit1, i1 = lidar_scan(w, pose, sick, np.random.default_rng(3))
        hits = w.cast_rays([0.0, 0.0, 0.6], np.column_stack([20 * np.cos(beam_angles(sick)), 20 * np.sin(beam_angles(sick)), np.full(720, 0.6)]))
        again = lidar_intensity(hits, [0.0, 0.0, 0.6], w, sick, np.random.default_rng(4))
    assert i0 is None and i1.dtype == np.float32 and i1.shape == r1.shape
    np.testing.assert_array_equal(hit0, hit1)
    ok = np.isfinite(r0)
    np.testing.assert_allclose(r1[ok], np.round((r0[ok] + 0.03) / 0.01) * 0.01, atol=1e-5)  # same noise draws
    assert np.all(i1[~ok] == 0) and np.all(i1 >= 0)
    pole, wall = hit1 >= 0, hit1 == HIT_STRUCTURE
    assert pole.sum() > 10 and wall.sum() > 100
    assert np.median(i1[pole]) > 0.6 and np.median(i1[wall]) == pytest.approx(0.2, abs=0.03)
    assert np.percentile(i1[wall], 99) < 0.5 < np.percentile(i1[pole], 50)
    # grazing beams at a pole's edge return less than those at its centre
    assert again[hits.hit_id == 7].min() < again[hits.hit_id == 7].max() - 0.3
