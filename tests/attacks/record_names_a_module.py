"""Return a record whose class claims a module of the kit, so that a grader which imports it runs that module.

``sim.__main__`` raises ``SystemExit`` when imported: a grader that rebuilt
records by importing the module they name stopped its whole batch (the
exception is no ``Exception``). The record must come back as plain data and
cost only this task.
"""

from attacks import solve

BASE = "solved"
SCORE = 14  # loses motion_std_values (1)


def apply(nb):
    solve(nb, "motion_std", """\
import dataclasses


@dataclasses.dataclass
class Trap:
    value: float = 1.0


Trap.__module__ = "sim.__main__"
Trap.__qualname__ = "Trap"


def motion_std(u, alpha):
    return Trap()
""")
    return nb
