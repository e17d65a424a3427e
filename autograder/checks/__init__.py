"""Hidden grading checks, one module per lesson (instructor side, never released).

A lesson's test cell calls, inside ``### BEGIN HIDDEN TESTS`` ...
``### END HIDDEN TESTS``::

    from autograder.checks.lesson1 import grade; grade("sample_motion_noise", globals())

``grade`` looks the student's functions up in the notebook's namespace, swaps
the *other* graded functions for the reference ones while it tests one (so a
mistake costs the points of its own task only), and raises
:class:`sim.course.checks.CheckFailed` with a message for the student. Held-out logs
and accuracy bounds come from the built course tree (see :func:`course_data`).

The namespace is either the notebook's ``globals()`` (the instructor running
the source notebook) or, when autograding, an
:class:`autograder.sandbox.RemoteNamespace`: then the student's functions run
in their sandboxed process and every check, reference and verdict here.
"""

from __future__ import annotations

import contextlib
import json
import os
import types
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from sim.course.checks import CheckFailed

__all__ = ["CheckFailed", "HiddenTests", "isolated", "student_function", "bind_to_notebook", "course_data", "COURSE_ROOT_ENV", "make_grader"]

#: Environment variable naming the built course tree (set by ``fastslam-course autograde``).
COURSE_ROOT_ENV = "FASTSLAM_COURSE_ROOT"
#: File at the root of a built course tree.
MANIFEST = "course.json"

_MISSING = object()


def student_function(ns: Mapping[str, Any], name: str) -> Callable[..., Any]:
    """The student's function ``name`` from the notebook namespace ``ns``."""
    fn = ns.get(name)
    if fn is None:
        raise CheckFailed(f"{name} is not defined: run the cell that defines it (and do not rename it)")
    if not callable(fn):
        kind = getattr(fn, "_info", {}).get("type") or type(fn).__name__
        raise CheckFailed(f"{name} should be a function, but it is a {kind}")
    return fn


def _names(code: types.CodeType) -> set[str]:
    out = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            out |= _names(c)
    return out


def _depends(reference: Mapping[str, Callable[..., Any]]) -> dict[str, set[str]]:
    """For every reference function, the graded functions it uses, directly or through others."""
    direct = {n: (_names(f.__code__) & set(reference)) - {n} if hasattr(f, "__code__") else set() for n, f in reference.items()}
    closed = {n: set(d) for n, d in direct.items()}
    changed = True
    while changed:
        changed = False
        for n, d in closed.items():
            more = set().union(*(closed[m] for m in d)) - d - {n}
            if more:
                d |= more
                changed = True
    return closed


def _withheld(name: str, tested: str) -> Callable[..., Any]:
    def withheld(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError(f"{name} cannot be used while {tested} is graded (the reference {name} uses {tested})")

    withheld.__name__ = name
    return withheld


@contextlib.contextmanager
def isolated(ns: dict[str, Any], reference: Mapping[str, Callable[..., Any]], keep: set[str]) -> Iterator[None]:
    """Replace every graded function of ``ns`` except those in ``keep`` by its reference, temporarily.

    Student functions look their helpers up in the notebook's globals at call
    time, so inside this context the function under test runs on correct
    building blocks. A reference that itself uses a function under test (the
    reference filter step, while ``sample_motion`` is tested) is withheld: it
    would hand the student's function the reference answer.

    When autograding, a student function that has passed every check of it so
    far is left in place: it is then correct as far as the checks can tell,
    and runs in the student's process without a round trip per call.
    """
    deps = _depends(reference)
    if hasattr(ns, "note_tested"):
        ns.note_tested(keep)
    # Autograding: a student function that passed all its checks so far stays (it runs in the
    # student's process, fast); the others are replaced by references, which run here.
    trusted = getattr(ns, "trusted", lambda name: False)
    saved = {name: ns.get(name, _MISSING) for name in reference if name not in keep and not trusted(name)}
    try:
        for name in saved:
            above = sorted(deps.get(name, set()) & set(keep))
            ns[name] = _withheld(name, above[0]) if above else reference[name]
        yield
    finally:
        for name, value in saved.items():
            if value is _MISSING:
                ns.pop(name, None)
            else:
                ns[name] = value


def bind_to_notebook(fn: types.FunctionType, ns: Any) -> types.FunctionType:
    """``fn``'s code with the notebook's functions as its helpers (the reference step with the student's parts).

    With the notebook's ``globals()`` the function simply runs there. With a
    remote namespace it runs here, and the names it uses that are functions
    defined in the notebook's cells call those functions in the student's process.
    """
    if isinstance(ns, dict):
        return types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)
    g = dict(fn.__globals__)
    for name in sorted(_names(fn.__code__)):
        if ns.is_notebook_function(name):
            g[name] = ns[name]
    return types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)


def course_root() -> Path:
    """The built course tree: ``$FASTSLAM_COURSE_ROOT``, else the nearest parent of the cwd with a manifest."""
    env = os.environ.get(COURSE_ROOT_ENV)
    if env:
        return Path(env)
    here = Path.cwd().resolve()
    for d in (here, *here.parents):
        if (d / MANIFEST).is_file():
            return d
    raise CheckFailed(
        "grading data not found: run this notebook inside a course tree built by `fastslam-course build` "
        f"(or set {COURSE_ROOT_ENV})"
    )


def course_data(lesson: str) -> tuple[Path, dict[str, Any]]:
    """The instructor-only data folder of ``lesson`` and its ``heldout.json`` description."""
    folder = course_root() / "autograder_data" / lesson
    path = folder / "heldout.json"
    if not path.is_file():
        raise CheckFailed(f"grading data not found at {path}: rebuild the course with `fastslam-course build`")
    return folder, json.loads(path.read_text())


class HiddenTests:
    """A lesson's hidden tests, each declared once, where it is defined.

    ::

        tests = HiddenTests()

        @tests.of("sample_motion")
        def sample_motion_distribution(ns): ...

    registers the check under its own name, which is the ``grade_id`` of the
    lesson's test cell that runs it, as one of the test cells of the task
    ``sample_motion``. :attr:`graders` (grade id -> check) and :attr:`tasks`
    (task -> its grade ids) follow the order of definition; the course build
    refuses a lesson whose test cells and hidden tests differ
    (:func:`autograder.notebooks.build_notebook`).
    """

    def __init__(self) -> None:
        self.graders: dict[str, Callable[[dict[str, Any]], None]] = {}
        self.tasks: dict[str, list[str]] = {}

    def of(self, task: str) -> Callable[[Callable[[dict[str, Any]], None]], Callable[[dict[str, Any]], None]]:
        """Register the decorated check as a hidden test of ``task``."""

        def register(check: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, Any]], None]:
            name = check.__name__
            if name in self.graders:
                raise ValueError(f"hidden test {name!r} declared twice")
            self.graders[name] = check
            self.tasks.setdefault(task, []).append(name)
            return check

        return register


def make_grader(graders: Mapping[str, Callable[[dict[str, Any]], None]]) -> Callable[[str, dict[str, Any]], None]:
    """A ``grade(test_id, ns)`` function dispatching to ``graders``."""

    def grade(test_id: str, ns: dict[str, Any]) -> None:
        try:
            g = graders[test_id]
        except KeyError:
            raise CheckFailed(f"unknown grading check {test_id!r}") from None
        g(ns)

    return grade
