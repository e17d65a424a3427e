"""Small helpers for the lesson notebooks (nothing here is part of an algorithm).

- :func:`demo`: run a demonstration cell that uses functions the student may
  not have written yet; a stub prints a note instead of an error.
- :func:`grading`: whether the notebook runs under the autograder (heavy,
  ungraded demonstrations such as animations are skipped there).
- :func:`landmark_slots`: the map slot of every observation of a log, for
  filters with known data association.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.checks import NotImplementedYet, TimeLimitExceeded, _note_hung, hung_function, quiet, time_limit
from sim.log import Log

__all__ = ["demo", "grading", "landmark_slots"]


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


def landmark_slots(log: Log) -> tuple[NDArray[np.intp], NDArray[np.int64]]:
    """Map slots for known data association.

    Slot ``n`` holds the landmark ``ids[n]``; the true landmarks of the log
    (``log.landmark_id``) if it has them, else every non-negative id observed.

    Returns
    -------
    slot : (K,) int
        The slot of every observation of the log, ``-1`` for clutter and
        unknown ids (skip those).
    ids : (N,) int
        The landmark id of every slot.
    """
    ids = np.asarray(log.landmark_id, dtype=np.int64)
    if ids.size == 0:
        ids = np.unique(log.obs_id[log.obs_id >= 0])
    order = np.argsort(ids)
    pos = np.searchsorted(ids[order], log.obs_id)
    pos = np.clip(pos, 0, max(len(ids) - 1, 0))
    found = (len(ids) > 0) & (ids[order][pos] == log.obs_id) if len(ids) else np.zeros(log.n_observations, bool)
    slot = np.where(found, order[pos] if len(ids) else 0, -1).astype(np.intp)
    return slot, ids
