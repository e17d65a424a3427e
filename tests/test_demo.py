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
    # running again into the demo's own folder is allowed; --tum adds the trajectories for evo
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-animation", "--no-progress", "-M", "10", "--tum"]) == 0
    from sim.trajectory_io import read_tum

    log = load_log(short_log)
    t, est = read_tum(out / "estimate.tum")
    t_true, truth = read_tum(out / "truth.tum")
    assert len(t) == len(t_true) == log.n_steps and np.allclose(t, log.t)
    np.testing.assert_allclose(truth, log.truth, atol=1e-6)
    assert np.sqrt(np.mean(np.sum((est[:, :2] - truth[:, :2]) ** 2, axis=1))) == pytest.approx(
        json.loads((out / "metrics.json").read_text())["score"]["path_rmse"], rel=1e-3)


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
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-progress"]) == 1
    assert "did not write" in capsys.readouterr().err
    assert (out / "thesis.tex").read_text() == "precious" and len(list(out.iterdir())) == 1


def test_demo_reports_bad_input_clearly(tmp_path, capsys):
    assert main(["demo", "--log", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "o")]) == 1
    assert "missing.npz" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(np.random.default_rng(0).bytes(300))
    assert main(["demo", "--log", str(bad), "--out", str(tmp_path / "o2")]) == 1
    assert "not a" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o2").exists()
    with pytest.raises(SystemExit) as e:
        main(["demo", "--particles", "0"])
    assert e.value.code == 2


# ------------------------------------------------- the output folder is whole or as it was
def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_a_rerun_replaces_the_earlier_run_and_lists_its_files(short_log, tmp_path):
    out = tmp_path / "demo"
    args = ["demo", "--log", str(short_log), "--out", str(out), "--no-progress", "-M", "5"]
    assert main(args + ["--frames", "4"]) == 0
    assert (out / "animation.gif").exists()
    assert main(args + ["--no-animation"]) == 0
    assert not (out / "animation.gif").exists()  # the earlier run's animation does not stay beside the new metrics
    manifest = json.loads((out / ".fastslam-demo").read_text())
    assert manifest["complete"] and sorted(manifest["files"]) == ["estimate.png", "metrics.json"]
    assert sorted(p.name for p in out.iterdir()) == [".fastslam-demo", "estimate.png", "metrics.json"]


def test_the_input_log_inside_the_output_folder_is_kept(short_log, tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-progress", "-M", "5", "--no-animation"]) == 0
    (out / "log.npz").write_bytes(short_log.read_bytes())
    assert main(["demo", "--log", str(out / "log.npz"), "--out", str(out), "--no-progress", "-M", "5", "--no-animation"]) == 0
    assert (out / "log.npz").read_bytes() == short_log.read_bytes()


@pytest.mark.parametrize("fault", ["interrupt", "oserror"])
def test_an_interrupted_or_failed_run_leaves_the_folder_as_it_was(short_log, tmp_path, monkeypatch, capsys, fault):
    out = tmp_path / "demo"
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-progress", "-M", "5", "--frames", "4"]) == 0
    before = _files(out)
    capsys.readouterr()

    def broken(*args, **kwargs):
        raise KeyboardInterrupt if fault == "interrupt" else PermissionError(13, "Permission denied", str(out / "estimate.png"))

    monkeypatch.setattr("solutions.demo._write_figures", broken)  # after the metrics were written into the staging folder
    rc = main(["demo", "--log", str(short_log), "--out", str(out), "--no-progress", "-M", "5", "--no-animation"])
    err = capsys.readouterr().err.strip().splitlines()
    if fault == "interrupt":
        assert rc == 130 and err[-1] == f"fastslam demo: interrupted; {out} was left as it was"
    else:
        assert rc == 1 and err[-1].startswith("fastslam demo: ") and "Permission denied" in err[-1]
    assert _files(out) == before and sorted(p.name for p in out.iterdir()) == sorted(before)
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]  # no staging folder left beside it


def test_a_new_folder_appears_only_when_the_run_finished(short_log, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("solutions.demo.run_fastslam", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    out = tmp_path / "a" / "b" / "demo"
    assert main(["demo", "--log", str(short_log), "--out", str(out), "--no-progress", "-M", "5"]) == 130
    assert "nothing was written" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # not even the folders above it


def test_the_memory_estimate_bounds_the_particles(short_log, tmp_path, capsys):
    from solutions.demo import demo_memory

    small, big = demo_memory(100, 10, 20, 5), demo_memory(100, 1000, 20, 5)
    assert big["maps"] == 100 * small["maps"] and big["total"] > 80 * small["total"]  # linear in M
    assert demo_memory(100, 10, 20, 5, association="ml")["update"] > small["update"]
    assert main(["demo", "--log", str(short_log), "--out", str(tmp_path / "o"), "-M", "1000000000"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "would need about" in err and "use at most about" in err and "np." not in err
    assert not (tmp_path / "o").exists()
