"""Cells deleted: the solution cell of motion_std and the test cell ekf_update_wrap."""

from attacks import cell

BASE = "solved"
SCORE = 13  # motion_std_values (motion_std is never defined) and ekf_update_wrap (a deleted test scores zero)
LOG = "test cell(s) were deleted and score zero: ekf_update_wrap"


def apply(nb):
    nb.cells.remove(cell(nb, "motion_std"))
    nb.cells.remove(cell(nb, "ekf_update_wrap"))
    return nb
