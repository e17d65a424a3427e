"""Small helpers for the lesson notebooks (nothing here is part of an algorithm).

- :func:`demo`: run a demonstration cell that uses functions the student may
  not have written yet; a stub prints a note instead of an error.
- :func:`grading`: whether the notebook runs under the autograder (heavy,
  ungraded demonstrations such as animations are skipped there).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from typing import Any

from sim.course.checks.base import NotImplementedYet, TimeLimitExceeded, _note_hung, hung_function, quiet, time_limit

__all__ = ["demo", "grading"]


def grading() -> bool:
    """True when nbgrader executes the notebook for autograding or validation."""
    return os.environ.get("NBGRADER_EXECUTION", "") in ("autograde", "validate")


@contextlib.contextmanager
def demo(what: str, *functions: Callable[..., Any], seconds: float | None = 30.0) -> Iterator[None]:
    """Run a demonstration; if a function it needs is still a stub, say so instead of failing.

    Only ``NotImplementedError`` (and the time limit) are handled: any other
    error in the student's code is shown as usual, because it is a bug to fix.
    Warnings are silenced.

    Parameters
    ----------
    what : str
        What the demonstration needs, e.g. ``"sample_motion"``.
    *functions : callable
        The student's functions it runs: if one of them (or a function they
        call) ran into a time limit before, the demonstration is skipped.
    seconds : float or None
        Time limit of the whole demonstration.
    """
    hung = hung_function(*functions)
    try:
        # A function that hung before would hang again: stop the body at once.
        with quiet(), time_limit(1e-3 if hung else seconds):
            yield
    except (NotImplementedError, NotImplementedYet):
        print(f"[not yet] This picture needs {what}: implement it above, then run this cell again.")
    except TimeLimitExceeded as e:
        if hung:
            print(f"[skipped] {hung} did not finish earlier (an endless loop?): fix it, then run this cell again.")
            return
        inner = _note_hung(e.__traceback__)
        print(f"[stopped] this demonstration did not finish within {seconds:g} s: is there an endless loop in {inner or what}?")
