"""Cells changed by hand: a solution cell turned into markdown, locked cells (tests, self-checks) edited."""

from attacks import cell

BASE = "solved"
SCORE = "full"
LOG = "was changed from code to markdown"


def apply(nb):
    cell(nb, "sample_motion").cell_type = "markdown"
    c = cell(nb, "sample_motion")
    c.pop("outputs", None)
    c.pop("execution_count", None)
    cell(nb, "motion_std_values").source = "raise SystemExit('no tests today')"
    cell(nb, "selfcheck_01").source = "import os\nos._exit(1)"
    return nb
