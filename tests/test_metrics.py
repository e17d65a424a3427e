"""Properties of sim.metrics: trajectory, map, consistency and repeated-run metrics."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import chi2

from sim.geometry import wrap_angle
from sim.metrics import (
    RunSummary,
    apply_transform,
    ate,
    distinct_ancestors,
    format_table,
    map_error,
    nees,
    nees_bounds,
    nees_summary,
    particle_mean_cov,
    rigid_alignment,
    rpe,
    summarize_runs,
)


def rotation(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


@pytest.fixture
def truth() -> np.ndarray:
    """A wiggly loop that crosses the +-pi heading seam several times."""
    s = np.linspace(0.0, 4.0 * np.pi, 200)
    x = 5.0 * np.cos(s) + 0.3 * np.sin(5 * s)
    y = 3.0 * np.sin(s)
    theta = wrap_angle(np.arctan2(np.gradient(y), np.gradient(x)))
    return np.stack([x, y, theta], axis=1)


# ----------------------------------------------------------------------- ATE
def test_ate_of_trajectory_against_itself_is_zero(truth):
    e = ate(truth, truth)
    assert e.rmse_xy == 0.0 and e.rmse_theta == 0.0 and e.max_xy == 0.0 and e.final_xy == 0.0
    assert e.n == e.n_theta == len(truth)
    np.testing.assert_array_equal(e.R, np.eye(2))
    e = ate(truth, truth, align="rigid")
    assert e.rmse_xy < 1e-12 and e.rmse_theta < 1e-12


def test_ate_of_rigidly_moved_copy(truth):
    phi, t = 0.4, np.array([2.0, -1.0])
    moved = apply_transform((rotation(phi), t), truth)
    before = ate(moved, truth)
    expected = np.sqrt(np.mean(np.sum((moved[:, :2] - truth[:, :2]) ** 2, axis=1)))
    assert before.rmse_xy == pytest.approx(expected, rel=1e-12)
    assert before.rmse_theta == pytest.approx(phi, abs=1e-12)  # seam crossings wrapped
    after = ate(moved, truth, align="rigid")
    assert after.rmse_xy < 1e-9 and after.rmse_theta < 1e-9 and after.max_xy < 1e-9
    # the alignment is the inverse motion
    np.testing.assert_allclose(after.R, rotation(-phi), atol=1e-12)
    np.testing.assert_allclose(after.apply(moved), np.column_stack([truth[:, :2], wrap_angle(truth[:, 2])]), atol=1e-9)


def test_ate_pure_translation_gives_the_offset(truth):
    e = ate(truth + [3.0, 4.0, 0.0], truth)
    assert e.rmse_xy == pytest.approx(5.0) and e.max_xy == pytest.approx(5.0) and e.final_xy == pytest.approx(5.0)
    assert e.rmse_theta == pytest.approx(0.0, abs=1e-12)


def test_ate_heading_difference_across_seam():
    gt = np.array([[0.0, 0.0, np.pi - 0.01], [1.0, 0.0, -np.pi + 0.02]])
    est = np.array([[0.0, 0.0, -np.pi + 0.01], [1.0, 0.0, np.pi - 0.02]])
    e = ate(est, gt)
    assert e.rmse_theta == pytest.approx(np.sqrt((0.02**2 + 0.04**2) / 2))
    np.testing.assert_allclose(e.errors_theta, [0.02, -0.04], atol=1e-12)


def test_ate_with_nan_truth(truth):
    gt = truth.copy()
    gt[10:20] = np.nan  # unknown poses
    gt[50:, 2] = np.nan  # position-only from step 50
    est = truth + [0.1, 0.0, 0.05]
    e = ate(est, gt)
    assert e.n == len(truth) - 10 and e.n_theta == 40
    assert e.rmse_xy == pytest.approx(0.1) and e.rmse_theta == pytest.approx(0.05)
    assert np.isnan(e.errors_xy[10:20]).all() and np.isnan(e.errors_theta[50:]).all()
    # GPS-only truth: no heading error at all
    gps = truth.copy()
    gps[:, 2] = np.nan
    e = ate(est, gps, align="rigid")
    assert np.isnan(e.rmse_theta) and e.n_theta == 0 and e.n == len(truth)
    # where the truth is unknown the estimate does not matter (and raises no warning)
    wild = est.copy()
    wild[10:20] = np.inf
    assert ate(wild, gt, align="rigid").rmse_xy == pytest.approx(ate(est, gt, align="rigid").rmse_xy)
    # an estimate with a hole where the truth is known is a bug, not a gap
    bad = est.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="step 3"):
        ate(bad, gt)
    with pytest.raises(ValueError, match="no step"):
        ate(est, np.full_like(gt, np.nan))


def test_ate_validates_inputs(truth):
    with pytest.raises(ValueError, match="same number of steps"):
        ate(truth[:-1], truth)
    with pytest.raises(ValueError, match="shape"):
        ate(truth[:, :1], truth)
    with pytest.raises(ValueError, match="align"):
        ate(truth, truth, align="similarity")


def test_rigid_alignment_recovers_transform():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(30, 2))
    R, t = rotation(-2.5), np.array([0.3, 7.0])
    R_hat, t_hat = rigid_alignment(p, p @ R.T + t)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)


# ----------------------------------------------------------------------- RPE
def test_rpe_of_constant_offset_is_zero(truth):
    moved = apply_transform((rotation(1.3), [5.0, -2.0]), truth)
    for delta in (1, 7):
        e = rpe(moved, truth, delta=delta)
        assert e.rmse_trans < 1e-9 and e.rmse_rot < 1e-9
        assert e.n == len(truth) - delta


def test_rpe_sees_a_local_jump():
    T = 20
    gt = np.stack([np.arange(T, dtype=float), np.zeros(T), np.zeros(T)], axis=1)
    est = gt.copy()
    est[5:, 0] += 0.5  # one jump between steps 4 and 5
    e = rpe(est, gt, delta=1)
    assert e.max_trans == pytest.approx(0.5)
    assert e.rmse_trans == pytest.approx(np.sqrt(0.25 / (T - 1)))
    assert e.start[np.argmax(e.errors_trans)] == 4
    # a heading error at one step shows in the rotation error and, for the
    # following motion, in the translation expressed in the robot frame
    est = gt.copy()
    est[10:, 2] = 0.1
    e = rpe(est, gt, delta=1)
    np.testing.assert_allclose(np.abs(e.errors_rot).max(), 0.1)


def test_rpe_validates(truth):
    gps = truth.copy()
    gps[:, 2] = np.nan
    with pytest.raises(ValueError, match="heading"):
        rpe(truth, gps)
    for bad in (0, len(truth), 1.5):
        with pytest.raises(ValueError, match="delta"):
            rpe(truth, truth, delta=bad)


# ----------------------------------------------------------------- map error
@pytest.fixture
def landmarks() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return rng.uniform(-10, 10, size=(12, 2)), np.arange(100, 112)


def test_map_error_permuted_copy_matches_exactly(landmarks):
    xy, ids = landmarks
    perm = np.random.default_rng(0).permutation(len(xy))
    by_id = map_error(xy[perm], xy, ids[perm], ids)
    by_assignment = map_error(xy[perm], xy)
    for m in (by_id, by_assignment):
        assert m.rmse == 0.0 and m.median == 0.0 and m.n_matched == len(xy)
        assert m.n_missed == 0 and m.n_spurious == 0
        np.testing.assert_array_equal(perm[m.est_index], m.truth_index)
    assert by_id.method == "id" and by_assignment.method == "assignment"
    np.testing.assert_array_equal(map_error(xy[perm], xy, truth_id=ids).truth_matched_id, ids)


def test_map_error_counts_missing_and_spurious(landmarks):
    xy, ids = landmarks
    noise = np.random.default_rng(3).normal(0, 0.1, size=xy.shape)
    est = np.vstack([xy[1:] + noise[1:], [[50.0, 50.0]]])  # landmark 0 missed, one spurious
    est_id = np.concatenate([ids[1:], [999]])
    for m in (map_error(est, xy, est_id, ids), map_error(est, xy, max_distance=1.0)):
        assert (m.n_matched, m.n_missed, m.n_spurious) == (len(xy) - 1, 1, 1)
        np.testing.assert_array_equal(m.missed_index, [0])
        np.testing.assert_array_equal(m.spurious_index, [len(est) - 1])
        expected = np.hypot(noise[1:, 0], noise[1:, 1])
        assert m.rmse == pytest.approx(np.sqrt(np.mean(expected**2)))
        assert m.median == pytest.approx(np.median(expected))
    # without a gate the assignment pairs the far estimate with the missed landmark
    m = map_error(est, xy)
    assert m.n_missed == 0 and m.n_spurious == 0 and m.max > 40
    # a gate also applies to id matches
    m = map_error(est, xy, est_id, ids, max_distance=1e-3)
    assert m.n_matched == 0 and np.isnan(m.rmse) and m.n_spurious == len(est)


def test_map_error_gate_maximises_matches():
    # greedy nearest would pair est 0 with truth 1 and lose truth 0 to the gate
    truth = np.array([[0.0, 0.0], [1.0, 0.0]])
    est = np.array([[0.9, 0.0], [1.8, 0.0]])
    m = map_error(est, truth, max_distance=1.0)
    assert m.n_matched == 2
    np.testing.assert_allclose(m.errors, [0.9, 0.8])


def test_map_error_with_ate_transform(truth, landmarks):
    xy, ids = landmarks
    R, t = rotation(0.7), np.array([1.0, 2.0])
    moved_traj = apply_transform((R, t), truth)
    moved_map = xy @ R.T + t
    alignment = ate(moved_traj, truth, align="rigid")
    m = map_error(moved_map, xy, ids, ids, transform=alignment.transform)
    assert m.rmse < 1e-9


def test_map_error_validates(landmarks):
    xy, ids = landmarks
    with pytest.raises(ValueError, match="est_xy"):
        map_error(xy[:, :1], xy)
    with pytest.raises(ValueError, match="est_id"):
        map_error(xy, xy, ids[:-1], ids)
    with pytest.raises(ValueError, match="more than once"):
        map_error(xy, xy, np.full(len(xy), ids[0]), ids)
    with pytest.raises(ValueError, match="nan"):
        map_error(np.full((2, 2), np.nan), xy)
    with pytest.raises(ValueError, match="transform"):
        map_error(xy, xy, transform=(np.eye(3), np.zeros(2)))
    empty = map_error(np.zeros((0, 2)), xy)
    assert empty.n_matched == 0 and empty.n_missed == len(xy) and np.isnan(empty.median)


# ---------------------------------------------------------------------- NEES
def test_nees_of_consistent_samples_averages_about_three():
    rng = np.random.default_rng(42)
    T = 4000
    A = rng.normal(size=(T, 3, 3)) * np.array([[0.5], [0.5], [0.1]])  # heading std ~0.2 rad
    P = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(3)
    truth = np.column_stack([rng.uniform(-5, 5, (T, 2)), np.full(T, np.pi - 0.05)])  # heading at the seam
    L = np.linalg.cholesky(P)
    est = truth + np.einsum("tij,tj->ti", L, rng.standard_normal((T, 3)))
    est[:, 2] = wrap_angle(est[:, 2])
    v = nees(est, P, truth)
    assert v.shape == (T,) and np.all(v >= 0)
    lo, hi = nees_bounds(3, T, p=0.999)
    assert lo < v.mean() < hi
    # 2-dof version on positions only
    lo2, hi2 = nees_bounds(2, T, p=0.999)
    assert lo2 < nees(est, P, truth, position_only=True).mean() < hi2


def test_nees_nan_truth_and_broadcasting():
    mean = np.zeros((4, 3))
    truth = np.array([[1.0, 0, 0], [np.nan, 0, 0], [0, 0, 0.5], [0, 1.0, np.nan]])
    v = nees(mean, np.eye(3), truth)  # one covariance for all steps
    np.testing.assert_allclose(v[[0, 2]], [1.0, 0.25])
    assert np.isnan(v[[1, 3]]).all()
    assert nees(mean, np.eye(3), truth, position_only=True)[3] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="singular"):
        nees(mean, np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="broadcast"):
        nees(mean, np.tile(np.eye(3), (3, 1, 1)), truth)


def test_nees_bounds():
    lo, hi = nees_bounds(3, 1, p=0.95)
    assert lo == pytest.approx(chi2.ppf(0.025, 3)) and hi == pytest.approx(chi2.ppf(0.975, 3))
    lo50, hi50 = nees_bounds(3, 50)
    assert lo < lo50 < 3 < hi50 < hi
    with pytest.raises(ValueError):
        nees_bounds(3, 0)
    with pytest.raises(ValueError):
        nees_bounds(3, 10, p=1.0)


# ----------------------------------------------------------- particle moments
def test_particle_mean_cov_concentrated_weight_gives_that_particle():
    rng = np.random.default_rng(5)
    pose = np.column_stack([rng.normal(size=(50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    log_w = np.full(50, -1000.0)
    log_w[17] = 0.0
    mean, cov = particle_mean_cov(pose, log_w)
    np.testing.assert_allclose(mean, pose[17], atol=1e-12)
    np.testing.assert_allclose(cov, 0.0, atol=1e-12)
    log_w[:] = -np.inf  # zero weights are allowed, as long as one is not
    log_w[17] = 3.0
    np.testing.assert_allclose(particle_mean_cov(pose, log_w)[0], pose[17], atol=1e-12)


def test_particle_mean_cov_equal_weights_and_seam():
    rng = np.random.default_rng(6)
    xy = rng.normal(size=(200, 2)) * [1.0, 2.0]
    theta = wrap_angle(np.pi + rng.normal(0, 0.1, 200))  # straddles +-pi
    pose = np.column_stack([xy, theta])
    mean, cov = particle_mean_cov(pose, np.full(200, 12.3))  # scale of log_w irrelevant
    np.testing.assert_allclose(mean[:2], xy.mean(axis=0))
    np.testing.assert_allclose(cov[:2, :2], np.cov(xy.T, bias=True), atol=1e-12)
    d = wrap_angle(theta - np.pi)
    assert abs(wrap_angle(mean[2] - np.pi)) == pytest.approx(abs(d.mean()), abs=1e-4)
    assert cov[2, 2] == pytest.approx(np.mean((d - d.mean()) ** 2), rel=1e-3)
    np.testing.assert_allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # batched over leading axes
    m2, c2 = particle_mean_cov(np.stack([pose, pose]), None)
    np.testing.assert_allclose(m2[1], mean) and np.testing.assert_allclose(c2[0], cov)


def test_logsumexp_is_scipys_to_the_bit():
    from scipy.special import logsumexp as scipy_logsumexp

    from sim.metrics.consistency import logsumexp

    rng = np.random.default_rng(9)
    a = rng.normal(0.0, 30.0, size=(40, 7, 25))
    a[rng.random(a.shape) < 0.2] = -np.inf  # zero weights
    a[3, 2, :] = 4.0  # every value at the maximum
    a[5, 1, 10:12] = a[5, 1].max() + 1.0  # a tie at the maximum
    a[6, 0, :] = -np.inf
    a[6, 0, 4] = -1e300  # a single finite value
    got = logsumexp(a)
    assert got.shape == (40, 7, 1)
    np.testing.assert_array_equal(got, scipy_logsumexp(a, axis=-1, keepdims=True))
    np.testing.assert_allclose(logsumexp(np.log([[1.0, 2.0, 3.0]])), [[np.log(6.0)]], rtol=1e-15)


def test_particle_mean_cov_validates():
    pose = np.zeros((3, 3))
    with pytest.raises(ValueError, match="shape"):
        particle_mean_cov(pose, np.zeros(4))
    with pytest.raises(ValueError, match="nan"):
        particle_mean_cov(pose, [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="zero"):
        particle_mean_cov(pose, np.full(3, -np.inf))


# ------------------------------------------------------------- repeated runs
def test_summarize_runs_statistics_and_failure_rate():
    values = [0.1, 0.2, 0.3, 0.9, np.nan]
    s = summarize_runs(values, failure=0.5, failure_description="ATE > 0.5 m")
    assert s.n == 5 and s.n_finite == 4
    assert s.mean == pytest.approx(0.375) and s.median == pytest.approx(0.25)
    assert s.std == pytest.approx(np.std([0.1, 0.2, 0.3, 0.9], ddof=1))
    assert (s.min, s.max) == (0.1, 0.9)
    assert s.n_failed == 2 and s.failure_rate == pytest.approx(0.4)  # 0.9 and the diverged run
    assert "ATE > 0.5 m" in s.failure and "non-finite" in s.failure
    s = summarize_runs([0.1, 0.6, 0.7], failure=0.5)
    assert s.failure_rate == pytest.approx(2 / 3) and s.failure == "value > 0.5"

    def lost(v: float) -> bool:
        return v > 0.15

    s = summarize_runs([0.1, 0.2], failure=lost)
    assert s.n_failed == 1 and s.failure == "lost"
    s = summarize_runs([0.1, 0.2], failure=lambda v: v < 0.15, failure_description="too good")
    assert s.n_failed == 1 and s.failure == "too good"
    s = summarize_runs([1.0])
    assert np.isnan(s.std) and np.isnan(s.failure_rate) and s.failure is None


def test_summarize_runs_validates():
    with pytest.raises(ValueError, match="description"):
        summarize_runs([1.0], failure=lambda v: v > 0)
    with pytest.raises(ValueError, match="non-empty"):
        summarize_runs([])
    with pytest.raises(ValueError, match="threshold"):
        summarize_runs([1.0], failure="big")


def test_format_table():
    rows = {
        "FastSLAM 1.0": summarize_runs([0.2, 0.3, 0.9], failure=0.5, failure_description="ATE > 0.5 m"),
        "FastSLAM 2.0": summarize_runs([0.1, 0.15, 0.2], failure=0.5, failure_description="ATE > 0.5 m"),
    }
    text = format_table(rows, unit="m", title="ATE over 3 seeds")
    lines = text.splitlines()
    assert lines[0] == "ATE over 3 seeds"
    assert "mean [m]" in lines[1] and "FastSLAM 2.0" in text
    assert "1/3 (33%)" in text and "0/3 (0%)" in text
    assert lines[-1] == "failed: ATE > 0.5 m"
    assert format_table(list(rows.items())) == format_table(rows)
    assert isinstance(rows["FastSLAM 1.0"], RunSummary)
    with pytest.raises(ValueError):
        format_table([rows["FastSLAM 1.0"]])


def test_metrics_do_not_import_matplotlib():
    code = "import sys, sim.metrics; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_nees_summary_of_chi_square_values():
    rng = np.random.default_rng(3)
    v = rng.chisquare(3, size=20000)
    v[::10] = np.nan  # steps without truth are left out
    s = nees_summary(v, n_dof=3, p=0.99)
    assert s.n == 18000 and s.n_dof == 3 and s.p == 0.99
    assert s.bounds == pytest.approx((chi2.ppf(0.005, 3), chi2.ppf(0.995, 3)))
    assert s.inside == pytest.approx(0.99, abs=0.003)
    assert s.above == pytest.approx(0.005, abs=0.002)
    assert s.mean == pytest.approx(3.0, abs=0.06) and s.median == pytest.approx(chi2.ppf(0.5, 3), abs=0.06)
    over = nees_summary(100.0 * v, n_dof=3)  # an overconfident filter: almost every step above the bound
    assert over.inside < 0.2 and over.above > 0.8
    empty = nees_summary([np.nan, np.nan])
    assert empty.n == 0 and np.isnan(empty.inside)
    with pytest.raises(ValueError, match="non-negative"):
        nees_summary([1.0, -0.5])
    with pytest.raises(ValueError, match="p must be"):
        nees_summary([1.0], p=1.0)


def brute_force_ancestors(parents: np.ndarray, k: int, j: int) -> int:
    """Distinct step-j ancestors of the particles of step k, walking back one particle at a time."""
    out = set()
    for i in range(parents.shape[1]):
        a = i
        for s in range(k - 1, j - 1, -1):
            a = parents[s, a]
        out.add(a)
    return len(out)


def test_distinct_ancestors_matches_brute_force():
    rng = np.random.default_rng(0)
    T, M = 60, 12
    parents = np.where(rng.random((T, 1)) < 0.5, np.arange(M), np.sort(rng.integers(0, M, (T, M)), axis=1))
    t = np.cumsum(rng.uniform(0.1, 0.5, T)) - 0.3
    lags = [0.0, 1.0, 4.0, np.inf]
    out = distinct_ancestors(parents, t, lags)
    assert out.shape == (4, T)
    assert (out[0] == M).all()
    for li, lag in enumerate(lags):
        for k in range(T):
            j = 0 if np.isinf(lag) else int(np.searchsorted(t, t[k] - lag, side="right") - 1)
            if j < 0:
                assert np.isnan(out[li, k])
            else:
                assert out[li, k] == brute_force_ancestors(parents, k, j)
    # coalescence: going further back never gives more ancestors
    assert np.all(np.nan_to_num(out[1], nan=M) >= np.nan_to_num(out[2], nan=0))


def test_distinct_ancestors_no_resampling_and_collapse():
    T, M = 10, 5
    t = np.arange(T, dtype=float)
    same = np.tile(np.arange(M), (T, 1))
    assert (distinct_ancestors(same, t, [np.inf])[0] == M).all()
    collapse = same.copy()
    collapse[3] = 2  # every particle of step 4 descends from particle 2 of step 3
    out = distinct_ancestors(collapse, t, [1.0, np.inf])
    assert out[1].tolist() == [M] * 4 + [1] * 6
    assert np.isnan(out[0, 0]) and out[0, 4] == 1 and out[0, 5] == M
    with pytest.raises(ValueError, match="indices"):
        distinct_ancestors(same + 1, t, [1.0])
    with pytest.raises(ValueError, match="non-decreasing"):
        distinct_ancestors(same, t[::-1], [1.0])
    with pytest.raises(ValueError, match="non-negative"):
        distinct_ancestors(same, t, [-1.0])
