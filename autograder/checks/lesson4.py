"""Hidden checks of lesson 4 (landmark detection). Instructor side: never released.

As in lessons 1 to 3: properties with tolerances on randomised (seeded)
synthetic scans and arcs, the public self-check of a function first, and every
other graded or provided function swapped for the reference while one is
tested (:func:`autograder.checks.isolated`), so that one mistake costs the
points of its own task only. The rejection rules are graded against the
reference's verdicts on the same segments (walls, corners, posts seen from
many places), the detector on synthetic scans and on a held-out recording of
the lidar world (precision, recall and centre error above bounds calibrated
with the reference).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autograder.checks import HiddenTests, course_data, isolated, make_grader, student_function
from sim.course.checks import lesson4 as public
from sim.course.checks import CheckFailed, call
from sim.log import load_log
from sim.metrics import log_detection_metrics
from solutions import detection as ref

__all__ = ["grade", "GRADERS", "TASKS", "REFERENCE", "calibrate"]

#: The lesson's hidden tests (see :class:`autograder.checks.HiddenTests`).
tests = HiddenTests()


#: The graded functions of the lesson, and the provided ones, with their reference implementations.
REFERENCE = {
    "scan_points": ref.scan_points,
    "is_full_turn": ref.is_full_turn,
    "find_breaks": ref.find_breaks,
    "segment_scan": ref.segment_scan,
    "fit_circle_kasa": ref.fit_circle_kasa,
    "refine_circle": ref.refine_circle,
    "fit_line": ref.fit_line,
    "fit_corner": ref.fit_corner,
    "fit_circle_taubin": ref.fit_circle_taubin,
    "fit_circle": ref.fit_circle,
    "fit_segment": ref.fit_segment,
    "screen_segments": ref.screen_segments,
    "classify_segment": ref.classify_segment,
    "circle_measurement": ref.circle_measurement,
    "detect": ref.detect,
    "detect_log": ref.detect_log,
}

CONFIG = ref.DetectorConfig()
SIGMA = public.SIGMA
B = public.ANGLES.size
VERDICTS = ("",) + ref.REJECTIONS


def _fail(msg: str) -> None:
    raise CheckFailed(msg)


def _get(ns: dict, name: str):
    return student_function(ns, name), isolated(ns, REFERENCE, {name})


def _config(ns: dict):
    cls = ns.get("DetectorConfig", ref.DetectorConfig)
    try:
        return cls()
    except Exception:  # the provided class was changed: take the reference one
        return CONFIG


def _noisy(r: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.where(np.isfinite(r), r + SIGMA * rng.standard_normal(r.shape), np.inf)


def _random_scan(rng: np.random.Generator, n_posts: int = 6):
    posts = []
    while len(posts) < n_posts:
        d, a, R = rng.uniform(1.2, 8.0), rng.uniform(-np.pi, np.pi), rng.choice([0.1, 0.2, 0.3])
        c = d * np.array([np.cos(a), np.sin(a)])
        if all(np.hypot(*(c - p[:2])) > 1.5 for p in posts):
            posts.append((c[0], c[1], R))
    walls = [public.wall_segment(rng.uniform(9, 12), rng.uniform(0, 2 * np.pi), 30.0) for _ in range(4)]
    boxes = public.box_sides(*(rng.uniform(3, 6) * np.array([np.cos(t := rng.uniform(0, 6.3)), np.sin(t)])), 1.0, 0.8, t)
    r, hit = public.cast_scan(posts, walls + boxes)
    return _noisy(r, rng), hit, posts


# ------------------------------------------------------ segmentation (2 points)
@tests.of("segmentation")
def segments_breaks(ns: dict) -> None:
    f, iso = _get(ns, "find_breaks")
    config = _config(ns)
    with iso:
        public.check_find_breaks(f, config)
        rng = np.random.default_rng(401)
        stack = np.stack([_random_scan(rng)[0] for _ in range(4)])
        stack[0, rng.integers(0, B, 20)] = np.inf
        for circular in (True, False):
            want = ref.find_breaks(stack, CONFIG, circular=circular)
            for row, w in zip(stack, want):
                got = np.asarray(call(f, row.copy(), config, circular=circular, name="find_breaks"))
                if got.shape != w.shape or not np.array_equal(got, w):
                    _fail("find_breaks disagrees on scans of posts, walls and boxes at many ranges: check the jump "
                          "threshold (both of its parts) and the neighbour of each beam")
            got = np.asarray(call(f, stack.copy(), config, circular=circular, name="find_breaks"))
            if got.shape != want.shape or not np.array_equal(got, want):
                _fail("find_breaks should also work on a stack of scans (S, B), one row per scan")


@tests.of("segmentation")
def segments_ring(ns: dict) -> None:
    f, iso = _get(ns, "segment_scan")
    config = _config(ns)
    with iso:
        public.check_segment_scan(f, config)
        rng = np.random.default_rng(402)
        for i in range(12):
            r, _, _ = _random_scan(rng)
            if i % 3 == 0:  # a post right behind the robot: its segment runs across the seam
                behind, _ = public.cast_scan([(-rng.uniform(2, 5), rng.uniform(-0.05, 0.05), 0.3)])
                r = np.where(np.isfinite(behind), _noisy(behind, rng), r)
            if i % 4 == 1:
                r[rng.integers(0, B, 15)] = np.inf
            for circular in (True, False):
                got = public._segments(f, r, config, circular)
                want = ref.segment_scan(r, CONFIG, circular=circular)
                if not np.array_equal(got, want):
                    where = "across the seam of a full turn" if circular else "of a scan that is not a full turn"
                    _fail(f"segment_scan's segments are wrong for a random scan {where} (with posts, walls, boxes "
                          "and missing returns)")


# ------------------------------------------------------ the algebraic fit (2 points)
def _random_arcs(rng: np.random.Generator, n_arcs: int, n_points: int, span=(0.3, 1.4)):
    centres = rng.uniform(-8, 8, (n_arcs, 2))
    radii = rng.uniform(0.05, 2.0, n_arcs)
    spans = rng.uniform(*span, n_arcs)
    arcs = np.stack([public.arc_points(c, R, s, n_points) for c, R, s in zip(centres, radii, spans)])
    return arcs, centres, radii


@tests.of("algebraic_fit")
def kasa_exact(ns: dict) -> None:
    f, iso = _get(ns, "fit_circle_kasa")
    with iso:
        public.check_fit_circle_kasa(f)
        rng = np.random.default_rng(403)
        arcs, centres, radii = _random_arcs(rng, 20, 6)
        for p, c, R in zip(arcs, centres, radii):
            gc, gR = public._fit(f, p)
            if not (np.allclose(gc, c, atol=1e-6 * (1 + R)) and np.isclose(gR, R, atol=1e-6 * (1 + R))):
                _fail("fit_circle_kasa is not exact on noise-free arcs of random circles (anywhere in the plane, "
                      "radius 5 cm to 2 m)")
        gc, gR = public._fit(f, arcs.reshape(4, 5, 6, 2))
        if not (np.allclose(gc, centres.reshape(4, 5, 2), atol=1e-6) and np.allclose(gR, radii.reshape(4, 5), atol=1e-6)):
            _fail("fit_circle_kasa: a stack of stacks of arcs (4, 5, n, 2) should give (4, 5) circles")


@tests.of("algebraic_fit")
def kasa_noisy(ns: dict) -> None:
    f, iso = _get(ns, "fit_circle_kasa")
    with iso:
        rng = np.random.default_rng(404)
        errs, errs_ref = [], []
        for _ in range(60):
            R = rng.uniform(0.2, 0.5)
            c = rng.uniform(2, 6) * np.array([1.0, 0.0])
            p = public.arc_points(c, R, 1.3, 15) + rng.normal(0, 0.005, (15, 2))
            gc, gR = public._fit(f, p)
            errs.append(np.hypot(*(gc - c)))
            errs_ref.append(np.hypot(*(ref.fit_circle_kasa(p)[0] - c)))
        if not np.median(errs) <= max(2.0 * np.median(errs_ref), 0.01):
            _fail(f"fit_circle_kasa: on noisy arcs (5 mm noise, 15 points) the median centre error is "
                  f"{100 * np.median(errs):.1f} cm; a least squares fit of the circle equation does much better")


# ------------------------------------------------------ the geometric fit (2 points)
@tests.of("geometric_fit")
def refine_exact(ns: dict) -> None:
    f, iso = _get(ns, "refine_circle")
    with iso:
        public.check_refine_circle(f)
        rng = np.random.default_rng(405)
        arcs, centres, radii = _random_arcs(rng, 15, 8, span=(0.6, 1.5))
        for p, c, R in zip(arcs, centres, radii):
            start = c + rng.normal(0, 0.05 * R, 2)
            gc, gR, _, rss = public._refine(f, p, start, R * rng.uniform(0.9, 1.1), SIGMA, None, 8)
            if not (np.allclose(gc, c, atol=1e-6) and abs(gR - R) < 1e-6 and rss < 1e-10):
                _fail("refine_circle does not converge onto noise-free arcs of random circles from starts a few "
                      "percent of the radius off")
        for _ in range(10):
            c = rng.uniform(2, 6, 2)
            p = public.arc_points(c, 0.2, 0.9, 7) + rng.normal(0, SIGMA, (7, 2))
            c0, R0 = ref.fit_circle_kasa(p)
            want = ref.refine_circle(p, c0, R0, sigma=SIGMA, iterations=5)
            gc, gR, _, rss = public._refine(f, p, c0, R0, SIGMA, None)
            if not (np.allclose(gc, want[0], atol=1e-5) and abs(gR - want[1]) < 1e-5 and abs(rss - want[3]) < 1e-8):
                _fail("refine_circle: on noisy arcs, the Gauss-Newton iterations should reach the circle of least "
                      "geometric cost (and report its rss)")


@tests.of("geometric_fit")
def refine_prior(ns: dict) -> None:
    f, iso = _get(ns, "refine_circle")
    with iso:
        rng = np.random.default_rng(406)
        prior = CONFIG.radius_prior
        for _ in range(10):
            c = rng.uniform(4, 8) * np.array([1.0, 0.0])
            p = public.arc_points(c, rng.choice([0.1, 0.2, 0.3]), 0.1, 3) + rng.normal(0, SIGMA, (3, 2))
            start = p.mean(axis=0) * (1 + prior[0] / np.hypot(*p.mean(axis=0)))
            want = ref.refine_circle(p, start, prior[0], sigma=SIGMA, radius_prior=prior, iterations=5)
            gc, gR, A, rss = public._refine(f, p, start, prior[0], SIGMA, prior)
            if not (abs(gR - want[1]) < 1e-4 and np.allclose(gc, want[0], atol=1e-4)):
                _fail("refine_circle: with a radius prior (R_0, s_R), three points of a far post should give the "
                      "circle of least cost including (R - R_0)^2 / s_R^2")
            if not np.allclose(A, want[2], rtol=1e-3, atol=1e-6):
                _fail("refine_circle: A at the solution should include the prior's information 1 / s_R^2 on the "
                      "radius")


# ------------------------------------------------------ rejection (3 points)
def _segments_of(r: np.ndarray, hit: np.ndarray, label):
    """(points, reference circle) of every segment of a scan that passes the screening and ``label(hit ids)``."""
    pts = ref.scan_points(public.ANGLES, r)
    segments = ref.segment_scan(r, CONFIG, circular=True)
    out = []
    for (s0, s1), screened in zip(segments, ref.screen_segments(public.ANGLES, r, segments, CONFIG)):
        idx = np.arange(s0, s1) % B
        if screened or not label(hit[idx]):
            continue
        fit = ref.fit_segment(pts[idx], CONFIG, SIGMA)
        out.append((pts[idx], (fit.centre, float(fit.radius), float(fit.rss))))
    return out


def _verdicts(f, config, segments) -> tuple[list[str], list[str]]:
    got, want = [], []
    for p, (c, R, rss) in segments:
        v = call(f, p.copy(), c.copy(), R, rss, config, SIGMA, name="classify_segment")
        if not isinstance(v, str) or v not in VERDICTS:
            _fail(f"classify_segment should return '' or the name of a rule ({', '.join(VERDICTS[1:])}), got {v!r}")
        got.append(v)
        want.append(ref.classify_segment(p, c, R, rss, CONFIG, SIGMA))
    return got, want


def _same_rule(got: list[str], want: list[str], rules: tuple[str, ...], what: str) -> None:
    """The rules of ``rules`` must reject what the reference's do (the first failed rule counts; one slip allowed)."""
    for rule in rules:
        should = [g for g, w in zip(got, want) if w == rule]
        if sum(1 for g in should if g != rule) > max(1, len(should) // 20):
            others = sorted({g or "accepted" for g in should if g != rule})
            _fail(f"classify_segment: of {len(should)} {what} that the rule {rule!r} rejects first, yours gave "
                  f"{sum(1 for g in should if g != rule)} another verdict ({', '.join(others)}); apply the rules in "
                  "the order of the docstring, each with its threshold")


def _accepted(v: list[str]) -> int:
    return sum(1 for x in v if x == "")


@tests.of("rejection")
def reject_walls(ns: dict) -> None:
    f, iso = _get(ns, "classify_segment")
    config = _config(ns)
    with iso:
        rng = np.random.default_rng(407)
        segs = []
        for d in np.linspace(1.0, 9.0, 17):
            for a in rng.uniform(0, 2 * np.pi, 3):  # short pieces (as seen between two posts), and long walls
                r, hit = public.cast_scan((), [public.wall_segment(d, a, rng.choice([rng.uniform(0.1, 0.4), 10.0]))])
                r = _noisy(r, rng)
                segs += _segments_of(r, hit, lambda h: np.all(h == -2))
        got, want = _verdicts(f, config, segs)
        if _accepted(got) > _accepted(want) + 1:
            _fail(f"classify_segment took {_accepted(got)} of {len(segs)} pieces of straight walls for posts")
        _same_rule(got, want, ("straight",), "pieces of straight walls, short and long")


@tests.of("rejection")
def reject_corners(ns: dict) -> None:
    f, iso = _get(ns, "classify_segment")
    config = _config(ns)
    with iso:
        rng = np.random.default_rng(408)
        segs = []
        for _ in range(40):
            d, t = rng.uniform(1.5, 7.0), rng.uniform(0, 2 * np.pi)
            size = rng.uniform(0.3, 1.2, 2)
            r, hit = public.cast_scan((), public.box_sides(d * np.cos(t), d * np.sin(t), *size, rng.uniform(0, np.pi)))
            segs += _segments_of(_noisy(r, rng), hit, lambda h: np.all(h == -2))
        got, want = _verdicts(f, config, segs)
        if _accepted(got) > _accepted(want) + 2:
            _fail(f"classify_segment took {_accepted(got)} of {len(segs)} segments of boxes (corners and faces) "
                  "for posts")
        _same_rule(got, want, ("corner",), "box corners")


@tests.of("rejection")
def accept_posts(ns: dict) -> None:
    f, iso = _get(ns, "classify_segment")
    config = _config(ns)
    with iso:
        public.check_classify_segment(f, config, lambda p: ref.fit_segment(p, CONFIG, SIGMA))
        rng = np.random.default_rng(409)
        segs = []
        for i in range(40):
            d, t, R = rng.uniform(1.5, 7.5), rng.uniform(0, 2 * np.pi), [0.1, 0.2, 0.3][i % 3]
            c = d * np.array([np.cos(t), np.sin(t)])
            circles = [(c[0], c[1], R)]
            if i % 2:  # partly hidden behind a nearer post
                side = np.array([-np.sin(t), np.cos(t)]) * (R + rng.uniform(-0.05, 0.15))
                circles.append((*(c * 0.6 + side * 0.6), 0.1))
            r, hit = public.cast_scan(circles, [public.wall_segment(d + 3.0, t, 30.0)])
            segs += _segments_of(_noisy(r, rng), hit, lambda h: np.mean(h == 0) > 0.8)
        got, want = _verdicts(f, config, segs)
        if _accepted(got) < _accepted(want) - 1:
            _fail(f"classify_segment rejected {len(segs) - _accepted(got)} of {len(segs)} posts (radius 0.1 to "
                  "0.3 m, 1.5 to 7.5 m away, some partly hidden)")


# ------------------------------------------------------ the measurement (2 points)
def _measure(f, c, cov):
    out = call(f, c.copy(), cov.copy(), name="circle_measurement")
    if not isinstance(out, tuple) or len(out) != 2:
        _fail("circle_measurement should return (z, Q)")
    return np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=float)


def _random_centres(rng: np.random.Generator, K: int):
    c = rng.uniform(-9, 9, (K, 2))
    A = rng.normal(0, 0.03, (K, 2, 2))
    return c, A @ np.swapaxes(A, -1, -2) + 1e-5 * np.eye(2)


@tests.of("measurement")
def measurement_values(ns: dict) -> None:
    f, iso = _get(ns, "circle_measurement")
    with iso:
        public.check_circle_measurement(f)
        rng = np.random.default_rng(410)
        c, cov = _random_centres(rng, 30)
        z, _ = _measure(f, c, cov)
        want, _ = ref.circle_measurement(c, cov)
        if z.shape != want.shape or not np.allclose(z, want, atol=1e-9):
            _fail("circle_measurement: range and bearing are wrong for random centres around the robot")


@tests.of("measurement")
def measurement_cov(ns: dict) -> None:
    f, iso = _get(ns, "circle_measurement")
    with iso:
        rng = np.random.default_rng(411)
        c, cov = _random_centres(rng, 30)
        _, Q = _measure(f, c, cov)
        _, want = ref.circle_measurement(c, cov)
        if Q.shape != want.shape or not np.allclose(Q, want, rtol=1e-7, atol=1e-14):
            _fail("circle_measurement: Q is wrong for random centres and covariances (propagate the centre's "
                  "covariance to range and bearing with the Jacobian)")
        _, Q2 = _measure(f, c[:6].reshape(2, 3, 2), cov[:6].reshape(2, 3, 2, 2))
        if Q2.shape != (2, 3, 2, 2):
            _fail("circle_measurement should work on stacks of centres (..., 2) and covariances (..., 2, 2)")


# ------------------------------------------------------ the detector (3 points)
def _match(z_got: np.ndarray, z_want: np.ndarray, tol: float = 0.01) -> bool:
    if len(z_got) != len(z_want):
        return False
    a = public._points(z_got[:, 0], z_got[:, 1]) if len(z_got) else np.zeros((0, 2))
    b = public._points(z_want[:, 0], z_want[:, 1]) if len(z_want) else np.zeros((0, 2))
    return all(np.min(np.hypot(*(a - q).T)) < tol for q in b)


@tests.of("detector")
def detect_synthetic(ns: dict) -> None:
    f, iso = _get(ns, "detect")
    config = _config(ns)
    with iso:
        public.check_detect(f, config)
        rng = np.random.default_rng(412)
        for i in range(8):
            r, _, posts = _random_scan(rng, 5)
            if i % 2 == 0:  # a post right behind the robot, across the seam
                behind, _ = public.cast_scan([(-rng.uniform(2, 5), rng.uniform(-0.05, 0.05), 0.2)])
                r = np.where(np.isfinite(behind) & ~(r < behind), _noisy(behind, rng), r)
            z, Q, radius, seg = public._detect(f, r, config)
            want = ref.detect(public.ANGLES, r, CONFIG, sigma=SIGMA)
            if not _match(z, want[0]):
                _fail(f"detect found {len(z)} posts where there are {len(want[0])} detectable ones (scans of posts, "
                      "walls and boxes, posts partly hidden and across the seam of the full turn)")
            if len(z) and not np.allclose(np.sort(radius), np.sort(want[2]), atol=1e-3):
                _fail("detect: the radii of the detections are not their fitted circles' radii")


@tests.of("detector")
def detect_heldout(ns: dict) -> None:
    student_function(ns, "detect")
    folder, info = course_data("lesson4")
    with isolated(ns, REFERENCE, {"detect"}):
        for item in info["logs"]:
            log = load_log(folder / item["file"])
            log = log.head(min(int(item.get("steps", log.n_steps)), log.n_steps))
            det = call(ref.detect_log, log, CONFIG, detector=ns["detect"], seconds=item["seconds"],
                       name="detect (over the scans of a held-out log)")
            m = log_detection_metrics(det)
            if not m.precision >= item["min_precision"]:
                _fail(f"your detector's precision on a held-out log is {m.precision:.2f} (needs at least "
                      f"{item['min_precision']:.2f}): too many of its detections are no posts")
            if not m.recall >= item["min_recall"]:
                _fail(f"your detector's recall on a held-out log is {m.recall:.2f} (needs at least "
                      f"{item['min_recall']:.2f}): it misses posts hit by 3 or more beams within 8 m")
            if not m.median_error <= item["max_median_error"]:
                _fail(f"your detector's median centre error on a held-out log is {100 * m.median_error:.1f} cm "
                      f"(needs at most {100 * item['max_median_error']:.1f} cm)")




#: Grading check of every test cell (grade id -> check), and each task's test cells.
GRADERS, TASKS = tests.graders, tests.tasks

grade = make_grader(GRADERS)


def calibrate(log, n_particles: int = 0, **_: Any) -> dict[str, float]:
    """Bounds of the held-out detection check, from the teaching reference on the graded part of the log.

    ``n_particles`` is unused (no filter is graded); the check runs on the first
    ``grading["steps"]`` steps (see :data:`autograder.lessons.LESSONS`).
    """
    from autograder.lessons import get_lesson

    if log.scans is None:
        raise ValueError("lesson 4 needs held-out logs with lidar scans: build the course with the PyBullet world")
    steps = int(get_lesson("lesson4").grading.get("steps", log.n_steps))
    log = log.head(min(steps, log.n_steps))
    m = log_detection_metrics(ref.detect_log(log, CONFIG, detector=ref.detect))
    if not (m.precision > 0.9 and m.recall > 0.9):
        raise ValueError(f"held-out log unsuitable: the reference detector has precision {m.precision:.3f}, recall {m.recall:.3f}")
    # A correct detector passes with a margin; one that keeps walls or corners, misses posts, or measures
    # the centres badly (e.g. the centroid of the points) does not.
    return {
        "steps": int(log.n_steps),
        "reference_precision": float(m.precision),
        "reference_recall": float(m.recall),
        "reference_median_error": float(m.median_error),
        "min_precision": float(min(m.precision - 0.02, 0.95)),  # keeping the walls' short pieces costs ~0.06
        "min_recall": float(min(m.recall - 0.03, 0.9)),
        "max_median_error": float(max(2.0 * m.median_error, 0.05)),
    }
