"""Batches of submissions: serial and parallel runs agree, an interrupted run resumes to the same grades,
regrading one student touches no other."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest

from _course_fixtures import LESSON, NOTEBOOK, _replace, course_copy, run_cli, solved_release
from autograder.course import cell_scores
from autograder.sandbox import confinement_available
from mistakes.lesson1 import MISTAKES

pytestmark = pytest.mark.skipif(not confinement_available(), reason="needs Linux with Landlock")

ARGS = ["--timeout", "20", "--memory", "1024"]


def _submissions(root: Path, dest: Path) -> list[str]:
    source = nbformat.read(root / "source" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    release = nbformat.read(root / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    good = solved_release(source, release)
    subs = {"a-instructor": source, "b-release": release, "c-good": good, "h-corrupt": '{"cells": ['}
    for i, name in enumerate(("shared_noise", "unwrapped_bearing")):  # with the above: full marks twice, zero, two partial, a corrupt file
        nb = nbformat.from_dict(json.loads(json.dumps(good)))
        for cell_id, old, new in MISTAKES[name].edits:
            _replace(nb, cell_id, old, new)
        subs[f"{'de'[i]}-{name}"] = nb
    for student, nb in subs.items():
        (dest / student).mkdir(parents=True)
        path = dest / student / f"{NOTEBOOK}.ipynb"
        path.write_text(nb) if isinstance(nb, str) else nbformat.write(nb, path)
    return sorted(subs)


@pytest.fixture(scope="module")
def courses(tmp_path_factory):
    """Three copies of the built course with the same submissions collected."""
    base = tmp_path_factory.mktemp("batch")
    out = {"serial": course_copy(tmp_path_factory, base / "serial")}
    students = _submissions(out["serial"], base / "subs")
    proc = run_cli("collect", str(base / "subs"), "--lesson", LESSON, "--course", str(out["serial"]))
    assert proc.returncode == 0, proc.stderr
    for name in ("parallel", "interrupted"):  # the same collected tree, file for file
        out[name] = Path(shutil.copytree(out["serial"], base / name))
    serial = run_cli("autograde", LESSON, "--course", str(out["serial"]), "--jobs", "1", *ARGS)
    assert serial.returncode == 0, serial.stderr
    parallel = run_cli("autograde", LESSON, "--course", str(out["parallel"]), "--jobs", "2", *ARGS)
    assert parallel.returncode == 0, parallel.stderr
    return out, students


def _grades(root: Path, students: list[str]) -> dict:
    cells = cell_scores(root, LESSON)
    return {s: cells[s] for s in students}


def _notebooks(root: Path, students: list[str]) -> dict:
    return {s: (root / "autograded" / s / LESSON / f"{NOTEBOOK}.ipynb").read_text() for s in students}


def test_serial_and_parallel_batches_give_identical_grades(courses):
    out, students = courses
    serial = _grades(out["serial"], students)
    assert serial == _grades(out["parallel"], students)
    assert _notebooks(out["serial"], students) == _notebooks(out["parallel"], students)
    # and the grades are the expected ones
    total = {s: sum(c["score"] for c in cells.values()) for s, cells in serial.items()}
    assert total["a-instructor"] == total["c-good"] == 15 and total["b-release"] == total["h-corrupt"] == 0
    assert total["d-shared_noise"] == 14 and total["e-unwrapped_bearing"] == 14


#: The course CLI with Ctrl-C handled as in a terminal, whatever the test process does with SIGINT. A child
#: inherits an ignored SIGINT, and Python then never raises KeyboardInterrupt: the batch grades everyone and
#: exits 0 despite the signal. That is exactly how this test failed once in the whole suite (and how it fails
#: when the test process ignores SIGINT); which earlier test or library left SIGINT ignored is not known.
_CTRL_C_ON = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
              "signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
              "from autograder.cli import main; sys.exit(main(sys.argv[1:]))")


def _interrupt(root: Path, sig: int, after_graded: int) -> tuple[int, str]:
    """Start a parallel batch and send ``sig`` to its whole process group once ``after_graded`` more students are done."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1",
           "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", _CTRL_C_ON, "autograde", LESSON, "--course", str(root), "--jobs", "2", *ARGS],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    seen, lines = 0, []
    for line in proc.stdout:
        lines.append(line)
        if line.strip().endswith("graded") and "already" not in line:
            seen += 1
            if seen >= after_graded:
                os.killpg(proc.pid, sig)
                break
    t0 = time.monotonic()
    rc = proc.wait(timeout=60)
    lines += proc.stdout.read().splitlines(keepends=True)
    assert time.monotonic() - t0 < 60
    return rc, "".join(lines) + proc.stderr.read()


def test_an_interrupted_batch_resumes_to_exactly_the_grades_of_an_uninterrupted_one(courses):
    out, students = courses
    root = out["interrupted"]
    submitted = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (root / "submitted").rglob("*") if p.is_file()}
    rc, text = _interrupt(root, signal.SIGINT, after_graded=1)  # Ctrl-C
    assert rc != 0 and "resume" in text, text[-2000:]
    rc, text = _interrupt(root, signal.SIGKILL, after_graded=2)  # power loss
    assert rc == -signal.SIGKILL
    con = sqlite3.connect(root / "gradebook.db")
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    done_before = {s for s in students if (root / "autograded" / s / LESSON / "grading.json").is_file()}
    assert 3 <= len(done_before) < len(students)
    proc = run_cli("autograde", LESSON, "--course", str(root), "--jobs", "2", *ARGS)
    assert proc.returncode == 0, proc.stderr
    skipped = {line.split()[0] for line in proc.stdout.splitlines() if "already graded" in line}
    assert skipped == done_before  # finished students are not graded again
    assert _grades(root, students) == _grades(out["serial"], students)
    assert _notebooks(root, students) == _notebooks(out["serial"], students)
    assert not (root / "reports" / "autograde" / ".staging").exists()
    assert sorted(p.name for p in (root / "autograded").iterdir()) == students  # nothing but the students' folders
    after = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (root / "submitted").rglob("*") if p.is_file()}
    assert after == submitted  # the submissions were only read


def test_regrading_one_student_leaves_the_others_untouched(courses):
    out, students = courses
    root = out["parallel"]
    others = [s for s in students if s != "c-good"]

    def snapshot():
        files = {p: (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
                 for s in others for p in (root / "autograded" / s).rglob("*") if p.is_file()}
        return files, _grades(root, others)

    before = snapshot()
    stamp = json.loads((root / "autograded" / "c-good" / LESSON / "grading.json").read_text())["graded"]
    time.sleep(1.1)
    proc = run_cli("autograde", LESSON, "--course", str(root), "--student", "c-good", "--force", *ARGS)
    assert proc.returncode == 0, proc.stderr
    assert snapshot() == before
    assert json.loads((root / "autograded" / "c-good" / LESSON / "grading.json").read_text())["graded"] != stamp
    assert _grades(root, ["c-good"]) == _grades(out["serial"], ["c-good"])


def test_an_unchanged_batch_is_not_graded_again(courses):
    out, students = courses
    proc = run_cli("autograde", LESSON, "--course", str(out["serial"]), *ARGS)
    assert proc.returncode == 0, proc.stderr
    assert sum("already graded" in line for line in proc.stdout.splitlines()) == len(students)
