"""Lesson 1 (the basic filter): the reference filter, the built notebooks, and running them."""

from __future__ import annotations

from pathlib import Path

import nbformat
import numpy as np
import pytest

from _notebooks import execute_notebook, function_body, notebook_problems
from _course_fixtures import LESSON, NOTEBOOK, built_course
from autograder.lessons import get_lesson
from autograder.notebooks import build_notebook
from sim.metrics import ate, map_error
from sim.synthetic import SyntheticWorld, simulate
from solutions import lesson1, models


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


# ----------------------------------------------------------- the reference
def test_reference_filter_is_accurate_on_a_fixed_log():
    log = simulate(SyntheticWorld(n_steps=400), rng=3)
    est, n_eff, (pose, log_w, mu, Sigma, exists) = lesson1.run_filter(log, 50, np.random.default_rng(0))
    assert est.shape == (log.n_steps, 3) and n_eff.shape == (log.n_steps,)
    assert np.all((n_eff >= 1 - 1e-9) & (n_eff <= 50 + 1e-9))
    err = ate(est, log.truth).rmse_xy
    dr = ate(log.dead_reckoning(), log.truth).rmse_xy
    best = int(np.argmax(log_w))
    merr = map_error(mu[best][exists[best]], log.landmark_xy, log.landmark_id[exists[best]], log.landmark_id)
    assert err < 0.25, err
    assert err < 0.25 * dr, (err, dr)
    assert merr.rmse < 0.3 and merr.n_matched == exists[best].sum()
    np.testing.assert_allclose(np.exp(log_w).sum(), 1.0)


def test_reference_step_keeps_weights_without_resampling_and_resets_them_after():
    rng = np.random.default_rng(0)
    M, N = 6, 3
    args = (np.zeros((M, 3)), np.log(np.full(M, 1 / M)), np.zeros((M, N, 2)), np.zeros((M, N, 2, 2)), np.zeros((M, N), bool))
    out = models.fastslam_step(*args, np.array([0, 1.0, 0]), np.array([[3.0, 0.1]]), np.array([2]), np.full(4, 0.01),
                                np.diag([0.01, 0.001]), rng, 0.5)
    assert out[4][:, 2].all() and not out[4][:, :2].any()
    np.testing.assert_allclose(out[1], -np.log(M))  # first sighting: weights unchanged
    assert not args[4].any()  # inputs untouched


# ------------------------------------------------- the built notebooks
def test_solution_cells_are_the_reference_functions():
    nb = build_notebook(get_lesson(LESSON).source, LESSON)
    cells = {c.metadata["nbgrader"]["grade_id"]: c for c in nb.cells if "nbgrader" in c.metadata}
    assert set(lesson1.FUNCTIONS) == {c.metadata["nbgrader"]["grade_id"] for c in nb.cells
                                      if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"}
    for name, fn in lesson1.FUNCTIONS.items():
        src = cells[name].source
        assert function_body(fn) in src, name
        assert src.index("### BEGIN SOLUTION") > src.index('"""', src.index('"""') + 3), f"{name}: docstring must stay outside the solution"
    tests = [c for c in cells.values() if c.metadata["nbgrader"]["grade"] and c.cell_type == "code"]
    assert len(tests) >= 20
    for c in tests:
        assert "### BEGIN HIDDEN TESTS" in c.source and c.metadata["nbgrader"]["locked"]
    ids = [c.id for c in nb.cells]
    assert len(ids) == len(set(ids))


def test_release_has_stubs_and_no_solution_or_hidden_test(course):
    nb = nbformat.read(course / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in (models.sample_motion, models.ekf_update, models.low_variance_resample, models.fastslam_step, lesson1.run_filter):
        assert function_body(fn) not in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == 11 and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON / "data" / "loop.npz").is_file()
    assert not list((course / "release").rglob("heldout*"))


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                       if o.output_type == "stream" and o.name == "stdout")
    assert stdout.count("[ok]") == 11 and "[not yet]" not in stdout
    assert "your filter" in stdout
    html = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "text/html" in o.get("data", {})]
    assert html, "the animation is shown"
    print(f"instructor notebook: {seconds:.1f} s")
    # Its time is a figure of benchmarks/bench_course.py, not a test: a loaded machine must not fail it.


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "stream")
    assert stdout.count("[not yet]") >= 11


# ------------------------------------------------ public self-checks
#: Typical mistakes the public self-checks already catch (the hidden checks catch all of them).
PUBLIC_CATCHES = {
    "shared_noise": ("sample_motion", "check_sample_motion"),
    "swapped_alpha": ("motion_std", "check_motion_std"),
    "transposed_jacobian": ("measurement_jacobians", "check_measurement_jacobians"),
    "init_cov_not_inverted": ("landmark_init", "check_landmark_init"),
    "unwrapped_bearing": ("ekf_update", "check_ekf_update"),
    "first_sightings_weighted": ("update_landmarks", "check_update_landmarks"),
    "naive_normalisation": ("normalize_log_weights", "check_normalize_log_weights"),
    "resampling_ignores_weights": ("low_variance_resample", "check_low_variance_resample"),
    "multinomial_resampling": ("low_variance_resample", "check_low_variance_resample"),
}


def _notebook_namespace() -> dict:
    """The names a lesson-1 solution cell sees: the notebook's imports and the (reference) functions."""
    from typing import Callable

    from numpy.typing import ArrayLike, NDArray

    from autograder.checks.lesson1 import REFERENCE
    from sim.geometry import apply_motion, point_from_range_bearing, range_bearing, wrap_angle
    from sim.linalg import inv2
    from sim.log import Log
    from sim.metrics import particle_mean_cov
    from sim.log import landmark_slots

    return dict(REFERENCE, np=np, Callable=Callable, ArrayLike=ArrayLike, NDArray=NDArray, Log=Log, inv2=inv2,
                apply_motion=apply_motion, point_from_range_bearing=point_from_range_bearing,
                range_bearing=range_bearing, wrap_angle=wrap_angle, particle_mean_cov=particle_mean_cov,
                landmark_slots=landmark_slots)


@pytest.mark.parametrize("mistake", sorted(PUBLIC_CATCHES))
def test_public_self_checks_catch_typical_mistakes_with_a_message(mistake):
    from _course_fixtures import MUTANTS
    from sim.course import checks
    from sim.course.checks import lesson1 as checks1

    nb = build_notebook(get_lesson(LESSON).source, LESSON)
    cells = {c.metadata["nbgrader"]["grade_id"]: c.source for c in nb.cells if "nbgrader" in c.metadata}
    name, check = PUBLIC_CATCHES[mistake]
    ns = _notebook_namespace()
    exec(compile(cells[name], f"<cell {name}>", "exec"), ns)  # the correct function passes ...
    getattr(checks1, check)(ns[name])
    for cell_id, old, new in MUTANTS[mistake][0]:
        exec(compile(cells[cell_id].replace(old, new), f"<cell {cell_id}>", "exec"), ns)
    with pytest.raises(checks.CheckFailed) as info:  # ... the mistaken one fails with a message
        getattr(checks1, check)(ns[name])
    assert len(str(info.value)) > 30 and "Traceback" not in str(info.value)
    assert info.value._render_traceback_()[0].count("\n") == 0


@pytest.mark.slow
def test_the_model_answer_of_q3_is_what_the_closing_experiment_shows(course):
    """Each claim of the Q3 model answer, on the lesson's log and seeds, with the reference filter."""
    from dataclasses import replace

    from sim.log import load_log

    log = load_log(course / "source" / LESSON / "data" / "loop.npz")
    seeds = (0, 1)  # the notebook's
    drift = ate(log.dead_reckoning(), log.truth).rmse_xy

    def run(M: int, q: float = 1.0):
        runs = [lesson1.run_filter(replace(log, Q=log.Q * q), M, np.random.default_rng(s)) for s in seeds]
        error = np.mean([ate(est, log.truth).rmse_xy for est, _, _ in runs])
        resampled = np.mean([np.mean(n_eff < 0.5 * M) for _, n_eff, _ in runs])
        spread = np.mean([np.trace(final[3][final[4]], axis1=-2, axis2=-1).mean() for _, _, final in runs])
        return error, resampled, spread

    one, three, sixty = run(1)[0], run(3)[0], run(60)[0]
    assert one > drift                  # one particle: worse than plain dead reckoning
    assert three < drift / 5            # three particles: a small fraction of the drift
    assert sixty < three                # more particles keep improving it
    small, right, large = run(30, 0.1), run(30, 1.0), run(30, 10.0)
    assert small[1] > 0.75 and small[1] > 2 * right[1]  # too small Q: resamples in almost every step
    assert small[0] >= 0.9 * right[0]                   # ... and is no more accurate
    assert large[1] < 0.5 * right[1]                    # too large Q: rarely resamples
    assert large[0] < drift / 5 and large[0] < right[0]  # no drift; here even a little better
    assert large[2] > 3 * right[2]                      # landmark covariances far too large
