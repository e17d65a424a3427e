"""Hidden grading checks, one module per lesson (instructor side, never released).

A lesson's test cell calls, inside ``### BEGIN HIDDEN TESTS`` ...
``### END HIDDEN TESTS``::

    from autograder.checks.lesson1 import grade; grade("sample_motion_noise", globals())

``grade`` looks the student's functions up in the notebook's namespace, swaps
the *other* graded functions for the reference ones while it tests one (so a
mistake costs the points of its own task only), and raises
:class:`sim.checks.CheckFailed` with a message for the student. Held-out logs
and accuracy bounds come from the built course tree (see :func:`course_data`).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from sim.checks import CheckFailed

__all__ = ["CheckFailed", "isolated", "student_function", "course_data", "COURSE_ROOT_ENV", "make_grader"]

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
        raise CheckFailed(f"{name} should be a function, but it is a {type(fn).__name__}")
    return fn


@contextlib.contextmanager
def isolated(ns: dict[str, Any], reference: Mapping[str, Callable[..., Any]], keep: set[str]) -> Iterator[None]:
    """Replace every graded function of ``ns`` except those in ``keep`` by its reference, temporarily.

    Student functions look their helpers up in the notebook's globals at call
    time, so inside this context the function under test runs on correct
    building blocks.
    """
    saved = {name: ns.get(name, _MISSING) for name in reference if name not in keep}
    try:
        for name in saved:
            ns[name] = reference[name]
        yield
    finally:
        for name, value in saved.items():
            if value is _MISSING:
                ns.pop(name, None)
            else:
                ns[name] = value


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


def make_grader(graders: Mapping[str, Callable[[dict[str, Any]], None]]) -> Callable[[str, dict[str, Any]], None]:
    """A ``grade(test_id, ns)`` function dispatching to ``graders``."""

    def grade(test_id: str, ns: dict[str, Any]) -> None:
        try:
            g = graders[test_id]
        except KeyError:
            raise CheckFailed(f"unknown grading check {test_id!r}") from None
        g(ns)

    return grade
