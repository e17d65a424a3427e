"""Bad input and faults against ``fastslam`` and ``fastslam-course``: a clear message, the documented exit status, nothing lost.

The cases are in ``tests/bad_input/`` (see its docstring for what each case
asserts). A case runs the installed console script in a subprocess, in a
folder of its own, exactly as a user would.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bad_input import Case, Context
from bad_input import course as course_cases
from bad_input import fastslam as fastslam_cases

from _course_fixtures import _locked, _shared_dir

CASES: list[Case] = [*fastslam_cases.CASES, *course_cases.CASES]
DATA = Path(os.environ.get("FASTSLAM_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
BIN = Path(sys.executable).parent


def test_the_table_is_large_and_its_names_unique():
    names = [c.name for c in CASES]
    assert len(names) == len(set(names)), [n for n in names if names.count(n) > 1]
    assert len(CASES) >= 150, len(CASES)


def _snapshot(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="session")
def shared_inputs(tmp_path_factory):
    """A built lesson-1 course and a small recorded log, made once per test session (shared by xdist workers)."""
    shared = _shared_dir(tmp_path_factory) / "bad_input"
    shared.mkdir(exist_ok=True)

    def course() -> Path:
        root = shared / "course"
        with _locked(shared / "course.lock"):
            if not (root / "built.ok").exists():
                proc = subprocess.run([str(BIN / "fastslam-course"), "build", "--out", str(root), "--lesson", "lesson1",
                                       "--log-source", "synthetic", "--timeout", "30", "--force"],
                                      capture_output=True, text=True, timeout=600)
                assert proc.returncode == 0, proc.stderr
                (root / "built.ok").write_text("")
        return root

    def log() -> Path:
        path = shared / "small.npz"
        with _locked(shared / "log.lock"):
            if not path.exists():
                from sim.log import save_log
                from sim.synthetic import SyntheticWorld, simulate  # small, exact-noise, no PyBullet

                save_log(simulate(SyntheticWorld(n_steps=60), rng=0), path)
        return path

    return course, log


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input(case: Case, tmp_path: Path, shared_inputs):
    if case.needs == "data" and not DATA.is_dir():
        pytest.skip(f"the public data sets are not in {DATA}")
    if case.needs == "pybullet":
        pytest.importorskip("pybullet")
    tmp = tmp_path / "case"
    tmp.mkdir()
    ctx = Context(tmp=tmp, data=DATA, _course=shared_inputs[0], _log=shared_inputs[1])
    extra = case.setup(ctx) if case.setup is not None else None
    argv = [w.replace("{tmp}", str(tmp)).replace("{data}", str(DATA)) for w in (*case.argv, *(extra or []))]
    argv[0] = str(BIN / argv[0])
    before = _snapshot(tmp)
    env = {**os.environ, "PYTHONWARNINGS": "ignore", **case.env}
    proc = subprocess.Popen(argv, cwd=tmp, env=env, stdin=subprocess.PIPE if case.stdin is not None else subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if case.signal is not None:
            wait, signum = case.signal
            t0 = time.monotonic()
            while proc.poll() is None and time.monotonic() - t0 < wait:
                time.sleep(0.05)
            if proc.poll() is None:
                proc.send_signal(signum)
        out, err = proc.communicate(case.stdin, timeout=case.timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"{case.name}: no answer within {case.timeout} s\n{err[-2000:]}")
    printed = out + err
    assert "Traceback (most recent call last)" not in printed, f"{case.name}: a traceback\n{printed[-3000:]}"
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines, f"{case.name}: exit {proc.returncode} with nothing on stderr\nstdout: {out[-1000:]}"
    assert re.search(case.message, lines[-1]), f"{case.name}: the last line of stderr does not say {case.message!r}:\n{err[-2000:]}"
    assert "np.float64(" not in lines[-1] and "np.int64(" not in lines[-1], lines[-1]
    assert proc.returncode == case.code, f"{case.name}: exit {proc.returncode}, expected {case.code}\n{err[-2000:]}"
    after = _snapshot(tmp)
    changed = [p for p in before if after.get(p) != before[p]]
    assert not changed, f"{case.name}: files changed or lost: {changed[:10]}"
    new = [p for p in after if p not in before and not any(Path(p).match(g) for g in case.creates)]
    assert not new, f"{case.name}: left new files behind: {new[:10]}"
