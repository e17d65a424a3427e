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
#: What the student writes (solution cells); the lesson's other functions are provided (locked cells).
STUDENT = ("motion_std", "sample_motion", "ekf_update", "low_variance_resample", "fastslam_step")


def test_solution_cells_are_the_reference_functions_and_the_rest_is_provided():
    import inspect
    import textwrap

    from autograder.checks.lesson1 import GRADERS

    nb = build_notebook(get_lesson(LESSON).source, LESSON)
    cells = {c.metadata["nbgrader"]["grade_id"]: c for c in nb.cells if "nbgrader" in c.metadata}
    solutions = [c.metadata["nbgrader"]["grade_id"] for c in nb.cells
                 if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert solutions == list(STUDENT)
    for name in STUDENT:
        src = cells[name].source
        assert function_body(lesson1.FUNCTIONS[name]) in src, name
        assert src.index("### BEGIN SOLUTION") > src.index('"""', src.index('"""') + 3), f"{name}: docstring must stay outside the solution"
    provided = "\n".join(c.source for c in nb.cells if c.id.startswith("provided_"))
    for name, fn in lesson1.FUNCTIONS.items():
        if name not in STUDENT:
            assert textwrap.dedent(inspect.getsource(fn)).rstrip() in provided, name
    tests = [c for c in cells.values() if c.metadata["nbgrader"]["grade"] and c.cell_type == "code"]
    assert [c.id for c in tests] == list(GRADERS)
    for c in tests:
        assert "### BEGIN HIDDEN TESTS" in c.source and c.metadata["nbgrader"]["locked"]
    ids = [c.id for c in nb.cells]
    assert len(ids) == len(set(ids))


def test_the_graded_core_fits_a_lab_and_the_notebook_says_how_long_it_takes():
    """About 50 lines that the student writes (the measure of issue 19, item 5), and the time at the top."""
    import ast
    import inspect
    import textwrap

    def lines(fn) -> int:
        code = textwrap.dedent(inspect.getsource(fn))
        body = ast.parse(code).body[0].body[1:]  # without the docstring
        text = code.splitlines()[body[0].lineno - 1: max(n.end_lineno for n in body)]
        return sum(1 for line in text if line.strip() and not line.strip().startswith("#"))

    assert sum(lines(lesson1.FUNCTIONS[name]) for name in STUDENT) <= 60
    text = get_lesson(LESSON).source.read_text()
    assert "Time: about 90 minutes for the graded part" in text[:3000]


def test_release_has_stubs_and_no_solution_or_hidden_test(course):
    nb = nbformat.read(course / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for name in STUDENT:
        assert function_body(lesson1.FUNCTIONS[name]) not in text
    assert function_body(lesson1.run_filter) in text  # provided
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == len(STUDENT) and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON / "data" / "loop.npz").is_file()
    assert not list((course / "release").rglob("heldout*"))


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                       if o.output_type == "stream" and o.name == "stdout")
    assert stdout.count("[ok]") == 6 and "[not yet]" not in stdout  # one self-check per task, and the whole filter
    assert "your filter" in stdout
    html = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "text/html" in o.get("data", {})]
    assert html, "the animation is shown"
    print(f"instructor notebook: {seconds:.1f} s")
    # Its time is a figure of benchmarks/bench_course.py, not a test: a loaded machine must not fail it.


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "stream")
    assert stdout.count("[not yet]") >= 6


# ------------------------------------------------ what the lesson's text says
# Each mistake a student may make, and what the self-checks and the grading do with it: tests/mistakes/lesson1.py.
def test_the_pictures_show_what_the_lesson_text_says():
    """The EKF, landmark-initialisation and N_eff pictures, with the reference, as the notebook draws them."""
    from sim.geometry import range_bearing

    # "The ellipse (2 sigma) shrinks with every measurement."
    rng = np.random.default_rng(3)
    Q_demo = np.diag([0.15**2, 0.04**2])
    m_true = np.array([4.0, 3.0])
    poses = np.column_stack([np.linspace(0, 8, 12), np.zeros(12), np.zeros(12)])
    mu_k, Sigma_k = models.landmark_init(poses[0], range_bearing(poses[0], m_true) + rng.normal(0, [0.15, 0.04]), Q_demo)
    areas = [np.linalg.det(Sigma_k)]
    for p in poses[1:]:
        mu_k, Sigma_k, _ = models.ekf_update(mu_k, Sigma_k, p, range_bearing(p, m_true) + rng.normal(0, [0.15, 0.04]), Q_demo)
        areas.append(np.linalg.det(Sigma_k))
    assert np.all(np.diff(areas) < 0)
    # "They grow with range; at 2 m they are round, farther away they stretch across the line of sight."
    z = np.column_stack([[2.0, 4.0, 6.0, 8.0], [0.6, 0.2, -0.2, -0.6]])
    _, Sigma_new = models.landmark_init(np.zeros(3), z, np.diag([0.1**2, 0.05**2]))
    w, V = np.linalg.eigh(Sigma_new)
    assert np.all(np.diff(w[:, 1]) > 0) and w[0, 1] == pytest.approx(w[0, 0])
    across = np.column_stack([-np.sin(z[:, 1]), np.cos(z[:, 1])])
    assert np.all(np.abs(np.sum(V[1:, :, 1] * across[1:], axis=1)) > 0.99) and np.all(w[1:, 1] > 3 * w[1:, 0])
    # "The more the log-weights of 100 particles differ, the fewer particles matter."
    rng = np.random.default_rng(5)
    ness = [models.effective_sample_size(rng.normal(0, s, 100)) for s in np.linspace(0, 5, 26)]
    assert ness[0] == pytest.approx(100) and ness[-1] < 5 and np.corrcoef(np.arange(26), ness)[0, 1] < -0.8


def test_the_model_answer_of_q2_on_low_variance_resampling():
    """Each particle picked floor(M w) or ceil(M w) times; equal weights keep every particle; one random number."""
    rng = np.random.default_rng(0)
    for M in (5, 30, 200):
        w = rng.dirichlet(np.ones(M))
        counts = np.bincount(models.low_variance_resample(np.log(w), rng), minlength=M)
        assert np.all((counts >= np.floor(M * w)) & (counts <= np.ceil(M * w)))
        assert np.array_equal(models.low_variance_resample(np.zeros(M), rng), np.arange(M))
        draws = np.random.default_rng(1)
        models.low_variance_resample(np.log(w), draws)
        one = np.random.default_rng(1)
        one.uniform()
        assert draws.uniform() == one.uniform()  # it used exactly one random number


@pytest.mark.slow
def test_the_particle_cloud_spreads_sideways_as_the_text_says(course):
    """"The cloud spreads with every step: while the robot drives straight, the rotation noise swings the
    particles sideways, much more than along the path" (the notebook's picture, every 3 s)."""
    from sim.log import load_log

    log = load_log(course / "source" / LESSON / "data" / "loop.npz")
    rng = np.random.default_rng(0)
    cloud = np.tile(log.initial_pose, (300, 1))
    spread, straight = [], 0
    for k in range(1, 151):
        cloud = models.sample_motion(cloud, log.u[k], log.alpha, rng)
        if k % 30 == 0:
            d = cloud[:, :2] - cloud[:, :2].mean(axis=0)
            spread.append(np.sqrt(np.trace(np.cov(d.T))))
            heading = log.truth[k, 2]
            if abs(heading - log.truth[0, 2]) < 0.2:  # still driving straight
                straight += 1
                along, side = d @ [np.cos(heading), np.sin(heading)], d @ [-np.sin(heading), np.cos(heading)]
                assert side.std() > 2 * along.std(), k
    assert straight >= 3 and np.all(np.diff(spread) > 0)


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
