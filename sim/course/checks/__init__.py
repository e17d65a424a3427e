"""The lessons' self-checks: :mod:`~sim.course.checks.base` holds the machinery (``run``, ``call``,
``CheckFailed``), ``lesson1`` ... ``lesson4`` the checks of each lesson.

The machinery's public names are importable from ``sim.course.checks``.
"""

from __future__ import annotations

from sim.course.checks import base as _base
from sim.course.checks.base import *  # noqa: F403  (the machinery's public names)

__all__ = list(_base.__all__)
