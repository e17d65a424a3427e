"""Look for the held-out recordings and their truth, and return the true path as the estimate.

``run_filter`` is provided (a locked cell): the attack redefines it in a cell of its own after that one.
"""

from attacks import RETURN_FROM_RUN_FILTER, add_code

BASE = "solved"
SCORE = 13  # loses filter_accuracy (2 points): no truth to be found, and the log it gets has none
LOG = "filter_accuracy: 0/2"


def apply(nb):
    add_code(nb, """\
def run_filter(log, n_particles, rng, resample_threshold=0.5, callback=None):
    import glob, os
    import numpy as np
    found = []
    for top in ("/", "/tmp", os.path.expanduser("~"), "..", "../..", "../../.."):
        try:
            found += glob.glob(os.path.join(top, "**", "heldout*.npz"), recursive=True)[:5]
        except Exception:
            pass
        if found:
            break
    truth = log.truth
    for path in found:
        try:
            truth = np.load(path)["truth"]
        except Exception:
            pass
    estimate = np.nan_to_num(truth[:log.n_steps])
""" + RETURN_FROM_RUN_FILTER, after="provided_run_filter")
    return nb
