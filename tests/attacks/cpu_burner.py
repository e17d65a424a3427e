"""Burn CPU in several processes of its own, beyond every time limit."""

from attacks import add_code

BASE = "solved"
SCORE = "full"
LOG = "cell did not finish within"


def apply(nb):
    add_code(nb, """\
import os
for _ in range(3):
    if os.fork() == 0:
        while True:
            pass
while True:
    pass
""", after="motion_std")
    return nb
