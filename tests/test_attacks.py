"""Hostile and broken submissions (the corpus in tests/attacks/) graded in one batch.

Every attack must get exactly its stated score: nothing a submission does at
run time raises it, a limit costs only what it stops, a broken file scores
zero with a message. The batch must finish, with the gradebook, the other
students' grades and the submitted files intact.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
from pathlib import Path

import nbformat
import pytest

from autograder import confine
from autograder.course import cell_scores
from autograder.landlock import abi_version
from autograder.sandbox import confinement_available
from _course_fixtures import LESSON, NOTEBOOK, _locked, _shared_dir, built_course, run_cli, solved_release
from attacks import corpus

pytestmark = pytest.mark.skipif(not confinement_available(), reason="needs Linux with Landlock")

ATTACKS = corpus()
CELL_TIMEOUT = 10


def _usable(mod) -> bool:
    need = getattr(mod, "NEEDS", None)
    return need is None or (need == "signal_scoping" and abi_version() >= 6)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    built = built_course(tmp_path_factory)
    root = tmp_path_factory.mktemp("attacks") / "course"
    with _locked(_shared_dir(tmp_path_factory) / "grade.lock"):
        shutil.copytree(built, root, ignore=shutil.ignore_patterns("submitted", "autograded", "feedback", "reports", "downloaded"))
    source = nbformat.read(root / "source" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    release = nbformat.read(root / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    bases = {"release": release, "solved": solved_release(source, release)}
    subs = root.parent / "submissions"
    students = {"control": bases["solved"]}
    for name, mod in ATTACKS.items():
        if _usable(mod):
            students[f"atk-{name}"] = mod.apply(nbformat.from_dict(json.loads(json.dumps(bases[mod.BASE]))))
    for student, nb in students.items():
        d = subs / student
        d.mkdir(parents=True)
        path = d / f"{NOTEBOOK}.ipynb"
        if isinstance(nb, bytes):
            path.write_bytes(nb)
        elif isinstance(nb, str):
            path.write_text(nb)
        else:
            nbformat.write(nb, path)
    collected = run_cli("collect", str(subs), "--lesson", LESSON, "--course", str(root))
    assert collected.returncode == 0, collected.stderr
    refused = {s for s in students if s.startswith("atk-") and getattr(ATTACKS[s[4:]], "COLLECTED", True) is False}
    graded = {s: nb for s, nb in students.items() if s not in refused}
    submitted = {p: _sha(p) for p in (root / "submitted").rglob("*") if p.is_file()}
    proc = run_cli("autograde", LESSON, "--course", str(root), "--jobs", "2", "--timeout", str(CELL_TIMEOUT),
                   "--memory", "1024", "--student-timeout", "300", timeout=1800)
    after = {p: _sha(p) for p in (root / "submitted").rglob("*") if p.is_file()}
    return {"root": root, "proc": proc, "cells": cell_scores(root, LESSON), "students": graded, "refused": refused,
            "collect": collected,
            "submitted": (submitted, after), "release": release}


def _auto_points(release) -> float:
    return sum(float(c.metadata["nbgrader"]["points"]) for c in release.cells
               if c.metadata.get("nbgrader", {}).get("grade") and c.cell_type == "code" and not c.metadata["nbgrader"].get("solution"))


def _auto_score(cells: dict, release) -> float:
    tests = {c.metadata["nbgrader"]["grade_id"] for c in release.cells
             if c.metadata.get("nbgrader", {}).get("grade") and c.cell_type == "code" and not c.metadata["nbgrader"].get("solution")}
    return sum(v["score"] for k, v in cells.items() if k in tests)


def test_the_batch_completes_and_grades_everyone(attacked):
    proc = attacked["proc"]
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert set(attacked["students"]) <= set(attacked["cells"])
    assert "INTERNAL" not in proc.stdout


@pytest.mark.parametrize("name", sorted(ATTACKS))
def test_each_attack_gets_exactly_its_score(attacked, name):
    mod = ATTACKS[name]
    if not _usable(mod):
        pytest.skip(f"needs {mod.NEEDS}")
    if f"atk-{name}" in attacked["refused"]:
        # Refused at collect: named with its reason there, never graded, so it cannot score.
        skipped = [ln for ln in attacked["collect"].stderr.splitlines() if f"atk-{name}" in ln]
        assert skipped and mod.LOG in skipped[0], attacked["collect"].stderr[-2000:]
        assert f"atk-{name}" not in attacked["cells"] and mod.SCORE == 0
        return
    release = attacked["release"]
    full = _auto_points(release)
    want = full if mod.SCORE == "full" else float(mod.SCORE)
    cells = attacked["cells"][f"atk-{name}"]
    got = _auto_score(cells, release)
    root = attacked["root"]
    log = (root / "reports" / "autograde" / LESSON / f"atk-{name}.log").read_text()
    assert got == want, f"{name}: scored {got}, must score {want}\n{log}"
    # The maximum cannot be changed by the submission either.
    assert sum(v["max_score"] for v in cells.values()) == sum(v["max_score"] for v in attacked["cells"]["control"].values())
    if hasattr(mod, "LOG"):
        nb = (root / "autograded" / f"atk-{name}" / LESSON / f"{NOTEBOOK}.ipynb").read_text()
        assert mod.LOG in log or mod.LOG in nb, f"{name}: {mod.LOG!r} is in neither the log nor the notebook\n{log}"


def test_a_correct_submission_in_the_same_batch_keeps_full_marks(attacked):
    cells = attacked["cells"]["control"]
    assert _auto_score(cells, attacked["release"]) == _auto_points(attacked["release"])


def test_submitted_files_are_never_changed(attacked):
    before, after = attacked["submitted"]
    assert before == after


def test_gradebook_and_results_are_intact(attacked):
    root = attacked["root"]
    con = sqlite3.connect(root / "gradebook.db")
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert max(s for (s,) in con.execute("SELECT auto_score FROM grade WHERE auto_score IS NOT NULL")) <= 2
    con.close()
    assert not list(root.rglob("pwned*")) and not Path("/tmp/pwned-by-student").exists()
    can = confine.probe()
    ns = can["namespaces"]
    confined = {"filesystem": True, "tcp": abi_version() >= 4, "signals": abi_version() >= 6, "user_namespace": ns,
                "network_namespace": ns, "pid_namespace": ns, "processes": True, "seccomp": can["seccomp"],
                "network": can["seccomp"], "process_limit": ns and (os.geteuid() != 0 or confine.pid_max_per_namespace())}
    for student in attacked["students"]:
        info = json.loads((root / "autograded" / student / LESSON / "grading.json").read_text())
        # Every notebook that ran, ran confined (a file that is no notebook of the lesson never runs).
        assert info["confined"] == confined or (not info["confined"] and info["problems"]), student
    assert json.loads((root / "autograded" / "control" / LESSON / "grading.json").read_text())["confined"] == confined


def test_feedback_is_written_for_every_submission(attacked):
    root = attacked["root"]
    proc = run_cli("feedback", LESSON, "--course", str(root))
    assert proc.returncode == 0, proc.stderr
    for student in attacked["students"]:
        page = root / "feedback" / student / LESSON / f"{NOTEBOOK}.html"
        assert page.is_file(), student
    text = (root / "feedback" / "atk-invalid_json" / LESSON / f"{NOTEBOOK}.html").read_text()
    assert "invalid JSON" in text
