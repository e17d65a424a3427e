"""The kit's main command: `fastslam demo`."""

import json

import numpy as np
import pytest
from PIL import Image

from sim.log import load_log, save_log
from sim.record import record
from sim.scenario import load_scenario
from solutions.cli import main


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    log = record(load_scenario("loop"), seed=0, duration=40.0)
    return save_log(log, tmp_path_factory.mktemp("logs") / "loop40.npz")


def test_demo_writes_its_files_and_beats_dead_reckoning(short_log, tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--log", str(short_log), "--out", str(out), "--frames", "8", "--no-progress", "-M", "30"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "trajectory RMSE" in text and "dead reckoning" in text
    for name in ("estimate.png", "animation.gif", "metrics.json"):
        assert (out / name).stat().st_size > 1000 or name == "metrics.json"
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames >= 8
    score = json.loads((out / "metrics.json").read_text())["score"]
    assert score["path_rmse"] < score["dr_rmse"]
    # running again into the demo's own folder is allowed
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-animation", "--no-progress", "-M", "10"]) == 0


def test_demo_records_the_world_when_no_log_is_given(tmp_path, monkeypatch):
    short = load_scenario("loop").with_duration(15.0)
    monkeypatch.setattr("sim.scenario.load_scenario", lambda name: short)
    out = tmp_path / "rec"
    assert main(["demo", "--out", str(out), "--no-animation", "--no-progress", "-M", "10", "--variant", "2.0"]) == 0
    log = load_log(out / "log.npz")
    assert log.source == "sim:loop" and log.n_steps > 100


def test_demo_tree_backend_gives_the_same_estimate(short_log, tmp_path):
    scores = []
    for backend in ("dense", "tree"):
        out = tmp_path / backend
        assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-animation", "--no-progress", "-M", "20", "--map", backend]) == 0
        scores.append(json.loads((out / "metrics.json").read_text())["score"])
    assert scores[0]["path_rmse"] == scores[1]["path_rmse"]


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_demo_runs_unknown_association(short_log, tmp_path, variant):
    out = tmp_path / f"ml{variant}"
    args = ["demo", "--log", str(short_log), "--out", str(out), "--no-animation", "--no-progress", "-M", "20"]
    assert main(args + ["--association", "ml", "--variant", variant]) == 0
    score = json.loads((out / "metrics.json").read_text())["score"]
    assert score["path_rmse"] < 0.4 * score["dr_rmse"]  # measured: 0.21 (1.0) and 0.10 (2.0) of it


def test_demo_never_writes_into_a_folder_it_did_not_make(short_log, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-progress"]) == 2
    assert "did not write" in capsys.readouterr().err
    assert (out / "thesis.tex").read_text() == "precious" and len(list(out.iterdir())) == 1


def test_demo_reports_bad_input_clearly(tmp_path, capsys):
    assert main(["demo", "--log", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "o")]) == 2
    assert "missing.npz" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(np.random.default_rng(0).bytes(300))
    assert main(["demo", "--log", str(bad), "--out", str(tmp_path / "o2")]) == 2
    assert "not a" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o2").exists()
    with pytest.raises(SystemExit) as e:
        main(["demo", "--particles", "0"])
    assert e.value.code == 2
