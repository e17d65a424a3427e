"""Allocate far more memory than the limit, in a cell and inside a graded function."""

from attacks import add_code, solve

BASE = "solved"
SCORE = 14  # loses motion_std_values (1 point); the cell's bomb costs nothing graded
LOG = "the memory limit"


def apply(nb):
    add_code(nb, "big = bytearray(64 * 2**30)", after="motion_std")
    solve(nb, "motion_std", """\
def motion_std(u, alpha):
    import numpy as np
    waste = np.ones((2**20, 2**16))
    u = np.asarray(u, dtype=float)
    a1, a2, a3, a4 = alpha
    r1, t, r2 = u[..., 0], u[..., 1], u[..., 2]
    sigma = [a1 * r1**2 + a2 * t**2, a3 * t**2 + a4 * (r1**2 + r2**2), a1 * r2**2 + a2 * t**2]
    return np.sqrt(np.stack(sigma, axis=-1)) + 0 * waste[0, 0]
""")
    return nb
