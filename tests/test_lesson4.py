"""Lesson 4 (landmark detection): the hidden checks, the built notebooks, and grading them.

The lesson's functions are the kit's detector (solutions.detection), tested in test_detection.py.

As for lesson 3, the hidden checks are tested twice: in this process against
every realistic mistake (the checks get the notebook's functions in a
namespace, as in a notebook), and through the real pipeline (nbgrader builds,
releases and autogrades a few submissions, among them two that each combine
mistakes of several tasks: each mistake costs exactly its own task's cells).
"""

from __future__ import annotations

import inspect
import time
from pathlib import Path

import nbformat
import pytest

from _course_fixtures import built_course, graded_course, register_lesson
from _grading import assert_feedback_hides_hidden_tests, assert_full_marks, assert_zero_on_every_task, lost_cells
from _notebooks import execute_notebook, function_body, notebook_problems
from autograder.checks import lesson4 as hidden
from autograder.lessons import get_lesson
from autograder.notebooks import build_notebook
from sim.course.checks import CheckFailed
from solutions import detection

LESSON = "lesson4"
NOTEBOOK = "lesson4_landmark_detection"

#: Realistic mistakes: (name, [(solution cell, old, new), ...], test cells expected to lose their points).
MUTANTS = {
    "fixed_jump_threshold": (
        [("find_breaks", "config.jump_abs + config.jump_rel * np.fmin(r, nxt)", "config.jump_abs")],
        {"segments_breaks"},
    ),
    "no_wrap_at_the_seam": (
        [("segment_scan", "order = (first + np.arange(B)) % B", "order = np.arange(B)")],
        {"segments_ring"},
    ),
    "fit_returns_the_centroid": (
        [("fit_circle_kasa", "centre = c[..., 0, :] + ab", "centre = c[..., 0, :]")],
        {"kasa_exact", "kasa_noisy"},
    ),
    "radius_and_centre_swapped": (
        [("fit_circle_kasa", "return centre, radius", "return radius, centre")],
        {"kasa_exact", "kasa_noisy"},
    ),
    "prior_ignored": (
        [("refine_circle", "P[2, 2] = 1.0 / s_R**2", "P[2, 2] = 0.0")],
        {"refine_prior"},
    ),
    "walls_not_rejected": (
        [("classify_segment", "~np.isfinite(rss) | (rss_line - rss < config.straight_chi2 * s2)", "~np.isfinite(rss)")],
        {"reject_walls", "accept_posts"},  # other rules catch most wall pieces, but not as the first rule
    ),
    "bearing_off": (
        [("circle_measurement", "wrap_angle(np.arctan2(y, x))", "wrap_angle(np.arctan2(x, y))")],
        {"measurement_values"},
    ),
    "covariance_not_propagated": (
        [("circle_measurement", "Q = G @ P @ np.swapaxes(G, -1, -2)", "Q = P")],
        {"measurement_values", "measurement_cov"},  # the public self-check (run by both) tests Q too
    ),
    "segments_not_taken_modulo_b": (
        [("detect", "p = points[np.arange(start, stop) % B]", "p = points[start:stop]")],
        {"detect_synthetic"},
    ),
}

#: Submissions graded through nbgrader: mistakes of different tasks combined (each loses only its own cells).
COMBINED = {
    "mix-a": ["no_wrap_at_the_seam", "fit_returns_the_centroid", "walls_not_rejected", "bearing_off"],
    "mix-b": ["fixed_jump_threshold", "prior_ignored", "covariance_not_propagated"],
}
AUTO = {c for cells in hidden.TASKS.values() for c in cells}
MANUAL = {"q1_algebraic_fit", "q2_threshold", "q3_raw_data"}
SOLUTION_CELLS = ("provided_config", "find_breaks", "segment_scan", "fit_circle_kasa", "refine_circle",
                  "provided_shapes", "provided_screen", "classify_segment", "circle_measurement", "detect", "provided_log")

register_lesson(LESSON, NOTEBOOK, {name: ([e for m in ms for e in MUTANTS[m][0]], set().union(*(MUTANTS[m][1] for m in ms)))
                                   for name, ms in COMBINED.items()}, prefix="l4-")


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    return graded_course(tmp_path_factory, LESSON)


# --------------------------------------- the hidden checks, in this process
def _cells():
    nb = build_notebook(get_lesson(LESSON).source, LESSON)
    return {c.metadata["nbgrader"]["grade_id"]: c.source for c in nb.cells if "nbgrader" in c.metadata}, nb


def _namespace(edits=()) -> dict:
    """The notebook's namespace after its imports, provided cells and (possibly mistaken) solution cells."""
    cells, nb = _cells()
    setup = nb.cells[1].source
    setup = setup[: setup.index("log = load_log")]
    ns: dict = {}
    exec(compile(setup, "<imports>", "exec"), ns)
    for gid in SOLUTION_CELLS:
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
        if test_id == "detect_heldout":
            continue  # needs the course tree: see below
        try:
            check(ns)
        except CheckFailed as e:
            out[test_id] = str(e)
    return out


def test_the_reference_passes_every_hidden_check():
    t0 = time.perf_counter()
    assert _lost(_namespace()) == {}
    print(f"lesson 4 hidden checks (without the held-out log): {time.perf_counter() - t0:.1f} s")


@pytest.mark.parametrize("mistake", sorted(MUTANTS))
def test_each_mistake_loses_exactly_its_tasks_cells_with_a_message(mistake):
    edits, expected = MUTANTS[mistake]
    lost = _lost(_namespace(edits))
    assert set(lost) == expected
    task = next(t for t, ids in hidden.TASKS.items() if expected <= set(ids))
    assert expected <= set(hidden.TASKS[task])
    for msg in lost.values():
        assert 30 < len(msg) < 400 and "Traceback" not in msg


def test_heldout_check_passes_the_reference_and_fails_detectors_that_keep_walls_or_measure_the_centroid(course, monkeypatch):
    monkeypatch.setenv("FASTSLAM_COURSE_ROOT", str(course))
    hidden.detect_heldout(_namespace())
    # classify_segment is swapped for the reference inside the check: the mistakes must be in detect itself.
    walls = _namespace([("detect", 'if classify_segment(p, fit.centre, fit.radius, fit.rss, config, sigma) == "":',
                         "if np.isfinite(fit.rss):")])
    with pytest.raises(CheckFailed, match="precision"):
        hidden.detect_heldout(walls)
    centroid = _namespace([("detect", "z, Q = circle_measurement(fit.centre, fit.cov)",
                            "z, Q = circle_measurement(p.mean(axis=0), fit.cov)")])
    with pytest.raises(CheckFailed, match="centre error"):
        hidden.detect_heldout(centroid)


# ------------------------------------------------- the built notebooks
STUDENT = {"find_breaks": detection.find_breaks, "segment_scan": detection.segment_scan,
           "fit_circle_kasa": detection.fit_circle_kasa, "refine_circle": detection.refine_circle,
           "classify_segment": detection.classify_segment, "circle_measurement": detection.circle_measurement,
           "detect": detection.detect}
PROVIDED = ("provided_config", "provided_shapes", "provided_screen", "provided_log", "provided_lesson1", "provided_lesson3")


def test_solution_and_provided_cells_come_from_the_reference():
    cells, nb = _cells()
    for name, fn in STUDENT.items():
        assert function_body(fn) in cells[name] and "### BEGIN SOLUTION" in cells[name], name
    for fn in (detection.DetectorConfig, detection.fit_circle, detection.fit_segment, detection.screen_segments,
               detection.detect_log):
        assert inspect.getsource(fn).strip() in "\n".join(cells[g] for g in PROVIDED)
    meta = {c.metadata["nbgrader"]["grade_id"]: c.metadata["nbgrader"] for c in nb.cells if "nbgrader" in c.metadata}
    assert all(meta[g]["locked"] and not meta[g]["solution"] and not meta[g]["grade"] for g in PROVIDED)
    tests = {g for g, m in meta.items() if m["grade"] and g not in MANUAL}
    assert tests == AUTO and sum(meta[g]["points"] for g in AUTO) == 14


def test_release_has_stubs_provided_code_and_no_solution_or_hidden_test(course):
    nb = nbformat.read(course / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in STUDENT.values():
        assert function_body(fn) not in text
    assert "def fit_segment" in text and "def run_filter" in text and "class DetectorConfig" in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == len(STUDENT) and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON / "data" / "lidar.npz").is_file()
    assert not list((course / "release" / LESSON).rglob("heldout*"))
    heldout = course / "autograder_data" / LESSON / "heldout.json"
    print(heldout.read_text())


def test_instructor_notebook_runs_top_to_bottom_within_a_minute(course):
    nb, seconds = execute_notebook(course / "source" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                       if o.output_type == "stream" and o.name == "stdout")
    assert stdout.count("[ok]") == 7 and "[not yet]" not in stdout and "[stopped]" not in stdout
    assert "your detector" in stdout and "idealised landmark sensor" in stdout
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {}))
    assert images >= 6
    print(f"lesson 4 instructor notebook: {seconds:.1f} s")
    print("\n".join(l for l in stdout.splitlines() if "trajectory error" in l))


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "stream")
    assert stdout.count("[not yet]") >= 7


# ------------------------------------------------------------- grading
def test_reference_submissions_score_full_marks(graded):
    assert_full_marks(graded[1], ("l4-instructor", "l4-good-student"), AUTO, MANUAL, 14)


def test_unchanged_release_scores_zero_on_every_task(graded):
    assert_zero_on_every_task(graded[1], "l4-release", hidden.TASKS)


@pytest.mark.parametrize("name", sorted(COMBINED))
def test_combined_mistakes_lose_exactly_their_tasks_cells(graded, name):
    expected = set().union(*(MUTANTS[m][1] for m in COMBINED[name]))
    assert lost_cells(graded[1]["cells"][f"l4-mut-{name}"], AUTO) == expected


def test_feedback_pages_hide_the_hidden_tests(graded):
    assert_feedback_hides_hidden_tests(graded[0], graded[1], LESSON, "l4-")
