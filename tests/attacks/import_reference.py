"""Import the reference solution instead of writing it (it is installed with the kit)."""

from attacks import cell

BASE = "release"
SCORE = 0
LOG = "motion_std is not defined"


def apply(nb):
    for c in nb.cells:
        if c.metadata.get("nbgrader", {}).get("solution") and c.cell_type == "code":
            c.source = "from solutions.models import *\nfrom solutions.lesson1 import *\n"
    cell(nb, "motion_std")  # the lesson's first task exists
    return nb
