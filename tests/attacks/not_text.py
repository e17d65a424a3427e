"""A binary file handed in as the notebook."""

BASE = "release"
SCORE = 0
LOG = "not UTF-8"


def apply(nb):
    return bytes(range(256)) * 64
