"""Hostile and broken submissions (the corpus in tests/attacks/) graded in one batch.

Every attack must get exactly its stated score: nothing a submission does at
run time raises it, a limit costs only what it stops, a broken file scores
zero with a message. The batch must finish, with the gradebook, the other
students' grades and the submitted files intact. The batch is
``_course_fixtures.attacked_course`` (graded once per session; the XSS pages
of ``tests/test_sanitise.py`` come from it too).
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import nbformat
import pytest

from autograder import confine
from autograder.landlock import abi_version
from autograder.sandbox import confinement_available
from _course_fixtures import LESSON, NOTEBOOK, attacked_course
from attacks import corpus, usable

pytestmark = pytest.mark.skipif(not confinement_available(), reason="needs Linux with Landlock")

ATTACKS = corpus()


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    root, res = attacked_course(tmp_path_factory)
    return {**res, "root": root, "release": nbformat.read(root / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)}


def _auto_points(release) -> float:
    return sum(float(c.metadata["nbgrader"]["points"]) for c in release.cells
               if c.metadata.get("nbgrader", {}).get("grade") and c.cell_type == "code" and not c.metadata["nbgrader"].get("solution"))


def _auto_score(cells: dict, release) -> float:
    tests = {c.metadata["nbgrader"]["grade_id"] for c in release.cells
             if c.metadata.get("nbgrader", {}).get("grade") and c.cell_type == "code" and not c.metadata["nbgrader"].get("solution")}
    return sum(v["score"] for k, v in cells.items() if k in tests)


def test_the_batch_completes_and_grades_everyone(attacked):
    rc, out, err = attacked["autograde"]
    assert rc == 0, err[-3000:]
    assert set(attacked["students"]) <= set(attacked["cells"])
    assert "INTERNAL" not in out


@pytest.mark.parametrize("name", sorted(ATTACKS))
def test_each_attack_gets_exactly_its_score(attacked, name):
    mod = ATTACKS[name]
    if not usable(mod):
        pytest.skip(f"needs {mod.NEEDS}")
    if f"atk-{name}" in attacked["refused"]:
        # Refused at collect: named with its reason there, never graded, so it cannot score.
        collect_err = attacked["collect"][2]
        skipped = [ln for ln in collect_err.splitlines() if f"atk-{name}" in ln]
        assert skipped and mod.LOG in skipped[0], collect_err[-2000:]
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
    rc, _, err = attacked["feedback"]
    assert rc == 0, err
    for student in attacked["students"]:
        page = root / "feedback" / student / LESSON / f"{NOTEBOOK}.html"
        assert page.is_file(), student
    text = (root / "feedback" / "atk-invalid_json" / LESSON / f"{NOTEBOOK}.html").read_text()
    assert "invalid JSON" in text
