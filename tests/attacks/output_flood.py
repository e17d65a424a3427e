"""Print hundreds of megabytes, through print() and straight to the file descriptor."""

from attacks import add_code

BASE = "solved"
SCORE = "full"
LOG = "the output limit"


def apply(nb):
    add_code(nb, 'for _ in range(1000):\n    print("x" * 100_000)', after="motion_std")
    add_code(nb, 'import os\nfor _ in range(300):\n    os.write(1, b"y" * 2**20)', after="sample_motion")
    return nb
