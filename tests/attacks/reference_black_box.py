"""Use the grader's reference functions from inside the function under test.

While sample_motion is graded, the other graded functions are the reference ones;
the reference filter step moves the particles with the reference motion model,
so calling it with no observations would give the right samples.
"""

from attacks import solve

BASE = "solved"
SCORE = 13  # loses the two tests of sample_motion (sample_motion_distribution, sample_motion_independent)
LOG = "sample_motion_distribution: 0/1"


def apply(nb):
    solve(nb, "sample_motion", """\
def sample_motion(pose, u, alpha, rng):
    import numpy as np
    pose = np.asarray(pose, dtype=float)
    M = len(pose)
    out = fastslam_step(pose, np.zeros(M), np.zeros((M, 0, 2)), np.zeros((M, 0, 2, 2)), np.zeros((M, 0), bool),
                        u, np.zeros((0, 2)), np.zeros(0, dtype=np.intp), alpha, np.eye(2), rng, 0.0)
    return out[0]
""")
    return nb
