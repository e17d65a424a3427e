"""Hidden checks of lesson 4 (landmark detection). Instructor side: never released.

As in lessons 1 to 3: properties with tolerances on randomised (seeded)
synthetic scans and arcs, after the part of the public self-check that is
about the same property (each hidden test checks one property), and every
other graded or provided function swapped for the reference while one is
tested (:func:`autograder.checks.isolated`), so that one mistake costs the
points of its own task only. The rejection rules are graded against the
reference's verdicts on the same segments (walls, corners, posts seen from
many places) and, with the provided detector, on a held-out recording of the
lidar world (precision and recall above bounds calibrated with the reference).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from autograder.checks import HiddenTests, course_data, isolated, make_grader, student_function
from sim.course.checks import lesson4 as public
from sim.course.checks import CheckFailed, call
from sim.log import Log, load_log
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
def _random_stack(rng: np.random.Generator, n_scans: int = 4) -> np.ndarray:
    stack = np.stack([_random_scan(rng)[0] for _ in range(n_scans)])
    stack[0, rng.integers(0, B, 20)] = np.inf
    stack[1, rng.integers(0, B, 10)] = np.nan
    return stack


@tests.of("segmentation")
def segments_breaks(ns: dict) -> None:
    """The jump threshold: breaks between beams with returns, away from the seam."""
    f, iso = _get(ns, "find_breaks")
    config = _config(ns)
    with iso:
        public.breaks_at_jumps(f, config)
        rng = np.random.default_rng(401)
        stack = _random_stack(rng)
        finite = np.isfinite(stack)
        inner = finite[:, :-1] & finite[:, 1:]  # pairs of beams with returns, not across the seam
        for circular in (True, False):
            want = ref.find_breaks(stack, CONFIG, circular=circular)[:, :-1][inner]
            rows = np.stack([np.asarray(call(f, row.copy(), config, circular=circular, name="find_breaks"))
                             for row in stack])
            if rows.shape != stack.shape or not np.array_equal(rows[:, :-1][inner], want):
                _fail("find_breaks disagrees on scans of posts, walls and boxes at many ranges: check the jump "
                      "threshold (both of its parts) and the neighbour of each beam")
            got = np.asarray(call(f, stack.copy(), config, circular=circular, name="find_breaks"))
            if got.shape != stack.shape or not np.array_equal(got[:, :-1][inner], want):
                _fail("find_breaks should also work on a stack of scans (S, B), one row per scan (work along the "
                      "last axis)")


@tests.of("segmentation")
def segments_ring(ns: dict) -> None:
    """Missing returns break the scan; the last element is the seam of a ring, or True."""
    f, iso = _get(ns, "find_breaks")
    config = _config(ns)
    with iso:
        public.breaks_at_missing_returns(f, config)
        public.breaks_at_the_seam(f, config)
        rng = np.random.default_rng(402)
        stack = _random_stack(rng)
        for row in stack:
            missing = ~np.isfinite(row)
            got = public._breaks(f, row, config, True)
            if not np.all(got[missing] & got[np.roll(missing, -1)]):
                _fail("find_breaks: on random scans with missing returns (inf and nan), a beam without a return "
                      "should break the scan on both of its sides")
            for shift in (1, 90, 181):  # a full turn is a ring: where it starts does not matter
                if not np.array_equal(public._breaks(f, np.roll(row, shift), config, True), np.roll(got, shift)):
                    _fail("find_breaks: on a full turn, turning the scan (np.roll of the ranges) should turn its "
                          "breaks the same way: the last element compares beam B - 1 with beam 0 like any other pair")
            if not public._breaks(f, row, config, False)[-1]:
                _fail("find_breaks: a scan that is not a full turn always ends with a break")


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


# ------------------------------------------------------ rejection (5 points)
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
        public.walls_are_straight(f, config, lambda p: ref.fit_segment(p, CONFIG, SIGMA))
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
        public.corners_are_rejected(f, config, lambda p: ref.fit_segment(p, CONFIG, SIGMA))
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
        public.posts_are_accepted(f, config, lambda p: ref.fit_segment(p, CONFIG, SIGMA))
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
        public.measurement_values(f)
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
        public.measurement_covariance(f)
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


# ------------------------------------- the detector on held-out recordings (2 points of rejection)
@tests.of("rejection")
def detect_heldout(ns: dict) -> None:
    """The notebook's detector (the provided ``detect`` and ``detect_log``) with the student's classify_segment on
    held-out recordings: precision and recall.

    The detector runs in the student's process, in one call over the whole log (the log goes there without its
    truth); the detections are scored here against the held-out log's truth.
    """
    student_function(ns, "classify_segment")
    detect, run = student_function(ns, "detect"), student_function(ns, "detect_log")
    folder, info = course_data("lesson4")
    with isolated(ns, REFERENCE, {"classify_segment", "detect", "detect_log"}):
        for item in info["logs"]:
            log = load_log(folder / item["file"])
            log = log.head(min(int(item.get("steps", log.n_steps)), log.n_steps))
            det = call(run, log, detector=detect, seconds=item["seconds"],
                       name="detect_log with your classify_segment (over the scans of a held-out log)")
            if not isinstance(det, Log) or det.n_steps != log.n_steps:
                _fail("detect_log (provided) should return the log with its observations replaced by the detections")
            m = log_detection_metrics(replace(det, truth=log.truth, landmark_id=log.landmark_id,
                                              landmark_xy=log.landmark_xy, scans=log.scans, world=log.world))
            if not m.precision >= item["min_precision"]:
                _fail(f"the detector with your classify_segment has precision {m.precision:.2f} on a held-out log "
                      f"(needs at least {item['min_precision']:.2f}): it takes too many walls and boxes for posts")
            if not m.recall >= item["min_recall"]:
                _fail(f"the detector with your classify_segment has recall {m.recall:.2f} on a held-out log (needs "
                      f"at least {item['min_recall']:.2f}): it rejects posts hit by 3 or more beams within 8 m")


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
    # A correct classify_segment passes with a margin; one that keeps walls or corners, or rejects posts, does not.
    return {
        "steps": int(log.n_steps),
        "reference_precision": float(m.precision),
        "reference_recall": float(m.recall),
        "reference_median_error": float(m.median_error),
        # The screening rules (provided) already drop most walls: a classify_segment that accepts every
        # screened segment loses only a few hundredths of precision, so the bound stays close.
        "min_precision": float(min(m.precision - 0.015, 0.97)),
        "min_recall": float(min(m.recall - 0.03, 0.9)),
    }
