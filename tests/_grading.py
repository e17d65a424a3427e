"""Assertions on a graded course (``graded_course``'s results), shared by the lesson tests."""

from __future__ import annotations

from pathlib import Path


def lost_cells(cells: dict, auto: set[str]) -> set[str]:
    """The autograded cells of one submission that scored less than their maximum."""
    return {k for k, v in cells.items() if k in auto and v["score"] < v["max_score"]}


def assert_full_marks(res: dict, students: tuple[str, ...], auto: set[str], manual: set[str], points: float) -> None:
    """The reference submissions score every autograded point; the written answers wait for a human."""
    assert res["autograde"][0] == 0, res["autograde"][2][-2000:]
    for student in students:
        cells = res["cells"][student]
        assert set(cells) == auto | manual
        assert lost_cells(cells, auto) == set(), student
        assert sum(cells[c]["max_score"] for c in auto) == points
        assert all(cells[c]["needs_manual_grade"] for c in manual)


def assert_zero_on_every_task(res: dict, student: str, tasks: dict[str, tuple[str, ...]]) -> None:
    cells = res["cells"][student]
    for task, ids in tasks.items():
        assert sum(cells[i]["score"] for i in ids) == 0, task


def assert_feedback_hides_hidden_tests(root: Path, res: dict, lesson: str, prefix: str) -> None:
    """Every feedback page of the lesson exists and shows nothing of the hidden checks."""
    assert res["feedback"][0] == 0, res["feedback"][2][-2000:]
    pages = sorted((root / "feedback").glob(f"{prefix}*/{lesson}/*.html"))
    assert pages
    for page in pages:
        html = page.read_text()
        assert "autograder.checks" not in html and "HIDDEN TESTS" not in html
    print(f"{lesson} autograding: {res['autograde_seconds']:.1f} s for {len(res['kinds'])} submissions (2 jobs)")
