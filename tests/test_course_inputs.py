"""The course pipeline's input rules, in-process and without nbgrader runs: student ids, CSV cells,
what collect reports, and the per-cell time limit autograde takes from the course."""

from __future__ import annotations

import json
import sqlite3
import zipfile
from pathlib import Path

import pytest

from autograder import course
from autograder.collect import InvalidStudentId, match_name, student_id

NB = "lesson1_basic_filter"


@pytest.mark.parametrize("raw, expected", [
    ("alice", "alice"), ("Alice", "alice"), ("ALICE", "alice"), ("s1234567", "s1234567"),
    ("ann.smith", "ann.smith"), ("ann-smith_2", "ann-smith_2"), ("ann@uni.edu", "ann@uni.edu"),
])
def test_student_ids_are_case_folded(raw, expected):
    assert student_id(raw) == expected


@pytest.mark.parametrize("raw, why", [
    ("", "is empty"), (".bob", "starts with '.'"), ("..", "starts with '.'"), ("a/b", "path separator"),
    ("a\\b", "path separator"), ("=1+1", "starts with '='"), ("+cmd", "starts with '+'"), ("-rf", "starts with '-'"),
    ("@sum", "starts with '@'"), ("ann smith", "holds ' '"), ("josé", "holds 'é'"), ("x" * 65, "longer than 64"),
    ("jos\udce9", "not valid UTF-8"), ("tab\there", "holds '\\t'"),
])
def test_invalid_student_ids_say_why(raw, why):
    with pytest.raises(InvalidStudentId, match=why.replace("+", r"\+").replace("\\t", r"\\t")):
        student_id(raw)


def test_the_file_name_rule_gives_the_student_as_written():
    assert match_name(f"x/extracted/Alice_123_{NB}.ipynb", [NB]) == {"student_id": "Alice", "file_id": f"{NB}.ipynb"}
    assert match_name(f"x/extracted/bob/{NB} (1).ipynb", [NB]) == {"student_id": "bob", "file_id": f"{NB}.ipynb"}
    assert match_name(f"x/extracted/{NB}.ipynb", [NB]) is None  # no student folder
    assert match_name("x/extracted/readme.txt", [NB]) is None
    rx = r".*/(?P<student_id>\w+)-(?P<file_id>\w+)\.ipynb"
    assert match_name("x/extracted/zed-" + NB + ".ipynb", [NB], rx) == {"student_id": "zed", "file_id": NB}


@pytest.mark.parametrize("value, shown", [
    ("=1+1", "'=1+1"), ("+SUM(A1)", "'+SUM(A1)"), ("-2+3", "'-2+3"), ("@cmd", "'@cmd"), ("\tx", "'\tx"),
    ("-1.5", "-1.5"), ("alice", "alice"), (3.0, 3.0),
])
def test_csv_cells_that_a_spreadsheet_would_run_are_escaped(value, shown):
    assert course.csv_cell(value) == shown


def _tree(root: Path, timeout: int = 45) -> Path:
    """A minimal course tree: manifest, an (empty) SQLite gradebook, and the lesson's notebooks and held-out data."""
    root.mkdir()
    (root / course.TREE_MARKER).write_text("")
    (root / "course.json").write_text(json.dumps({"kit": "fastslam-kit", "timeout": timeout, "lessons": {"lesson1": {}}}))
    sqlite3.connect(root / "gradebook.db").execute("CREATE TABLE t (x)").connection.commit()
    for part in ("release", "source"):
        (root / part / "lesson1").mkdir(parents=True)
        (root / part / "lesson1" / f"{NB}.ipynb").write_text("{}")
    (root / "autograder_data" / "lesson1").mkdir(parents=True)
    (root / "autograder_data" / "lesson1" / "heldout.json").write_text("{}")
    return root


def _zip(path: Path, *students: str) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for s in students:
            zf.writestr(f"{s}_1_{NB}.ipynb", '{"cells": []}')
    return path


def test_a_second_zip_with_force_reports_only_its_own_students(tmp_path):
    root = _tree(tmp_path / "course")
    first = course.collect(root, _zip(tmp_path / "a.zip", "Ann", "ben"), "lesson1")
    assert first.students == ["ann", "ben"] and first.replaced == [] and first.skipped == []
    second = course.collect(root, _zip(tmp_path / "b.zip", "BEN", "cid"), "lesson1", force=True)
    assert second.students == ["ben", "cid"] and second.replaced == ["ben"]
    assert sorted(p.name for p in (root / "submitted").iterdir()) == ["ann", "ben", "cid"]
    assert not (root / "downloaded" / "lesson1" / ".collecting").exists()


def test_student_folders_and_zips_are_collected_with_the_same_ids(tmp_path):
    root = _tree(tmp_path / "course")
    subs = tmp_path / "subs"
    (subs / "Dora").mkdir(parents=True)
    (subs / "Dora" / "my_work.ipynb").write_text("{}")  # the only notebook of the folder
    _zip(subs / "lms.zip", "Eve")
    res = course.collect(root, subs, "lesson1")
    assert res.students == ["dora", "eve"]
    assert (root / "submitted" / "dora" / "lesson1" / f"{NB}.ipynb").read_text() == "{}"
    assert (root / "submitted" / "dora" / "lesson1" / "timestamp.txt").is_file()  # a folder's file time is the submission time


def test_autograde_uses_the_cell_time_limit_the_course_was_built_with(tmp_path, monkeypatch):
    import autograder.batch

    root = _tree(tmp_path / "course", timeout=45)
    (root / "submitted" / "ann" / "lesson1").mkdir(parents=True)
    seen = {}

    def fake(root_, lesson, students, *, limits, **kw):
        seen.update(limits=limits, students=students)
        return []

    monkeypatch.setattr(autograder.batch, "grade_batch", fake)
    from autograder.sandbox import Limits

    course.autograde(root, "lesson1", limits=Limits(memory_mib=1024), confine=False, progress=lambda s: None)
    assert seen["limits"].cell_seconds == 45 and seen["limits"].memory_mib == 1024 and seen["students"] == ["ann"]
    course.autograde(root, "lesson1", ["ANN"], timeout=7, confine=False, progress=lambda s: None)
    assert seen["limits"].cell_seconds == 7 and seen["students"] == ["ann"]


def test_a_build_that_fails_leaves_nothing(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise course.CourseError("a simulated failure")

    monkeypatch.setattr(course, "_build_lesson", broken)
    with pytest.raises(course.CourseError, match="simulated"):
        course.build(tmp_path / "a" / "b" / "tree", ["lesson1"], log_source="synthetic")
    assert list(tmp_path.iterdir()) == []
    existing = _tree(tmp_path / "course")
    (existing / "submitted" / "ann" / "lesson1").mkdir(parents=True)
    with pytest.raises(course.CourseError, match="simulated"):
        course.build(existing, ["lesson1"], force=True, log_source="synthetic")
    # a forced rebuild that failed: half-built (refused by every step, rebuilt by --force), submissions kept
    assert (existing / course.TREE_MARKER).is_file() and not (existing / "course.json").exists()
    assert (existing / "submitted" / "ann" / "lesson1").is_dir()
    with pytest.raises(course.CourseError, match="half-built"):
        course.autograde(existing, "lesson1", confine=False)


def test_a_lesson_source_that_cannot_be_built_is_refused_by_name_and_leaves_nothing(tmp_path, monkeypatch):
    from autograder import notebooks

    def broken(source, lesson):
        raise notebooks.BuildError(f"{Path(source).name}: the test cells and the hidden tests differ")

    monkeypatch.setattr(notebooks, "build_notebook", broken)
    with pytest.raises(course.CourseError, match=r"the lesson source of lesson1 cannot be built: .*hidden tests differ"):
        course.build(tmp_path / "tree", ["lesson1"], log_source="synthetic")
    assert list(tmp_path.iterdir()) == []
