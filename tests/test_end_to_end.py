"""SLAM from raw sensor data, end to end: lidar scans -> post detector -> unknown association -> FastSLAM.

One short, seeded recording of the ``lidar`` world. The same drive is run
twice with FastSLAM 1.0 and maximum-likelihood association (observation ids
ignored in both): on the idealised landmark sensor's range-bearing
measurements (10 cm, 1 degree), and on the reference detector's posts found in
the lidar scans (``solutions.detection.detect_log``). Measured before the
bound was set (40 s, 20 particles, mean of 3 filter seeds; recording seeds 0
to 3): the detector run's trajectory RMSE was 0.81, 0.88, 1.43 and 0.82 times
the idealised run's; the test demands at most 2 times.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.metrics import log_detection_metrics
from sim.record import record
from sim.scenario import load_scenario
from solutions.detection import detect_log
from solutions.evaluate import score_run
from solutions.fastslam import FastSLAMConfig, run_fastslam

DURATION = 40.0
N_PARTICLES = 20
FILTER_SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def runs():
    log = record(load_scenario("lidar"), seed=0, duration=DURATION)
    detected = detect_log(log)
    cfg = FastSLAMConfig(n_particles=N_PARTICLES, association="ml")
    scores = {name: [score_run(L, run_fastslam(L, cfg, s)) for s in FILTER_SEEDS]
              for name, L in (("ideal", log), ("detector", detected))}
    return log, detected, scores


def test_the_detections_are_unlabelled_and_good(runs):
    log, detected, _ = runs
    assert np.all(detected.obs_id == -1) and detected.n_observations > 0.3 * log.n_observations
    m = log_detection_metrics(detected)
    assert m.precision >= 0.95 and m.recall >= 0.9 and m.median_error < 0.05


def test_slam_on_detected_posts_is_within_twice_the_idealised_sensors_error(runs):
    log, detected, scores = runs
    ideal = np.mean([s.path_rmse for s in scores["ideal"]])
    det = np.mean([s.path_rmse for s in scores["detector"]])
    ideal_map = np.mean([s.map_rmse for s in scores["ideal"]])
    det_map = np.mean([s.map_rmse for s in scores["detector"]])
    dr = scores["ideal"][0].dr_rmse
    print(f"trajectory RMSE: idealised sensor {ideal:.3f} m, detector {det:.3f} m (ratio {det / ideal:.2f}), "
          f"dead reckoning {dr:.3f} m; map RMSE {ideal_map:.3f} m vs {det_map:.3f} m")
    assert det <= 2.0 * ideal
    assert det < 0.25 * dr
    assert det_map <= 2.0 * ideal_map
    assert all(s.n_mapped >= 10 for s in scores["detector"])
