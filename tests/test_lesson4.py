"""Lesson 4 (landmark detection): the built notebooks, grading them, and the claims of the lesson's text and answers.

The lesson's functions are the kit's detector (solutions.detection), tested in test_detection.py. The
mistake catalogue (tests/mistakes/lesson4.py, run by test_mistakes.py) tests the hidden checks in this
process against every realistic mistake; here the real pipeline (nbgrader builds, releases and
autogrades a few submissions, among them two that each combine catalogued mistakes of several tasks:
each mistake costs exactly its own task's cells) grades what needs the course tree, the held-out
test ``detect_heldout`` among them.
"""

from __future__ import annotations

import inspect
from dataclasses import replace
from pathlib import Path

import nbformat
import numpy as np
import pytest

from _course_fixtures import built_course, graded_course, register_lesson
from _grading import assert_feedback_hides_hidden_tests, assert_full_marks, assert_zero_on_every_task, lost_cells
from _notebooks import execute_notebook, function_body, notebook_problems
from autograder.checks import lesson4 as hidden
from mistakes.lesson4 import HARNESS, MISTAKES
from sim.course.checks import CheckFailed
from sim.course.checks import lesson4 as scenes
from sim.geometry import range_bearing
from sim.log import load_log
from sim.metrics import ate, log_detection_metrics, map_error
from solutions import detection
from solutions.association import AssociationConfig, ExistenceConfig
from solutions.lesson3 import run_filter

LESSON = "lesson4"
NOTEBOOK = "lesson4_landmark_detection"

#: Submissions graded through nbgrader: catalogued mistakes of different tasks combined (each loses only its own cells).
COMBINED = {
    "mix-a": ["no_wrap_at_the_seam", "fit_returns_the_centroid", "rules_out_of_order", "bearing_arguments_swapped"],
    "mix-b": ["fixed_jump_threshold", "in_front_inverted", "covariance_not_propagated"],
}
#: Catalogued mistakes that the held-out test (skipped by the catalogue's harness) also sees: posts rejected.
HELDOUT_SEES = {"in_front_inverted"}
AUTO = {c for cells in hidden.TASKS.values() for c in cells}
MANUAL = {"q1_algebraic_fit", "q2_threshold", "q3_raw_data"}
POINTS = 11


def _expected(names: list[str]) -> set[str]:
    lost = set().union(*(MISTAKES[m].loses for m in names))
    return lost | ({"detect_heldout"} if HELDOUT_SEES & set(names) else set())


register_lesson(LESSON, NOTEBOOK, {name: ([e for m in ms for e in MISTAKES[m].edits], _expected(ms))
                                   for name, ms in COMBINED.items()}, prefix="l4-")


@pytest.fixture(scope="session")
def course(tmp_path_factory) -> Path:
    return built_course(tmp_path_factory)


@pytest.fixture(scope="session")
def graded(tmp_path_factory):
    return graded_course(tmp_path_factory, LESSON)


# --------------------------------------- the held-out check, in this process
def test_heldout_check_passes_the_reference_and_fails_a_classifier_that_keeps_walls_or_rejects_posts(course, monkeypatch):
    monkeypatch.setenv("FASTSLAM_COURSE_ROOT", str(course))
    hidden.detect_heldout(HARNESS.namespace())
    keeps_walls = HARNESS.namespace([("classify_segment", 'return str(verdict) if verdict.ndim == 0 else verdict',
                                      'return ""')])
    with pytest.raises(CheckFailed, match="precision"):
        hidden.detect_heldout(keeps_walls)
    with pytest.raises(CheckFailed, match="recall"):
        hidden.detect_heldout(HARNESS.namespace(MISTAKES["in_front_inverted"].edits))


# ------------------------------------------------- the built notebooks
STUDENT = {"find_breaks": detection.find_breaks, "fit_circle_kasa": detection.fit_circle_kasa,
           "classify_segment": detection.classify_segment, "circle_measurement": detection.circle_measurement}
PROVIDED = ("provided_config", "provided_segments", "provided_shapes", "provided_screen", "provided_detect",
            "provided_log", "provided_lesson1", "provided_lesson3")


def test_solution_and_provided_cells_come_from_the_reference():
    cells, nb = HARNESS.cells(), HARNESS.notebook
    for name, fn in STUDENT.items():
        assert function_body(fn) in cells[name] and "### BEGIN SOLUTION" in cells[name], name
    for fn in (detection.DetectorConfig, detection.segment_scan, detection.refine_circle, detection.fit_circle,
               detection.fit_segment, detection.screen_segments, detection.detect, detection.detect_log):
        assert inspect.getsource(fn).strip() in "\n".join(cells[g] for g in PROVIDED)
    meta = {c.metadata["nbgrader"]["grade_id"]: c.metadata["nbgrader"] for c in nb.cells if "nbgrader" in c.metadata}
    assert all(meta[g]["locked"] and not meta[g]["solution"] and not meta[g]["grade"] for g in PROVIDED)
    assert {g for g, m in meta.items() if m["solution"] and not m["grade"]} == set(STUDENT)
    tests = {g for g, m in meta.items() if m["grade"] and g not in MANUAL}
    assert tests == AUTO and sum(meta[g]["points"] for g in AUTO) == POINTS


def test_release_has_stubs_provided_code_and_no_solution_or_hidden_test(course):
    nb = nbformat.read(course / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    text = "\n".join(c.source for c in nb.cells)
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "autograder" not in text
    for fn in STUDENT.values():
        assert function_body(fn) not in text
    for provided in ("def segment_scan", "def refine_circle", "def fit_segment", "def detect(", "def run_filter",
                     "class DetectorConfig"):
        assert provided in text
    stubs = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code"]
    assert len(stubs) == len(STUDENT) and all("raise NotImplementedError()" in c.source for c in stubs)
    assert (course / "release" / LESSON / "data" / "lidar.npz").is_file()
    assert not list((course / "release" / LESSON).rglob("heldout*"))


def test_instructor_notebook_runs_top_to_bottom(course):
    nb, seconds = execute_notebook(course / "source" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs
                       if o.output_type == "stream" and o.name == "stdout")
    assert stdout.count("[ok]") == 5 and "[not yet]" not in stdout and "[stopped]" not in stdout
    assert "your detector" in stdout and "idealised landmark sensor" in stdout
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {}))
    assert images >= 6
    print(f"lesson 4 instructor notebook: {seconds:.1f} s")  # the figure is the benchmark's: no wall-clock assertion
    print("\n".join(line for line in stdout.splitlines() if "trajectory error" in line))


def test_released_notebook_runs_without_any_error(course):
    nb, _ = execute_notebook(course / "release" / LESSON / f"{NOTEBOOK}.ipynb")
    assert notebook_problems(nb) == []
    stdout = "\n".join(o.text for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "stream")
    assert stdout.count("[not yet]") >= 5


# ------------------------------------------------------------- grading
def test_reference_submissions_score_full_marks(graded):
    assert_full_marks(graded[1], ("l4-instructor", "l4-good-student"), AUTO, MANUAL, POINTS)


def test_unchanged_release_scores_zero_on_every_task(graded):
    assert_zero_on_every_task(graded[1], "l4-release", hidden.TASKS)


@pytest.mark.parametrize("name", sorted(COMBINED))
def test_combined_mistakes_lose_exactly_their_tasks_cells(graded, name):
    assert lost_cells(graded[1]["cells"][f"l4-mut-{name}"], AUTO) == _expected(COMBINED[name])


def test_feedback_pages_hide_the_hidden_tests(graded):
    assert_feedback_hides_hidden_tests(graded[0], graded[1], LESSON, "l4-")


# ------------------------------------------- the claims of the lesson's text and model answers
def _demo_fits(iterations: int = 4):
    """The lesson's demo (seed 3): 300 noisy scans of a post of radius 0.2 m at 4 m, Kasa's fit and the geometric one."""
    rng = np.random.default_rng(3)
    config, sigma = detection.DetectorConfig(), scenes.SIGMA
    r_exact, _ = scenes.cast_scan([(4.0, 0.0, 0.2)])
    on = np.flatnonzero(np.isfinite(r_exact))
    out = []
    for _ in range(300):
        p = detection.scan_points(scenes.ANGLES[on], r_exact[on] + sigma * rng.standard_normal(on.size))
        c0, R0 = detection.fit_circle_kasa(p)
        fit = detection.fit_circle(p, sigma=sigma, radius_prior=config.radius_prior, algebraic="kasa")
        c4 = detection.refine_circle(p, c0, R0, sigma=sigma, radius_prior=config.radius_prior, iterations=iterations)[0]
        c50 = detection.refine_circle(p, c0, R0, sigma=sigma, radius_prior=config.radius_prior, iterations=50)[0]
        out.append((*c0, R0, *fit.centre, fit.radius, np.hypot(*(c4 - c50))))
    return on.size, np.array(out)


def test_the_demo_and_q1_kasa_is_biased_towards_small_circles_and_a_good_start():
    n_beams, f = _demo_fits()
    assert n_beams == 5  # "hit by 5 beams"
    kasa_c, kasa_R, geo_c, geo_R = f[:, :2], f[:, 2], f[:, 3:5], f[:, 5]
    assert np.median(kasa_R) < 0.9 * 0.2                               # the radius biased low
    assert abs(np.median(geo_R) - 0.2) < 0.01                          # the geometric fit is not
    assert np.mean(kasa_c[:, 0]) < np.mean(geo_c[:, 0]) - 0.015         # pulled towards the points (the sensor)
    assert np.std(kasa_c[:, 0]) > 1.3 * np.std(geo_c[:, 0])             # scatters more along the beam
    assert np.hypot(*(np.mean(geo_c, axis=0) - [4.0, 0.0])) < 0.01      # the geometric fit is centred on the truth
    assert np.percentile(f[:, 6], 95) < 1e-3                            # 4 iterations: within 1 mm in 95% of the fits


def test_q1_the_algebraic_residual_is_about_2R_times_the_distance_and_a_line_has_no_circle():
    rng = np.random.default_rng(0)
    R, d = rng.uniform(0.1, 2.0, 50), rng.uniform(-1e-3, 1e-3, 50)
    algebraic = (R + d) ** 2 - R**2                                     # x^2 + y^2 - 2ax - 2by - k at distance d
    assert np.allclose(algebraic / (2 * R * d), 1.0, atol=0.01)
    centre, radius = detection.fit_circle_kasa(scenes.arc_points((2.0, 1.0), 0.3, 1.0, 6))
    assert np.allclose(centre, (2.0, 1.0)) and np.isclose(radius, 0.3)  # exact for points on a circle
    y = np.linspace(-0.3, 0.3, 8)                                       # a 0.6 m piece of wall at 3 m
    centred = np.stack([np.zeros(8), y - y.mean(), np.ones(8)], axis=-1)  # Kasa's rows [x, y, 1]
    assert np.linalg.matrix_rank(centred) == 2                          # singular: no circle fits a line
    radii = [detection.fit_circle_kasa(np.stack([3.0 + 0.02 * rng.standard_normal(8), y], -1))[1] for _ in range(50)]
    assert np.percentile(radii, 10) < 0.3 and np.percentile(radii, 90) > 0.6  # the noise decides: 0.2 to 0.8 m


def test_the_text_without_the_prior_a_post_hit_by_three_beams_can_have_any_radius_and_centre():
    rng = np.random.default_rng(7)
    r_exact, _ = scenes.cast_scan([(7.0, 0.0, 0.2)])
    on = np.flatnonzero(np.isfinite(r_exact))
    assert on.size == 3
    error, radius = {}, {}
    for prior in (None, detection.DetectorConfig().radius_prior):
        arcs = [detection.scan_points(scenes.ANGLES[on], r_exact[on] + scenes.SIGMA * rng.standard_normal(3))
                for _ in range(200)]
        fits = [detection.fit_circle(p, sigma=scenes.SIGMA, radius_prior=prior, algebraic="kasa") for p in arcs]
        error[prior] = np.percentile([np.hypot(*(f.centre - [7.0, 0.0])) for f in fits], 90)
        radius[prior] = np.diff(np.percentile([f.radius for f in fits], [10, 90]))[0]
    prior = detection.DetectorConfig().radius_prior
    assert error[None] > 4 * error[prior] and radius[None] > 3 * radius[prior]


def test_the_text_and_q2_the_step_between_beams_grows_with_range():
    assert np.isclose(np.radians(1.0) * 1.0, 0.017, atol=5e-4) and np.isclose(np.radians(1.0) * 10.0, 0.17, atol=5e-3)
    r, _ = scenes.cast_scan((), [scenes.wall_segment(2.0, 0.0, 30.0)])  # a wall, seen ever more slanted
    ahead = np.flatnonzero(np.abs(scenes.ANGLES) < np.radians(70))
    steps, ranges = np.abs(np.diff(r[ahead])), np.minimum(r[ahead][1:], r[ahead][:-1])
    assert np.all(np.diff(steps[ranges.argsort()]) > -1e-9) and steps.max() > 10 * steps.min()


def test_the_noise_experiment_an_honest_q_gives_a_mean_nees_of_about_2_and_a_inverse_alone_is_too_large():
    rng = np.random.default_rng(11)  # the notebook's experiment, with the reference detector
    config, sigma = detection.DetectorConfig(), scenes.SIGMA
    r_exact, _ = scenes.cast_scan([(4.0, 1.0, 0.2)])
    zs, Qs, Qs_isotropic = [], [], []
    for _ in range(500):
        rr = np.where(np.isfinite(r_exact), r_exact + sigma * rng.standard_normal(r_exact.shape), np.inf)
        z, Q, _, seg = detection.detect(scenes.ANGLES, rr, config, sigma=sigma)
        if len(z) == 1:
            zs.append(z[0])
            Qs.append(Q[0])
            p = detection.scan_points(scenes.ANGLES, rr)[np.arange(*seg[0]) % scenes.ANGLES.size]
            fit = detection.fit_circle(p, sigma=sigma, radius_prior=config.radius_prior, iterations=config.iterations,
                                       algebraic=config.algebraic, cos2_floor=config.cos2_floor, range_noise=False)
            Qs_isotropic.append(detection.circle_measurement(fit.centre, fit.cov)[1])  # from A^-1 alone
    nu = np.array(zs) - range_bearing(np.zeros(3), np.array([4.0, 1.0]))
    nees = lambda Q: np.mean(np.einsum("ni,nij,nj->n", nu, np.linalg.inv(np.array(Q)), nu))  # noqa: E731
    assert len(zs) > 450 and 1.6 < nees(Qs) < 2.5
    assert nees(Qs_isotropic) < 1.5  # the full range noise on every point: Q too large


@pytest.fixture(scope="module")
def lidar_log(course):
    return load_log(course / "source" / LESSON / "data" / "lidar.npz")


def test_q2_a_fixed_threshold_too_small_cuts_too_large_merges(lidar_log):
    log, config = lidar_log.head(300), detection.DetectorConfig()
    def per_scan(c):
        return np.mean([len(detection.segment_scan(r, c, circular=True)) for r in log.scans.ranges[::10]])

    default = log_detection_metrics(detection.detect_log(log, config))
    small_config = replace(config, jump_abs=0.1, jump_rel=0.0)
    small = log_detection_metrics(detection.detect_log(log, small_config))
    large = log_detection_metrics(detection.detect_log(log, replace(config, jump_abs=1.5, jump_rel=0.0)))
    assert per_scan(small_config) > 2 * per_scan(config)                # many more pieces
    assert small.precision < default.precision - 0.05 and small.recall < default.recall - 0.03
    near, far = slice(0, 2), slice(2, None)                             # bins below and beyond 4 m
    assert small.bins[2] == 4.0
    loss = lambda a, b, s: np.nanmean(a[s] - b[s])  # noqa: E731
    assert loss(default.bin_recall, small.bin_recall, far) > loss(default.bin_recall, small.bin_recall, near)
    assert loss(default.bin_precision, small.bin_precision, far) > loss(default.bin_precision, small.bin_precision, near)
    assert large.recall < default.recall - 0.1 and large.precision >= default.precision - 0.01


def test_q3_slam_on_the_detections_against_the_idealised_sensor(lidar_log):
    """The notebook's closing experiment (15 particles, seed 0) with the reference detector and filter."""
    log = lidar_log
    detected = detection.detect_log(log, detection.DetectorConfig(), detector=detection.detect)
    m = log_detection_metrics(detected)
    assert 0.02 <= m.median_error <= 0.03                                  # "2 to 3 cm"
    assert np.allclose(np.sqrt(np.diag(log.Q)), [0.1, np.radians(1.0)])    # the idealised sensor's noise
    assert 0.95 < m.precision < 0.995                                      # about 2% are no posts
    assert m.bin_recall[3] < m.bin_recall[0]                               # found less often far away
    assert detected.n_observations < log.n_observations
    sd = np.sqrt(detection.detection_covariances(detected)[:, 0, 0])
    assert 4 < np.percentile(sd, 90) / np.percentile(sd, 10) < 7           # "a factor of 5"
    assert np.allclose(detected.Q, np.median(detection.detection_covariances(detected), axis=0))  # one Q, the median
    da, existence = AssociationConfig(), ExistenceConfig()
    out = {}
    for name, L in (("idealised", log), ("detector", detected)):
        est, _, (_, log_w, mu, _, exists, odds), _ = run_filter(L, 15, np.random.default_rng(0), da, existence)
        best = int(np.argmax(log_w))
        confident = exists[best] & (odds[best] >= existence.confirm)
        out[name] = (ate(est, log.truth).rmse_xy, map_error(mu[best][confident], log.landmark_xy, max_distance=1.0),
                     int(confident.sum()))
    (ate_i, map_i, n_i), (ate_d, map_d, n_d) = out["idealised"], out["detector"]
    assert ate_d < 0.7 * ate_i and map_d.rmse < 0.7 * map_i.rmse           # better: about half the error
    assert n_d < n_i                                                       # fewer landmarks in the map
