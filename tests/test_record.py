"""Recording runs (sim.record) and the command line (sim.cli, ``python -m sim``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.cli import main
from sim.geometry import range_bearing, wrap_angle
from sim.log import Log, load_log, save_log
from sim.record import record, render_scenario
from sim.scenario import parse_scenario

SMALL = """
name = "small"
description = "a short drive for the tests"

[run]
duration = 6.0
physics_rate = 200.0
control_rate = 50.0
sensing_rate = 10.0

[robot]
speed = 1.0
lookahead = 1.5

[path]
shape = "rounded_rectangle"
size = [12.0, 8.0]
corner_radius = 2.5
closed = true
loops = 1

[walls]
rectangles = [[-9.0, -7.0, 9.0, 7.0]]

[boxes]
items = [[0.0, 0.0, 1.0, 1.0, 20.0]]

[landmarks]
radius_choices = [0.1, 0.2]
positions = [[0.0, -6.0], [3.0, 2.0], [-5.0, 6.0], [7.5, 0.0], [-7.5, -1.0], [1.0, 6.2]]

[odometry]
track_width = 1.03
sigma_travel = 0.01

[landmark_sensor]
max_range = 10.0
fov_deg = 180.0
sigma_range = 0.05
sigma_bearing_deg = 1.0
detection_probability = 0.9
clutter_rate = 0.5

[lidar]
beams = 90
max_range = 15.0
sigma = 0.01
rate = 5.0
"""


@pytest.fixture(scope="module")
def small():
    return parse_scenario(SMALL, source="small.toml")


@pytest.fixture(scope="module")
def small_log(small) -> Log:
    return record(small, 3)


def assert_same(a: Log, b: Log) -> None:
    for name in ("t", "u", "initial_pose", "truth", "obs_index", "obs_z", "obs_id", "landmark_xy", "alpha", "Q"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("step", "angles", "ranges", "hit_id"):
        np.testing.assert_array_equal(getattr(a.scans, name), getattr(b.scans, name), err_msg=name)
    assert a.meta == b.meta and a.world == b.world


def test_same_scenario_and_seed_give_an_identical_log(small, small_log) -> None:
    assert_same(small_log, record(small, 3))


def test_the_seed_changes_the_noise_not_the_drive(small, small_log) -> None:
    other = record(small, 4)
    np.testing.assert_array_equal(other.truth, small_log.truth)  # the physics does not see the noise
    assert not np.array_equal(other.u, small_log.u)
    assert not np.array_equal(other.obs_z, small_log.obs_z) or not np.array_equal(other.obs_id, small_log.obs_id)


def test_log_layout(small, small_log) -> None:
    log = small_log
    T = log.n_steps
    assert T == 61 and log.source == "sim:small"
    np.testing.assert_allclose(np.diff(log.t), 0.1)
    np.testing.assert_array_equal(log.initial_pose, log.truth[0])
    np.testing.assert_array_equal(log.u[0], 0.0)
    np.testing.assert_allclose(log.initial_pose, small.start, atol=0.01)
    np.testing.assert_array_equal(log.landmark_id, np.arange(6))
    np.testing.assert_allclose(log.Q, np.diag([0.05**2, np.radians(1.0) ** 2]))
    assert log.max_range == 10.0 and log.fov == pytest.approx(np.pi)
    np.testing.assert_allclose(log.alpha, small.alpha)
    assert set(np.unique(log.obs_id)) <= {-1, 0, 1, 2, 3, 4, 5}
    assert (log.obs_id == -1).any()  # clutter
    # lidar every second step
    np.testing.assert_array_equal(log.scans.step, np.arange(0, T, 2))
    assert log.scans.ranges.shape == (31, 90) and log.scans.hit_id.dtype == np.int32
    assert set(np.unique(log.scans.hit_id)) <= {-3, -2, 0, 1, 2, 3, 4, 5}
    assert (log.scans.hit_id == -2).mean() > 0.5  # the yard's walls surround the robot
    # provenance and plotting geometry
    m = log.meta
    assert m["scenario"] == "small" and m["seed"] == 3 and m["scenario_toml"] == SMALL
    assert m["kit_version"] and m["pybullet_version"].startswith("3.")
    assert len(log.world["walls"]) == 4 and len(log.world["boxes"]) == 1
    assert log.world["boxes"][0][4] == pytest.approx(np.radians(20.0))
    assert len(log.world["landmark_radius"]) == 6


def test_observations_agree_with_the_truth_within_the_noise(small_log) -> None:
    log = small_log
    k = log.obs_step()
    real = log.obs_id >= 0
    z_true = range_bearing(log.truth[k[real]], log.landmark_xy[log.obs_id[real]])
    err = log.obs_z[real] - z_true
    err[:, 1] = wrap_angle(err[:, 1])
    assert np.all(np.abs(err[:, 0]) < 5 * 0.05)
    assert np.all(np.abs(err[:, 1]) < 5 * np.radians(1.0))
    assert np.all(np.abs(z_true[:, 1]) <= np.pi / 2 + 1e-9) and np.all(z_true[:, 0] <= 10.0)


def test_the_robot_follows_the_path_and_odometry_is_close(small, small_log) -> None:
    log = small_log
    d = np.min(np.hypot(log.truth[:, None, 0] - small.path[None, :, 0], log.truth[:, None, 1] - small.path[None, :, 1]), axis=1)
    assert d.max() < 0.5
    travelled = np.hypot(*np.diff(log.truth[:, :2], axis=0).T).sum()
    assert travelled == pytest.approx(5.2, abs=0.6)  # 6 s at up to 1 m/s with a 0.5 m/s^2 ramp
    err = np.hypot(*(log.dead_reckoning()[:, :2] - log.truth[:, :2]).T)
    assert err[-1] < 0.05 * travelled + 0.1


def test_duration_override_and_save_round_trip(small, tmp_path: Path) -> None:
    log = record(small, 0, duration=2.0)
    assert log.n_steps == 21 and log.meta["duration"] == pytest.approx(2.0)
    back = load_log(save_log(log, tmp_path / "short.npz"))
    assert_same(log, back)


def test_a_blocked_path_is_reported(small) -> None:
    from sim.world import WorldError

    blocked = parse_scenario(SMALL.replace("items = [[0.0, 0.0, 1.0, 1.0, 20.0]]", "items = [[6.0, 0.0, 1.0, 3.0, 0.0]]"))
    with pytest.raises(WorldError, match="stuck"):
        record(blocked, 0, duration=60.0)


def test_bad_seed(small) -> None:
    with pytest.raises(ValueError, match="seed"):
        record(small, -1)


def test_render_scenario(small) -> None:
    img = render_scenario(small, 64, 48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 5  # not a blank picture


# ------------------------------------------------------------------- the CLI
def _err_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def test_cli_record_show_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "small.toml"
    toml.write_text(SMALL)
    out = tmp_path / "run.npz"
    assert main(["record", str(toml), "--seed", "1", "--out", str(out), "--duration", "1.5"]) == 0
    assert load_log(out).n_steps == 16
    capsys.readouterr()
    # refuses to overwrite, then --force
    assert main(["record", str(toml), "--out", str(out), "--duration", "1"]) == 1
    err = _err_lines(capsys)
    assert len(err) == 1 and "exists" in err[0] and "--force" in err[0]
    assert main(["record", str(toml), "--out", str(out), "--duration", "1", "--force"]) == 0
    assert load_log(out).n_steps == 11
    # show
    png = tmp_path / "run.png"
    assert main(["show", str(out), "--out", str(png), "--step", "5"]) == 0
    assert png.stat().st_size > 1000
    capsys.readouterr()
    # show refuses to replace a picture without --force, and leaves it as it was
    before = png.read_bytes()
    assert main(["show", str(out), "--out", str(png), "--step", "3"]) == 1
    assert "exists; pass --force" in _err_lines(capsys)[0] and png.read_bytes() == before
    assert main(["show", str(out), "--out", str(png), "--step", "3", "--force"]) == 0
    capsys.readouterr()
    assert main(["show", str(out), "--out", str(png), "--step", "99", "--force"]) == 1
    assert "--step must be in 0..10" in _err_lines(capsys)[0]


@pytest.mark.parametrize(
    "argv, code, needle",
    [
        (["record", "nope", "--out", "{tmp}/x.npz"], 1, "unknown scenario 'nope'"),
        (["record", "{tmp}/bad.toml", "--out", "{tmp}/x.npz"], 1, "malformed TOML"),
        (["record", "{tmp}/invalid.toml", "--out", "{tmp}/x.npz"], 1, "key 'robot.speed'"),
        (["record", "{tmp}/missing.toml", "--out", "{tmp}/x.npz"], 1, "no such scenario file"),
        (["record", "loop"], 2, "--out"),
        (["record", "loop", "--out", "{tmp}/x.npz", "--seed", "minus"], 2, "--seed"),
        (["record", "loop", "--out", "{tmp}/x.npz", "--duration", "-3"], 2, "--duration"),
        (["show", "{tmp}/noise.npz", "--out", "{tmp}/x.png"], 1, "noise.npz"),
        (["show", "{tmp}/none.npz", "--out", "{tmp}/x.png"], 1, "no log file"),
        (["render", "nope", "--out", "{tmp}/x.png"], 1, "unknown scenario"),
        (["render", "loop", "--out", "{tmp}/x.png", "--width", "0"], 2, "--width"),
        (["frobnicate"], 2, "invalid choice"),
        ([], 2, "give a command"),
    ],
)
def test_cli_errors_are_one_clear_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], code: int, needle: str
) -> None:
    (tmp_path / "bad.toml").write_text("[path\n")
    (tmp_path / "invalid.toml").write_text("[path]\nwaypoints = [[0, 0], [1, 0]]\n[robot]\nspeed = 'x'\n")
    (tmp_path / "noise.npz").write_bytes(np.random.default_rng(0).bytes(300))
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == code
    err = _err_lines(capsys)
    assert err and needle in err[-1], err
    assert not any("Traceback" in line for line in err)
    if code == 1:
        assert len(err) == 1
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "x.png").exists()


def test_cli_render(tmp_path: Path) -> None:
    toml = tmp_path / "small.toml"
    toml.write_text(SMALL)
    assert main(["render", str(toml), "--out", str(tmp_path / "pic"), "--width", "80", "--height", "60"]) == 0
    import matplotlib.image

    assert matplotlib.image.imread(tmp_path / "pic.png").shape[:2] == (60, 80)


def test_python_m_sim_help() -> None:
    out = subprocess.run([sys.executable, "-m", "sim", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stderr == ""
    for word in ("record", "show", "render"):
        assert word in out.stdout
    out = subprocess.run([sys.executable, "-m", "sim", "record", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--force" in out.stdout and "--gui" in out.stdout and "pybullet build" not in out.stdout


def test_add_subcommands_plugs_into_another_parser() -> None:
    import argparse

    from sim.cli import add_subcommands

    parser = argparse.ArgumentParser(prog="fastslam")
    add_subcommands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["render", "loop", "--out", "x.png"])
    assert callable(args.func) and args.width == 960
