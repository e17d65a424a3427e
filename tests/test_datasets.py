"""Tests of the data-set loaders (sim.datasets).

Small files written by the tests check each format's parsing, steps,
increments, id mapping, dropped records, truth and error messages; tests
marked ``data`` check the real data sets in ``../shared/data`` and skip,
naming the missing folder, when they are absent.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import sim.datasets
from sim.datasets import (
    DatasetError,
    MissingDataError,
    find_data_root,
    load_dataset,
    load_freiburg,
    load_mrclam,
    load_victoria_park,
)
from sim.datasets.victoria import STEERING, STEERING_FIT_TIME, SteeringCalibration, car_poses, fit_steering
from sim.geometry import apply_motion, point_from_range_bearing, range_bearing, relative_motion, to_world, wrap_angle
from sim.log import Log, LogError, load_log, save_log

HEADER = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# test file\n# Format:\n# a b c\n"


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def assert_same_log(a: Log, b: Log) -> None:
    for name in ("t", "u", "initial_pose", "truth", "obs_index", "obs_z", "obs_id", "landmark_id", "landmark_xy", "alpha", "Q"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.source == b.source and a.meta == b.meta and a.world == b.world
    assert a.max_range == b.max_range and a.fov == b.fov
    assert set(a.obs_extra) == set(b.obs_extra)
    for name in a.obs_extra:
        np.testing.assert_array_equal(a.obs_extra[name], b.obs_extra[name])


# ====================================================================== Freiburg
FREIBURG_WORLD = "1 2 1\n2 0 4\n3 5 5\n"
FREIBURG_SENSOR = """ODOMETRY 0.1 1.0 0.0
SENSOR 1 2.0 0.5
SENSOR 2 3.0 3.5
ODOMETRY 0.2 -0.5 0.1
ODOMETRY 0.0 0.0 0.3
SENSOR 3 -0.2 0.4
SENSOR 1 1.5 -0.2
"""


def freiburg_folder(tmp_path: Path, sensor: str = FREIBURG_SENSOR, world: str = FREIBURG_WORLD) -> Path:
    folder = tmp_path / "freiburg_robot_mapping"
    write(folder / "world.dat", world)
    write(folder / "sensor_data.dat", sensor)
    return folder


def test_freiburg_small_file(tmp_path):
    log = load_freiburg(freiburg_folder(tmp_path))
    assert log.source == "freiburg" and log.n_steps == 3
    np.testing.assert_array_equal(np.diff(log.obs_index), [2, 0, 2])
    np.testing.assert_array_equal(log.obs_id, [1, 2, 3, 1])
    np.testing.assert_array_equal(log.landmark_id, [1, 2, 3])
    np.testing.assert_array_equal(log.landmark_xy, [[2, 1], [0, 4], [5, 5]])
    assert np.isnan(log.truth).all() and not log.has_truth
    np.testing.assert_array_equal(log.initial_pose, np.zeros(3))
    np.testing.assert_allclose(log.u[0], [0.1, 1.0, 0.0])
    np.testing.assert_allclose(log.t, [0, 1, 2])
    # bearings wrapped
    assert np.all((log.obs_z[:, 1] >= -np.pi) & (log.obs_z[:, 1] < np.pi))
    np.testing.assert_allclose(log.obs_z[1], [3.0, 3.5 - 2 * np.pi])
    assert "Freiburg" in log.meta["citation"]


def test_freiburg_backward_motion_is_exactly_equivalent(tmp_path):
    log = load_freiburg(freiburg_folder(tmp_path))
    assert log.u[1, 1] == pytest.approx(0.5) and log.meta["backward_motions"] == 1
    pose = np.array([0.3, -0.2, 0.7])
    # the file's motion, by hand: turn 0.2, drive 0.5 backwards, turn 0.1
    heading = pose[2] + 0.2
    expected = [pose[0] - 0.5 * np.cos(heading), pose[1] - 0.5 * np.sin(heading), wrap_angle(pose[2] + 0.3)]
    np.testing.assert_allclose(apply_motion(pose, log.u[1]), expected, atol=1e-12)
    # the log's whole path equals the file's motions applied in turn
    p = np.zeros(3)
    for r1, tr, r2 in [(0.1, 1.0, 0.0), (0.2, -0.5, 0.1), (0.0, 0.0, 0.3)]:
        h = p[2] + r1
        p = np.array([p[0] + tr * np.cos(h), p[1] + tr * np.sin(h), wrap_angle(h + r2)])
    np.testing.assert_allclose(log.dead_reckoning()[-1], p, atol=1e-12)


def test_freiburg_negative_range_is_the_same_point(tmp_path):
    log = load_freiburg(freiburg_folder(tmp_path))
    assert log.meta["negative_ranges"] == 1
    z, ids = log.observations(2)
    assert ids[0] == 3 and z[0, 0] == pytest.approx(0.2)
    pose = np.array([1.0, 2.0, 0.5])
    a, r = pose[2] + 0.4, -0.2
    np.testing.assert_allclose(point_from_range_bearing(pose, z[0]), [pose[0] + r * np.cos(a), pose[1] + r * np.sin(a)], atol=1e-12)


@pytest.mark.parametrize(
    "line, message",
    [
        ("ODOMETRY 0.1 1.0", "needs 3 numbers"),
        ("SENSOR 1 abc 0.3", "not a number"),
        ("LASER 1 2 3", "expected 'ODOMETRY' or 'SENSOR'"),
        ("SENSOR 1.5 2 0.1", "not an integer"),
    ],
)
def test_freiburg_malformed_line_names_file_and_line(tmp_path, line, message):
    text = "ODOMETRY 0.1 1.0 0.0\nSENSOR 1 2.0 0.5\n" + line + "\n"
    with pytest.raises(DatasetError, match=rf"sensor_data\.dat, line 3: .*{message}"):
        load_freiburg(freiburg_folder(tmp_path, sensor=text))


def test_freiburg_other_errors(tmp_path):
    with pytest.raises(DatasetError, match="line 1: SENSOR line before the first ODOMETRY"):
        load_freiburg(freiburg_folder(tmp_path / "a", sensor="SENSOR 1 2.0 0.5\nODOMETRY 0 1 0\n"))
    with pytest.raises(DatasetError, match=r"world\.dat, line 2: expected 3 columns"):
        load_freiburg(freiburg_folder(tmp_path / "b", world="1 2 1\n2 0\n"))
    folder = freiburg_folder(tmp_path / "c")
    (folder / "world.dat").unlink()
    with pytest.raises(MissingDataError, match=r"missing file .*world\.dat"):
        load_freiburg(folder)
    with pytest.raises(FileNotFoundError):  # also a FileNotFoundError
        load_freiburg(tmp_path / "nowhere")


# ====================================================================== MR.CLAM
V, W1, W2, T_SWITCH = 0.5, 0.2, -0.4, 105.0
LM = {6: (3.0, 1.0), 7: (-1.0, 4.0)}
START = np.array([1.0, -2.0, 0.3])


def mrclam_true_pose(t: np.ndarray) -> np.ndarray:
    """Closed-form pose of the test robot: still before 100 s, then arcs (v, W1) and (v, W2)."""
    t = np.atleast_1d(np.asarray(t, float))
    out = np.tile(START, (len(t), 1))

    def arc(p, w, d):
        x, y, th = p[:, 0], p[:, 1], p[:, 2]
        return np.column_stack([x + V / w * (np.sin(th + w * d) - np.sin(th)), y - V / w * (np.cos(th + w * d) - np.cos(th)), th + w * d])

    d1 = np.clip(t - 100.0, 0.0, T_SWITCH - 100.0)
    out = arc(out, W1, d1)
    d2 = np.clip(t - T_SWITCH, 0.0, None)
    out = arc(out, W2, d2)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def mrclam_folder(tmp_path: Path, name: str = "MRCLAM_Dataset9", robot: int = 1, **replace: str) -> Path:
    folder = tmp_path / name
    files = {}
    files["Barcodes.dat"] = HEADER + "  1 \t   5 \n  2 \t  14 \n  6 \t  63 \n  7 \t  81 \n"
    files["Landmark_Groundtruth.dat"] = HEADER + "".join(f"{s} {x} {y} 0.0001 0.0001\n" for s, (x, y) in LM.items())
    t_odo = 100.0 + 0.1 * np.arange(101)  # 100.0 .. 110.0
    w = np.where(t_odo < T_SWITCH - 1e-9, W1, W2)
    files[f"Robot{robot}_Odometry.dat"] = HEADER + "".join(f"{t:.3f} \t {V} \t {wi}\n" for t, wi in zip(t_odo, w))
    t_gt = 99.0 + 0.01 * np.arange(1201)  # 99.00 .. 111.00
    gt = mrclam_true_pose(t_gt)
    files[f"Robot{robot}_Groundtruth.dat"] = HEADER + "".join(f"{t:.3f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f}\n" for t, p in zip(t_gt, gt))
    code = {6: 63, 7: 81}
    rows = []
    for t, what in [(99.5, 6), (100.5, 6), (100.501, 7), (100.501, "robot"), (100.8, "misread"), (101.0, 7), (104.0, 6), (110.5, 6)]:
        if what == "robot":
            rows.append(f"{t:.3f} 5 2.0 0.1\n")
        elif what == "misread":
            rows.append(f"{t:.3f} 43 2.0 0.1\n")
        else:
            r, b = range_bearing(mrclam_true_pose(t)[0], LM[what])
            rows.append(f"{t:.3f} {code[what]} {r:.6f} {b:.6f}\n")
    files[f"Robot{robot}_Measurement.dat"] = HEADER + "".join(rows)
    files.update(replace)
    for fname, text in files.items():
        write(folder / fname, text)
    return folder


def test_mrclam_steps_ids_and_dropped_records(tmp_path):
    log = load_mrclam(mrclam_folder(tmp_path))
    assert log.source == "mrclam:MRCLAM_Dataset9/Robot1"
    # steps: start, the (merged) sighting times, fillers in the 3 s and 6 s gaps, the end
    np.testing.assert_allclose(log.t, 0.5 * np.arange(21), atol=1e-9)
    assert log.meta["time_origin_unix"] == pytest.approx(100.0)
    counts = np.diff(log.obs_index)
    assert counts[1] == 2 and counts[2] == 1 and counts[8] == 1 and counts.sum() == 4
    np.testing.assert_array_equal(log.obs_id, [6, 7, 7, 6])  # subjects, not barcodes
    assert log.meta["dropped"] == {"robot_sightings": 1, "misreads": 1, "outside_time_span": 2}
    np.testing.assert_array_equal(log.landmark_id, [6, 7])
    assert "Leung" in log.meta["citation"]


def test_mrclam_increments_truth_and_start(tmp_path):
    log = load_mrclam(mrclam_folder(tmp_path))
    # by hand: 0.5 s on the first arc, rot1 = rot2 = w dt / 2, trans = chord = 2 v / w sin(w dt / 2)
    dth = W1 * 0.5
    np.testing.assert_allclose(log.u[1], [dth / 2, 2 * V / W1 * np.sin(dth / 2), dth / 2], atol=1e-12)
    np.testing.assert_array_equal(log.u[0], np.zeros(3))
    truth = mrclam_true_pose(100.0 + log.t)
    np.testing.assert_allclose(log.truth[:, :2], truth[:, :2], atol=1e-5)
    np.testing.assert_allclose(wrap_angle(log.truth[:, 2] - truth[:, 2]), 0, atol=1e-5)
    np.testing.assert_allclose(log.initial_pose, START, atol=1e-6)
    # the commands are exact, so dead reckoning follows the truth
    dr = log.dead_reckoning()
    np.testing.assert_allclose(dr[:, :2], truth[:, :2], atol=1e-5)
    # sightings agree with the truth at their steps (the merged one is 1 ms off)
    xy = np.array([LM[int(i)] for i in log.obs_id])
    z_hat = range_bearing(log.truth[log.obs_step()], xy)
    np.testing.assert_allclose(log.obs_z, z_hat, atol=2e-3)
    assert "fallback" in log.meta["noise"]["Q_method"]  # too few sightings to estimate Q


def test_mrclam_fixed_rate_steps(tmp_path):
    log = load_mrclam(mrclam_folder(tmp_path), step_dt=0.3)
    np.testing.assert_allclose(np.diff(log.t), 0.3, atol=1e-9)
    assert log.t[-1] <= 10.0 + 1e-9
    # each sighting at its nearest step: 100.5 -> 0.6, 100.501 -> 0.6, 101.0 -> 0.9, 104.0 -> 3.9
    np.testing.assert_allclose(log.t[log.obs_step()], [0.6, 0.6, 0.9, 3.9], atol=1e-9)


def test_mrclam_command_delay_shifts_the_start(tmp_path):
    log = load_mrclam(mrclam_folder(tmp_path), command_delay=0.2)
    assert log.meta["time_origin_unix"] == pytest.approx(100.2)
    assert log.meta["dropped"]["outside_time_span"] == 2



def test_mrclam_calibration_options(tmp_path):
    plain = load_mrclam(mrclam_folder(tmp_path))
    # odometry scale: each increment's translation and rotations shrink by the factors
    scaled = load_mrclam(mrclam_folder(tmp_path / "a"), odometry_scale=(0.9, 0.8))
    dth = 0.8 * W1 * 0.5
    np.testing.assert_allclose(scaled.u[1], [dth / 2, 2 * 0.9 * V / (0.8 * W1) * np.sin(dth / 2), dth / 2], atol=1e-12)
    assert scaled.meta["odometry_scale"] == [0.9, 0.8]
    # depth to range: r = depth / cos(bearing), then divided by the scale
    depth = load_mrclam(mrclam_folder(tmp_path / "b"), range_is_depth=True, range_scale=1.05)
    np.testing.assert_allclose(depth.obs_z[:, 0], plain.obs_z[:, 0] / np.cos(plain.obs_z[:, 1]) / 1.05, rtol=1e-12)
    np.testing.assert_array_equal(depth.obs_z[:, 1], plain.obs_z[:, 1])
    for bad in ({"range_scale": 0.0}, {"range_scale": float("nan")}, {"odometry_scale": (1.0, -1.0)}):
        with pytest.raises(ValueError, match="range_scale|odometry_scale"):
            load_mrclam(mrclam_folder(tmp_path / "c"), **bad)
    behind = HEADER + "100.5 63 2.0 1.8\n"
    with pytest.raises(DatasetError, match=r"Measurement.dat, line 5: bearing beyond"):
        load_mrclam(mrclam_folder(tmp_path / "d", **{"Robot1_Measurement.dat": behind}), range_is_depth=True)

def test_mrclam_calibration_is_fitted_on_the_robots_given(tmp_path):
    from sim.datasets.mrclam import MrclamCalibration, calibrate_mrclam

    # commands that overstate the motion (v by 1/0.9, omega by 1/0.8) and are stamped 0.2 s before they act
    t_odo = 100.0 + 0.1 * np.arange(101)
    w = np.where(t_odo < T_SWITCH - 1e-9, W1, W2)
    odo = HEADER + "".join(f"{t - 0.2:.3f} \t {V / 0.9} \t {wi / 0.8}\n" for t, wi in zip(t_odo, w))
    folder = mrclam_folder(tmp_path, robot=2, **{"Robot2_Odometry.dat": odo})
    mrclam_folder(tmp_path / "other", robot=3)  # another robot elsewhere: not read
    cal = calibrate_mrclam(folder, [2])
    assert isinstance(cal, MrclamCalibration) and cal.fitted_on == "MRCLAM_Dataset9 robot 2"
    assert cal.command_delay == pytest.approx(0.2)
    np.testing.assert_allclose(cal.odometry_scale, (0.9, 0.8), rtol=0.02)
    assert cal.range_is_depth is False and cal.range_scale == pytest.approx(1.0, abs=1e-3)  # the ranges are exact
    log = load_mrclam(folder, 2, **cal.loader_options())
    np.testing.assert_allclose(log.dead_reckoning()[:, :2], log.truth[:, :2], atol=0.05)  # the calibration undoes the distortion
    assert log.meta["noise"]["alpha_source"] == "given" and log.meta["noise"]["Q_source"] == "given"
    with pytest.raises(ValueError, match="robots"):
        calibrate_mrclam(folder, [])
    with pytest.raises(ValueError, match="robots"):
        calibrate_mrclam(folder, [2, 2])
    with pytest.raises(DatasetError, match="Robot1_Odometry.dat"):
        calibrate_mrclam(folder, [1])


def test_mrclam_estimates_noise_from_residuals(tmp_path):
    # 40 sightings with known noise: the estimated Q must be near it
    rng = np.random.default_rng(3)
    rows = []
    for t in np.linspace(100.2, 109.8, 40):
        r, b = range_bearing(mrclam_true_pose(t)[0], LM[6])
        rows.append(f"{t:.3f} 63 {r + rng.normal(0, 0.05):.6f} {b + rng.normal(0, 0.01):.6f}\n")
    log = load_mrclam(mrclam_folder(tmp_path, **{"Robot1_Measurement.dat": HEADER + "".join(rows)}))
    s_r, s_b = np.sqrt(np.diag(log.Q))
    assert 0.025 < s_r < 0.1 and 0.005 < s_b < 0.02
    assert log.Q[0, 1] == 0.0 and log.meta["noise"]["n_residuals"] == 40
    assert np.all(log.alpha >= 0) and log.meta["noise"]["alpha_source"] == "estimated"
    fixed = load_mrclam(mrclam_folder(tmp_path / "b"), alpha=[1, 2, 3, 4], Q=np.diag([0.04, 0.01]))
    np.testing.assert_array_equal(fixed.alpha, [1, 2, 3, 4])
    assert fixed.meta["noise"]["Q_source"] == "given"


def test_mrclam_other_robot_numbers(tmp_path):
    log = load_mrclam(mrclam_folder(tmp_path, robot=4), robot=4)
    assert log.source == "mrclam:MRCLAM_Dataset9/Robot4"
    with pytest.raises(MissingDataError, match=r"Robot2_Odometry\.dat"):
        load_mrclam(mrclam_folder(tmp_path / "b"), robot=2)
    with pytest.raises(ValueError, match="robot must be one of"):
        load_mrclam(mrclam_folder(tmp_path / "c"), robot=6)


def test_mrclam_errors_name_file_and_line(tmp_path):
    odo = HEADER + "100.0 0.5 0.2\n100.1 0.5 0.2\n100.05 0.5 0.2\n100.2 0.5 0.2\n"
    with pytest.raises(DatasetError, match=r"Robot1_Odometry\.dat, line 7: time .* earlier"):
        load_mrclam(mrclam_folder(tmp_path / "a", **{"Robot1_Odometry.dat": odo}))
    meas = HEADER + "100.5 63 2.0 0.1\n100.6 63 2.0\n"
    with pytest.raises(DatasetError, match=r"Robot1_Measurement\.dat, line 6: expected 4 columns, found 3"):
        load_mrclam(mrclam_folder(tmp_path / "b", **{"Robot1_Measurement.dat": meas}))
    gt = HEADER + "99.0 1.0 -2.0 0.3\n99.5 1.0 x -2.0\n"
    with pytest.raises(DatasetError, match=r"Robot1_Groundtruth\.dat, line 6: 'x' is not a number"):
        load_mrclam(mrclam_folder(tmp_path / "c", **{"Robot1_Groundtruth.dat": gt}))
    gt = HEADER + "200.0 1.0 -2.0 0.3\n201.0 1.0 -2.0 0.3\n"
    with pytest.raises(DatasetError, match="do not overlap in time"):
        load_mrclam(mrclam_folder(tmp_path / "d", **{"Robot1_Groundtruth.dat": gt}))
    folder = mrclam_folder(tmp_path / "e")
    (folder / "Barcodes.dat").unlink()
    with pytest.raises(MissingDataError, match=r"Barcodes\.dat"):
        load_mrclam(folder)


# ====================================================================== Victoria Park
CAR_L, CAR_H, LASER = 2.83, 0.76, np.array([3.78, 0.5])
SPEED, STEER, T_TURN = 2.0, 0.1, 3.0
GPS_ANGLE, GPS_SHIFT = 0.3, np.array([10.0, -5.0])


def victoria_laser_pose(t: np.ndarray) -> np.ndarray:
    """Closed form: rear axle straight at 2 m/s until 3 s, then an arc with steering 0.1; laser pose."""
    t = np.atleast_1d(np.asarray(t, float))
    v_c = SPEED / (1 - np.tan(STEER) * CAR_H / CAR_L)
    w = v_c * np.tan(STEER) / CAR_L
    d1 = np.clip(t - 1.0, 0, T_TURN - 1.0)
    d2 = np.clip(t - T_TURN, 0, None)
    x = SPEED * d1 + v_c / w * np.sin(w * d2)
    y = v_c / w * (1 - np.cos(w * d2))
    rear = np.column_stack([x, y, w * d2])
    return np.column_stack([to_world(rear, LASER), rear[:, 2]])


def to_gps_frame(xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(GPS_ANGLE), np.sin(GPS_ANGLE)
    return xy @ np.array([[c, -s], [s, c]]).T + GPS_SHIFT


SCANS = [0.9, 1.2, 1.4, 1.6, 2.8, 3.0, 3.2, 4.0, 4.2]


def victoria_folder(tmp_path: Path, **replace: str) -> Path:
    folder = tmp_path / "victoria_park"
    t_in = 1.0 + 0.025 * np.arange(161)  # 1.0 .. 5.0
    steer = np.where(t_in < T_TURN - 1e-9, 0.0, STEER)
    files = {"inputs.dat": "".join(f"{t:10.3f} {SPEED:10.3f} {s:10.4f}\n" for t, s in zip(t_in, steer))}
    rows = []
    for k, t in enumerate(SCANS):
        rows.append(f"{t:10.3f} {10.0 + k:10.5f} {np.pi / 2:10.5f} {0.3:10.5f}\n")
        if k % 2:
            rows.append(f"{t:10.3f} {20.0:10.5f} {0.2:10.5f} {0.5 + 0.01 * k:10.5f}\n")
    files["measurements.dat"] = "".join(rows)
    t_gps = np.concatenate([1.0 + 0.2 * np.arange(6), 3.0 + 0.2 * np.arange(11)])  # gap 2.0 .. 3.0
    g = to_gps_frame(victoria_laser_pose(t_gps)[:, :2])
    files["gps.dat"] = "".join(f"{t:10.3f} {x:10.3f} {y:10.3f}\n" for t, (x, y) in zip(t_gps, g))
    files.update(replace)
    for name, text in files.items():
        write(folder / name, text)
    return folder


def test_victoria_steps_observations_and_increments(tmp_path):
    log = load_victoria_park(victoria_folder(tmp_path), align_to_gps=False, steering=SteeringCalibration())
    assert log.source == "victoria_park"
    np.testing.assert_allclose(log.t, [1.0, 1.2, 1.4, 1.6, 2.0, 2.4, 2.8, 3.0, 3.2, 3.6, 4.0, 4.2, 4.6, 5.0], atol=1e-9)
    assert log.meta["dropped"]["outside_time_span"] == 1  # the scan at 0.9 s precedes the inputs
    counts = np.diff(log.obs_index)
    np.testing.assert_array_equal(counts, [0, 2, 1, 2, 0, 0, 1, 2, 1, 0, 2, 1, 0, 0])
    assert np.all(log.obs_id == -1) and log.landmark_id.size == 0
    # bearing pi/2 is straight ahead; 0.2 is to the right
    z, _ = log.observations(1)
    np.testing.assert_allclose(z, [[11.0, 0.0], [20.0, 0.2 - np.pi / 2]], atol=1e-5)
    np.testing.assert_allclose(log.obs_extra["diameter"][[0, 1]], [0.3, 0.51], atol=1e-9)
    # increments of the laser pose, by hand
    expected = victoria_laser_pose(log.t)
    np.testing.assert_allclose(log.u[1], [0.0, SPEED * 0.2, 0.0], atol=1e-9)
    np.testing.assert_allclose(log.u[1:], relative_motion(expected[:-1], expected[1:]), atol=1e-9)
    np.testing.assert_array_equal(log.initial_pose, np.zeros(3))
    assert log.fov == pytest.approx(np.pi) and log.max_range == 40.0 and log.meta["dropped"]["beyond_max_range"] == 0


def test_victoria_gps_truth_and_alignment(tmp_path):
    log = load_victoria_park(victoria_folder(tmp_path), steering=SteeringCalibration())
    laser = victoria_laser_pose(log.t)
    has = np.isfinite(log.truth[:, 0])
    # steps between two fixes at most 0.5 s apart have truth; 2.4 and 2.8 lie in the GPS gap
    np.testing.assert_array_equal(has, ~np.isin(np.round(log.t, 3), [2.4, 2.8]))
    assert np.isnan(log.truth[:, 2]).all()
    np.testing.assert_allclose(log.truth[has, :2], to_gps_frame(laser[has, :2]), atol=2e-3)
    # the start pose is the laser's start in the GPS frame, so dead reckoning lands on the GPS
    np.testing.assert_allclose(log.initial_pose[:2], to_gps_frame(laser[:1, :2])[0], atol=5e-3)
    assert log.initial_pose[2] == pytest.approx(GPS_ANGLE, abs=1e-3)
    np.testing.assert_allclose(log.dead_reckoning()[has, :2], log.truth[has, :2], atol=5e-3)


def test_victoria_steering_calibration_applies_to_the_readings(tmp_path):
    folder = victoria_folder(tmp_path)
    cal = SteeringCalibration(gain=1.1, offset=0.01)
    log = load_victoria_park(folder, align_to_gps=False, steering=cal)
    inp = np.loadtxt(folder / "inputs.dat")
    expected = car_poses(inp[:, 0], inp[:, 1], 1.1 * inp[:, 2] + 0.01, log.t)
    np.testing.assert_allclose(log.u[1:], relative_motion(expected[:-1], expected[1:]), atol=1e-9)
    assert log.meta["steering"] == {"gain": 1.1, "offset": 0.01}
    assert load_victoria_park(folder).meta["steering"] == {"gain": STEERING.gain, "offset": STEERING.offset}
    with pytest.raises(ValueError, match="gain"):
        SteeringCalibration(gain=0.0)


def test_fit_steering_recovers_a_known_calibration():
    """GPS positions of the laser, from readings with a known gain and offset and 5 cm of noise, over 10 minutes."""
    rng = np.random.default_rng(3)
    t_in = np.arange(0.0, 600.0, 0.025)
    speed = np.full(len(t_in), 4.0)
    steer = np.repeat(rng.uniform(-0.15, 0.15, len(t_in) // 200 + 1), 200)[: len(t_in)]  # a new angle every 5 s
    true = SteeringCalibration(gain=1.06, offset=0.006)
    t_gps = np.arange(0.0, 599.0, 0.2)
    xy = car_poses(t_in, speed, steer, t_gps, calibration=true)[:, :2] + 0.05 * rng.standard_normal((len(t_gps), 2))
    fit = fit_steering(t_in, speed, steer, np.column_stack([t_gps, xy]), (0.0, 600.0))
    assert fit.gain == pytest.approx(1.06, abs=0.015) and fit.offset == pytest.approx(0.006, abs=7e-4)
    with pytest.raises(DatasetError, match="too few GPS"):
        fit_steering(t_in, speed, steer, np.column_stack([t_gps, xy])[:20], (0.0, 600.0))


def test_victoria_errors_name_file_and_line(tmp_path):
    bad = "  1.0 10.0 1.5 0.3\n  1.2 10.0 1.5\n"
    with pytest.raises(DatasetError, match=r"measurements\.dat, line 2: expected 4 columns, found 3"):
        load_victoria_park(victoria_folder(tmp_path / "a", **{"measurements.dat": bad}))
    bad = "1.000 2.0 0.0\n1.025 abc 0.0\n"
    with pytest.raises(DatasetError, match=r"inputs\.dat, line 2: 'abc' is not a number"):
        load_victoria_park(victoria_folder(tmp_path / "b", **{"inputs.dat": bad}))
    bad = "1.0 0 0\n1.2 0 0\n1.1 0 0\n"
    with pytest.raises(DatasetError, match=r"gps\.dat, line 3: time .* earlier"):
        load_victoria_park(victoria_folder(tmp_path / "c", **{"gps.dat": bad}))
    with pytest.raises(DatasetError, match="too few GPS fixes"):
        load_victoria_park(victoria_folder(tmp_path / "d", **{"gps.dat": ""}))
    folder = victoria_folder(tmp_path / "e")
    (folder / "inputs.dat").unlink()
    with pytest.raises(MissingDataError, match=r"inputs\.dat"):
        load_victoria_park(folder)


# ====================================================================== finding and dispatching
def test_find_data_root_order(tmp_path, monkeypatch):
    monkeypatch.delenv("FASTSLAM_DATA", raising=False)
    assert find_data_root(tmp_path) == tmp_path
    with pytest.raises(FileNotFoundError, match="given explicitly"):
        find_data_root(tmp_path / "missing")
    monkeypatch.setenv("FASTSLAM_DATA", str(tmp_path))
    assert find_data_root() == tmp_path
    monkeypatch.setenv("FASTSLAM_DATA", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="FASTSLAM_DATA"):
        find_data_root()
    monkeypatch.delenv("FASTSLAM_DATA")
    # ../shared/data relative to the current directory
    (tmp_path / "shared" / "data").mkdir(parents=True)
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    assert find_data_root() == (tmp_path / "shared" / "data").resolve()


def test_find_data_root_error_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.delenv("FASTSLAM_DATA", raising=False)
    (tmp_path / "a" / "b").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "a" / "b")
    monkeypatch.setattr(sim.datasets, "__file__", str(tmp_path / "repo" / "sim" / "datasets" / "__init__.py"))
    with pytest.raises(FileNotFoundError) as err:
        find_data_root()
    msg = str(err.value)
    assert str(tmp_path / "a" / "shared" / "data") in msg and str(tmp_path / "shared" / "data") in msg
    assert "FASTSLAM_DATA" in msg and "asrl.utias.utoronto.ca" in msg and "freiburg" in msg.lower()


def test_load_dataset_dispatch(tmp_path):
    freiburg_folder(tmp_path)
    mrclam_folder(tmp_path / "mrclam", name="MRCLAM_Dataset9", robot=2)
    assert load_dataset("freiburg", root=tmp_path).n_steps == 3
    log = load_dataset("mrclam", root=tmp_path, dataset=9, robot=2, step_dt=0.5)
    assert log.source == "mrclam:MRCLAM_Dataset9/Robot2" and log.meta["step_dt"] == 0.5
    with pytest.raises(FileNotFoundError, match="victoria_park"):
        load_dataset("victoria_park", root=tmp_path)
    with pytest.raises(MissingDataError, match="intel_lab"):
        load_dataset("intel_lab", root=tmp_path)
    (tmp_path / "intel_lab").mkdir()
    (tmp_path / "intel_lab" / "intel-corrected.log.gz").write_text(
        "FLASER 3 1 2 81.83 0 0 0 0 0 0 0.5 host 0.5\nODOM 0 0 0 0 0 0 0 host 0\nODOM 0.5 0 0 0 0 0 1.5 host 1.5\n"
        "FLASER 3 1 2 3 0.4 0 0 0.4 0 0 1.5 host 1.5\n")  # a plain file under the gzip name: told apart by its bytes
    log = load_dataset("intel_lab", root=tmp_path)
    assert log.source == "intel_lab" and log.n_steps == 2 and log.scans.hit_id is None and np.isinf(log.scans.ranges[0, 2])
    np.testing.assert_allclose(log.u[1], [0.0, 0.5, 0.0], atol=1e-12)  # the ODOM stream, not the corrected poses
    with pytest.raises(ValueError, match="unknown data set"):
        load_dataset("kitti", root=tmp_path)


# ====================================================================== per-observation extras in the log
def test_log_obs_extra_validates_slices_and_round_trips(tmp_path):
    log = load_victoria_park(victoria_folder(tmp_path), align_to_gps=False)
    path = save_log(log, tmp_path / "vp.npz")
    assert_same_log(log, load_log(path))
    head = log.head(3)
    np.testing.assert_array_equal(head.obs_extra["diameter"], log.obs_extra["diameter"][: head.n_observations])
    with pytest.raises(LogError, match=r"obs_extra\.diameter"):
        replace(log, obs_extra={"diameter": np.zeros(log.n_observations + 1)})


# ====================================================================== the real data sets
def real_folder(*parts: str) -> Path:
    try:
        root = find_data_root()
    except FileNotFoundError as e:
        pytest.skip(f"public data sets not available: {e}")
    folder = root.joinpath(*parts)
    if not folder.is_dir():
        pytest.skip(f"data set folder {folder} is missing")
    return folder


@pytest.mark.data
def test_real_freiburg():
    log = load_freiburg(real_folder("freiburg_robot_mapping"))
    assert log.n_steps == 331 and len(log.landmark_id) == 9
    assert np.isin(log.obs_id, log.landmark_id).all() and not log.has_truth
    assert 1000 < log.n_observations < 1500
    assert np.all(np.abs(log.obs_z[:, 1]) <= np.pi)


@pytest.mark.data
def test_real_mrclam_drift_and_residuals():
    log = load_mrclam(real_folder("mrclam", "MRCLAM_Dataset6"), 1)
    assert log.source == "mrclam:MRCLAM_Dataset6/Robot1"
    assert 700 < log.t[-1] < 800 and np.isfinite(log.truth).all()
    np.testing.assert_allclose(log.initial_pose, log.truth[0])
    drift = np.hypot(*(log.dead_reckoning()[-1, :2] - log.truth[-1, :2]))
    assert 5.0 < drift < 12.0  # "about 8 m after about 800 s"
    assert log.meta["dropped"]["robot_sightings"] > 100 and log.meta["dropped"]["misreads"] >= 1
    assert set(np.unique(log.obs_id)) <= set(range(6, 21))
    xy = dict(zip(log.landmark_id.tolist(), log.landmark_xy))
    z_hat = range_bearing(log.truth[log.obs_step()], np.array([xy[int(i)] for i in log.obs_id]))
    e_r = log.obs_z[:, 0] - z_hat[:, 0]
    e_b = wrap_angle(log.obs_z[:, 1] - z_hat[:, 1])
    assert np.median(np.abs(e_r)) < 0.2 and np.median(np.abs(e_b)) < 0.05
    assert np.mean(np.abs(e_r) < 0.3) > 0.8
    s_r, s_b = np.sqrt(np.diag(log.Q))
    assert 0.02 < s_r < 0.3 and 0.002 < s_b < 0.05
    assert np.diff(log.t).max() <= 0.5 + 1e-6


@pytest.mark.data
def test_real_mrclam_calibration_held_apart():
    from sim.datasets.mrclam import calibrate_mrclam

    folder = real_folder("mrclam", "MRCLAM_Dataset6")
    cal = calibrate_mrclam(folder, [2])
    assert cal.fitted_on == "MRCLAM_Dataset6 robot 2"
    # the commands act late and overstate the motion; the ranges read best as camera depths, a few % long
    assert 0.1 <= cal.command_delay <= 0.3
    assert all(0.85 < k < 1.0 for k in cal.odometry_scale)
    assert cal.range_is_depth and 1.0 < cal.range_scale < 1.1
    # robot 1 loaded with robot 2's calibration: its own truth is not used, and dead reckoning improves
    held = load_mrclam(folder, 1, **cal.loader_options())
    plain = load_mrclam(folder, 1)
    assert held.meta["noise"]["alpha_source"] == "given" and held.meta["noise"]["Q_source"] == "given"
    np.testing.assert_allclose(held.Q, cal.Q)

    def drift(log):
        return np.sqrt(np.nanmean(np.sum((log.dead_reckoning()[:, :2] - log.truth[:, :2]) ** 2, axis=1)))

    assert drift(held) < drift(plain)


@pytest.mark.data
def test_real_victoria_park():
    log = load_victoria_park(real_folder("victoria_park"))
    assert 6000 < log.n_steps < 8000 and 40000 < log.n_observations < 70000
    assert np.all(log.obs_id == -1) and log.obs_extra["diameter"].shape == (log.n_observations,)
    frac = np.isfinite(log.truth[:, 0]).mean()
    assert 0.2 < frac < 0.9 and np.isnan(log.truth[:, 2]).all()
    assert np.all(np.abs(log.obs_z[:, 1]) <= np.pi / 2 + 1e-9)
    # dead reckoning follows the GPS at first, then drifts
    dr = log.dead_reckoning()
    has = np.isfinite(log.truth[:, 0])
    err = np.hypot(*(dr[:, :2] - log.truth[:, :2]).T)
    assert np.nanmax(err[has & (log.t < 40)]) < 5.0
    assert np.nanmax(err[has]) > 20.0
    assert log.max_range == 40.0 and 0 < log.meta["dropped"]["beyond_max_range"] < 0.2 * log.n_observations


@pytest.mark.data
def test_real_victoria_park_fastslam_prefix_follows_gps():
    """FastSLAM with unknown association on the first 1500 steps (about 320 s of driving) stays near the GPS.

    The calibrated steering drifts far less than the readings as they are, and
    the filter stays within a few metres of the GPS where dead reckoning does not.
    """
    from solutions.association import chi2_gate
    from solutions.evaluate import score_run
    from solutions.fastslam import FastSLAMConfig, run_fastslam

    log = load_victoria_park(real_folder("victoria_park")).head(1500)
    raw = load_victoria_park(real_folder("victoria_park"), steering=SteeringCalibration()).head(1500)
    result = run_fastslam(log, FastSLAMConfig(n_particles=50, gate=chi2_gate(0.999), association="ml"), rng=0)
    score = score_run(log, result)
    assert score_run(raw, result).dr_rmse > 4.0 * score.dr_rmse
    assert score.path_rmse < min(3.0, score.dr_rmse)


@pytest.mark.data
def test_real_victoria_park_steering_fit_is_held_apart():
    """``STEERING`` is the fit on the first ``STEERING_FIT_TIME`` s; the fit on the rest of the run is close to it."""
    folder = real_folder("victoria_park")
    inp, gps = np.loadtxt(folder / "inputs.dat"), np.loadtxt(folder / "gps.dat")
    first = fit_steering(inp[:, 0], inp[:, 1], inp[:, 2], gps, (0.0, STEERING_FIT_TIME))
    assert first.gain == pytest.approx(STEERING.gain, abs=5e-4) and first.offset == pytest.approx(STEERING.offset, abs=5e-5)
    rest = fit_steering(inp[:, 0], inp[:, 1], inp[:, 2], gps, (STEERING_FIT_TIME, np.inf))
    assert rest.gain == pytest.approx(first.gain, abs=0.05) and rest.offset == pytest.approx(first.offset, abs=1e-3)
    assert rest.gain > 1.02 and rest.offset > 0.003  # the readings as they are (gain 1, offset 0) are off


@pytest.mark.data
@pytest.mark.parametrize("name, kwargs", [("freiburg", {}), ("mrclam", {"dataset": 6, "robot": 2}), ("victoria_park", {})])
def test_real_logs_round_trip(tmp_path, name, kwargs):
    folder = {"freiburg": ("freiburg_robot_mapping",), "mrclam": ("mrclam", "MRCLAM_Dataset6"), "victoria_park": ("victoria_park",)}[name]
    real_folder(*folder)
    log = load_dataset(name, **kwargs)
    assert_same_log(log, load_log(save_log(log, tmp_path / f"{name}.npz")))
