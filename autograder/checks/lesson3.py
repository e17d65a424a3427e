"""Hidden checks of lesson 3 (data association). Instructor side: never released.

As in lesson 1: properties with tolerances on randomised (seeded) inputs, one
property per test cell (the public self-check, which tests many at once, is
the student's, not one of them), and every other graded or provided function
swapped for the reference while one is tested
(:func:`autograder.checks.isolated`), so that one mistake costs the points of
its own task only. Three tasks: the likelihood and its gate (4 points), the
decision with mutual exclusion (3 points, and 2 for the decisions in the
provided filter on held-out logs) and the existence log-odds (3 points). Where a check needs a reference function to call the
student's (the filter step calling the student's existence update), the
reference function's code is bound to the notebook's namespace
(:func:`_bound`): it then looks its helpers up there. The held-out filter
check runs the notebook's own provided loop in the student's process (its test
cell follows the provided step), one call per log.
"""

from __future__ import annotations

import types
from dataclasses import replace
from typing import Any

import numpy as np

from autograder.checks import HiddenTests, bind_to_notebook, course_data, isolated, make_grader, student_function
from sim.course.checks import lesson3 as public
from sim.course.checks import CheckFailed, call
from sim.geometry import range_bearing
from sim.log import UNKNOWN_ID, load_log
from sim.metrics import association_metrics, ate
from solutions import association as ref_assoc
from solutions import lesson3 as ref3

__all__ = ["grade", "GRADERS", "TASKS", "REFERENCE", "calibrate"]

#: The lesson's hidden tests (see :class:`autograder.checks.HiddenTests`).
tests = HiddenTests()


#: The graded functions of the lesson, and the provided ones, with their reference implementations.
REFERENCE = ref3.FUNCTIONS

Q = np.diag([0.15**2, 0.035**2])
#: The lesson's gate (:class:`solutions.association.AssociationConfig`'s default).
GATE = ref_assoc.AssociationConfig().gate
#: ``max_range``, ``fov`` of the hand-made scenes: a landmark is expected within 9 m (range_fraction 0.9).
SENSOR = (10.0, np.pi)


def _fail(msg: str) -> None:
    raise CheckFailed(msg)


def _get(ns: dict, name: str, keep: set[str] | None = None):
    fn = student_function(ns, name)
    return fn, isolated(ns, REFERENCE, keep or {name})


def _bound(fn: types.FunctionType, ns: dict) -> types.FunctionType:
    """``fn``'s code with the notebook's functions as its helpers (see :func:`autograder.checks.bind_to_notebook`)."""
    return bind_to_notebook(fn, ns)


def _configs(ns: dict) -> tuple[Any, Any]:
    """The lesson's settings ``(AssociationConfig(), ExistenceConfig())``, made by the notebook's classes."""
    out = []
    for ref_cls in (ref_assoc.AssociationConfig, ref_assoc.ExistenceConfig):
        cls = ns.get(ref_cls.__name__, ref_cls)
        try:
            out.append(cls())
        except TypeError:  # the provided class was changed: take the reference one
            out.append(ref_cls())
    return out[0], out[1]


# ------------------------------------------------------ likelihoods (4 points)
def _random_maps(rng: np.random.Generator, M: int, N: int, K: int):
    """Particles near the origin facing +x, landmarks and observations in front."""
    pose = np.column_stack([rng.normal(0, 0.3, (M, 2)), rng.normal(0, 0.1, M)])
    ang = rng.uniform(-1.2, 1.2, N)
    r = rng.uniform(2.0, 8.0, N)
    lm = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    mu = lm[None] + rng.normal(0, 0.3, (M, N, 2))
    A = rng.normal(0, 0.25, (M, N, 2, 2))
    Sigma = A @ np.swapaxes(A, -1, -2) + 0.005 * np.eye(2)
    exists = rng.random((M, N)) < 0.8
    exists[0] = True
    pick = rng.integers(0, N, K)
    z = range_bearing(np.zeros(3), lm[pick]) + rng.normal(0, [0.2, 0.05], (K, 2))
    z[:, 1] = (z[:, 1] + np.pi) % (2 * np.pi) - np.pi
    return pose, mu, Sigma, exists, z


def _ll_out(f, case, gate, pure: bool = False):
    pose, mu, Sigma, exists, z = case
    return public._ll(f, pose, mu, Sigma, exists, z, Q, gate, pure=pure)


def _mapped(exists: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``exists (M, N)`` broadcast to the ``(M, K, N)`` pairs."""
    return np.broadcast_to(exists[:, None, :], shape)


@tests.of("likelihood")
def likelihood_values(ns: dict) -> None:
    f, iso = _get(ns, "association_log_likelihoods")
    with iso:
        rng = np.random.default_rng(301)
        for _ in range(3):
            case = _random_maps(rng, 6, 8, 5)
            ll, d2 = _ll_out(f, case, 1e9)
            want, d2_want = ref_assoc.association_log_likelihoods(*case[:4], case[4], Q, 1e9)
            mapped = _mapped(case[3], d2.shape)
            if not np.allclose(d2[mapped], d2_want[mapped], rtol=1e-6, atol=1e-6):
                _fail("association_log_likelihoods: the squared Mahalanobis distances are wrong for random maps "
                      "(d2 = nu^T S^-1 nu with S = H Sigma H^T + Q, H at each particle's landmark)")
            if not np.allclose(ll[mapped], want[mapped], rtol=1e-6, atol=1e-6):
                _fail("association_log_likelihoods: the log-likelihoods are wrong for random maps (a 2D Gaussian "
                      "density of the innovation with covariance S, in logs)")


@tests.of("likelihood")
def likelihood_mahalanobis(ns: dict) -> None:
    f, iso = _get(ns, "association_log_likelihoods")
    with iso:
        rng = np.random.default_rng(302)
        for _ in range(20):
            # A well-known landmark A and an uncertain landmark B; the observation is nearer to A.
            c = np.array([rng.uniform(4, 7), rng.uniform(-1, 1)])
            sep = rng.uniform(0.8, 1.5)
            A, B = c + [0, -sep / 2], c + [0, sep / 2]
            zpt = c + [0, rng.uniform(-0.25 * sep, -0.05 * sep)]
            mu = np.array([[A, B]])
            Sigma = np.array([[np.eye(2) * 0.03**2, np.diag([0.2**2, 0.6**2])]])
            z = range_bearing(np.zeros(3), zpt[None])
            case = (np.zeros((1, 3)), mu, Sigma, np.ones((1, 2), bool), z)
            ll, _ = _ll_out(f, case, 1e9)
            want, _ = ref_assoc.association_log_likelihoods(*case, Q, 1e9)
            if np.argmax(ll[0, 0]) != np.argmax(want[0, 0]):
                _fail("association_log_likelihoods: for an observation between a precisely known and an uncertain "
                      "landmark, the preferred landmark is wrong: measure the distance with the innovation "
                      "covariance S of each landmark, not in metres and radians")


@tests.of("likelihood")
def likelihood_gate(ns: dict) -> None:
    """Unmapped slots and pairs beyond the gate (by the student's own ``d2``) are impossible, the others are not."""
    f, iso = _get(ns, "association_log_likelihoods")
    with iso:
        rng = np.random.default_rng(303)
        for gate in (ref_assoc.chi2_gate(0.95), GATE):
            case = _random_maps(rng, 8, 6, 6)
            ll, d2 = _ll_out(f, case, gate, pure=True)
            mapped = _mapped(case[3], ll.shape)
            if not np.all(np.isneginf(ll[~mapped])):
                _fail("association_log_likelihoods: unmapped slots must have log_lik -inf")
            if not np.all(np.isposinf(d2[~mapped])):
                _fail("association_log_likelihoods: unmapped slots must have d2 inf")
            if not np.all(np.isneginf(ll[mapped & (d2 > gate)])):
                _fail(f"association_log_likelihoods: pairs with d2 beyond the gate ({gate:g}) must be impossible "
                      "(log_lik -inf)")
            if not np.all(np.isfinite(ll[mapped & (d2 <= gate)])):
                _fail(f"association_log_likelihoods: pairs inside the gate ({gate:g}) must keep their finite "
                      "log-likelihood")


@tests.of("likelihood")
def likelihood_wrap(ns: dict) -> None:
    """Turned around (heading + pi) with its observations (bearing + pi), a particle's likelihoods stay the same."""
    f, iso = _get(ns, "association_log_likelihoods")
    with iso:
        rng = np.random.default_rng(304)
        for _ in range(3):
            pose, mu, Sigma, exists, z = case = _random_maps(rng, 5, 6, 4)
            turned = (pose + [0.0, 0.0, np.pi], mu, Sigma, exists, z + [0.0, np.pi])
            for c in turned[0][:, 2], turned[4][:, 1]:
                c[:] = (c + np.pi) % (2 * np.pi) - np.pi
            ll, d2 = _ll_out(f, case, 1e9)
            ll_t, d2_t = _ll_out(f, turned, 1e9)
            mapped = _mapped(exists, d2.shape)
            if not (np.allclose(d2_t[mapped], d2[mapped], rtol=1e-6, atol=1e-6)
                    and np.allclose(ll_t[mapped], ll[mapped], rtol=1e-6, atol=1e-6)):
                _fail("association_log_likelihoods is wrong for landmarks behind the robot, where the measured and "
                      "the predicted bearing lie on both sides of +-pi: particles turned around with their "
                      "observations got other likelihoods than facing forward")


# ------------------------------------------------------ decisions (3 points, and 2 in the filter)
def _random_ll(rng: np.random.Generator, M: int, K: int, N: int, p_inf: float = 0.3):
    ll = rng.normal(-6.0, 3.0, (M, K, N))
    ll[rng.random((M, K, N)) < p_inf] = -np.inf
    return ll


def _choice(f, ll, lp0, me):
    return public._choice(f, ll, lp0, me)


@tests.of("associate")
def associate_threshold(ns: dict) -> None:
    f, iso = _get(ns, "associate")
    with iso:
        rng = np.random.default_rng(311)
        for lp0 in (-9.0, -5.0, -2.0):
            ll = _random_ll(rng, 30, 4, 6)
            out = _choice(f, ll, lp0, False)
            want = ref_assoc.associate(ll, lp0, False)
            if not np.array_equal(out, want):
                wrong_new = np.sum((out == -1) != (want == -1))
                _fail(f"associate (mutual_exclusion=False) made {wrong_new} wrong new-landmark decisions and "
                      f"{np.sum((out != want) & (want >= 0) & (out >= 0))} wrong landmark choices on random likelihoods "
                      f"with log p0 = {lp0:g}: take the most likely landmark if its log-likelihood is above log p0")
        # Without conflicts, mutual exclusion changes nothing.
        ll = np.full((10, 3, 5), -np.inf)
        for m in range(10):
            cols = rng.permutation(5)[:3]
            ll[m, np.arange(3), cols] = rng.uniform(-6, -1, 3)
        if not np.array_equal(_choice(f, ll, -8.0, True), ref_assoc.associate(ll, -8.0, True)):
            _fail("associate with mutual exclusion: when every observation wants a different landmark, each should "
                  "simply get its most likely one")


def _check_exclusive(out: np.ndarray) -> None:
    for m in range(len(out)):
        used = out[m][out[m] >= 0]
        if len(np.unique(used)) != len(used):
            _fail("associate with mutual_exclusion=True gave one landmark two observations of the same scan")


@tests.of("associate")
def associate_exclusion(ns: dict) -> None:
    f, iso = _get(ns, "associate")
    with iso:
        rng = np.random.default_rng(312)
        for _ in range(5):
            ll = _random_ll(rng, 40, 5, 3, p_inf=0.2)  # more observations than landmarks: conflicts
            out = _choice(f, ll, -9.0, True)
            _check_exclusive(out)
        # Particles without conflict keep their independent choice.
        ind = ref_assoc.associate(ll, -9.0, False)
        for m in range(len(ll)):
            used = ind[m][ind[m] >= 0]
            if len(np.unique(used)) == len(used) and not np.array_equal(out[m], ind[m]):
                _fail("associate with mutual exclusion changed the choice of a particle whose observations did not "
                      "compete for a landmark")


@tests.of("associate")
def associate_joint(ns: dict) -> None:
    f, iso = _get(ns, "associate")
    with iso:
        rng = np.random.default_rng(313)
        lp0 = -7.0
        for K, N in ((3, 3), (4, 2), (2, 4)):
            ll = _random_ll(rng, 50, K, N, p_inf=0.15)
            ll -= rng.uniform(0, 2, (50, K, 1))
            out = _choice(f, ll, lp0, True)
            for m in range(len(ll)):
                for k, n in enumerate(out[m]):
                    if n >= 0 and not ll[m, k, n] > lp0:
                        _fail("associate with mutual exclusion gave an observation a landmark that is outside the gate "
                              "or less likely than a new landmark (log p0)")
                if public._total(out[m], ll[m], lp0) < public._best_total(ll[m], lp0) - 1e-9:
                    _fail("associate with mutual exclusion: some scans got a joint association whose product of "
                          "likelihoods (new landmarks counting p0) is not the largest possible; deciding one "
                          "observation after the other is not enough (an assignment problem)")


# ------------------------------------------------------ existence (3 points)
def _existence_case(rng: np.random.Generator, M: int, N: int, spread: float, odds: tuple[float, float] = (-0.25, 6.0),
                    p_observed: float = 0.4):
    """Particles anywhere, landmarks within ``spread`` of each heading; log-odds multiples of 0.25 in ``odds``."""
    pose = np.column_stack([rng.normal(0, 1, (M, 2)), rng.uniform(-np.pi, np.pi, M)])
    ang = pose[:, 2:3] + rng.uniform(-spread, spread, (M, N))
    r = rng.uniform(0.5, 14.0, (M, N))
    mu = pose[:, None, :2] + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)
    exists = rng.random((M, N)) < 0.8
    log_odds = np.where(exists, 0.25 * rng.integers(round(4 * odds[0]), round(4 * odds[1]) + 1, (M, N)), 0.0)
    observed = exists & (rng.random((M, N)) < p_observed)
    return pose, mu, exists, log_odds, observed


def _ex_out(f, case, *args, pure: bool = False):
    out = public._tuple(call(f, *case, *args, pure=pure and "update_existence modified the arrays it was given: compute "
                             "new ones instead"), 2, "update_existence")
    M, N = case[2].shape
    odds = public._array(out[0], "update_existence's log_odds", (M, N)).astype(float)
    ex = public._array(out[1], "update_existence's exists", (M, N))
    return odds, ex.astype(bool)


@tests.of("existence")
def existence_hit_miss(ns: dict) -> None:
    f, iso = _get(ns, "update_existence")
    with iso:
        rng = np.random.default_rng(321)
        for hit, miss, cap in ((1.0, -0.25, 6.0), (0.7, -0.4, 3.0)):
            case = _existence_case(rng, 20, 10, 1.2)
            args = (1e3, 2 * np.pi, hit, miss, 0.0, cap)  # every landmark in view
            odds, ex = _ex_out(f, case, *args, pure=True)
            w_odds, w_ex = ref_assoc.update_existence(*case, *args)
            if not np.allclose(odds, w_odds, atol=1e-9):
                _fail(f"update_existence: wrong log-odds for landmarks in view (hit {hit:g}, miss {miss:g}, cap {cap:g}, "
                      "removed ones reset to 0)")
            if not np.array_equal(ex, w_ex):
                _fail("update_existence: the wrong landmarks were removed (remove those whose log-odds fall below "
                      "remove_below)")


@tests.of("existence")
def existence_in_view(ns: dict) -> None:
    f, iso = _get(ns, "update_existence")
    with iso:
        rng = np.random.default_rng(322)
        for view_range, fov in ((9.0, np.pi), (6.0, 2 * np.pi / 3), (12.0, 2 * np.pi)):
            # Nothing observed, log-odds far from the cap and from removal: only what counts as missed matters.
            case = _existence_case(rng, 20, 12, np.pi, odds=(2.0, 4.0), p_observed=0.0)
            args = (view_range, fov, 1.0, -0.25, 0.0, 6.0)
            odds, ex = _ex_out(f, case, *args)
            w_odds, w_ex = ref_assoc.update_existence(*case, *args)
            if not (np.allclose(np.where(w_ex, odds, 0.0), w_odds, atol=1e-9) and np.array_equal(ex, w_ex)):
                _fail(f"update_existence: wrong log-odds for landmarks all around the robot (view range {view_range:g} m, "
                      f"field of view {np.degrees(fov):.0f} deg): only a landmark within range and field of view "
                      "(from each particle's own pose and heading) can be missed")


@tests.of("existence")
def existence_clutter_removed(ns: dict) -> None:
    f, iso = _get(ns, "update_existence")
    with iso:
        step = _bound(ref3.fastslam_step_unknown, ns)  # the reference step, with the student's update_existence
        # The scene has a generator of its own: what the filter draws (here or in the student's process)
        # never changes the scans. With 20 clutter-free scans at the end the reference removes every
        # clutter landmark on 100 of 100 scene seeds (300-399); with 6 it did so on only about half.
        rng, filter_rng = np.random.default_rng(323), np.random.default_rng(10_323)
        clean = 20
        M = 5
        real = np.array([[3.0, 2.0], [5.0, -1.5], [7.0, 1.0], [4.0, -3.5], [6.5, 4.0], [2.5, -0.5]])
        da, existence = _configs(ns)
        pose = np.zeros((M, 3))
        log_w = np.full(M, -np.log(M))
        mu, Sigma, exists, log_odds = (np.zeros((M, 0) + tail, dtype) for tail, dtype in
                                       (((2,), float), ((2, 2), float), ((), bool), ((), float)))
        n_scans = 34 + clean
        for k in range(n_scans):
            seen = real[rng.random(len(real)) < 0.85]
            n_c = int(rng.integers(1, 3)) if k < n_scans - clean else 0
            clutter = []
            while len(clutter) < n_c:
                r, b = rng.uniform(2, 8), rng.uniform(-1.3, 1.3)
                c = np.array([r * np.cos(b), r * np.sin(b)])
                if np.min(np.linalg.norm(real - c, axis=1)) > 1.5:
                    clutter.append(c)
            pts = np.vstack([seen, *clutter]) if clutter else seen
            z = range_bearing(np.zeros(3), pts) + rng.normal(0, [0.05, 0.01], (len(pts), 2))
            try:
                with np.errstate(all="ignore"):
                    pose, log_w, mu, Sigma, exists, log_odds, _ = step(
                        pose, log_w, mu, Sigma, exists, log_odds, np.zeros(3), z, np.zeros(4), Q, filter_rng, da, existence,
                        *SENSOR)
            except CheckFailed:
                raise
            except Exception as e:
                _fail(f"the filter step failed with your update_existence: {type(e).__name__}: {e}")
        for m in range(M):
            lm = mu[m][exists[m]]
            near = np.array([np.min(np.linalg.norm(lm - r, axis=1)) if len(lm) else np.inf for r in real])
            if np.any(near > 0.3):
                _fail(f"update_existence: after {n_scans} scans of a static scene, real landmarks (detected 85 % of the "
                      "time) were removed")
            if len(lm) > len(real):
                _fail(f"update_existence: after {n_scans} scans of a static scene with clutter (none in the last {clean} scans), "
                      f"a particle still has {len(lm) - len(real)} landmarks created by clutter: they were in view "
                      "and never seen again")


# ------------------------------------------- the decisions in the filter (2 points)
@tests.of("associate")
def filter_accuracy(ns: dict) -> None:
    """The student's ``associate`` in the notebook's filter (the provided step and loop) on held-out logs.

    The filter runs in the student's process, in one call per log (the log goes there without its truth and
    without the observations' ids: they are the answer); the estimate and the association are scored here.
    The notebook's settings are the loop's defaults (``AssociationConfig()``, ``ExistenceConfig()``).
    """
    student_function(ns, "associate")
    run = student_function(ns, "run_filter")
    folder, info = course_data("lesson3")
    with isolated(ns, REFERENCE, {"associate", "fastslam_step_unknown", "run_filter"}):
        for item in info["logs"]:
            log = load_log(folder / item["file"])
            log = log.head(min(int(item.get("steps", log.n_steps)), log.n_steps))
            unlabelled = replace(log, obs_id=np.full_like(log.obs_id, UNKNOWN_ID))
            out = call(run, unlabelled, item["n_particles"], np.random.default_rng(item["seeds"][0]),
                       seconds=item["seconds"], name="run_filter with your associate (on a held-out log)")
            if not isinstance(out, tuple) or len(out) != 4 or not isinstance(out[2], tuple) or len(out[2]) < 2:
                _fail("run_filter should return (estimate, n_eff, final, assoc)")
            est = np.asarray(out[0], dtype=float)
            assoc = np.asarray(out[3])
            lw = np.asarray(out[2][1], dtype=float)
            if (est.shape != (log.n_steps, 3) or assoc.ndim != 2 or assoc.shape[1] != log.n_observations
                    or lw.shape != (assoc.shape[0],) or not np.isfinite(est).all()):
                _fail("run_filter with your associate gave estimates of the wrong shape or with nan")
            am = association_metrics(log.obs_id, assoc[int(np.argmax(lw))])
            err = ate(est, log.truth).rmse_xy
            if not am.correct >= item["min_correct"]:
                _fail(f"your filter associates too few observations correctly on a held-out log: {am.correct:.0%} "
                      f"(needs at least {item['min_correct']:.0%}; wrong {am.wrong:.0%}, duplicates {am.false_new:.0%})")
            if not err <= item["max_ate"]:
                _fail(f"your filter is not accurate enough on a held-out log: trajectory error {err:.2f} m (needs at "
                      f"most {item['max_ate']:.2f} m; dead reckoning: {item['dead_reckoning_ate']:.2f} m)")


#: Grading check of every test cell (grade id -> check), and each task's test cells.
GRADERS, TASKS = tests.graders, tests.tasks

grade = make_grader(GRADERS)


def calibrate(log, n_particles: int = 20, seeds: tuple[int, ...] = (0, 1, 2)) -> dict[str, float]:
    """Bounds of the filter check for one held-out log, from the reference (generous, far from dead reckoning).

    The filter check runs on the first ``grading["steps"]`` steps of the log
    (see :data:`autograder.lessons.LESSONS`); so does the calibration.
    """
    from autograder.lessons import get_lesson

    steps = int(get_lesson("lesson3").grading.get("steps", log.n_steps))
    log = log.head(min(steps, log.n_steps))
    correct, ates = [], []
    for seed in seeds:
        est, _, final, assoc = ref3.run_filter(log, n_particles, np.random.default_rng(seed))
        correct.append(association_metrics(log.obs_id, assoc[int(np.argmax(final[1]))]).correct)
        ates.append(ate(est, log.truth).rmse_xy)
    dr = float(ate(log.dead_reckoning(), log.truth).rmse_xy)
    # Association is what this lesson grades: a correct filter passes with a wide margin, one that maps
    # every observation anew (or merges everything) does not. The trajectory bound only catches a
    # filter that does not correct its pose at all.
    min_correct = min(min(correct) - 0.1, 0.8)
    max_ate = max(2.0 * max(ates), float(np.mean(ates)) + 0.5)
    if max_ate > 0.8 * dr or min_correct < 0.5:
        raise ValueError(f"held-out log unsuitable: reference ATE up to {max(ates):.2f} m (dead reckoning {dr:.2f} m), "
                         f"correct associations down to {min(correct):.0%}")
    return {
        "steps": int(log.n_steps),
        "reference_correct": float(np.mean(correct)),
        "reference_correct_min": float(min(correct)),
        "min_correct": float(min_correct),
        "reference_ate": float(np.mean(ates)),
        "reference_ate_max": float(max(ates)),
        "dead_reckoning_ate": dr,
        "max_ate": float(max_ate),
    }
