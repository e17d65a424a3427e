"""Lesson 3 (data association): the teaching reference, the hidden checks, the built notebooks, and grading them.

The hidden checks are tested twice: in this process against every realistic
mistake (fast: the checks get the notebook's functions in a namespace, as in a
notebook), and through the real pipeline (nbgrader builds, releases and
autogrades a few submissions, among them two that each combine mistakes of
several tasks: since every check swaps the other tasks' functions for the
reference, each mistake costs exactly its own task's test cells).
"""

from __future__ import annotations

import inspect
from pathlib import Path

import nbformat
import numpy as np
import pytest

from _course_fixtures import built_course, graded_course, register_lesson
from _grading import assert_feedback_hides_hidden_tests, assert_full_marks, assert_zero_on_every_task, lost_cells
from _notebooks import execute_notebook, function_body, notebook_problems
from autograder.checks import lesson3 as hidden
from autograder.lessons import get_lesson
from autograder.notebooks import build_notebook
from sim.course.checks import lesson3 as association_checks
from sim.course.association_plots import CORRECT, FALSE_NEW, WRONG, association_labels
from sim.course.checks import CheckFailed
from sim.geometry import range_bearing
from sim.metrics import association_metrics, ate
from solutions import association, lesson3, models

LESSON = "lesson3"
NOTEBOOK = "lesson3_data_association"
Q = np.diag([0.1**2, 0.02**2])

#: Realistic mistakes: (name, [(solution cell, old, new), ...], test cells expected to lose their points).
MUTANTS = {
    "euclidean_distance": (
        [("association_log_likelihoods", "d2 = mahalanobis2(nu, S_inv[:, None])", "d2 = np.sum(nu * nu, axis=-1)")],
        {"likelihood_values", "likelihood_mahalanobis", "likelihood_gate", "likelihood_wrap"},
    ),
    "no_gate": (
        [("association_log_likelihoods", "log_lik = np.where(d2 <= gate, log_lik, -np.inf)",
          "log_lik = np.where(np.isfinite(d2), log_lik, -np.inf)")],
        {"likelihood_values", "likelihood_gate"},
    ),
    "unwrapped_bearing": (
        [("association_log_likelihoods", "nu = innovation(z[None, :, None, :], measurement_model(",
          "nu = np.subtract(z[None, :, None, :], measurement_model(")],
        {"likelihood_wrap"},
    ),
    "threshold_inverted": (
        [("associate", "best_ll > new_log_likelihood", "best_ll < new_log_likelihood")],
        {"associate_threshold", "associate_exclusion", "associate_joint"},
    ),
    "no_mutual_exclusion": (
        [("associate", "if not mutual_exclusion or K < 2 or C == 0:", "if True:")],
        {"associate_threshold", "associate_exclusion", "associate_joint"},
    ),
    "greedy_exclusion": (  # mutually exclusive, but one observation after the other: not the joint optimum
        [("associate", "if not mutual_exclusion or K < 2 or C == 0:\n        return choice",
          "if not mutual_exclusion or K < 2 or C == 0:\n        return choice\n"
          "    for m in range(M):\n        taken = set()\n        for k in np.argsort(-best_ll[m]):\n"
          "            if choice[m, k] >= 0 and choice[m, k] in taken:\n                choice[m, k] = NEW\n"
          "            taken.add(int(choice[m, k]))\n    return choice")],
        {"associate_joint"},
    ),
    "existence_never_decremented": (
        [("update_existence", "np.where(in_view, log_odds + miss, log_odds)", "log_odds")],
        {"existence_hit_miss", "existence_in_view", "existence_clutter_removed"},
    ),
    "missed_out_of_view": (
        [("update_existence", "in_view = exists & (z_hat[..., 0] <= view_range) & (np.abs(z_hat[..., 1]) <= 0.5 * fov)",
          "in_view = exists")],
        {"existence_hit_miss", "existence_in_view"},
    ),
    "new_landmarks_weigh_nothing": (
        [("fastslam_step_unknown", "log_lik = ll_k + new.sum(axis=1) * da.new_log_likelihood", "log_lik = ll_k")],
        {"step_update"},
    ),
    "existence_not_updated": (
        [("fastslam_step_unknown", "    log_odds, exists = update_existence(", "    _ = update_existence(")],
        {"step_new_landmarks"},
    ),
}

#: Submissions graded through nbgrader: mistakes of different tasks combined (each loses only its own cells).
COMBINED = {
    "mix-a": ["euclidean_distance", "threshold_inverted", "missed_out_of_view", "new_landmarks_weigh_nothing"],
    "mix-b": ["unwrapped_bearing", "greedy_exclusion"],
}
AUTO = {c for cells in hidden.TASKS.values() for c in cells}
MANUAL = {"q1_per_particle", "q2_threshold", "q3_existence"}

register_lesson(LESSON, NOTEBOOK, {name: ([e for m in ms for e in MUTANTS[m][0]], set().union(*(MUTANTS[m][1] for m in ms)))
                                   for name, ms in COMBINED.items()}, prefix="l3-")


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    return graded_course(tmp_path_factory, LESSON)


# ----------------------------------------------------------- the reference
def test_the_lessons_functions_are_the_references():
    for name in ("association_log_likelihoods", "associate", "update_existence", "chi2_gate"):
        assert lesson3.FUNCTIONS[name] is getattr(association, name)
    for name in ("measurement_model", "innovation", "mahalanobis2", "update_landmarks"):
        assert lesson3.FUNCTIONS[name] is getattr(models, name)


def test_a_measurement_between_two_landmarks_and_one_far_from_all():
    pose, mu, Sigma, exists = association_checks.one_particle_map([[5.0, -0.3], [5.0, 0.3]])
    z = range_bearing(pose[0], np.array([[5.0, 0.08], [2.0, 3.0]]))
    ll, d2 = association.association_log_likelihoods(pose, mu, Sigma, exists, z, Q, association.AssociationConfig().gate)
    assert np.argmax(ll[0, 0]) == 1 and np.all(np.isfinite(d2))
    assert np.all(np.isneginf(ll[0, 1]))  # gated out
    assert list(association.associate(ll, -8.0)[0]) == [1, association.NEW]


def test_mutual_exclusion_finds_the_joint_optimum():
    ll = np.array([[[-1.0, -2.0], [-1.5, -6.0]]])
    assert list(association.associate(ll, -10.0, False)[0]) == [0, 0]
    assert list(association.associate(ll, -10.0, True)[0]) == [1, 0]  # -3.5 beats -7 (greedy) and -11


def test_clutter_landmarks_are_removed_while_real_ones_stay():
    rng = np.random.default_rng(1)
    M, configs = 6, (association.AssociationConfig(), association.ExistenceConfig(), 10.0, np.pi)
    real = np.array([[3.0, 2.0], [5.0, -1.5], [7.0, 1.0], [4.0, -3.5]])
    state = (np.zeros((M, 3)), np.full(M, -np.log(M)), np.zeros((M, 0, 2)), np.zeros((M, 0, 2, 2)),
             np.zeros((M, 0), bool), np.zeros((M, 0)))
    for k in range(30):
        pts = real[rng.random(len(real)) < 0.85]
        if k < 20 and k % 2 == 0:
            pts = np.vstack([pts, [[2.0 + 0.2 * k, 4.0 - 0.3 * k]]])  # a phantom, seen once
        z = range_bearing(np.zeros(3), pts) + rng.normal(0, [0.05, 0.01], (len(pts), 2))
        *state, slots = lesson3.fastslam_step_unknown(*state, np.zeros(3), z, np.zeros(4), Q, rng, *configs)
        assert slots.shape == (M, len(z))
    mu, exists, odds = state[2], state[4], state[5]
    for m in range(M):
        lm = mu[m][exists[m]]
        assert len(lm) == len(real)
        assert all(np.min(np.linalg.norm(lm - r, axis=1)) < 0.2 for r in real)
        assert np.all(odds[m][exists[m]] >= 3.0)


@pytest.fixture(scope="module")
def short_log():
    from sim.record import record
    from sim.scenario import load_scenario

    return record(load_scenario("ambiguous"), seed=102, duration=70.0)


def test_reference_filter_associates_correctly_on_a_fixed_log(short_log):
    log = short_log
    est, n_eff, final, assoc = lesson3.run_filter(log, 20, np.random.default_rng(0))
    assert est.shape == (log.n_steps, 3) and assoc.shape == (20, log.n_observations)
    assert np.all((n_eff >= 1 - 1e-9) & (n_eff <= 20 + 1e-9))
    best = int(np.argmax(final[1]))
    am = association_metrics(log.obs_id, assoc[best])
    assert am.correct > 0.85 and am.wrong < 0.05, am
    assert ate(est, log.truth).rmse_xy < 0.4 * ate(log.dead_reckoning(), log.truth).rmse_xy
    labels = association_labels(log.obs_id, assoc[best])
    real = log.obs_id >= 0
    assert np.isclose(np.mean(labels[real] == CORRECT), am.correct)
    assert np.isclose(np.mean(labels[real] == FALSE_NEW), am.false_new)
    assert np.isclose(np.mean(labels[real] == WRONG), am.wrong)


# --------------------------------------- the hidden checks, in this process
def _cells() -> dict[str, str]:
    nb = build_notebook(get_lesson(LESSON).source, LESSON)
    return {c.metadata["nbgrader"]["grade_id"]: c.source for c in nb.cells if "nbgrader" in c.metadata}, nb


def _namespace(edits=()) -> dict:
    """The notebook's namespace after its imports, provided cells and (possibly mistaken) solution cells."""
    cells, nb = _cells()
    setup = nb.cells[1].source
    setup = setup[: setup.index("log = load_log")]
    ns: dict = {}
    exec(compile(setup, "<imports>", "exec"), ns)
    for gid in ("provided_lesson1", "provided_lesson3", "association_log_likelihoods", "associate", "update_existence",
                "fastslam_step_unknown", "provided_run_filter"):
        src = cells[gid]
        for cell_id, old, new in edits:
            if cell_id == gid:
                assert old in src, f"mutation of {cell_id}: {old!r} not in its source"
                src = src.replace(old, new)
        exec(compile(src, f"<cell {gid}>", "exec"), ns)
    return ns


def _lost(ns: dict) -> dict[str, str]:
    out = {}
    for test_id, check in hidden.GRADERS.items():
        if test_id == "filter_accuracy":
            continue  # needs the course tree: graded through nbgrader below
        try:
            check(ns)
        except CheckFailed as e:
            out[test_id] = str(e)
    return out


def test_the_reference_passes_every_hidden_check():
    assert _lost(_namespace()) == {}


@pytest.mark.parametrize("mistake", sorted(MUTANTS))
def test_each_mistake_loses_exactly_its_tasks_cells_with_a_message(mistake):
    edits, expected = MUTANTS[mistake]
    lost = _lost(_namespace(edits))
    assert set(lost) == expected
    task = next(t for t, ids in hidden.TASKS.items() if expected <= set(ids))
    assert expected <= set(hidden.TASKS[task])
    for msg in lost.values():
        assert 30 < len(msg) < 400 and "Traceback" not in msg


def test_filter_check_passes_the_reference_and_fails_a_filter_that_never_associates(course, monkeypatch):
    monkeypatch.setenv("FASTSLAM_COURSE_ROOT", str(course))
    ns = _namespace()
    hidden.filter_accuracy(ns)
    # Every observation a new landmark: the particles never correct their poses.
    ns = _namespace([("fastslam_step_unknown", "choice = associate(ll, da.new_log_likelihood, da.mutual_exclusion)",
                      "choice = np.full((M, K), NEW)")])
    with pytest.raises(CheckFailed, match="associates too few observations correctly"):
        hidden.filter_accuracy(ns)


# ------------------------------------------------- the built notebooks
STUDENT = {name: lesson3.FUNCTIONS[name]
           for name in ("association_log_likelihoods", "associate", "update_existence", "fastslam_step_unknown")}


def test_solution_and_provided_cells_come_from_the_reference():
    cells, nb = _cells()
    for name, fn in STUDENT.items():
        assert function_body(fn) in cells[name] and "### BEGIN SOLUTION" in cells[name], name
    for fn in (models.sample_motion, models.update_landmarks, models.low_variance_resample):
        assert inspect.getsource(fn).strip() in cells["provided_lesson1"]
    assert inspect.getsource(lesson3.run_filter).strip() in cells["provided_run_filter"]
    for obj in (association.chi2_gate, association.AssociationConfig, association.ExistenceConfig, lesson3.make_room):
        assert inspect.getsource(obj).strip() in cells["provided_lesson3"]
    meta = {c.metadata["nbgrader"]["grade_id"]: c.metadata["nbgrader"] for c in nb.cells if "nbgrader" in c.metadata}
    assert all(meta[g]["locked"] and not meta[g]["solution"] and not meta[g]["grade"]
               for g in ("provided_lesson1", "provided_lesson3", "provided_run_filter"))
    tests = {g for g, m in meta.items() if m["grade"] and g not in MANUAL}
    assert tests == AUTO and sum(meta[g]["points"] for g in AUTO) == 14


def test_release_has_stubs_provided_code_and_no_solution_or_hidden_test(course):
    nb = nbformat.read(course / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in STUDENT.values():
        assert function_body(fn) not in text
    assert "def low_variance_resample" in text and "def run_filter" in text and "def make_room" in text
    assert "class AssociationConfig" in text and "class ExistenceConfig" in text and "def chi2_gate" in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == 4 and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON / "data" / "ambiguous.npz").is_file()
    assert not list((course / "release" / LESSON).rglob("heldout*"))


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                       if o.output_type == "stream" and o.name == "stdout")
    assert stdout.count("[ok]") == 4 and "[not yet]" not in stdout and "[stopped]" not in stdout
    assert "associations of the best particle" in stdout and "no mutual exclusion" in stdout
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {}))
    assert images >= 6
    print(f"instructor notebook: {seconds:.1f} s")  # the figure is the benchmark's: no wall-clock assertion here


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "stream")
    assert stdout.count("[not yet]") >= 4


# ------------------------------------------------------------- grading
def test_reference_submissions_score_full_marks(graded):
    assert_full_marks(graded[1], ("l3-instructor", "l3-good-student"), AUTO, MANUAL, 14)


def test_unchanged_release_scores_zero_on_every_task(graded):
    assert_zero_on_every_task(graded[1], "l3-release", hidden.TASKS)


@pytest.mark.parametrize("name", sorted(COMBINED))
def test_combined_mistakes_lose_exactly_their_tasks_cells(graded, name):
    expected = set().union(*(MUTANTS[m][1] for m in COMBINED[name]))
    assert lost_cells(graded[1]["cells"][f"l3-mut-{name}"], AUTO) == expected


def test_feedback_pages_hide_the_hidden_tests(graded):
    assert_feedback_hides_hidden_tests(graded[0], graded[1], LESSON, "l3-")
