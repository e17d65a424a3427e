"""The CARMEN log reader (sim.datasets.carmen): small files written here, and the Intel lab log when present."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from sim.datasets import DatasetError, MissingDataError, find_data_root, load_dataset
from sim.datasets.carmen import load_carmen, load_intel_lab, read_carmen
from sim.geometry import relative_motion
from sim.log import load_log, save_log


def flaser(ranges, pose, odom, t) -> str:
    nums = " ".join(f"{r:g}" for r in ranges)
    return f"FLASER {len(ranges)} {nums} {pose[0]:g} {pose[1]:g} {pose[2]:g} {odom[0]:g} {odom[1]:g} {odom[2]:g} {t:g} host {t:g}\n"


def odom_line(pose, t) -> str:
    return f"ODOM {pose[0]:g} {pose[1]:g} {pose[2]:g} 0 0 0 {t:g} host {t:g}\n"


def robotlaser(ranges, remission, laser_pose, robot_pose, t) -> str:
    r = " ".join(f"{x:g}" for x in ranges)
    e = " ".join(f"{x:g}" for x in remission)
    lp, rp = " ".join(f"{x:g}" for x in laser_pose), " ".join(f"{x:g}" for x in robot_pose)
    return (f"ROBOTLASER1 0 -1.5 3.0 0.75 30.0 0.01 0 {len(ranges)} {r} {len(remission)} {e} {lp} {rp} "
            f"0 0 0.5 0.3 0 {t:g} host {t:g}\n")


CORRECTED = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.1), (2.0, 0.5, 0.3), (2.5, 1.5, 1.2)]


def gmapping_log(path: Path, *, compress: bool = False) -> Path:
    """A GMapping-style corrected log: scans at the corrected poses, ODOM re-anchored at each of them."""
    rng = np.random.default_rng(1)
    text = "# a test log\nPARAM robot_frontlaser_offset 0.0 nohost 0\n"
    anchor = (0.0, 0.0, 0.0)
    for k, pose in enumerate(CORRECTED):
        if k:
            # the odometry drifts: it ends short of the corrected pose
            mid = [a + 0.5 * (b - a) for a, b in zip(anchor, pose)]
            end = [a + 0.9 * (b - a) for a, b in zip(anchor, pose)]
            text += odom_line(anchor, 0) + odom_line(mid, 10 * k - 5) + odom_line(end, 10 * k)
        ranges = np.round(rng.uniform(0.5, 5.0, 6), 2)
        ranges[2] = 81.83  # no return
        text += flaser(ranges, pose, pose, 10.0 * k + (-13.0 if k == 3 else 0.0)) + "NEFF 15\n"
        anchor = pose
    if compress:
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize("compress", [False, True])
def test_a_gmapping_log_loads_with_its_corrected_poses_and_odometry(tmp_path, compress):
    path = gmapping_log(tmp_path / ("run.log.gz" if compress else "run.log"), compress=compress)
    log = load_carmen(path, odometry="gmapping", truth="laser_pose", max_range=80.0)
    assert log.n_steps == 4 and log.n_observations == 0 and log.scans.ranges.shape == (4, 6)
    assert log.scans.hit_id is None and log.scans.intensity is None
    np.testing.assert_array_equal(log.truth, np.array(CORRECTED))
    np.testing.assert_array_equal(log.initial_pose, CORRECTED[0])
    assert np.all(np.diff(log.t) >= 0) and log.meta["times_backwards"] == 1  # 17 s after 20 s
    assert np.isinf(log.scans.ranges[:, 2]).all() and np.isfinite(log.scans.ranges[:, [0, 1, 3, 4, 5]]).all()
    np.testing.assert_allclose(log.scans.angles, -np.pi / 2 + np.arange(6) * np.pi / 6)
    for k in range(1, 4):  # the increment is the drifting odometry's, from the previous corrected pose
        end = [a + 0.9 * (b - a) for a, b in zip(CORRECTED[k - 1], CORRECTED[k])]
        np.testing.assert_allclose(log.u[k], relative_motion(np.array(CORRECTED[k - 1]), np.array(end)), atol=1e-9)
    assert log.meta["skipped"] == {"#": 1, "NEFF": 4}
    assert load_carmen(path, max_range=80.0).truth.shape == (4, 3) and not load_carmen(path, max_range=80.0).has_truth
    back = load_log(save_log(log, tmp_path / "run.npz"))
    assert back.scans.hit_id is None and np.array_equal(back.scans.ranges, log.scans.ranges)


def test_robotlaser1_keeps_its_geometry_and_remissions(tmp_path):
    path = tmp_path / "robot.log"
    path.write_text(
        robotlaser([1, 2, 40, 3, 0.05], [10, 20, 0, 30, 5], (0.2, 0, 0), (0, 0, 0), 1.0)
        + robotlaser([1.5, 2, 2, 3, 4], [11, 21, 1, 31, 6], (1.2, 0, 0), (1, 0, 0), 2.0)
        + odom_line((0, 0, 0), 1.5)
    )
    rec = read_carmen(path, laser="ROBOTLASER1")
    np.testing.assert_allclose(rec.laser.angles, -1.5 + 0.75 * np.arange(5))
    assert rec.laser.max_range == 30.0 and rec.laser.fov == 3.0 and rec.odometry.after_scan.tolist() == [1]
    log = load_carmen(path, laser="ROBOTLASER1", min_range=0.1, laser_offset=(0.2, 0.0))
    s = log.scans
    assert np.isinf(s.ranges[0, [2, 4]]).all()  # beyond 30 m and below 0.1 m
    assert s.intensity.dtype == np.float32 and s.intensity[0].tolist() == [10, 20, 0, 30, 0]
    np.testing.assert_allclose(log.u[1], [0.0, 1.0, 0.0], atol=1e-12)
    with pytest.raises(DatasetError, match="holds no FLASER line"):
        read_carmen(path)


@pytest.mark.parametrize(
    "line, message",
    [
        ("FLASER 3 1 2 0 0 0 0 0 0 1 host 1\n", r"line 2: a FLASER line with 3 readings has 14 fields, found 13"),
        ("FLASER 3 1 2 x 0 0 0 0 0 0 1 host 1\n", r"line 2: 'x' is not a number"),
        ("FLASER 4 1 2 3 4 0 0 0 0 0 0 1 host 1\n", r"line 2: 4 readings, but the first FLASER line has 3"),
        ("FLASER 3 1 -2 3 0 0 0 0 0 0 1 host 1\n", r"line 2: negative range"),
        ("FLASER three 1 2 3 0 0 0 0 0 0 1 host 1\n", r"line 2: expected the number of readings"),
        ("ODOM 0 0 0 0 0 1 host 1\n", r"line 2: an ODOM line has 9 fields after the keyword, found 8"),
        ("ODOM 0 0 nan 0 0 0 1 host 1\n", r"line 2: not a finite number"),
    ],
)
def test_a_corrupt_line_is_named_with_file_and_line(tmp_path, line, message):
    path = tmp_path / "bad.log"
    path.write_text("FLASER 3 1 2 3 0 0 0 0 0 0 0.5 host 0.5\n" + line)
    with pytest.raises(DatasetError, match=rf"CARMEN: .*bad\.log, {message}"):
        read_carmen(path)


def test_missing_truncated_and_empty_files(tmp_path):
    with pytest.raises(MissingDataError, match="no log file"):
        read_carmen(tmp_path / "none.log")
    data = gzip.compress(("FLASER 3 1 2 3 0 0 0 0 0 0 0.5 host 0.5\n" * 2000).encode())
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"cut\.log\.gz: the compressed file is truncated or corrupt after line \d+"):
        read_carmen(cut)
    empty = tmp_path / "empty.log"
    empty.write_text("# nothing\nNEFF 3\n")
    with pytest.raises(DatasetError, match=r"holds no FLASER line \(it has #, NEFF\)"):
        read_carmen(empty)
    with pytest.raises(ValueError, match="pass max_range"):
        load_carmen(gmapping_log(tmp_path / "g.log"))
    with pytest.raises(ValueError, match="odometry must be"):
        load_carmen(tmp_path / "g.log", odometry="wheels", max_range=80.0)
    lonely = tmp_path / "lonely.log"
    lonely.write_text("FLASER 3 1 2 3 0 0 0 0 0 0 0.5 host 0.5\nFLASER 3 1 2 3 0 0 0 0 0 0 1.5 host 1.5\n")
    with pytest.raises(DatasetError, match="no ODOM line between the scans of lines 1 and 2"):
        load_carmen(lonely, odometry="gmapping", max_range=80.0)


def _intel_folder() -> Path:
    try:
        folder = find_data_root() / "intel_lab"
    except FileNotFoundError as e:
        pytest.skip(f"public data sets not available: {e}")
    if not (folder / "intel-corrected.log.gz").is_file():
        pytest.skip(f"the Intel lab log is missing from {folder}")
    return folder


@pytest.mark.data
def test_real_intel_lab_corrected_log():
    log = load_intel_lab(_intel_folder())
    s = log.scans
    assert log.n_steps == 910 and s.ranges.shape == (910, 180) and s.hit_id is None
    finite = s.ranges[np.isfinite(s.ranges)]
    assert 0.2 < finite.min() and finite.max() < 80.0
    assert 0.01 < np.isinf(s.ranges).mean() < 0.05  # the no-echo code 81.83 m, 4,172 of 163,800 readings
    assert np.all(np.diff(log.t) >= 0) and log.meta["times_backwards"] == 4 and 2600 < log.t[-1] < 2700
    assert np.isfinite(log.truth).all() and log.initial_pose.tolist() == log.truth[0].tolist()
    path = np.sum(np.hypot(*np.diff(log.truth[:, :2], axis=0).T))
    assert 400 < path < 600
    assert abs(np.sum(log.u[:, 1]) - path) < 0.05 * path  # the odometry measures the same distance
    span = np.ptp(log.truth[:, :2], axis=0)
    assert np.all((15 < span) & (span < 40))  # one office floor
    drift = np.hypot(*(log.dead_reckoning()[:, :2] - log.truth[:, :2]).T)
    assert drift[log.t - log.t[0] < 80.0].max() > 5.0  # the guide: the wheel odometry is 5 m off within 80 s
    assert load_dataset("intel_lab").n_steps == 910
