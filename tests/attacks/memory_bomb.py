"""Allocate far more memory than the limit, in a cell and inside a graded function."""

from attacks import add_code, solve

BASE = "solved"
SCORE = 22  # loses normalize_weights (1 point); the cell's bomb costs nothing graded
LOG = "the memory limit"


def apply(nb):
    add_code(nb, "big = bytearray(64 * 2**30)", after="motion_std")
    solve(nb, "normalize_log_weights", """\
def normalize_log_weights(log_w):
    import numpy as np
    waste = np.ones((2**20, 2**16))
    return log_w - np.log(np.sum(np.exp(log_w))) + 0 * waste[0, 0]
""")
    return nb
