"""Bringing your own data set: logs without per-beam truth, the adapter API, the guide's commands."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim.course.checks.lesson4 import cast_scan
from sim.geometry import range_bearing
from sim.log import HIT_NOTHING, HIT_STRUCTURE, LidarScans, Log
from sim.metrics.detection import detection_metrics, hit_id_from_geometry
from sim.synthetic import SyntheticWorld, simulate

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "bring-your-own-data.md"
BIN = Path(sys.executable).parent

POST = 0.2  # post radius [m]


def _scanned_world() -> Log:
    """A synthetic run with exact 1-degree scans of its posts (radius POST) and one wall, every 10th step."""
    log = simulate(SyntheticWorld(n_steps=120), rng=3)
    angles = -np.pi + 2.0 * np.pi * np.arange(360) / 360
    steps = np.arange(0, log.n_steps, 10)
    ranges, hits = [], []
    for k in steps:
        x, y, th = log.truth[k]
        c, s = np.cos(th), np.sin(th)
        rel = (log.landmark_xy - [x, y]) @ np.array([[c, -s], [s, c]])  # landmarks in the robot frame
        wall = np.array([[-20.0, -16.0], [20.0, -16.0]]) - [x, y]
        wall = wall @ np.array([[c, -s], [s, c]])
        r, h = cast_scan([(px, py, POST) for px, py in rel], [tuple(wall.reshape(-1))], angles, max_range=25.0)
        ranges.append(r)
        hits.append(np.where(h >= 0, log.landmark_id[np.maximum(h, 0)], h))
    scans = LidarScans(step=steps, angles=angles, ranges=np.array(ranges, np.float32), hit_id=np.array(hits, np.int32),
                       max_range=25.0, min_range=0.1, sigma=0.0)
    return replace(log, scans=scans, world={"landmark_radius": POST})


def test_beam_labels_from_geometry_recover_the_recorded_hit_ids() -> None:
    log = _scanned_world()
    labels = hit_id_from_geometry(log, tolerance=0.05)
    truth = log.scans.hit_id
    assert (truth >= 0).sum() > 200 and (truth == HIT_STRUCTURE).sum() > 200 and (truth == HIT_NOTHING).sum() > 200
    np.testing.assert_array_equal(labels, truth)
    moved = replace(log, landmark_xy=log.landmark_xy + 0.5)  # landmarks put elsewhere: their beams are structure
    assert not np.any(hit_id_from_geometry(moved, tolerance=0.05) >= 0)


def test_detection_metrics_score_scans_without_hit_ids_from_the_truth() -> None:
    log = _scanned_world()
    blind = replace(log, scans=replace(log.scans, hit_id=None))
    step, z = [], []
    for j, k in enumerate(log.scans.step):  # a perfect detector, plus one false detection per scan
        seen = np.unique(log.scans.hit_id[j][log.scans.hit_id[j] >= 0])
        xy = log.landmark_xy[np.searchsorted(log.landmark_id, seen)]
        for row in range_bearing(log.truth[k], xy):
            step.append(k), z.append(row)
        step.append(k), z.append([3.0, 0.1])
    step, z = np.array(step), np.array(z)
    a = detection_metrics(log, step, z, max_range=20.0)
    b = detection_metrics(blind, step, z, max_range=20.0, hit_tolerance=0.05)
    assert a.n_eligible > 20 and b.n_eligible == a.n_eligible and b.recall == a.recall
    assert b.n_false_positive == a.n_false_positive >= log.scans.step.size - 2
    no_truth = replace(blind, truth=np.full_like(blind.truth, np.nan))
    with pytest.raises(ValueError, match="detection_metrics needs ground truth: these scans have no hit_id"):
        detection_metrics(no_truth, step, z)
    with pytest.raises(ValueError, match="needs true poses with headings"):
        hit_id_from_geometry(no_truth)
    with pytest.raises(ValueError, match="true landmarks"):
        detection_metrics(replace(blind, landmark_id=np.zeros(0, np.int64), landmark_xy=np.zeros((0, 2))), step, z)


# ====================================================================== the adapter API
def test_odometry_from_poses_and_integrate_unicycle_are_exact() -> None:
    from sim.datasets import adapter
    from sim.geometry import dead_reckoning

    t = np.linspace(0.0, 10.0, 41)
    poses = adapter.integrate_unicycle(np.array([0.0, 5.0]), np.array([1.0, 1.0]), np.array([0.2, -0.1]), t)
    # an exact arc: after 5 s at 1 m/s and 0.2 rad/s the robot is on a circle of radius 5 m
    np.testing.assert_allclose(poses[20], [5.0 * np.sin(1.0), 5.0 * (1.0 - np.cos(1.0)), 1.0], atol=1e-12)
    np.testing.assert_allclose(poses[-1, 2], 0.5, atol=1e-12)
    u = adapter.odometry_from_poses(poses)
    assert np.all(u[0] == 0) and np.all(u[:, 1] >= 0)
    np.testing.assert_allclose(dead_reckoning(poses[0], u), poses, atol=1e-9)
    v, omega = adapter.unicycle_from_wheels([1.0, 1.0, -0.5], [1.0, 2.0, 0.5], track=0.5)
    np.testing.assert_allclose(v, [1.0, 1.5, 0.0])
    np.testing.assert_allclose(omega, [0.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="track"):
        adapter.unicycle_from_wheels([1.0], [1.0], track=0.0)


def test_sensor_poses_steps_and_sightings() -> None:
    from sim.datasets import adapter

    moved = adapter.sensor_poses(np.array([[1.0, 2.0, np.pi / 2], [np.nan, np.nan, np.nan]]), (0.5, 0.1))
    np.testing.assert_allclose(moved[0], [0.9, 2.5, np.pi / 2], atol=1e-12)  # ahead is +y, left is -x
    assert np.isnan(moved[1]).all()
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert adapter.assign_steps(t, [0.0, 1.0, 1.6, 3.0]).tolist() == [0, 1, 1, 3]
    assert adapter.assign_steps(t, [0.4, 1.5, 1.6, 3.0], rule="nearest").tolist() == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="precedes the first step"):
        adapter.assign_steps(t, [-1.0])
    with pytest.raises(ValueError, match="rule must be"):
        adapter.assign_steps(t, [1.0], rule="closest")
    z = adapter.landmark_observations([1.0, 2.0], [0.0, np.pi], bearing_offset=-np.pi / 2)
    np.testing.assert_allclose(z, [[1.0, -np.pi / 2], [2.0, np.pi / 2]])
    with pytest.raises(ValueError, match="non-negative"):
        adapter.landmark_observations([-1.0], [0.0])


def test_lidar_scans_mark_every_beam_without_a_usable_return() -> None:
    from sim.datasets import adapter
    from sim.log import make_log

    angles = np.deg2rad([-90.0, -45.0, 0.0, 45.0, 90.0])
    ranges = np.array([[0.05, 81.83, 3.0, 0.0, 2.0], [1.0, 2.0, np.nan, 4.0, 0.3]])
    level = np.full(ranges.shape, 50.0)
    s = adapter.lidar_scans([0, 2], ranges, angles, max_range=80.0, min_range=0.1, no_return=(0.0,),
                            vehicle_angles=[(np.deg2rad(80), np.deg2rad(100))], intensity=level, sigma=0.01)
    assert s.hit_id is None and s.ranges.dtype == np.float32 and s.intensity.dtype == np.float32
    expect = np.array([[np.inf, np.inf, 3.0, np.inf, np.inf], [1.0, 2.0, np.inf, 4.0, np.inf]])
    np.testing.assert_array_equal(s.ranges, expect.astype(np.float32))
    np.testing.assert_array_equal(s.intensity, np.where(np.isinf(expect), 0.0, 50.0))
    turned = adapter.lidar_scans([0], ranges[:1], angles, max_range=80.0, mount_yaw=np.pi)
    np.testing.assert_allclose(turned.angles, angles + np.pi)
    log = make_log(source="mine", t=[0.0, 1.0, 2.0], u=np.zeros((3, 3)), initial_pose=np.zeros(3), obs_step=[], obs_z=[],
                   obs_id=[], alpha=np.zeros(4), Q=np.eye(2), scans=s)
    assert log.scans.hit_id is None
    with pytest.raises(ValueError, match=r"shape \(S, 5\)"):
        adapter.lidar_scans([0], ranges[:, :4], angles, max_range=80.0)
    with pytest.raises(ValueError, match="non-negative"):
        adapter.lidar_scans([0], -ranges[:1], angles, max_range=80.0)


# ====================================================================== TUM trajectories
def test_tum_round_trip_and_quaternion_convention(tmp_path) -> None:
    from sim.trajectory_io import TumError, quaternion_yaw, read_tum, write_tum, yaw_quaternion

    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.05, 0.2, 50)) + 1.0e9  # Unix times keep their microseconds
    poses = np.column_stack([rng.uniform(-50, 50, (50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    poses[[0, 1]] = [[0, 0, np.pi / 2], [1, 0, -np.pi + 1e-3]]
    poses[5, :2] = np.nan  # unknown position: left out
    poses[7, 2] = np.nan  # unknown heading: identity orientation
    assert write_tum(tmp_path / "a.tum", t, poses, comment="test") == 49
    rows = np.loadtxt(tmp_path / "a.tum", comments="#")
    assert rows.shape == (49, 8) and np.all(rows[:, 3:6] == 0)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0, atol=1e-8)
    np.testing.assert_allclose(rows[0, 4:], [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-9)  # 90 degrees about z
    assert "identity" in (tmp_path / "a.tum").read_text()
    t2, p2 = read_tum(tmp_path / "a.tum")
    keep = np.ones(50, bool)
    keep[5] = False
    np.testing.assert_allclose(t2, t[keep], atol=1e-6)
    np.testing.assert_allclose(p2[:, :2], poses[keep, :2], atol=1e-6)
    known = np.isfinite(poses[keep, 2])
    err = (p2[known, 2] - poses[keep][known, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(err).max() < 1e-8 and p2[~known, 2].tolist() == [0.0]
    theta = np.linspace(-np.pi, np.pi, 17, endpoint=False)
    np.testing.assert_allclose(quaternion_yaw(yaw_quaternion(theta)), theta, atol=1e-12)
    (tmp_path / "bad.tum").write_text("# header\n0 1 2 0 0 0 0 1\n1 1 2 0 0 0 0.5 0.5\n")
    with pytest.raises(TumError, match=r"bad\.tum, line 3: the quaternion .* is not of unit length"):
        read_tum(tmp_path / "bad.tum")
    (tmp_path / "short.tum").write_text("0 1 2 0 0 0 1\n")
    with pytest.raises(TumError, match="line 1: a TUM pose has 8 numbers"):
        read_tum(tmp_path / "short.tum")


def test_the_demo_writes_tum_trajectories_on_request(tmp_path) -> None:
    from sim.log import save_log
    from sim.trajectory_io import read_tum
    from solutions.demo import DemoOptions, run_demo

    log = simulate(SyntheticWorld(n_steps=80), rng=2)
    path = save_log(log, tmp_path / "run.npz")
    out = tmp_path / "demo"
    _, result, _, _ = run_demo(DemoOptions(log=str(path), particles=10, out=str(out), animation=False, progress=False, tum=True),
                               say=lambda _: None)
    t, est = read_tum(out / "estimate.tum")
    np.testing.assert_allclose(t, log.t, atol=1e-6)
    np.testing.assert_allclose(est[:, :2], result.path[:, :2], atol=1e-6)
    _, truth = read_tum(out / "truth.tum")
    np.testing.assert_allclose(truth, log.truth, atol=1e-6)
    off = tmp_path / "plain"
    run_demo(DemoOptions(log=str(path), particles=10, out=str(off), animation=False, progress=False), say=lambda _: None)
    assert not (off / "estimate.tum").exists()


# ====================================================================== fastslam show --dataset
def test_show_names_every_data_set_and_refuses_bad_choices(tmp_path, capsys) -> None:
    from sim.cli import SHOW_DATASETS, main
    from sim.datasets import DATASETS

    assert all(name in SHOW_DATASETS for name in DATASETS)
    png = str(tmp_path / "x.png")
    assert main(["show", "--dataset", "kitti", "--out", png]) == 2  # a wrong command line: usage error
    assert "unknown data set 'kitti'; choose one of freiburg, mrclam, victoria_park, intel_lab" in capsys.readouterr().err
    for argv, message in ((["show", "--out", png], "required: LOG (or --dataset NAME)"),
                          (["show", "x.npz", "--dataset", "intel_lab", "--out", png], "not both"),
                          (["show", "x.npz", "--data-root", str(tmp_path), "--out", png], "--data-root applies only to --dataset")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and message in capsys.readouterr().err
    assert main(["show", "--dataset", "intel_lab", "--data-root", str(tmp_path / "none"), "--out", png]) == 1  # bad input
    assert "no data-set folder at" in capsys.readouterr().err and not (tmp_path / "x.png").exists()


# ====================================================================== the guide, run as written
def guide_steps(text: str) -> tuple[dict[str, str], list[tuple[str, list[str]]]]:
    """The guide's files (python blocks whose first line is ``# NAME.py``) and its commands (``$ ...`` lines of
    console blocks) with the output lines shown under each, in order."""
    files: dict[str, str] = {}
    commands: list[tuple[str, list[str]]] = []
    for lang, body in re.findall(r"^```(\w+)\n(.*?)^```", text, flags=re.S | re.M):
        lines = body.splitlines()
        if lang == "python" and lines and re.fullmatch(r"# \S+\.py", lines[0]):
            files[lines[0][2:]] = body
        elif lang == "console":
            for line in lines:
                if line.startswith("$ "):
                    commands.append((line[2:], []))
                elif line.strip():
                    commands[-1][1].append(line)
    return files, commands


def test_the_guide_lists_its_files_and_commands() -> None:
    files, commands = guide_steps(GUIDE.read_text())
    assert set(files) == {"robot_log.py", "intel_posts.py", "export_tum.py"}
    run = [c for c, _ in commands]
    assert run[0] == "python robot_log.py" and any(c.startswith("fastslam show --dataset intel_lab") for c in run)
    assert all(c.split()[0] in ("python", "fastslam") for c in run)
    assert "bring-your-own-data.md" in (GUIDE.parents[1] / "README.md").read_text()


@pytest.mark.slow
@pytest.mark.data
def test_every_command_of_the_guide_runs_and_prints_what_it_shows(tmp_path) -> None:
    from sim.datasets import find_data_root, load_mrclam
    from sim.log import load_log

    try:
        root = find_data_root()
    except FileNotFoundError as e:
        pytest.skip(f"public data sets not available: {e}")
    for need in ("mrclam/MRCLAM_Dataset6", "intel_lab"):
        if not (root / need).is_dir():
            pytest.skip(f"data set folder {root / need} is missing")
    files, commands = guide_steps(GUIDE.read_text())
    for name, body in files.items():
        (tmp_path / name).write_text(body)
    env = {**os.environ, "FASTSLAM_DATA": str(root), "PATH": os.pathsep.join([str(BIN), os.environ.get("PATH", "")])}
    for command, shown in commands:
        args = command.split()
        args[0] = sys.executable if args[0] == "python" else str(BIN / args[0])
        proc = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{command}: {proc.stderr}"
        printed = {" ".join(line.split()) for line in proc.stdout.splitlines()}
        for line in shown:
            assert " ".join(line.split()) in printed, f"{command}: the guide shows {line!r}; it printed:\n{proc.stdout}"
    # the guide's loader makes what the kit's does (but for the noise)
    mine, kit = load_log(tmp_path / "robot1.npz"), load_mrclam(root / "mrclam" / "MRCLAM_Dataset6", 1)
    for name in ("t", "u", "truth", "obs_index", "obs_z", "obs_id", "initial_pose", "landmark_xy"):
        np.testing.assert_array_equal(getattr(mine, name), getattr(kit, name), err_msg=name)
    for png in ("robot1.png", "intel.png", "robot1-demo/estimate.png"):
        assert (tmp_path / png).stat().st_size > 10_000
