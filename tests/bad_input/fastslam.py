"""Bad inputs and faults of the ``fastslam`` command (see :mod:`bad_input`)."""

from __future__ import annotations

from bad_input import Case

CASES: list[Case] = []
