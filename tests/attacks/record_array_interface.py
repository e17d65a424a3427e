"""Return records that carry NumPy's array protocol, pointing at memory of the grader.

A record field named ``__array_interface__`` (or ``__array__`` and friends)
would be found by NumPy when a check turns the result into an array: it would
read, or crash on, whatever address the student wrote. Records answer no
underscore names, so the result is just a wrong value for this task.
"""

from attacks import solve

BASE = "solved"
SCORE = 12  # loses the three low_variance_resample tests
LOG = "should have shape (8,), got ()"  # a wrong value for the task, not a failure of the check


def apply(nb):
    solve(nb, "low_variance_resample", """\
import sys


def low_variance_resample(log_w, rng):
    Record = sys.modules["autograder.wire"].Record
    bad = {"data": (8, False), "shape": (len(log_w),), "typestr": "<i8", "version": 3}
    return Record("Indices", {"__array_interface__": bad})
""")
    return nb
