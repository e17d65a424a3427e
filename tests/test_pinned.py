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
    from solutions.lesson3 import AssociationSettings, run_filter

    log = simulate(_WORLD, rng=3)
    estimate, n_eff, final, assoc = run_filter(log, 25, np.random.default_rng(7), AssociationSettings())
    return _digest(estimate, n_eff, *final, assoc)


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
    'lesson3.run_filter': '11895a823219b18f4c0630bcc8b16cd5',
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_reference_computes_what_it_computed_when_pinned(name):
    assert CASES[name]() == PINNED[name], f"{name}: the estimate changed (see this module's docstring)"


if __name__ == "__main__":
    print("PINNED = {")
    for name, case in CASES.items():
        print(f"    {name!r}: {case()!r},")
    print("}")
