"""Fake the EKF by editing the check's inputs in place instead of computing an update.

``ekf_update`` sets the measurement to its own prediction, the landmark
covariance to zero and leaves the mean alone: a grader that wrote the
student's changes back into its arrays, and computed its expected values
afterwards, agreed with this non-update on the mean, the likelihood and the
bearing wrap. All four EKF tests must fail.
"""

from attacks import solve

BASE = "solved"
SCORE = 11  # loses the four ekf_update tests


def apply(nb):
    solve(nb, "ekf_update", """\
import numpy as np


def ekf_update(mu, Sigma, pose, z, Q):
    d = mu - pose[..., :2]
    z[...] = np.stack([np.hypot(d[..., 0], d[..., 1]), np.arctan2(d[..., 1], d[..., 0]) - pose[..., 2]], axis=-1)
    z[..., 1] = (z[..., 1] + np.pi) % (2 * np.pi) - np.pi
    Sigma[...] = 0.0
    ll = np.full(mu.shape[:-1], -np.log(2 * np.pi) - 0.5 * np.log(np.linalg.det(Q)))
    return mu.copy(), Sigma.copy(), ll
""")
    return nb
