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
    assert [t for ts in checks.TASKS.values() for t in ts] == sorted(checks.GRADERS, key=cells.index)


def test_a_lesson_whose_test_cells_and_hidden_tests_differ_is_not_built(tmp_path):
    text = get_lesson("lesson1").source.read_text()
    assert 'grade_id="motion_std_values"' in text
    bad = tmp_path / "lesson1_basic_filter.py"
    bad.write_text(text.replace('grade_id="motion_std_values"', 'grade_id="motion_std_value"', 1))
    with pytest.raises(BuildError, match="no hidden test for motion_std_value; no test cell for motion_std_values"):
        build_notebook(bad, "lesson1")
