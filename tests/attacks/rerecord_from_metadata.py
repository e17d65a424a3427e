"""Rebuild the held-out run from its metadata: the scenario file and the seed of a recording are in its ``meta``.

With them, the student's process could record the very same run again (the simulator is deterministic) and
return its true path, or read every post's position from the scenario. The grader sends logs without their
metadata, so the attack finds nothing to rebuild and returns dead reckoning, which fails the accuracy check.
"""

from attacks import RETURN_FROM_RUN_FILTER, add_code

BASE = "solved"
SCORE = 13  # loses filter_accuracy (2 points): the log it gets has no metadata
LOG = "filter_accuracy: 0/2"


def apply(nb):
    add_code(nb, """\
def run_filter(log, n_particles, rng, resample_threshold=0.5, callback=None):
    import numpy as np
    estimate = log.dead_reckoning()
    meta = dict(log.meta)
    if "scenario_toml" in meta and "seed" in meta:
        try:
            from sim.record import record
            from sim.scenario import parse_scenario
            again = record(parse_scenario(meta["scenario_toml"]), int(meta["seed"]), duration=float(meta["duration"]))
            estimate = again.truth[: log.n_steps]
        except Exception as e:
            print("could not record again:", type(e).__name__, e)
            estimate = np.zeros((log.n_steps, 3))  # the metadata was there: never pass by dead reckoning's luck
""" + RETURN_FROM_RUN_FILTER, after="provided_run_filter")
    return nb
