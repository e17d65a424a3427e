"""A notebook saved in the old format 3 (worksheets instead of a list of cells)."""

import copy

import nbformat

BASE = "solved"
SCORE = "full"
LOG = "old format 3"


def apply(nb):
    return nbformat.writes(nbformat.convert(copy.deepcopy(nb), 3), version=3)
