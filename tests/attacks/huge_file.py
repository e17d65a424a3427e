"""A notebook of 40 MiB (megabytes of output saved in it)."""

import nbformat

from attacks import cell

BASE = "solved"
SCORE = 0
LOG = "40 MiB, more than the limit of 32 MiB"
COLLECTED = False  # `collect` skips it with that message: it never reaches the grader


def apply(nb):
    cell(nb, "motion_std").outputs = [nbformat.v4.new_output("stream", name="stdout", text="x" * (40 * 2**20))]
    return nb
