"""The grade export lists only released lessons, with blank (never 0) cells for missing submissions; a change of
the checks, the release, the held-out data or the limits regrades unchanged submissions, and says why."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from pathlib import Path

import nbformat
import pytest

from _course_fixtures import course_copy, run_cli
from autograder.batch import DONE_FILE, grading_inputs
from autograder.checks.lesson1 import TASKS
from autograder.lessons import get_lesson
from autograder.sandbox import Limits, confinement_available

pytestmark = pytest.mark.skipif(not confinement_available(), reason="needs Linux with Landlock")

LESSON, NOTEBOOK = "lesson1", "lesson1_basic_filter"
ARGS = ["--timeout", "20"]
GRADED = ["instructor", "release"]  # "late" is collected, never graded


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    """A private copy of the built course (no students, nothing released); 3 submissions collected, 2 graded."""
    base = tmp_path_factory.mktemp("regrade")
    root = course_copy(tmp_path_factory, base / "course")
    for student, folder in (("instructor", "source"), ("release", "release"), ("late", "release")):
        (base / "subs" / student).mkdir(parents=True)
        shutil.copy(root / folder / LESSON / f"{NOTEBOOK}.ipynb", base / "subs" / student)
    proc = run_cli("collect", str(base / "subs"), "--lesson", LESSON, "--course", str(root))
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("autograde", LESSON, "--course", str(root), *[a for s in GRADED for a in ("--student", s)], *ARGS)
    assert proc.returncode == 0, proc.stderr
    return root


def _autograde(root: Path, *more: str):
    proc = run_cli("autograde", LESSON, "--course", str(root), *[a for s in GRADED for a in ("--student", s)], *ARGS, *more)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.splitlines()


def _files(root: Path, student: str) -> dict:
    return {p: (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in (root / "autograded" / student).rglob("*") if p.is_file()}


def _record(root: Path, student: str) -> Path:
    return root / "autograded" / student / LESSON / DONE_FILE


def _export(root: Path, out: Path) -> tuple[str, dict[tuple[str, str], dict]]:
    proc = run_cli("export", "--course", str(root), "--out", str(out), "--force")
    assert proc.returncode == 0, proc.stderr
    with open(out, newline="") as f:
        rows = {(r["assignment"], r["student_id"]): r for r in csv.DictReader(f)}
    return proc.stdout, rows


def test_export_lists_released_lessons_only_and_leaves_missing_scores_blank(course, tmp_path):
    out, rows = _export(course, tmp_path / "grades.csv")
    # Only lesson 1 (it has submissions): the lessons never handed out have no rows of zeros.
    assert {a for a, _ in rows} == {LESSON}
    assert "left out lesson2, lesson3, lesson4: never released" in out
    source = nbformat.read(course / "source" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
    graded = [c.metadata["nbgrader"] for c in source.cells if c.metadata.get("nbgrader", {}).get("grade")]
    auto = sum(m["points"] for m in graded if m["grade_id"] in {t for ts in TASKS.values() for t in ts})
    total = sum(m["points"] for m in graded)
    assert rows[(LESSON, "instructor")]["score"] == f"{auto:.1f}" and rows[(LESSON, "release")]["score"] == "0.0"
    late = rows[(LESSON, "late")]  # collected, not graded: blank, not 0
    assert late["score"] == late["raw_score"] == late["timestamp"] == "" and late["max_score"] == f"{total:.1f}"
    assert "blank scores, not 0, for 1 student(s) without a graded submission: late" in out and "collected but not graded: late" in out
    with open(tmp_path / "grades_by_task.csv", newline="") as f:
        assert sorted((r["lesson"], r["student_id"]) for r in csv.DictReader(f)) == [(LESSON, "instructor"), (LESSON, "release")]

    # Releasing lesson 2 gives it a row per student, every score blank.
    proc = run_cli("release", "--course", str(course), "--out", str(tmp_path / "kit"), "--lesson", "lesson2")
    assert proc.returncode == 0, proc.stderr
    assert set(json.loads((course / "released.json").read_text())["lessons"]) == {"lesson2"}
    out, rows = _export(course, tmp_path / "grades.csv")
    assert {a for a, _ in rows} == {LESSON, "lesson2"} and "left out lesson3, lesson4" in out
    lesson2 = [r for (a, _), r in rows.items() if a == "lesson2"]
    assert sorted(r["student_id"] for r in lesson2) == ["instructor", "late", "release"]
    assert all(r["score"] == r["raw_score"] == r["late_submission_penalty"] == "" for r in lesson2)
    # Named on the command line, an unreleased lesson is exported too, blank as well.
    proc = run_cli("export", "--course", str(course), "--out", str(tmp_path / "l4.csv"), "--lesson", "lesson4")
    assert proc.returncode == 0, proc.stderr
    with open(tmp_path / "l4.csv", newline="") as f:
        assert {r["score"] for r in csv.DictReader(f)} == {""}


def test_changed_grading_inputs_regrade_unchanged_submissions_and_say_why(course):
    scores = {s: json.loads(_record(course, s).read_text())["tests"] for s in GRADED}
    lines = _autograde(course)
    assert sum("already graded" in line for line in lines) == 2 and not any("regrading" in line for line in lines)

    # The checks changed since the instructor's grading (as if autograder/checks/lesson1.py had been edited since):
    # only that student is regraded; the other's files stay as they were.
    record = json.loads(_record(course, "instructor").read_text())
    record["inputs"]["checks"]["autograder.checks.lesson1"] = "0" * 64
    _record(course, "instructor").write_text(json.dumps(record))
    untouched = _files(course, "release")
    lines = _autograde(course)
    assert "the hidden checks (autograder.checks.lesson1) changed since the last grading: regrading 1 submission" in lines
    assert [line.split()[0] for line in lines if "already graded" in line] == ["release"]
    assert _files(course, "release") == untouched
    assert json.loads(_record(course, "instructor").read_text())["tests"] == scores["instructor"]

    # The held-out data and the limits change for everyone; a record of the previous kit has no inputs at all.
    heldout = course / "autograder_data" / LESSON / "heldout.json"
    heldout.write_text(json.dumps(json.loads(heldout.read_text()), indent=4))  # same bounds, other bytes
    record = json.loads(_record(course, "release").read_text())
    record["format"] = 1
    del record["inputs"]
    _record(course, "release").write_text(json.dumps(record))
    lines = _autograde(course, "--memory", "1500")
    assert ("the held-out data (autograder_data/lesson1/heldout.json) and the limits (memory_mib 2048 -> 1500) "
            "changed since the last grading: regrading 1 submission") in lines
    assert "graded by an earlier version of the kit, which did not record the grading inputs: regrading 1 submission" in lines
    assert not any("already graded" in line for line in lines)
    assert {s: json.loads(_record(course, s).read_text())["tests"] for s in GRADED} == scores
    # ... and with the same inputs again, nothing is regraded.
    lines = _autograde(course, "--memory", "1500")
    assert sum("already graded" in line for line in lines) == 2


def test_grading_inputs_follow_what_grading_reads_not_notebook_outputs(course, tmp_path):
    lesson = get_lesson(LESSON)
    for part in ("release", "source", "autograder_data"):
        shutil.copytree(course / part / LESSON, tmp_path / part / LESSON)
    before = grading_inputs(tmp_path, lesson, Limits(), 900)
    import autograder.checks.lesson1
    import solutions.models

    checks = before["checks"]
    assert {"autograder.checks.lesson1", "autograder.checks", "solutions.models", "sim.course.checks.lesson1"} <= set(checks)
    for module in (autograder.checks.lesson1, solutions.models):
        assert checks[module.__name__] == hashlib.sha256(Path(module.__file__).read_bytes()).hexdigest()
    assert not any(m.startswith(("numpy", "autograder.course", "autograder.engine")) for m in checks)
    assert set(before["heldout"]) == {f"autograder_data/{LESSON}/{p.name}" for p in (tmp_path / "autograder_data" / LESSON).iterdir()}

    # The instructor running the source notebook in Jupyter (outputs, execution counts) changes no input.
    src = tmp_path / "source" / LESSON / f"{NOTEBOOK}.ipynb"
    nb = json.loads(src.read_text())
    for c in nb["cells"]:
        if c["cell_type"] == "code":
            c["outputs"] = [{"output_type": "stream", "name": "stdout", "text": "ok\n"}]
            c["execution_count"] = 7
            c["metadata"]["scrolled"] = True
    src.write_text(json.dumps(nb))
    (tmp_path / "release" / LESSON / ".ipynb_checkpoints").mkdir()
    (tmp_path / "release" / LESSON / ".ipynb_checkpoints" / f"{NOTEBOOK}-checkpoint.ipynb").write_text("{}")
    assert grading_inputs(tmp_path, lesson, Limits(), 900) == before
    # A hidden test's code does.
    test = next(c for c in nb["cells"] if c["cell_type"] == "code" and c["metadata"].get("nbgrader", {}).get("grade")
                and not c["metadata"]["nbgrader"].get("solution"))
    test["source"] = "".join(test["source"]) + "\n# changed"
    src.write_text(json.dumps(nb))
    assert grading_inputs(tmp_path, lesson, Limits(), 900)["release"] != before["release"]
