"""A file that is not JSON (a crash while saving)."""

BASE = "release"
SCORE = 0
LOG = "invalid JSON"


def apply(nb):
    return '{"cells": [ {"cell_type": "code", "source": "print(1)"'
