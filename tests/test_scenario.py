"""Scenario files (sim.scenario): the shipped ones, layout rules and validation messages."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sim.sensors import LandmarkSensorConfig, LidarConfig, OdometryConfig
from sim.world import HuskyConfig, PurePursuitConfig

import sim.scenario
from sim.scenario import (
    ScenarioError,
    list_scenarios,
    load_scenario,
    parse_scenario,
    path_points,
    read_scenario,
    scenario_dir,
    scenario_from_dict,
)

MINIMAL = """
[path]
waypoints = [[0, 0], [10, 0], [10, 5], [0, 5]]
"""


def test_the_four_scenarios_are_shipped() -> None:
    assert set(list_scenarios()) >= {"loop", "park", "ambiguous", "lidar", "sick"}


@pytest.mark.parametrize("name", ["loop", "park", "ambiguous", "lidar", "sick"])
def test_shipped_scenarios_parse_and_are_deterministic(name: str) -> None:
    a, b = load_scenario(name), load_scenario(name)
    assert a.name == name and a.text and a.source.endswith(f"{name}.toml")
    np.testing.assert_array_equal(a.landmark_xy, b.landmark_xy)
    np.testing.assert_array_equal(a.landmark_radius, b.landmark_radius)
    assert a.landmark_xy.shape == (a.n_landmarks, 2) and np.all(a.landmark_radius > 0)
    np.testing.assert_array_equal(a.landmark_id, np.arange(a.n_landmarks))
    # generated landmarks keep clear of the path the robot drives
    d, _ = cKDTree(path_points(a.path, a.path_closed, 0.1)).query(a.landmark_xy)
    assert d.min() > 1.0
    assert not a.landmark_xy.flags.writeable


def test_loop_scenario() -> None:
    s = load_scenario("loop")
    assert 30 <= s.n_landmarks <= 40
    lap = np.hypot(*np.diff(np.vstack([s.path, s.path[:1]]), axis=0).T).sum()
    assert 60 <= lap <= 100 and s.path_closed and s.path_loops in (1, 2)
    assert s.sensing_rate == 10.0
    assert lap * s.path_loops / s.controller.speed == pytest.approx(180, rel=0.15)


def test_park_scenario() -> None:
    s = load_scenario("park")
    assert 3000 <= s.n_landmarks <= 5000
    x0, y0, x1, y1 = s.bounds()
    assert (x1 - x0) * (y1 - y0) > 10_000  # m^2
    assert not s.path_closed


def test_ambiguous_scenario() -> None:
    s = load_scenario("ambiguous")
    d, _ = cKDTree(s.landmark_xy).query(s.landmark_xy, k=2)
    close = d[:, 1][(d[:, 1] >= 0.6) & (d[:, 1] <= 1.5)]
    assert close.size >= 16  # at least 8 close pairs
    assert s.landmark_sensor.detection_probability < 1.0
    assert s.landmark_sensor.clutter_rate > 0.0


def test_lidar_scenario() -> None:
    s = load_scenario("lidar")
    assert s.lidar is not None and s.lidar.beams == 360 and s.lidar.rate == 10.0
    assert s.walls.shape[0] >= 4 and s.boxes.shape[0] >= 3
    radii = np.unique(s.landmark_radius)
    assert radii.size >= 3 and radii.min() >= 0.1 and radii.max() <= 0.3


def test_sick_scenario_and_lidar_model() -> None:
    s = load_scenario("sick")
    assert s.lidar == LidarConfig.sick_lms2xx()
    assert s.landmark_radius.min() == pytest.approx(0.05) and s.landmark_radius.max() == pytest.approx(0.3)
    assert np.sum(np.max(s.boxes[:, 2:4], axis=1) <= 0.3) >= 20  # thin dull clutter posts among the poles
    t = parse_scenario(MINIMAL + '[lidar]\nmodel = "sick_lms2xx"\nbias = -0.01\nintensity = false\nintensity_sigma = 0.2\n')
    assert t.lidar == LidarConfig.sick_lms2xx(bias=-0.01, intensity=False, intensity_sigma=0.2)


def test_minimal_scenario_defaults() -> None:
    s = parse_scenario(MINIMAL, source="mini.toml")
    assert s.name == "mini" and s.n_landmarks == 0 and s.lidar is None
    np.testing.assert_allclose(s.start, [0, 0, 0])
    assert s.with_duration(5.0).duration == 5.0 and s.duration != 5.0


def test_configuration_defaults_are_those_of_the_dataclasses() -> None:
    """Tables left out (or empty) give the dataclasses' defaults, bit for bit."""
    s = parse_scenario(MINIMAL + "[lidar]\n")
    assert s.controller == PurePursuitConfig()
    assert s.robot == HuskyConfig()
    assert s.odometry == OdometryConfig()
    assert s.landmark_sensor == LandmarkSensorConfig()
    assert s.lidar == LidarConfig()


@pytest.mark.parametrize("table", ["robot", "odometry", "landmark_sensor", "lidar"])
def test_the_layout_in_the_docstring_shows_the_defaults(table: str) -> None:
    """Every scalar shown in a configuration table of sim.scenario's file layout is that field's default."""
    block = re.search(rf"^    \[{table}\][^\n]*\n(.*?)(?:\n\n|\Z)", sim.scenario.__doc__, re.S | re.M).group(1)
    block = "\n".join(line.split("#")[0] for line in block.splitlines())
    shown = dict(re.findall(r"(\w+) = (-?[0-9.]+|true|false)\b", block))
    configs = {"robot": (PurePursuitConfig(), HuskyConfig()), "odometry": (OdometryConfig(),),
               "landmark_sensor": (LandmarkSensorConfig(),), "lidar": (LidarConfig(),)}[table]
    assert shown
    for key, text in shown.items():
        name = key.removesuffix("_deg")
        value = getattr(next(c for c in configs if hasattr(c, name)), name)
        want = {"true": True, "false": False}[text] if text in ("true", "false") else float(text)
        assert (math.degrees(value) if key.endswith("_deg") else value) == pytest.approx(want, rel=1e-12), key


def test_explicit_landmarks_come_first_and_layout_rules() -> None:
    text = MINIMAL + """
[landmarks]
positions = [[5.0, 10.0], [5.0, -10.0]]
radius_choices = [0.1, 0.3]
seed = 7
clear_of_path = 1.0
[[landmarks.generate]]
rule = "grid"
region = [-20, -20, 30, 25]
spacing = 5.0
[[landmarks.generate]]
rule = "pairs"
region = [-20, -20, 30, 25]
count = 5
separation = [0.6, 1.5]
"""
    s = parse_scenario(text)
    np.testing.assert_array_equal(s.landmark_xy[:2], [[5.0, 10.0], [5.0, -10.0]])
    assert set(np.unique(s.landmark_radius)) <= {0.1, 0.3}
    # another layout seed moves the pairs (the grid has no jitter)
    s2 = parse_scenario(text.replace("seed = 7", "seed = 8"))
    assert not np.array_equal(s.landmark_xy, s2.landmark_xy)


def test_read_scenario_from_a_file(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text(MINIMAL)
    assert read_scenario(p).name == "mine"
    assert load_scenario(str(p)).name == "mine"
    assert load_scenario(p).source == str(p)
    assert (scenario_dir() / "loop.toml").exists()


BAD = [
    # (TOML text, what the message must contain)
    ("speed = 1\n" + MINIMAL, "key 'speed': unknown key"),
    (MINIMAL + "[robot]\nsped = 1.0\n", "key 'robot.sped': unknown key"),
    (MINIMAL + "[robot]\nspeed = 'fast'\n", "key 'robot.speed': expected a number"),
    (MINIMAL + "[robot]\nspeed = 5.0\n", "key 'robot.speed': must be in (0, 2]"),
    (MINIMAL + "[robot]\nspeed = true\n", "key 'robot.speed': expected a number"),
    (MINIMAL + "[robot]\nstart = [1, 2]\n", "key 'robot.start': expected a list of 3 numbers"),
    (MINIMAL + "[run]\nduration = -1\n", "key 'run.duration': must be in (0"),
    (MINIMAL + "[run]\nphysics_rate = 200\ncontrol_rate = 30\n", "key 'run.control_rate': must divide physics_rate"),
    (MINIMAL + "[run]\nsensing_rate = 7\n", "key 'run.sensing_rate': must divide control_rate"),
    ("[run]\nduration = 10\n", "key 'path': is required"),
    ("[path]\nwaypoints = [[0, 0]]\n", "key 'path.waypoints': needs at least two points"),
    ("[path]\nwaypoints = [[0, 0], [1]]\n", "key 'path.waypoints[1]': expected a list of 2 numbers"),
    ("[path]\nshape = 'circle'\n", "key 'path.shape': must be one of"),
    (MINIMAL.replace("[path]", "[path]\nshape = 'ellipse'\nradii = [3, 2]"), "give either 'waypoints' or 'shape'"),
    ("[path]\nshape = 'lawnmower'\nregion = [0, 0, 10, 10]\nlane_spacing = 2\n", "key 'path.closed': a lawnmower path is open"),
    (MINIMAL.replace("[path]", "[path]\nclosed = false\nloops = 2"), "key 'path.loops': only a closed path"),
    (MINIMAL + "[landmarks]\nradius = 0\n", "key 'landmarks.radius': must be in [0.01"),
    (MINIMAL + "[landmarks]\nradius = 0.1\nradius_choices = [0.1]\n", "key 'landmarks.radius'"),
    (MINIMAL + "[[landmarks.generate]]\nrule = 'hex'\n", "key 'landmarks.generate[0].rule': must be one of"),
    (MINIMAL + "[[landmarks.generate]]\nrule = 'grid'\nregion = [0, 0, 10, 10]\n", "key 'landmarks.generate[0].spacing': is required"),
    (MINIMAL + "[[landmarks.generate]]\nrule = 'grid'\nregion = [10, 0, 0, 10]\nspacing = 1\n", "key 'landmarks.generate[0].region'"),
    (MINIMAL + "[[landmarks.generate]]\nrule = 'uniform'\nregion = [0, 0, 2, 2]\ncount = 50\nmin_spacing = 1\n", "could place only"),
    (MINIMAL + "[[landmarks.generate]]\nrule = 'grid'\nregion = [0, 0, 10, 10]\nspacing = 1\ncolour = 1\n", "key 'landmarks.generate[0].colour': unknown key"),
    (MINIMAL + "[walls]\nsegments = [[0, 0, 0, 0]]\n", "key 'walls.segments[0]': has two equal end points"),
    (MINIMAL + "[boxes]\nitems = [[0, 0, 1, 1]]\n", "key 'boxes.items[0]': expected a list of 5 or 6 numbers"),
    (MINIMAL + "[motion_noise]\nalpha = [0.1, 0.1, 0.1]\n", "key 'motion_noise.alpha': expected a list of 4 numbers"),
    (MINIMAL + "[motion_noise]\nalpha = [0.1, -0.1, 0.1, 0.1]\n", "key 'motion_noise.alpha[1]': must be in [0"),
    (MINIMAL + "[landmark_sensor]\ndetection_probability = 1.5\n", "key 'landmark_sensor.detection_probability': must be in [0, 1]"),
    (MINIMAL + "[landmark_sensor]\nsigma_range = 0\n", "key 'landmark_sensor.sigma_range'"),
    (MINIMAL + "[landmark_sensor]\nfov = 180\n", "key 'landmark_sensor.fov': unknown key (known here:"),
    (MINIMAL + "[lidar]\nbeams = 0\n", "key 'lidar.beams': must be in [1"),
    (MINIMAL + "[lidar]\nbeams = 90.5\n", "key 'lidar.beams': expected an integer"),
    (MINIMAL + "[lidar]\nrate = 3\n", "key 'lidar.rate': must divide sensing_rate"),
    (MINIMAL + '[lidar]\nmodel = "lms"\n', "key 'lidar.model': must be one of 'ideal', 'sick_lms2xx'"),
    (MINIMAL + "[lidar]\nresolution = -0.01\n", "key 'lidar.resolution': must be in [0"),
    (MINIMAL + "[lidar]\nintensity = 1\n", "key 'lidar.intensity'"),
    (MINIMAL + "[robot]\nslip_velocity = 0.01\n", "key 'robot.slip_velocity': too stiff"),
    ("robot = 3\n" + MINIMAL, "table '[robot]' must be a table"),
]


@pytest.mark.parametrize("text, needle", BAD, ids=[b[1][:40] for b in BAD])
def test_validation_errors_name_the_file_and_the_key(text: str, needle: str) -> None:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, source="my/scenario.toml")
    msg = str(e.value)
    assert msg.startswith("my/scenario.toml: "), msg
    assert needle in msg, msg
    assert "\n" not in msg


def test_malformed_toml() -> None:
    with pytest.raises(ScenarioError, match=r"^bad\.toml: malformed TOML: .*line 2"):
        parse_scenario("[path]\nwaypoints = = [[0, 0], [1, 1]]\n", source="bad.toml")
    with pytest.raises(ScenarioError, match=r"^bad\.toml: malformed TOML: Unclosed array"):
        parse_scenario("[path]\nwaypoints = [[0, 0], [1, 1]\n", source="bad.toml")


def test_unknown_name_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*loop"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(str(tmp_path / "missing.toml"))
    with pytest.raises(ScenarioError, match="no such scenario file"):
        read_scenario(tmp_path / "missing.toml")


def test_dictionary_input() -> None:
    s = scenario_from_dict({"path": {"shape": "ellipse", "radii": [5.0, 3.0]}, "robot": {"start": [1.0, 2.0, 90.0]}})
    assert s.source == "<dict>" and s.path_closed
    np.testing.assert_allclose(s.start, [1.0, 2.0, math.pi / 2])
    lap = np.hypot(*np.diff(np.vstack([s.path, s.path[:1]]), axis=0).T).sum()
    assert lap == pytest.approx(2 * math.pi * math.sqrt((25 + 9) / 2), rel=0.02)
