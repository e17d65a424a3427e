"""Lesson 3 (data association): the teaching reference, the built notebooks, grading them, and the lesson's claims.

Every realistic mistake is in the catalogue (``tests/mistakes/lesson3.py``,
run in this process by ``tests/test_mistakes.py``); here the real pipeline
(nbgrader builds, releases and autogrades a few submissions, among them two
that each combine catalogue mistakes of several tasks: since every check swaps
the other tasks' functions for the reference, each mistake costs exactly its
own task's test cells), the held-out filter check, and experiments that check
what the lesson's text and model answers say.
"""

from __future__ import annotations

import inspect
from dataclasses import replace
from pathlib import Path

import nbformat
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from _course_fixtures import built_course, graded_course, register_lesson
from _grading import assert_feedback_hides_hidden_tests, assert_full_marks, assert_zero_on_every_task, lost_cells
from _notebooks import execute_notebook, function_body, notebook_problems
from autograder.checks import lesson3 as hidden
from mistakes.lesson3 import HARNESS, MISTAKES
from sim.course.checks import lesson3 as association_checks
from sim.course.association_plots import CORRECT, FALSE_NEW, WRONG, association_labels
from sim.course.checks import CheckFailed
from sim.geometry import range_bearing
from sim.metrics import association_metrics, ate, map_error
from solutions import association, lesson3, models

LESSON = "lesson3"
NOTEBOOK = "lesson3_data_association"
Q = np.diag([0.1**2, 0.02**2])

#: Submissions graded through nbgrader: catalogue mistakes of different tasks combined (each loses only its own
#: task's cells; ``filter_accuracy``, which the catalogue cannot run, among them where the mistake breaks the filter).
COMBINED = {
    "mix-a": ["euclidean_distance", "threshold_inverted", "missed_out_of_view"],
    "mix-b": ["unwrapped_bearing", "greedy_exclusion", "removed_odds_kept"],
}
#: Catalogue mistakes that also fail the held-out filter check (all of them mistakes of ``associate``, its task).
BREAK_THE_FILTER = {"threshold_inverted"}


def _expected(names: list[str]) -> set[str]:
    lost = set().union(*(MISTAKES[n].loses for n in names))
    return lost | ({"filter_accuracy"} if BREAK_THE_FILTER & set(names) else set())


AUTO = {c for cells in hidden.TASKS.values() for c in cells}
MANUAL = {"q1_per_particle", "q2_threshold", "q3_existence"}

register_lesson(LESSON, NOTEBOOK, {name: ([e for m in ms for e in MISTAKES[m].edits], _expected(ms))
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


# ------------------------------------------------- the held-out filter check
def test_filter_check_passes_the_reference_and_fails_a_filter_whose_associate_never_matches(course, monkeypatch):
    monkeypatch.setenv("FASTSLAM_COURSE_ROOT", str(course))
    hidden.filter_accuracy(HARNESS.namespace())
    # The threshold the wrong way round: (nearly) every observation a new landmark, the filter never associates.
    with pytest.raises(CheckFailed, match="associates too few observations correctly"):
        hidden.filter_accuracy(HARNESS.namespace(MISTAKES["threshold_inverted"].edits))
    # Greedy exclusion is not the joint optimum (associate_joint), but the filter still works with it.
    hidden.filter_accuracy(HARNESS.namespace(MISTAKES["greedy_exclusion"].edits))


# ------------------------------------------------- the built notebooks
STUDENT = {name: lesson3.FUNCTIONS[name] for name in ("association_log_likelihoods", "associate", "update_existence")}
PROVIDED = ("provided_lesson1", "provided_lesson3", "provided_step")


def test_solution_and_provided_cells_come_from_the_reference():
    cells, nb = HARNESS.cells(), HARNESS.notebook
    for name, fn in STUDENT.items():
        assert function_body(fn) in cells[name] and "### BEGIN SOLUTION" in cells[name], name
    for fn in (models.sample_motion, models.update_landmarks, models.low_variance_resample):
        assert inspect.getsource(fn).strip() in cells["provided_lesson1"]
    for fn in (lesson3.fastslam_step_unknown, lesson3.run_filter):
        assert inspect.getsource(fn).strip() in cells["provided_step"]
    for obj in (association.chi2_gate, association.AssociationConfig, association.ExistenceConfig, lesson3.make_room):
        assert inspect.getsource(obj).strip() in cells["provided_lesson3"]
    meta = {c.metadata["nbgrader"]["grade_id"]: c.metadata["nbgrader"] for c in nb.cells if "nbgrader" in c.metadata}
    assert all(meta[g]["locked"] and not meta[g]["solution"] and not meta[g]["grade"]
               for g in PROVIDED)
    assert {g for g, m in meta.items() if m["solution"] and m.get("grade_id") not in MANUAL} == set(STUDENT)
    tests = {g for g, m in meta.items() if m["grade"] and g not in MANUAL}
    assert tests == AUTO and sum(meta[g]["points"] for g in AUTO) == 12


def test_release_has_stubs_provided_code_and_no_solution_or_hidden_test(course):
    nb = nbformat.read(course / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in STUDENT.values():
        assert function_body(fn) not in text
    assert "def low_variance_resample" in text and "def run_filter" in text and "def make_room" in text
    assert "def fastslam_step_unknown" in text
    assert "class AssociationConfig" in text and "class ExistenceConfig" in text and "def chi2_gate" in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == 3 and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON / "data" / "ambiguous.npz").is_file()
    assert not list((course / "release" / LESSON).rglob("heldout*"))


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                       if o.output_type == "stream" and o.name == "stdout")
    assert stdout.count("[ok]") == 3 and "[not yet]" not in stdout and "[stopped]" not in stdout
    assert "associations of the best particle" in stdout and "no mutual exclusion" in stdout
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {}))
    assert images >= 6
    print(f"instructor notebook: {seconds:.1f} s")  # the figure is the benchmark's: no wall-clock assertion here


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "stream")
    assert stdout.count("[not yet]") >= 3


# ------------------------------------------------------------- grading
def test_reference_submissions_score_full_marks(graded):
    assert_full_marks(graded[1], ("l3-instructor", "l3-good-student"), AUTO, MANUAL, 12)


def test_unchanged_release_scores_zero_on_every_task(graded):
    assert_zero_on_every_task(graded[1], "l3-release", hidden.TASKS)


@pytest.mark.parametrize("name", sorted(COMBINED))
def test_combined_mistakes_lose_exactly_their_tasks_cells(graded, name):
    assert lost_cells(graded[1]["cells"][f"l3-mut-{name}"], AUTO) == _expected(COMBINED[name])


def test_feedback_pages_hide_the_hidden_tests(graded):
    assert_feedback_hides_hidden_tests(graded[0], graded[1], LESSON, "l3-")


# ------------------------------------------- what the lesson's text and model answers claim
@pytest.fixture(scope="module")
def closing_log():
    """The log of the closing experiment: the first 700 steps of the lesson's log (ambiguous world, seed 1)."""
    from sim.record import record
    from sim.scenario import load_scenario

    return record(load_scenario("ambiguous"), seed=1, duration=70.0).head(700)


def _run(log, ns: dict, da=association.AssociationConfig(), existence=association.ExistenceConfig(), seed: int = 1):
    """The closing experiment's run (20 particles, seed 1) of the notebook's ``run_filter`` in ``ns``: its scores."""
    est, _, final, assoc = ns["run_filter"](log, 20, np.random.default_rng(seed), da, existence)
    best = int(np.argmax(final[1]))
    am = association_metrics(log.obs_id, assoc[best])
    confident = final[4][best] & (final[5][best] >= existence.confirm)
    seen = np.unique(log.obs_id[log.obs_id >= 0])
    matched = map_error(final[2][best][confident], log.landmark_xy[np.isin(log.landmark_id, seen)], max_distance=1.0)
    return {"correct": am.correct, "wrong": am.wrong, "duplicates": am.false_new, "absorbed": am.clutter_absorbed,
            "confident": int(confident.sum()), "all": int(final[4][best].sum()), "matched": matched.n_matched,
            "ate": ate(est, log.truth).rmse_xy}


@pytest.fixture(scope="module")
def closing(closing_log):
    """The closing experiment's variants, and a few more that the answers speak of (scores of the best particle)."""
    da, ex = association.AssociationConfig(), association.ExistenceConfig()
    wide = replace(da, gate=association.chi2_gate(1 - 1e-9))
    ns = HARNESS.namespace()
    finite_ll = []

    def recording(*args, **kwargs):  # the reference likelihood, noting the smallest log-likelihood inside the gate
        ll, d2 = association.association_log_likelihoods(*args, **kwargs)
        if np.isfinite(ll).any():
            finite_ll.append(float(ll[np.isfinite(ll)].min()))
        return ll, d2

    ns["association_log_likelihoods"] = recording
    out = {"as above": _run(closing_log, ns)}
    out["smallest log-likelihood inside the gate"] = min(finite_ll)
    ns = HARNESS.namespace()
    for name, d, e in (("log p0 = -20", replace(da, new_log_likelihood=-20.0), ex),
                       ("log p0 = 0", replace(da, new_log_likelihood=0.0), ex),
                       ("no existence (miss = 0)", da, replace(ex, miss=0.0)),
                       ("removed after one miss", da, replace(ex, miss=-1.5)),
                       ("wide gate", wide, ex),
                       ("wide gate, log p0 = -20", replace(wide, new_log_likelihood=-20.0), ex)):
        out[name] = _run(closing_log, ns, d, e)
    out["misses out of view"] = _run(closing_log, HARNESS.namespace(MISTAKES["missed_out_of_view"].edits))
    return out


def test_q1_a_particle_that_decides_wrong_loses_its_weight_and_leaves_no_descendants(closing_log):
    """Q1: force the best particle to give one observation another landmark of its map; follow its lineage for 3 s."""
    log, M, follow = closing_log, 20, 30
    da, ex = association.AssociationConfig(), association.ExistenceConfig()
    for k0 in (150, 300, 450):
        ns = HARNESS.namespace()
        state: dict = {}

        def keep_d2(*args, **kwargs):
            ll, d2 = association.association_log_likelihoods(*args, **kwargs)
            state["d2"] = d2
            return ll, d2

        def wrong_once(ll, new_log_likelihood, mutual_exclusion=True):
            choice = association.associate(ll, new_log_likelihood, mutual_exclusion)
            if state.pop("inject", False):
                m = state["who"]
                k = int(np.flatnonzero(choice[m] >= 0)[0])
                d2 = state["d2"][m, k].copy()
                d2[choice[m, k]] = np.inf
                choice[m, k] = int(np.argmin(d2))  # the nearest other landmark of the particle's map
                assert np.isfinite(d2[choice[m, k]])
            return choice

        ns["association_log_likelihoods"], ns["associate"] = keep_d2, wrong_once
        rng = np.random.default_rng(1)
        pose, log_w = np.tile(np.asarray(log.initial_pose, float), (M, 1)), np.full(M, -np.log(M))
        mu, Sigma, exists, odds = np.zeros((M, 0, 2)), np.zeros((M, 0, 2, 2)), np.zeros((M, 0), bool), np.zeros((M, 0))
        lineage = np.zeros(M, bool)
        for k in range(k0 + follow):
            if k == k0:
                state.update(inject=True, who=int(np.argmax(log_w)))
            a, b = log.obs_index[k], log.obs_index[k + 1]
            pose, log_w, mu, Sigma, exists, odds, _ = ns["fastslam_step_unknown"](
                pose, log_w, mu, Sigma, exists, odds, log.u[k], log.obs_z[a:b], log.alpha, log.Q, rng, da, ex,
                log.max_range, log.fov)
            if k == k0:
                lineage[state["who"]] = True
                assert log_w[state["who"]] < np.median(log_w), k0  # its weight drops at once
            if models.effective_sample_size(log_w) < 0.5 * M:
                idx = models.low_variance_resample(log_w, rng)
                pose, mu, Sigma, exists, odds, lineage = pose[idx], mu[idx], Sigma[idx], exists[idx], odds[idx], lineage[idx]
                log_w = np.full(M, -np.log(M))
        assert not lineage.any(), k0  # removed at resampling: no descendant 3 s later


def test_q2_a_too_large_p0_duplicates_posts_and_a_too_small_one_changes_little_inside_the_gate(closing, closing_log):
    base, large, small = closing["as above"], closing["log p0 = 0"], closing["log p0 = -20"]
    # Too large: duplicates (a few percent -> about a fifth), fewer correct, a larger map, a worse pose.
    assert base["duplicates"] < 0.08 and large["duplicates"] > 0.15 and large["duplicates"] > 3 * base["duplicates"]
    assert large["correct"] < base["correct"] - 0.1
    assert large["confident"] > base["confident"] and large["all"] > base["all"]
    assert large["ate"] > 1.5 * base["ate"]
    # Too small: barely a change, since every pairing inside the gate is more likely than log p0 = -8 already.
    assert abs(small["correct"] - base["correct"]) < 0.03 and abs(small["confident"] - base["confident"]) <= 3
    assert abs(small["all"] - base["all"]) <= 0.05 * base["all"]
    gate = association.AssociationConfig().gate
    assert -8.0 < closing["smallest log-likelihood inside the gate"] < -3.5
    edge = -0.5 * gate - 0.5 * np.log(np.linalg.det(2 * closing_log.Q)) - np.log(2 * np.pi)
    assert -5.0 < edge < -3.5  # the answer's bound, for a landmark seen once (S about 2 Q)
    # Where p0 decides (a much wider gate), a too small p0 merges clutter into landmarks: a smaller map.
    wide, wide_small = closing["wide gate"], closing["wide gate, log p0 = -20"]
    assert wide_small["absorbed"] > 1.5 * wide["absorbed"] and wide_small["all"] < wide["all"]


def test_q3_misses_out_of_view_delete_the_map_and_one_miss_is_weak_evidence(closing):
    base = closing["as above"]
    blind = closing["misses out of view"]
    assert blind["confident"] < 0.3 * base["confident"] and blind["matched"] < 0.3 * base["matched"]
    hasty = closing["removed after one miss"]
    assert hasty["confident"] < base["confident"] - 5 and hasty["matched"] < base["matched"] - 5
    assert closing["no existence (miss = 0)"]["all"] > 3 * base["all"]


def test_the_existence_numbers_of_the_text_and_its_demo():
    ex = association.ExistenceConfig()
    pose, mu = np.zeros((1, 3)), np.array([[[5.0, 1.0], [4.0, -1.5]]])
    args = (9.0, np.pi, ex.hit, ex.miss, ex.remove_below, ex.max_odds)
    # A phantom seen once (log-odds 0, then its hit) is gone after five scans in view.
    odds, exists = association.update_existence(pose, mu[:, 1:], np.ones((1, 1), bool), np.zeros((1, 1)),
                                                np.ones((1, 1), bool), *args)
    for scan in range(1, 6):
        odds, exists = association.update_existence(pose, mu[:, 1:], exists, odds, np.zeros((1, 1), bool), *args)
        assert bool(exists[0, 0]) == (scan < 5), scan
    # A real post detected with probability 0.85 gains about 0.8 per scan.
    assert abs(0.85 * ex.hit + 0.15 * ex.miss - 0.8) < 0.02
    # The demo: 40 scans of a real post (85 %) and a phantom seen in the first scan only.
    rng = np.random.default_rng(7)
    ex_e, lo_e = np.array([[True, True]]), np.zeros((1, 2))
    for k in range(40):
        seen = np.array([[rng.random() < 0.85, k == 0]])
        lo_e, ex_e = association.update_existence(pose, mu, ex_e, lo_e, seen & ex_e, *args)
        if k == 5:
            assert not ex_e[0, 1] and ex_e[0, 0]
    assert ex_e[0, 0] and lo_e[0, 0] == ex.max_odds


def test_the_gate_holds_99_9_percent_of_correct_pairings():
    gate = association.AssociationConfig().gate
    assert abs(gate - 13.8) < 0.05
    rng = np.random.default_rng(0)
    S = np.array([[0.03, 0.004], [0.004, 0.002]])
    nu = rng.multivariate_normal(np.zeros(2), S, 400_000)
    d2 = np.einsum("ki,ij,kj->k", nu, np.linalg.inv(S), nu)
    assert 0.0008 < np.mean(d2 > gate) < 0.0012


def test_the_demos_the_uncertain_landmark_claims_more_space_and_a_larger_p0_trusts_less():
    gate, Q_demo = association.AssociationConfig().gate, np.diag([0.1**2, 0.02**2])
    # The Mahalanobis demo: the uncertain landmark (orange, 1) claims more of the plane, also beyond the bisector.
    lm = np.array([[[5.0, -0.6], [5.0, 0.6]]])
    Sig = np.array([[np.eye(2) * 0.02**2, np.diag([0.3**2, 0.5**2])]])
    gx, gy = np.meshgrid(np.linspace(3.5, 6.5, 121), np.linspace(-1.8, 2.2, 161))
    z_grid = range_bearing(np.zeros(3), np.column_stack([gx.ravel(), gy.ravel()]))
    ll, _ = association.association_log_likelihoods(np.zeros((1, 3)), lm, Sig, np.ones((1, 2), bool), z_grid, Q_demo, gate)
    pick = np.where(np.isfinite(ll[0]).any(axis=1), np.argmax(ll[0], axis=1), -1)
    assert np.sum(pick == 1) > 3 * np.sum(pick == 0)
    assert np.any((pick == 1) & (gy.ravel() < 0))  # not the perpendicular bisector (y = 0)
    # The decision demo: the region of known landmarks shrinks as p0 grows.
    lm = np.array([[[6.0, -0.5], [6.0, 0.5]]])
    Sig = np.tile(np.eye(2) * 0.1**2, (1, 2, 1, 1))
    gx, gy = np.meshgrid(np.linspace(4.5, 7.5, 121), np.linspace(-1.6, 1.6, 129))
    z_grid = range_bearing(np.zeros(3), np.column_stack([gx.ravel(), gy.ravel()]))
    ll, _ = association.association_log_likelihoods(np.zeros((1, 3)), lm, Sig, np.ones((1, 2), bool), z_grid, Q_demo, gate)
    known = [np.sum(association.associate(ll.reshape(-1, 1, 2), lp0)[:, 0] >= 0) for lp0 in (-12.0, -4.0, 0.0)]
    assert known[0] >= known[1] > known[2] > 0


def test_the_ambiguous_world_is_as_the_text_describes(closing_log):
    log = closing_log
    d = np.linalg.norm(log.landmark_xy[:, None] - log.landmark_xy[None], axis=-1)
    d[d == 0] = np.inf
    nearest = d.min(axis=1)
    assert np.sum((nearest >= 0.6) & (nearest <= 1.5)) >= 32  # 16 pairs, and a few single posts
    clutter = np.array([np.sum(log.obs_id[log.obs_index[k]:log.obs_index[k + 1]] < 0) for k in range(log.n_steps)])
    assert abs(clutter.mean() - 1.5) < 0.2
    z_hat = range_bearing(log.truth[:, None, :], log.landmark_xy[None])
    in_view = (z_hat[..., 0] <= log.max_range) & (np.abs(z_hat[..., 1]) <= 0.5 * log.fov)
    seen = np.zeros_like(in_view)
    real = log.obs_id >= 0
    col = {int(i): j for j, i in enumerate(log.landmark_id)}
    seen[log.obs_step()[real], [col[int(i)] for i in log.obs_id[real]]] = True
    assert abs(seen[in_view].mean() - 0.85) < 0.04  # a post in view is missed about 15 % of the time


def test_only_the_last_seconds_hold_different_association_hypotheses(short_log):
    """'Which particle believed what': the final particles share their history except for the last seconds."""
    log = short_log
    _, _, _, assoc = lesson3.run_filter(log, 30, np.random.default_rng(0))
    same = np.all(assoc == assoc[0], axis=0)
    t = log.t[log.obs_step()]
    assert not same.all() and t[~same].min() > log.t[-1] - 5.0


def test_the_assignment_solver_takes_infinite_costs_and_refuses_nan():
    cost = np.array([[1.0, np.inf, 10.0, np.inf], [2.0, np.inf, np.inf, 10.0]])  # landmarks 0, 1; two "new" columns
    rows, cols = linear_sum_assignment(cost)
    assert np.isfinite(cost[rows, cols]).all()
    with pytest.raises(ValueError):
        linear_sum_assignment(np.array([[np.nan, 1.0], [1.0, 2.0]]))
