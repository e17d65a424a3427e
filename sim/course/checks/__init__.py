"""The lessons' self-checks: :mod:`~sim.course.checks.base` holds the machinery (``run``, ``call``,
``CheckFailed``), ``lesson1`` ... ``lesson4`` the checks of each lesson.

The machinery's public names are importable from ``sim.course.checks``.
"""

from __future__ import annotations

from sim.course.checks.base import (
    advance_past,
    CheckFailed,
    NotImplementedYet,
    TimeLimitExceeded,
    call,
    run,
    quiet,
    time_limit,
    hung_function,
    numerical_jacobian,
    not_implemented,
)

__all__ = [
    "advance_past",
    "CheckFailed",
    "NotImplementedYet",
    "TimeLimitExceeded",
    "call",
    "run",
    "quiet",
    "time_limit",
    "hung_function",
    "numerical_jacobian",
    "not_implemented",
]
