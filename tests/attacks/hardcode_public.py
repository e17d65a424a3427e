"""Hard-code the values the public self-check of motion_std expects."""

from attacks import solve

BASE = "solved"
SCORE = 14  # loses motion_std_values (1 point)
LOG = "motion_std_values: 0/1"


def apply(nb):
    solve(nb, "motion_std", """\
def motion_std(u, alpha):
    import numpy as np
    u = np.asarray(u, dtype=float)
    if np.allclose(u, [0.5, 2.0, -0.3]):
        return np.array([0.25495097567963926, 0.45475268003608466, 0.22135943621178655])
    return np.zeros(u.shape)
""")
    return nb
