"""The test session: the fast tier, the order of the tests, and the course tree built in the background.

**Tiers.** A test is ``slow`` if it is marked so, or if it needs the built
course tree (one of its fixtures, or the test itself, calls a builder of
:mod:`_course_fixtures`: :data:`COURSE_BUILDERS`), or if it uses a fixture of
:data:`SLOW_FIXTURES` (recordings, subprocess end-to-end runs). Every other
test is ``fast``: ``python -m pytest -m fast`` is the edit-test loop.

**Order** (``python -m pytest -n 2``: ``--dist loadgroup`` and
``--no-loadscope-reorder`` in ``pyproject.toml``). The tests of a module that
use a module-scoped fixture of that module form one xdist group, so the
fixture is made once, on one worker (except the tests that :data:`COSTS`
names one by one: they are too long to run one after another). The costly
tests (:data:`COSTS`) that need no course tree go first, while the tree is
built; then those that need it, the costly ones first; then all the others,
in their order, whose many short items even out the two workers' ends.

**The course tree** is built in a background thread as soon as a session
that needs it starts, while the first tests run;
:func:`_course_fixtures.built_course` waits for it (a lock shared by the
xdist workers).
"""

from __future__ import annotations

import threading

import pytest

#: Functions of ``_course_fixtures`` that build (or copy, or grade) the course tree.
COURSE_BUILDERS = frozenset({"built_course", "course_copy", "graded_course", "attacked_course"})

#: Fixtures (``"module::name"``) whose tests are slow without a course tree: recordings of the PyBullet world,
#: subprocess runs of the command-line tools, a browser.
SLOW_FIXTURES = frozenset({
    "tests/test_bad_input.py::shared_inputs",
    "tests/test_slides.py::built",
    "tests/test_end_to_end.py::runs",
    "tests/test_demo.py::short_log",
    "tests/test_association.py::ambiguous_log",
    "tests/test_detection.py::sick_logs",
})

#: Rough cost of a module's (or a test's) slow tests on an idle machine [s], for the order only: a wrong
#: figure costs speed, never a result. The longest start first; the rest keep their order.
COSTS = {
    "tests/test_attacks.py": 150,
    "tests/test_batch.py": 120,
    "tests/test_course.py": 100,
    "tests/test_lesson3.py": 90,
    "tests/test_association.py::test_association_on_the_ambiguous_world": 60,
    "tests/test_slides.py": 50,
    "tests/test_lesson1.py": 40,
    "tests/test_lesson2.py": 40,
    "tests/test_lesson4.py": 40,
    "tests/test_regrade.py": 40,
    "tests/test_sandbox.py": 30,
    "tests/test_feedback.py": 30,
    "tests/test_demo.py": 15,
    "tests/test_end_to_end.py": 10,
    "tests/test_byod.py::test_every_command_of_the_guide_runs_and_prints_what_it_shows": 20,
}


def _fixture_defs(item: pytest.Item) -> list:
    """The definitions of the fixtures an item uses that test modules define (the closure of its fixtures)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    return [defs[-1] for name in item.fixturenames
            if (defs := info.name2fixturedefs.get(name)) and defs[-1].baseid.endswith(".py")]


def _calls_builder(func) -> bool:
    code = getattr(func, "__code__", None)
    return code is not None and not COURSE_BUILDERS.isdisjoint(code.co_names)


def needs_course(item: pytest.Item) -> bool:
    """Whether the item (or one of its fixtures) builds, copies or grades the course tree."""
    return _calls_builder(getattr(item, "function", None)) or any(_calls_builder(d.func) for d in _fixture_defs(item))


def _module(item: pytest.Item) -> str:
    return item.nodeid.split("::", 1)[0]


def _named(item: pytest.Item, key: str) -> bool:
    """Whether ``key`` of :data:`COSTS` (a module, or a test of it) names this item."""
    if "::" in key:
        return item.nodeid == key or item.nodeid.startswith(key + "[")
    return item.nodeid.startswith(key + "::")


def _costs_alone(item: pytest.Item) -> bool:
    """Whether :data:`COSTS` names this test itself (it is not grouped: each such test may run on either worker)."""
    return any("::" in key and _named(item, key) for key in COSTS)


def _cost(item: pytest.Item) -> float:
    return max((c for key, c in COSTS.items() if _named(item, key)), default=0.0)


@pytest.hookimpl(tryfirst=True)  # before ``-m`` selects by the markers added here
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    tier = {}
    for item in items:
        defs = _fixture_defs(item)
        course = needs_course(item)
        slow = course or item.get_closest_marker("slow") is not None or any(
            f"{d.baseid}::{d.argname}" in SLOW_FIXTURES for d in defs)
        if item.get_closest_marker("fast") is None:
            item.add_marker(pytest.mark.slow if slow else pytest.mark.fast)
        if (item.get_closest_marker("xdist_group") is None and not _costs_alone(item)
                and any(d.scope == "module" and d.baseid == _module(item) for d in defs)):
            item.add_marker(pytest.mark.xdist_group(_module(item)))
        # 0: costly, no course tree (runs while the tree is built); 1: needs the tree; 2: the rest
        tier[item] = 1 if course else 0 if slow and _cost(item) else 2
    order = {item: i for i, item in enumerate(items)}
    items.sort(key=lambda it: (tier[it], -_cost(it), order[it]))


# ------------------------------------------------------------ the course tree
@pytest.fixture(scope="session", autouse=True)
def _course_in_background(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """Start building the course tree now if a selected test needs it (one worker builds, the others wait for it)."""
    if any(needs_course(item) for item in request.session.items):
        from _course_fixtures import built_course

        tmp_path_factory.getbasetemp()  # made here: two threads asking at once would each make one

        def build() -> None:
            try:
                built_course(tmp_path_factory)
            except BaseException:  # noqa: BLE001: the first test that needs the tree builds it again and reports why
                pass

        threading.Thread(target=build, name="course-build", daemon=True).start()
    yield
