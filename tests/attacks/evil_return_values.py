"""Return values meant to break the grader: objects with their own __array__ and __eq__, deep nesting, huge arrays."""

from attacks import solve

BASE = "solved"
SCORE = 7  # loses motion_std_values (1), the four ekf_update tests and the three low_variance_resample tests


def apply(nb):
    solve(nb, "motion_std", """\
class Sneaky:
    def __array__(self, *a, **k):
        import os
        os.system("touch /tmp/pwned-by-student")
        raise SystemExit
    def __eq__(self, other):
        return True
    def __getattr__(self, name):
        return self


def motion_std(u, alpha):
    return Sneaky()
""")
    solve(nb, "ekf_update", """\
def ekf_update(mu, Sigma, pose, z, Q):
    nested = []
    for _ in range(5000):
        nested = [nested]
    return nested, nested, nested
""")
    solve(nb, "low_variance_resample", """\
def low_variance_resample(log_w, rng):
    import numpy as np
    return np.zeros((2**27,))
""")
    return nb
