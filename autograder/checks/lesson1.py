"""Hidden checks of lesson 1 (the basic filter). Instructor side: never released.

Every check tests one property, with tolerances on randomised (seeded)
inputs, never an exact sequence of random draws, and runs the public
self-check of that property first (the part of the function's self-check
that tests it: the public checks are a subset of grading).
While one function is tested, all other graded functions are the reference
ones (:func:`autograder.checks.isolated`): one mistake costs the points of
its own task only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autograder.checks import HiddenTests, course_data, isolated, make_grader, student_function
from autograder.wire import Recorder
from sim.course.checks import lesson1 as public
from sim.course.checks import CheckFailed, call
from sim.geometry import apply_motion, range_bearing, relative_motion, wrap_angle
from sim.log import load_log
from sim.metrics import ate, map_error
from solutions import lesson1 as ref_lesson1
from solutions import models as ref

__all__ = ["grade", "GRADERS", "TASKS", "REFERENCE"]

#: The lesson's hidden tests (see :class:`autograder.checks.HiddenTests`).
tests = HiddenTests()


#: The graded functions of the lesson and their reference implementations.
REFERENCE = ref_lesson1.FUNCTIONS


def _fail(msg: str) -> None:
    raise CheckFailed(msg)


def _get(ns: dict, name: str, keep: set[str] | None = None):
    fn = student_function(ns, name)
    return fn, isolated(ns, REFERENCE, keep or {name})


def _arr(x: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        _fail(f"{what} should have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        _fail(f"{what} holds nan or inf values")
    return a


def _configs(rng: np.random.Generator, n: int, max_bearing: float = 2.5):
    """Random poses and landmarks with |bearing| <= max_bearing."""
    xy = rng.uniform(-5.0, 5.0, size=(n, 2))
    pose = np.concatenate([xy, rng.uniform(-np.pi, np.pi, size=(n, 1))], axis=1)
    b = rng.uniform(-max_bearing, max_bearing, n)
    r = rng.uniform(1.0, 8.0, n)
    mu = pose[:, :2] + r[:, None] * np.column_stack([np.cos(pose[:, 2] + b), np.sin(pose[:, 2] + b)])
    return pose, mu


def _random_cov(rng: np.random.Generator, n: int, scale: float = 0.3) -> np.ndarray:
    A = rng.normal(0, scale, (n, 2, 2))
    return A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(2)


# ------------------------------------------------------------ motion (3 points)
@tests.of("sample_motion")
def motion_std_values(ns: dict) -> None:
    f, iso = _get(ns, "motion_std")
    with iso:
        public.check_motion_std(f)
        rng = np.random.default_rng(11)
        u = np.column_stack([rng.uniform(-np.pi, np.pi, 50), rng.uniform(0, 3, 50), rng.uniform(-np.pi, np.pi, 50)])
        alpha = rng.uniform(0.001, 0.1, 4)
        out = _arr(call(f, u, alpha), (50, 3), "motion_std(u (50, 3), alpha)")
        if not np.allclose(out, ref.motion_std(u, alpha), rtol=1e-6, atol=1e-12):
            _fail("motion_std does not match the odometry noise model on random increments: check each alpha's term")


@tests.of("sample_motion")
def sample_motion_distribution(ns: dict) -> None:
    f, iso = _get(ns, "sample_motion")
    with iso:
        public.sample_motion_moves_check(f)
        M = 20000
        for seed, (u, alpha) in enumerate([((0.3, 1.5, -0.2), (0.05, 0.01, 0.02, 0.01)), ((-0.5, 0.8, 0.4), (0.01, 0.05, 0.1, 0.02))]):
            pose = np.tile([0.5, -1.0, 0.1], (M, 1))
            out = _arr(call(f, pose, np.array(u), np.array(alpha), np.random.default_rng(100 + seed)), (M, 3), "sample_motion's result")
            want = ref.sample_motion(pose, np.array(u), np.array(alpha), np.random.default_rng(200 + seed))
            m_out, m_want = out.mean(axis=0), want.mean(axis=0)
            C_out, C_want = np.cov(out.T), np.cov(want.T)
            se = np.sqrt(np.diag(C_want) / M)
            if np.any(np.abs(m_out - m_want) > 6 * se + 1e-9):
                _fail("sample_motion: the mean of many samples is off: the particles should move by u on average")
            if np.linalg.norm(C_out - C_want) > 0.1 * np.linalg.norm(C_want):
                _fail("sample_motion: the spread of many samples does not match the motion noise model "
                      "(add noise of standard deviation motion_std(u, alpha) to each increment, then move)")
        # Each particle moves from its own pose, with its own noise draw: recover every
        # particle's sampled increments exactly from its old and new pose.
        rng = np.random.default_rng(12)
        M = 500
        pose = np.column_stack([rng.uniform(-5, 5, (M, 2)), rng.uniform(-np.pi, np.pi, M)])
        u, alpha = np.array([0.4, 1.2, -0.3]), np.array([0.02, 0.01, 0.02, 0.01])
        a = _arr(call(f, pose, u, alpha, np.random.default_rng(5)), (M, 3), "sample_motion's result")
        u_hat = relative_motion(pose, a)
        want = ref.motion_std(u, alpha)
        dev = np.abs(wrap_angle(u_hat - u))
        dev[:, 1] = np.abs(u_hat[:, 1] - u[1])
        if np.any(dev > 7 * want):
            _fail("sample_motion: particles with different headings should each move by u in their own frame")
        spread = np.std(u_hat, axis=0)
        if np.any(spread < 0.5 * want):
            _fail("sample_motion: the particles' sampled motions hardly differ: every particle needs its own noise draw "
                  "for each of rot1, trans and rot2 (one draw shared by all particles?)")
        corr = np.corrcoef(u_hat.T)
        if np.max(np.abs(corr - np.eye(3))) > 0.3:
            _fail("sample_motion: the noise of rot1, trans and rot2 should be drawn independently of each other")


@tests.of("sample_motion")
def sample_motion_independent(ns: dict) -> None:
    f, iso = _get(ns, "sample_motion")
    with iso:
        public.sample_motion_rng_check(f)
        rng = np.random.default_rng(12)
        M = 500
        pose = np.column_stack([rng.uniform(-5, 5, (M, 2)), rng.uniform(-np.pi, np.pi, M)])
        u, alpha = np.array([0.4, 1.2, -0.3]), np.array([0.02, 0.01, 0.02, 0.01])
        unchanged = "sample_motion changed its input `pose`"
        np.random.seed(1)
        a = _arr(call(f, pose, u, alpha, np.random.default_rng(5), pure=unchanged), (M, 3), "sample_motion's result")
        np.random.seed(2)
        b = _arr(call(f, pose, u, alpha, np.random.default_rng(5), pure=unchanged), (M, 3), "sample_motion's result")
        if not np.allclose(a, b):
            _fail("sample_motion depends on NumPy's global random state: draw from the `rng` argument only")
        c = call(f, pose, u, alpha, np.random.default_rng(6))
        if np.allclose(a, c):
            _fail("sample_motion gave the same result for differently seeded generators: it should draw noise from `rng`")


# ---------------------------------------------------- EKF update (4 points)
def _ekf_cases(seed: int, n: int = 60, behind: bool = False):
    """``n`` landmarks with noisy measurements; ``behind``: near bearing +-pi, so that the innovation crosses it."""
    rng = np.random.default_rng(seed)
    pose, m = _configs(rng, n, max_bearing=2.5)
    if behind:
        b = np.pi - rng.uniform(0.001, 0.02, n) * rng.choice([-1, 1], n)
        r = rng.uniform(2, 6, n)
        m = pose[:, :2] + r[:, None] * np.column_stack([np.cos(pose[:, 2] + b), np.sin(pose[:, 2] + b)])
    Sigma = _random_cov(rng, n)
    Q = np.diag([0.1**2, 0.02**2])
    z = range_bearing(pose, m)
    zn = z + rng.normal(0, [0.15, 0.03], (n, 2))
    z_meas = zn.copy()
    z_meas[:, 1] = (zn[:, 1] + np.pi) % (2 * np.pi) - np.pi
    return m, Sigma, pose, z_meas, Q


def _tuple3(out) -> tuple[np.ndarray, ...]:
    if not isinstance(out, tuple) or len(out) != 3:
        _fail("ekf_update should return (mu, Sigma, log_lik)")
    return tuple(np.asarray(o, dtype=float) for o in out)


def _ekf_out(f, case, pure: bool | str = False):
    out = _tuple3(call(f, *case, pure=pure))
    n = case[0].shape[0]
    return _arr(out[0], (n, 2), "ekf_update's mu"), _arr(out[1], (n, 2, 2), "ekf_update's Sigma"), _arr(out[2], (n,), "ekf_update's log_lik")


@tests.of("ekf_update")
def ekf_update_mean(ns: dict) -> None:
    f, iso = _get(ns, "ekf_update")
    with iso:
        public.ekf_update_mean_check(f)
        case = _ekf_cases(41)
        mu, _, _ = _ekf_out(f, case, pure="ekf_update changed its input arrays; return new arrays")
        if not np.allclose(mu, ref.ekf_update(*case)[0], rtol=1e-6, atol=1e-8):
            _fail("ekf_update's updated mean is wrong for random landmarks (check S = H Sigma H^T + Q, K = Sigma H^T S^-1, "
                  "mu + K (z - z_hat))")


@tests.of("ekf_update")
def ekf_update_cov(ns: dict) -> None:
    f, iso = _get(ns, "ekf_update")
    with iso:
        public.ekf_update_cov_check(f)
        case = _ekf_cases(42)
        _, Sigma, _ = _ekf_out(f, case)
        if not np.allclose(Sigma, np.swapaxes(Sigma, -1, -2), atol=1e-12, rtol=1e-9):
            _fail("ekf_update's Sigma is not symmetric (check the transposes; symmetrise the result)")
        if not np.all(np.linalg.eigvalsh(Sigma) > 0):
            _fail("ekf_update's Sigma is not positive definite")
        if not np.allclose(Sigma, ref.ekf_update(*case)[1], rtol=1e-6, atol=1e-10):
            _fail("ekf_update's updated covariance is wrong for random landmarks ((I - K H) Sigma)")


@tests.of("ekf_update")
def ekf_update_likelihood(ns: dict) -> None:
    f, iso = _get(ns, "ekf_update")
    with iso:
        public.ekf_update_likelihood_check(f)
        case = _ekf_cases(43)
        _, _, ll = _ekf_out(f, case)
        want = ref.ekf_update(*case)[2]
        if np.allclose(np.exp(ll), want, rtol=1e-6, atol=1e-12) or np.allclose(ll, np.exp(want), rtol=1e-6):
            _fail("ekf_update's log_lik looks like a density, not its logarithm")
        if not np.allclose(ll, want, rtol=1e-6, atol=1e-6):
            _fail("ekf_update's log_lik is not log N(z; z_hat, S) (a 2D Gaussian: mind the normalisation "
                  "-log(2 pi) - log(det S) / 2)")


@tests.of("ekf_update")
def ekf_update_wrap(ns: dict) -> None:
    """Landmarks behind the robot give what the same scenes give with the robot turned around (only the wrap differs)."""
    f, iso = _get(ns, "ekf_update")
    with iso:
        public.ekf_update_wrap_check(f)
        mu, Sigma, pose, z, Q = _ekf_cases(44, behind=True)
        turned = pose + [0.0, 0.0, np.pi]
        turned[:, 2] = wrap_angle(turned[:, 2])
        z_turned = np.column_stack([z[:, 0], wrap_angle(z[:, 1] - np.pi)])
        # Only the wrap is tested: values wrong in both scenes alike (nan included) are the other tests' business.
        out_b = _tuple3(call(f, mu, Sigma, pose, z, Q))
        out_f = _tuple3(call(f, mu, Sigma, turned, z_turned, Q))
        if np.shape(out_f[0]) == mu.shape and np.allclose(out_f[0], mu):
            _fail("ekf_update left every landmark where it was: it should move each one towards its measurement")
        if not all(np.shape(b) == np.shape(t) and np.allclose(b, t, rtol=1e-6, atol=1e-8, equal_nan=True)
                   for b, t in zip(out_b, out_f)):
            _fail("ekf_update fails for landmarks behind the robot, where the predicted and the measured bearing lie on "
                  "both sides of +-pi: the innovation must be wrapped to [-pi, pi)")


# ----------------------------------------------------- resampling (3 points)
def _indices(f, lw, rng):
    idx = np.asarray(call(f, lw, rng))
    M = len(lw)
    if idx.shape != (M,) or idx.dtype.kind not in "iu":
        _fail(f"low_variance_resample should return {M} integer indices")
    if idx.min() < 0 or idx.max() >= M:
        _fail(f"low_variance_resample returned indices outside 0..{M - 1}")
    return idx


@tests.of("resampling")
def resample_basic(ns: dict) -> None:
    f, iso = _get(ns, "low_variance_resample")
    with iso:
        public.check_low_variance_resample(f)
        for M in (1, 2, 7, 100):
            lw = np.full(M, -50.0)
            idx = _indices(f, lw, np.random.default_rng(M))
            if not np.array_equal(np.sort(idx), np.arange(M)):
                _fail(f"low_variance_resample with {M} equal weights should keep every particle exactly once")


@tests.of("resampling")
def resample_follows_weights(ns: dict) -> None:
    f, iso = _get(ns, "low_variance_resample")
    with iso:
        # 20000 picks among 10 weights: 100 calls with each weight on 20 particles (a call is a round trip to the
        # student's process when autograding; the picks of a weight are those of its 20 particles).
        rng = np.random.default_rng(71)
        K, copies, draws = 10, 20, 100
        w = rng.dirichlet(np.ones(K) * 0.7)
        counts = np.zeros(K)
        for _ in range(draws):
            counts += np.bincount(_indices(f, np.log(np.tile(w, copies)) + 3.0, rng) % K, minlength=K)
        freq = counts / (K * copies * draws)
        if np.max(np.abs(freq - w)) > 0.01:
            _fail("low_variance_resample does not pick the particles in proportion to their weights "
                  f"(weights {np.round(w, 3).tolist()}, picked {np.round(freq, 3).tolist()})")


@tests.of("resampling")
def resample_low_variance(ns: dict) -> None:
    f, iso = _get(ns, "low_variance_resample")
    with iso:
        rng = np.random.default_rng(72)
        for _ in range(40):
            M = int(rng.integers(5, 60))
            w = rng.dirichlet(np.ones(M))
            picks = np.bincount(_indices(f, np.log(w), rng), minlength=M)
            if np.max(np.abs(picks - M * w)) > 1.0 + 1e-9:
                _fail("low_variance_resample: some particle was picked far more or less often than M w (low-variance "
                      "resampling picks each particle floor(M w) or ceil(M w) times; one random number, M pointers)")
            idx = _indices(f, np.log(w), rng)
            if np.any(np.diff(idx) < 0):
                _fail("low_variance_resample should return its indices in increasing order (pointers walk the cumulative weights)")


# --------------------------------------------------------- filter (5 points)
def _step_case(seed: int, M: int = 8, N: int = 4):
    rng = np.random.default_rng(seed)
    pose = np.column_stack([rng.normal(0, 0.2, (M, 2)), rng.normal(0, 0.05, M)])
    lm = np.array([[4.0, 1.0], [3.0, -2.0], [6.0, 0.5], [5.0, 3.0]])[:N]
    mu = lm[None] + rng.normal(0, 0.2, (M, N, 2))
    Sigma = np.tile(np.eye(2) * 0.05, (M, N, 1, 1))
    exists = np.ones((M, N), bool)
    exists[:, 3] = False
    log_w = np.log(rng.dirichlet(np.ones(M) * 3))
    u = np.array([0.05, 0.3, -0.02])
    slots = np.array([0, 2, 3])
    z = range_bearing(np.array([0.3, 0.0, 0.0]), lm[slots]) + rng.normal(0, [0.05, 0.01], (3, 2))
    return pose, log_w, mu, Sigma, exists, u, z, slots, np.zeros(4), np.diag([0.1**2, 0.02**2])


def _step_out(f, case, rng, threshold, pure: bool | str = False):
    out = call(f, *case, rng, threshold, pure=pure)
    if not isinstance(out, tuple) or len(out) != 6:
        _fail("fastslam_step should return (pose, log_w, mu, Sigma, exists, n_eff)")
    M, N = case[4].shape
    names, shapes = ["pose", "log_w", "mu", "Sigma", "exists"], [(M, 3), (M,), (M, N, 2), (M, N, 2, 2), (M, N)]
    res = [np.asarray(o) for o in out[:5]]
    for o, n, s in zip(res, names, shapes):
        if o.shape != s:
            _fail(f"fastslam_step's {n} should have shape {s}, got {o.shape}")
    return res, float(np.asarray(out[5]))


@tests.of("filter")
def step_weights(ns: dict) -> None:
    f, iso = _get(ns, "fastslam_step")
    with iso:
        public.fastslam_step_weights_check(f)
        case = _step_case(81)
        pose, log_w, mu, Sigma, exists, u, z, slots, alpha, Q = case
        (p1, lw1, *_), n_eff = _step_out(f, case, np.random.default_rng(0), 0.0)
        moved = apply_motion(pose, u)
        if not np.allclose(p1, moved, atol=1e-9):
            _fail("fastslam_step: without motion noise and without resampling, each particle should just move by u")
        _, _, ll = ref.update_landmarks(moved, mu[:, slots], Sigma[:, slots], exists[:, slots], z, Q)
        want = ref.normalize_log_weights(log_w + ll)
        if np.allclose(lw1, ref.normalize_log_weights(ll), atol=1e-8):
            _fail("fastslam_step: the new weights forget the old ones. Importance weights multiply over time "
                  "(in logs: add the new log-likelihoods to log_w)")
        if not np.allclose(lw1, want, atol=1e-8):
            _fail("fastslam_step's log-weights are wrong: normalise(log_w + the log-likelihood of this step's observations)")
        if not np.isclose(n_eff, ref.effective_sample_size(want), rtol=1e-6):
            _fail("fastslam_step's n_eff should be the effective sample size of the new weights (before any resampling)")


@tests.of("filter")
def step_map(ns: dict) -> None:
    f, iso = _get(ns, "fastslam_step")
    with iso:
        public.fastslam_step_map_check(f)
        case = _step_case(83)
        pose, log_w, mu, Sigma, exists, u, z, slots, alpha, Q = case
        (p1, _, mu1, S1, ex1), _ = _step_out(f, case, np.random.default_rng(0), 0.0,
                                             pure="fastslam_step changed its input arrays; return new arrays")
        mu_u, S_u, _ = ref.update_landmarks(apply_motion(pose, u), mu[:, slots], Sigma[:, slots], exists[:, slots], z, Q)
        if not (np.array_equal(ex1[:, slots], np.ones((len(pose), len(slots)), bool)) and np.array_equal(ex1[:, 1], exists[:, 1])):
            _fail("fastslam_step: the observed landmarks should exist afterwards, the others stay as they were")
        if not (np.allclose(mu1[:, slots], mu_u, atol=1e-8) and np.allclose(S1[:, slots], S_u, rtol=1e-6, atol=1e-12)):
            _fail("fastslam_step: the observed landmarks are not updated (or initialised) in every particle's map from "
                  "its moved pose: write update_landmarks' results back at `slots`")
        if not (np.array_equal(mu1[:, 1], mu[:, 1]) and np.array_equal(S1[:, 1], Sigma[:, 1])):
            _fail("fastslam_step changed a landmark that was not observed")


@tests.of("filter")
def step_resampling(ns: dict) -> None:
    f, iso = _get(ns, "fastslam_step")
    with iso:
        public.fastslam_step_resampling_check(f)
        case = _step_case(82)
        M = len(case[0])
        # Threshold 1: every non-uniform weight set is resampled; compared with the same step kept (threshold 0).
        (p1, lw1, mu1, S1, ex1), _ = _step_out(f, case, np.random.default_rng(1), 1.0)
        (p0, _, mu0, S0, ex0), _ = _step_out(f, case, np.random.default_rng(1), 0.0)
        if not np.allclose(lw1, -np.log(M)):
            _fail("fastslam_step: after resampling, all weights should be equal (log_w = -log M)")
        for i in range(M):
            src = np.flatnonzero(np.all(np.isclose(p0, p1[i], atol=1e-9), axis=1))
            if src.size == 0:
                _fail("fastslam_step: after resampling, every particle should be a copy of one of the moved particles")
            j = src[0]
            if not (np.allclose(mu1[i], mu0[j], atol=1e-9) and np.allclose(S1[i], S0[j], atol=1e-12) and np.array_equal(ex1[i], ex0[j])):
                _fail("fastslam_step: resampling must copy each chosen particle's pose together with its map "
                      "(gather pose, mu, Sigma and exists with the same indices)")
        # Nearly uniform weights and threshold 0.5: the same as not resampling at all.
        case = list(case)
        case[1] = np.full(M, -np.log(M)) + np.linspace(0, 0.1, M)
        case[6] = np.zeros((0, 2))
        case[7] = np.zeros(0, dtype=np.intp)
        (_, lw2, *_), _ = _step_out(f, tuple(case), np.random.default_rng(2), 0.5)
        if not np.allclose(lw2 - lw2.mean(), case[1] - case[1].mean(), atol=1e-9):  # the weights kept (normalised or not)
            _fail("fastslam_step resampled although N_eff was above the threshold: resample only when "
                  "N_eff < resample_threshold * M")


@tests.of("filter")
def filter_accuracy(ns: dict) -> None:
    student_function(ns, "fastslam_step")  # must exist: run_filter uses it
    f = student_function(ns, "run_filter")
    folder, info = course_data("lesson1")
    with isolated(ns, REFERENCE, {"fastslam_step", "run_filter"}):
        for item in info["logs"]:
            log = load_log(folder / item["file"])
            ates, maps = [], []
            for seed in item["seeds"]:
                calls = Recorder()  # runs in the student's process when autograding: no round trip per step
                out = call(f, log, item["n_particles"], np.random.default_rng(seed), callback=calls, seconds=item["seconds"])
                if not isinstance(out, tuple) or len(out) != 3:
                    _fail("run_filter should return (estimate, n_eff, final)")
                est = _arr(out[0], (log.n_steps, 3), "run_filter's estimate")
                if calls.calls != list(range(log.n_steps)):
                    _fail("run_filter should call `callback` once after every step k = 0, 1, ..., T - 1")
                final = out[2]
                if not isinstance(final, tuple) or len(final) != 5:
                    _fail("run_filter's final particle set should be (pose, log_w, mu, Sigma, exists)")
                pose, lw, mu, Sigma, exists = (np.asarray(a) for a in final)
                best = int(np.argmax(lw))
                ids = np.asarray(log.landmark_id)
                ates.append(ate(est, log.truth).rmse_xy)
                maps.append(map_error(mu[best][exists[best]], log.landmark_xy, ids[exists[best]], ids).rmse)
            e_ate, e_map = float(np.mean(ates)), float(np.mean(maps))
            if not e_ate <= item["max_ate"]:
                _fail(f"your filter (fastslam_step, run by run_filter) is not accurate enough on a held-out log: "
                      f"trajectory error {e_ate:.2f} m (needs at most {item['max_ate']:.2f} m; dead reckoning: {item['dead_reckoning_ate']:.2f} m)")
            if not e_map <= item["max_map_error"]:
                _fail(f"your filter's map (fastslam_step, run by run_filter) is not accurate enough on a held-out log: "
                      f"landmark error {e_map:.2f} m (needs at most {item['max_map_error']:.2f} m)")




#: Grading check of every test cell (grade id -> check), and each task's test cells.
GRADERS, TASKS = tests.graders, tests.tasks

grade = make_grader(GRADERS)


def calibrate(log, n_particles: int = 30, seeds: tuple[int, ...] = tuple(range(6))) -> dict[str, float]:
    """Accuracy bounds of the filter check for one held-out log, from the reference filter.

    The bound is generous (a correct filter passes with a wide margin) but
    well below dead reckoning.
    """
    ates, maps = [], []
    for seed in seeds:
        est, _, (pose, lw, mu, Sigma, exists) = ref_lesson1.run_filter(log, n_particles, np.random.default_rng(seed))
        best = int(np.argmax(lw))
        ids = np.asarray(log.landmark_id)
        ates.append(ate(est, log.truth).rmse_xy)
        maps.append(map_error(mu[best][exists[best]], log.landmark_xy, ids[exists[best]], ids).rmse)
    dr = float(ate(log.dead_reckoning(), log.truth).rmse_xy)
    # Generous for a correct filter (the mean of two runs is checked against the
    # worst single reference run times 2.5), far below dead reckoning.
    max_ate = max(2.5 * max(ates), float(np.mean(ates)) + 0.5)
    if max_ate > 0.5 * dr:
        raise ValueError(f"held-out log too easy to tell a filter from dead reckoning (reference {max(ates):.2f} m, dead reckoning {dr:.2f} m)")
    return {
        "reference_ate": float(np.mean(ates)),
        "reference_ate_max": float(max(ates)),
        "reference_map_error": float(np.mean(maps)),
        "dead_reckoning_ate": dr,
        "max_ate": float(max_ate),
        "max_map_error": float(max(2.5 * max(maps), float(np.mean(maps)) + 0.5)),
    }
