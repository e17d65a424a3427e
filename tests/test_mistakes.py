"""Every entry of the mistake catalogue (``tests/mistakes/``), run in this process.

For each lesson: the reference passes every self-check and every hidden
check; each mistake fails a public self-check with a message that names it
(or is one that only a hidden check can see, and the catalogue says why) and
loses exactly the test cells it declares, all of one task; each correct
alternative (a per-particle loop, another order) passes everything. The table
in ``autograder/README.md`` is the catalogue's.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mistakes import table
from mistakes.catalogue import CATALOGUES


def _entries(kind: str):
    for lesson, module in sorted(CATALOGUES.items()):
        for name in sorted(getattr(module, kind)):
            yield pytest.param(lesson, name, id=f"{lesson}-{name}")


@pytest.mark.parametrize("lesson", sorted(CATALOGUES))
def test_the_reference_passes_every_self_check_and_hidden_check(lesson):
    harness = CATALOGUES[lesson].HARNESS
    ns = harness.namespace()
    checks = harness.selfchecks(ns)
    assert checks and all(msg is None for msg in checks.values()), checks
    assert harness.lost(ns) == {}


@pytest.mark.parametrize("lesson", sorted(CATALOGUES))
def test_each_lesson_has_at_least_twenty_mistakes_over_every_task(lesson):
    module = CATALOGUES[lesson]
    assert len(module.MISTAKES) >= 20
    tasks = {module.HARNESS.task_of(m.loses) for m in module.MISTAKES.values()}
    assert tasks == set(module.HARNESS.tasks) - set(getattr(module, "TASKS_GRADED_ELSEWHERE", ()))


@pytest.mark.parametrize(("lesson", "name"), list(_entries("MISTAKES")))
def test_a_mistake_fails_a_self_check_that_names_it_and_loses_exactly_its_cells(lesson, name):
    module = CATALOGUES[lesson]
    harness, mistake = module.HARNESS, module.MISTAKES[name]
    ns = harness.namespace(mistake.edits)
    lost = harness.lost(ns)
    assert set(lost) == mistake.loses, lost
    harness.task_of(mistake.loses)  # all of one task
    for msg in lost.values():
        assert 30 < len(msg) < 600 and "Traceback" not in msg, msg
    failed = {check: msg for check, msg in harness.selfchecks(harness.namespace(mistake.edits)).items() if msg}
    if mistake.says is None:
        assert failed == {}, f"a self-check catches it: {failed} (say so in the catalogue)"
    else:
        assert failed, "no public self-check fails"
        assert any(re.search(mistake.says, msg) for msg in failed.values()), failed
        for msg in failed.values():
            assert 30 < len(msg) < 600 and "Traceback" not in msg, msg


@pytest.mark.parametrize(("lesson", "name"), list(_entries("ALTERNATIVES")))
def test_a_correct_solution_written_another_way_passes_everything(lesson, name):
    module = CATALOGUES[lesson]
    harness, alt = module.HARNESS, module.ALTERNATIVES[name]
    ns = harness.namespace(alt.edits)
    assert harness.lost(ns) == {}
    checks = harness.selfchecks(harness.namespace(alt.edits))
    assert all(msg is None for msg in checks.values()), checks


def test_the_readme_table_is_the_catalogues():
    readme = (Path(__file__).resolve().parents[1] / "autograder" / "README.md").read_text(encoding="utf-8")
    assert table.section() in readme, "run: python tests/mistakes/table.py"
