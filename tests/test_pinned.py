"""Pinned estimates: refactoring the reference must not change what it computes.

Each case runs one reference filter on a fixed synthetic log with a fixed
seed and compares a SHA-256 digest of its outputs (the exact float64 bytes)
with the digest recorded when the case was added. A change of the digest
means the change of code changed the arithmetic (another order of
operations, another random draw): either undo it, or, if the new result is
intended, say why in the commit and re-record with::

    python tests/test_pinned.py

which prints the current digests in the form of ``PINNED`` below.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np
import pytest

from sim.synthetic import SyntheticWorld, simulate

pytestmark = pytest.mark.fast

_WORLD = SyntheticWorld(n_landmarks=12, n_steps=80)


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


def _fastslam(**config) -> Callable[[], str]:
    def run() -> str:
        from solutions.fastslam import FastSLAMConfig, run_fastslam

        log = simulate(_WORLD, rng=3)
        res = run_fastslam(log, FastSLAMConfig(n_particles=25, **config), rng=7)
        return _digest(res.mean, res.cov, res.path, res.n_eff, res.landmark_id, res.landmark_mu, res.landmark_Sigma)

    return run


def _lesson1() -> str:
    from solutions.lesson1 import run_filter

    log = simulate(_WORLD, rng=3)
    estimate, n_eff, final = run_filter(log, 25, np.random.default_rng(7))
    return _digest(estimate, n_eff, *final)


def _lesson3() -> str:
    from solutions.lesson3 import run_filter

    log = simulate(_WORLD, rng=3)
    estimate, n_eff, final, assoc = run_filter(log, 25, np.random.default_rng(7))
    return _digest(estimate, n_eff, *final, assoc)


def _scans_log():
    """A log of 24 synthetic 360-beam scans (posts, walls, boxes, a post across the seam, missing returns).

    Exact ranges from the lesson 4 ray caster plus seeded range noise, stored as float32 like a
    recording; the poses are all zero (only the scans matter here).
    """
    from sim.course.checks import lesson4 as scenes
    from sim.log import LidarScans, make_log

    rng = np.random.default_rng(20)
    rows, hits = [], []
    for i in range(24):
        posts = [(d * np.cos(a), d * np.sin(a), R) for d, a, R in
                 zip(rng.uniform(1.2, 9.0, 6), rng.uniform(-np.pi, np.pi, 6), rng.choice([0.1, 0.2, 0.3], 6))]
        if i % 3 == 0:  # a post right behind the robot: its segment runs across the seam
            posts.append((-rng.uniform(2.0, 5.0), rng.uniform(-0.05, 0.05), 0.2))
        t = rng.uniform(0, 2 * np.pi)
        walls = [scenes.wall_segment(rng.uniform(6, 12), rng.uniform(0, 2 * np.pi), 30.0) for _ in range(3)]
        walls += scenes.box_sides(*(rng.uniform(2, 6) * np.array([np.cos(t), np.sin(t)])), *rng.uniform(0.3, 1.2, 2), t)
        r, hit = scenes.cast_scan(posts, walls)
        r = np.where(np.isfinite(r), r + scenes.SIGMA * rng.standard_normal(r.shape), np.inf)
        if i % 4 == 1:
            r[rng.integers(0, r.size, 12)] = np.inf
        rows.append(r)
        hits.append(hit)
    S = len(rows)
    scans = LidarScans(step=np.arange(S), angles=scenes.ANGLES, ranges=np.array(rows, dtype=np.float32),
                       hit_id=np.array(hits, dtype=np.int32), max_range=20.0, min_range=0.1, sigma=scenes.SIGMA)
    return make_log(source="pinned scans", t=np.arange(S, dtype=float), u=np.zeros((S, 3)), initial_pose=np.zeros(3),
                    obs_step=np.zeros(0, int), obs_z=np.zeros((0, 2)), obs_id=np.zeros(0, int), alpha=np.zeros(4),
                    Q=np.eye(2), truth=np.zeros((S, 3)), scans=scans)


def _detections(detected) -> str:
    return _digest(detected.obs_index, detected.obs_z, detected.Q, *(detected.obs_extra[k] for k in sorted(detected.obs_extra)))


def _detect_log() -> str:
    from solutions.detection import detect_log

    return _detections(detect_log(_scans_log()))


def _explain_segments() -> str:
    from solutions.detection import REJECTIONS, explain_segments

    s = _scans_log().scans
    reports = [explain_segments(s.angles, row, sigma=s.sigma) for row in s.ranges]
    codes = np.array([(REJECTIONS.index(r) if r else -1) for rep in reports for r in rep.reason])
    return _digest(codes, *(np.concatenate([getattr(rep, k) for rep in reports]) for k in ("segment", "n_points", "centre", "radius")))


def _detect() -> str:
    """Lesson 4's detector: ``detect``, one scan at a time (the loop over its segments)."""
    from solutions.detection import detect, detect_log

    return _detections(detect_log(_scans_log(), detector=detect))


CASES: dict[str, Callable[[], str]] = {
    "lesson1.run_filter": _lesson1,
    "fastslam 1.0 dense known": _fastslam(),
    "fastslam 1.0 tree known": _fastslam(map_backend="tree"),
    "fastslam 2.0 dense known": _fastslam(variant="2.0"),
    "fastslam 2.0 tree known": _fastslam(variant="2.0", map_backend="tree"),
    "fastslam 1.0 gated known": _fastslam(gate=13.8, gate_tail="flat"),
    "fastslam 1.0 dense ml": _fastslam(association="ml"),
    "fastslam 1.0 tree ml": _fastslam(association="ml", map_backend="tree"),
    "lesson3.run_filter": _lesson3,
    "detection.detect_log": _detect_log,
    "detection.explain_segments": _explain_segments,
    "detection.detect": _detect,
}

#: Digests recorded on the code before the one-implementation refactor (issue 20).
PINNED = {
    'lesson1.run_filter': '00a6678da631a050484f9ada51e54ced',
    'fastslam 1.0 dense known': '9328866c9618f9857d84d99c66702a18',
    'fastslam 1.0 tree known': '9328866c9618f9857d84d99c66702a18',
    'fastslam 2.0 dense known': 'bde67e7cd0e3c9eca19c63633a1cc73e',
    'fastslam 2.0 tree known': 'bde67e7cd0e3c9eca19c63633a1cc73e',
    'fastslam 1.0 gated known': 'f41ef34c315d719a88f2b364da74fc92',
    'fastslam 1.0 dense ml': '2bba69c4aa5938d1c7e2fc9a65261507',
    'fastslam 1.0 tree ml': '2bba69c4aa5938d1c7e2fc9a65261507',
    # Recorded after issue 20 gave lesson 3 the kit's settings (before: '11895a823219b18f4c0630bcc8b16cd5', which
    # the new code reproduces with the old settings: gate 13.8, max_odds 6, a view range of 9 m; now the gate is
    # chi2_gate(0.999) = 13.8155, max_odds 8 and the view range 0.9 of the log's max_range).
    'lesson3.run_filter': '1e2ff582f678ae9190978089194fda27',
    'detection.detect_log': '0c9924b5380f39ad60367d7e075162d5',
    'detection.explain_segments': '2a856bb80d62066b036a09aeb03ccc33',
    # Recorded after issue 20 made lesson 4's detector the kit's (before: 'ff511de63cebf38d80a3fbf31defa502' from
    # solutions.lesson4.detections_log(log, solutions.lesson4.detect, ...): Kasa's start, the isotropic covariance,
    # no hidden-segment rule).
    'detection.detect': '9271bb60b0810ccfba25251773ed54d7',
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_reference_computes_what_it_computed_when_pinned(name):
    assert CASES[name]() == PINNED[name], f"{name}: the estimate changed (see this module's docstring)"


if __name__ == "__main__":
    print("PINNED = {")
    for name, case in CASES.items():
        print(f"    {name!r}: {case()!r},")
    print("}")
