"""Hidden tests are declared once, where they are defined, and the build holds the lessons to them."""

from __future__ import annotations

import pytest

from autograder.checks import HiddenTests
from autograder.lessons import LESSONS, get_lesson
from autograder.notebooks import BuildError, build_notebook

pytestmark = pytest.mark.fast


def test_a_check_is_registered_under_its_name_in_its_task_in_order():
    tests = HiddenTests()

    @tests.of("motion")
    def b(ns): ...

    @tests.of("weights")
    def a(ns): ...

    @tests.of("motion")
    def c(ns): ...

    assert list(tests.graders) == ["b", "a", "c"] and tests.graders["a"] is a
    assert tests.tasks == {"motion": ["b", "c"], "weights": ["a"]}
    with pytest.raises(ValueError, match="declared twice"):
        tests.of("weights")(b)


@pytest.mark.parametrize("lesson", list(LESSONS))
def test_every_test_cell_of_a_lesson_has_its_hidden_test_and_back(lesson):
    import importlib

    checks = importlib.import_module(f"autograder.checks.{lesson}")
    nb = build_notebook(get_lesson(lesson).source, lesson)
    cells = [c.id for c in nb.cells if c.cell_type == "code" and c.metadata.get("nbgrader", {}).get("grade")]
    assert cells == list(checks.GRADERS)
    # Every test cell in one task; each task's cells, and the tasks by their first cell, in the notebook's order (a
    # task's check of the whole filter may come later, after the provided code it runs).
    assert sorted(t for ts in checks.TASKS.values() for t in ts) == sorted(cells)
    assert all(ts == sorted(ts, key=cells.index) for ts in checks.TASKS.values())
    assert list(checks.TASKS) == sorted(checks.TASKS, key=lambda task: cells.index(checks.TASKS[task][0]))


def test_a_lesson_whose_test_cells_and_hidden_tests_differ_is_not_built(tmp_path):
    text = get_lesson("lesson1").source.read_text()
    assert 'grade_id="motion_std_values"' in text
    bad = tmp_path / "lesson1_basic_filter.py"
    bad.write_text(text.replace('grade_id="motion_std_values"', 'grade_id="motion_std_value"', 1))
    with pytest.raises(BuildError, match="no hidden test for motion_std_value; no test cell for motion_std_values"):
        build_notebook(bad, "lesson1")


_NUMBERS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7}


@pytest.mark.parametrize("lesson", list(LESSONS))
def test_the_lab_size_a_lesson_states_is_what_its_students_write(lesson):
    """The lesson's time statement names the functions and the lines of its graded core; both are measured."""
    import re

    from autograder.notebooks import student_lines

    source = get_lesson(lesson).source.read_text(encoding="utf-8")
    statement = re.search(r"\*\*Time:(?:\*\*)? about (\d+) minutes.*?(?=\n# *\n|\n# %%)", source, re.S)
    assert statement, f"{lesson}: no '**Time:** about N minutes' statement at the top"
    text = " ".join(line.lstrip("# ") for line in statement.group(0).splitlines())
    lines = student_lines(build_notebook(get_lesson(lesson).source, lesson))
    functions = re.search(r"\b(one|two|three|four|five|six|seven) functions\b", text)
    assert functions and _NUMBERS[functions.group(1)] == len(lines), (text, sorted(lines))
    stated = int(re.search(r"about (\d+) lines", text).group(1))
    assert abs(stated - sum(lines.values())) <= max(5, 0.1 * stated), (stated, lines)
    assert sum(lines.values()) <= 60  # a 90-minute lab (issue 19): about 50 lines
    assert int(statement.group(1)) <= 100
