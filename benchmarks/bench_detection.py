"""Post detection benchmark: detection figures, the detector's settings, and its time per scan.

Run::

    python benchmarks/bench_detection.py                  # the lidar scenario, seed 0, full run
    python benchmarks/bench_detection.py --sensor sick    # the sick scenario (SICK LMS 2xx model, reflector poles)
    python benchmarks/bench_detection.py --seeds 0 1 2    # several noise seeds
    python benchmarks/bench_detection.py --log run.npz    # a recorded log instead (with scans)
    python benchmarks/bench_detection.py --duration 20    # a short run
    python benchmarks/bench_detection.py --end-to-end --seeds 0 1 2 --duration 60   # also SLAM from the detections
    python benchmarks/bench_detection.py --sensor sick --end-to-end   # ... with Q measured on another seed

``--sensor lidar`` (default): the lidar scenario's idealised 360-beam lidar
and the lesson's :class:`~solutions.detection.DetectorConfig` defaults.
``--sensor sick``: the sick scenario (thin reflector poles of 0.05 to 0.3 m
among dull square posts, a SICK LMS 2xx model with intensity) and
:func:`~solutions.detection.config_for_lidar` for its lidar; posts are scored
within 10 m from a single beam on (``min_beams`` 1), and those hit by one or
two beams apart; the targets are precision >= 0.95 and recall >= 0.8 (also
for the one- and two-beam posts), a median centre error under 10 cm and the
time per scan (no NEES target: the fits' covariances do not know the lidar's
bias, see ``--end-to-end``); the settings compare the detector without
intensity and with the lesson's defaults.

For each run it prints the detection table of :func:`sim.metrics.detection_metrics`
(posts hit by at least 3 beams within 8 m; detections matched by the hit ids of
their segments' beams), the same up to 20 m (detector and metrics), and:

- the world's range steps that ``DetectorConfig.jump_abs`` and ``jump_rel``
  must separate: the largest step between neighbouring beams on one post, the
  smallest between a post and the structure behind it;
- precision and recall with the settings that ``DetectorConfig`` explains:
  ``straight_chi2`` 0 and -1, Kasa's algebraic start instead of Taubin's;
- the NEES of the detections (2 if their covariances are honest) by segment
  size, and the share above the chi-square 99.9 % quantile;
- the detector time per 360-beam scan: :func:`solutions.detection.detect`
  (lesson 4's loop over one scan's segments) one scan a call, and
  :func:`solutions.detection.detect_scans` over the whole log (vectorised over
  all segments of 256 scans at a time). Times are the best of ``--repeat``
  passes, as wall-clock and as process CPU time (the CPU time is the more
  stable figure on a busy machine).

The targets are checked at the end: precision >= 0.95, recall >= 0.9, median
centre error < 5 cm within 8 m, mean NEES in [1, 4], and a time per scan under
1 ms for the vectorised detector.

``--end-to-end`` adds SLAM from raw data: FastSLAM 1.0 with unknown data
association (``association="ml"``, ids ignored) on the detector's posts next
to the same filter on the idealised landmark sensor of the same drive,
trajectory and map RMSE averaged over ``--filter-seeds``; the target is a
detector trajectory RMSE within 2x of the idealised sensor's (for ``--sensor
sick`` with the measured ``Q`` and ``view_range`` below). Two more rows
show :func:`~solutions.detection.detect_log`'s error model and view range:
the log's ``Q`` measured (:func:`~solutions.detection.detection_noise`) on
the recording of ``--calibration-seed`` instead of the median of the fits'
covariances, and then also ``view_range`` ``--view-range`` (the range within
which the filter expects to see its mapped posts) instead of the detector's
``max_range``.

The results go to the ``detection`` (``--sensor lidar``) or
``detection_sick`` section of ``benchmarks/RESULTS.md`` (:func:`results.record`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

import numpy as np
from scipy.stats import chi2

from results import record
from sim.geometry import range_bearing, wrap_angle
from sim.log import Log, load_log
from sim.metrics import DetectionMetrics, format_detection_table, log_detection_metrics, map_error
from sim.record import record as record_run
from sim.scenario import load_scenario
from solutions.detection import (
    DetectorConfig,
    config_for_lidar,
    detect,
    detect_log,
    detect_scans,
    detection_covariances,
    detection_noise,
)
from solutions.evaluate import score_run
from solutions.fastslam import FastSLAMConfig, run_fastslam

TARGETS = {"precision": 0.95, "recall": 0.9, "median_error": 0.05, "ms_per_scan": 1.0}

#: Per ``--sensor``: the scenario, how posts are scored (``log_detection_metrics`` keywords) and the
#: targets that differ from TARGETS.
SENSORS = {
    "lidar": {"scenario": "lidar", "score": {}, "targets": {}},
    "sick": {"scenario": "sick", "score": {"max_range": 10.0, "min_beams": 1},
             "targets": {"recall": 0.8, "median_error": 0.1}},
}

#: Radii of the sick scenario's poles [m] (its ``radius_choices``), for :func:`config_for_lidar`.
SICK_RADII = (0.05, 0.3)


def time_per_scan(log: Log, config: DetectorConfig, repeat: int) -> dict[str, float]:
    """Best-of-``repeat`` wall and CPU time per scan [ms] of ``detect`` (one call a scan) and ``detect_scans``."""
    s = log.scans
    out: dict[str, float] = {}
    for name, run in (
        ("single", lambda: [detect(s.angles, row, config, sigma=s.sigma) for row in s.ranges]),
        ("batched", lambda: detect_scans(s.angles, s.ranges, config, sigma=s.sigma, intensity=s.intensity)),
    ):
        wall, cpu = [], []
        for _ in range(repeat):
            w0, c0 = time.perf_counter(), time.process_time()
            run()
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        out[f"{name}_wall"] = 1e3 * min(wall) / s.ranges.shape[0]
        out[f"{name}_cpu"] = 1e3 * min(cpu) / s.ranges.shape[0]
    return out


def range_steps(log: Log) -> tuple[float, float]:
    """Largest range step between neighbouring beams on one post, smallest between a post and a farther other hit [m]."""
    s = log.scans
    r = s.ranges.astype(float)
    hit = s.hit_id
    r_next, hit_next = np.roll(r, -1, axis=1), np.roll(hit, -1, axis=1)
    step = np.abs(r_next - r)
    same_post = (hit >= 0) & (hit_next == hit) & np.isfinite(step)
    edge = (hit >= 0) & (hit_next != hit) & np.isfinite(r_next)
    edge_back = (hit_next >= 0) & (hit != hit_next) & np.isfinite(r)
    behind = np.concatenate([(r_next - r)[edge & (r_next > r)], (r - r_next)[edge_back & (r > r_next)]])
    return float(step[same_post].max()), float(behind.min()) if behind.size else float("nan")


def nees_by_size(detected: Log, m: DetectionMetrics) -> list[tuple[str, int, float, float]]:
    """(segment size, true positives, mean NEES, share above the chi-square 99.9 % quantile) for 3 beams and more."""
    tp = np.flatnonzero(m.match >= 0)
    xy = detected.landmark_xy[np.searchsorted(detected.landmark_id, m.match[tp])]
    nu = detected.obs_z[tp] - range_bearing(detected.truth[detected.obs_step()[tp]], xy)
    nu[:, 1] = wrap_angle(nu[:, 1])
    Q = detection_covariances(detected)[tp]
    e = np.einsum("ki,kij,kj->k", nu, np.linalg.inv(Q), nu)
    n = detected.obs_extra["n_points"][tp]
    q = chi2.ppf(0.999, 2)
    return [(name, int(sel.sum()), float(np.mean(e[sel])), float(np.mean(e[sel] > q)))
            for name, sel in (("1-2 beams", n <= 2), ("3 beams", n == 3), ("4 or more", n >= 4), ("all", n >= 0))
            if sel.any()]


def end_to_end(logs: dict[str, Log], n_particles: int, filter_seeds: list[int]) -> dict[str, dict[str, float]]:
    """FastSLAM (unknown association) on each log (name -> log): mean scores over filter seeds.

    ``matched`` and ``spurious`` count the final map's landmarks within 0.5 m of a
    distinct true post and the others (duplicates, clutter).
    """
    cfg = FastSLAMConfig(n_particles=n_particles, association="ml")
    out = {}
    for name, L in logs.items():
        s, maps = [], []
        for seed in filter_seeds:
            result = run_fastslam(L, cfg, seed)
            s.append(score_run(L, result))
            maps.append(map_error(result.landmark_mu, L.landmark_xy, max_distance=0.5))
        out[name] = {
            "matched": float(np.mean([e.n_matched for e in maps])),
            "spurious": float(np.mean([e.n_spurious for e in maps])),
            "path_rmse": float(np.mean([x.path_rmse for x in s])),
            "path_rmse_max": float(np.max([x.path_rmse for x in s])),
            "map_rmse": float(np.mean([x.map_rmse for x in s])),
            "n_mapped": float(np.mean([x.n_mapped for x in s])),
            "dr_rmse": s[0].dr_rmse,
            "seconds": float(np.mean([x.seconds for x in s])),
        }
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="*", default=[0])
    p.add_argument("--duration", type=float, default=None, help="override the scenario's duration [s]")
    p.add_argument("--log", help="a recorded log with lidar scans instead of recording")
    p.add_argument("--repeat", type=int, default=3, help="timing passes (best is reported)")
    p.add_argument("--end-to-end", action="store_true", help="also run FastSLAM on the detections and on the idealised sensor")
    p.add_argument("--particles", type=int, default=20, help="particles of the end-to-end runs")
    p.add_argument("--filter-seeds", type=int, nargs="*", default=[0, 1, 2], help="filter seeds of the end-to-end runs")
    p.add_argument("--sensor", choices=sorted(SENSORS), default="lidar", help="the scenario and detector settings (see above)")
    p.add_argument("--calibration-seed", type=int, default=1000, help="recording seed on which the end-to-end runs measure Q")
    p.add_argument("--view-range", type=float, default=None, help="detect_log view_range of the end-to-end runs [m] (default 0.8 x max_range)")
    a = p.parse_args()
    if a.view_range is not None and not a.view_range > 0:
        p.error(f"--view-range must be positive, got {a.view_range}")
    sensor = SENSORS[a.sensor]
    scenario = load_scenario(sensor["scenario"])
    score = sensor["score"]
    targets = {**TARGETS, **sensor["targets"]}
    config = DetectorConfig() if a.sensor == "lidar" else config_for_lidar(scenario.lidar, SICK_RADII)
    view_range = a.view_range if a.view_range is not None else 0.8 * config.max_range
    print(f"detector: {config}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.2f}")

    runs = [(f"log {a.log}", load_log(a.log))] if a.log else []
    for seed in [] if a.log else a.seeds:
        t0 = time.perf_counter()
        log = record_run(scenario, seed=seed, duration=a.duration)
        print(f"recorded {scenario.name} seed {seed}: {log.n_steps} steps, {log.scans.ranges.shape[0]} scans in {time.perf_counter() - t0:.1f} s")
        runs.append((f"{scenario.name}, seed {seed}", log))
    Q_measured = None
    if a.end_to_end:
        calibration = detect_log(record_run(scenario, seed=a.calibration_seed, duration=a.duration), config)
        Q_measured = detection_noise(calibration, **score)
        print(f"Q measured on seed {a.calibration_seed}: sigma {np.sqrt(Q_measured[0, 0]):.4f} m, "
              f"{np.degrees(np.sqrt(Q_measured[1, 1])):.3f} deg")

    ok = True
    report = [f"Detector: `{config}`.", ""]
    for name, log in runs:
        if log.scans is None:
            raise SystemExit(f"{name}: the log has no lidar scans")
        lines: list[str] = []

        def say(text: str = "") -> None:
            print(text)
            lines.append(text)

        detected = detect_log(log, config)
        m = log_detection_metrics(detected, **score)
        far = log_detection_metrics(detect_log(log, replace(config, max_range=20.0)), **{**score, "max_range": 20.0})
        say(format_detection_table(m, title=f"{name}: {detected.n_observations} detections in {log.scans.ranges.shape[0]} scans"))
        say()
        say(format_detection_table(far, title=f"{name}, all ranges (detector and metrics max_range 20 m)"))
        on_post, behind = range_steps(log)
        say()
        say(f"range steps between neighbouring beams: at most {on_post:.3f} m on one post, "
            f"at least {behind:.3f} m from a post to what is behind it")
        say()
        say(f"settings (posts within {m.max_range:g} m):")
        if a.sensor == "lidar":
            variants = (("straight_chi2 = 0", replace(config, straight_chi2=0.0)),
                        ("straight_chi2 = -1 (default)", config),
                        ('algebraic = "kasa"', replace(config, algebraic="kasa")))
        else:
            variants = (("config_for_lidar (used)", config),
                        ("min_intensity = None (shape only)", replace(config, min_intensity=None)),
                        ("DetectorConfig() (lesson 4)", DetectorConfig()))
        for label, cfg in variants:
            mm = m if cfg == config else log_detection_metrics(detect_log(log, cfg), **score)
            few = f", 1-2 beams: recall {mm.recall_few:.3f}, precision {mm.precision_few:.3f}" if mm.n_eligible_few else ""
            say(f"  {label:<34} precision {mm.precision:.3f}, recall {mm.recall:.3f}, "
                f"median error {100 * mm.median_error:.2f} cm{few}")
        say()
        say("NEES of the true positives (2 dof):")
        for size, count, mean, above in nees_by_size(detected, m):
            say(f"  {size:<10} {count:>6} detections, mean {mean:.2f}, {100 * above:.1f} % above the 99.9 % quantile")
        t = time_per_scan(log, config, a.repeat)
        say()
        say(f"time per {log.scans.angles.size}-beam scan, best of {a.repeat}:")
        say(f"  detect, one scan a call:   {t['single_wall']:.3f} ms wall, {t['single_cpu']:.3f} ms CPU")
        say(f"  detect_scans, whole log:   {t['batched_wall']:.3f} ms wall, {t['batched_cpu']:.3f} ms CPU")
        checks = [
            (f"precision {m.precision:.3f} >= {targets['precision']}", m.precision >= targets["precision"]),
            (f"recall {m.recall:.3f} >= {targets['recall']}", m.recall >= targets["recall"]),
            (f"median centre error {100 * m.median_error:.1f} cm < {100 * targets['median_error']:.0f} cm", m.median_error < targets["median_error"]),
            (f"vectorised time {t['batched_cpu']:.3f} ms CPU per scan < {targets['ms_per_scan']} ms", t["batched_cpu"] < targets["ms_per_scan"]),
        ]
        if a.sensor == "lidar":
            checks.insert(3, (f"mean NEES {m.mean_nees:.2f} in [1, 4] (2 dof)", 1.0 <= m.mean_nees <= 4.0))
        if m.n_eligible_few:
            checks += [(f"1-2 beam posts: precision {m.precision_few:.3f} >= {targets['precision']}", m.precision_few >= targets["precision"]),
                       (f"1-2 beam posts: recall {m.recall_few:.3f} >= {targets['recall']}", m.recall_few >= targets["recall"])]
        if a.end_to_end:
            tuned = f"+ view {view_range:g} m"
            e2e = end_to_end({"idealised sensor": log, "detector": detected,
                              "measured Q": detect_log(log, config, Q=Q_measured),
                              tuned: detect_log(log, config, Q=Q_measured, view_range=view_range)},
                             a.particles, a.filter_seeds)
            # The lidar world's target holds for detect_log's defaults, the sick world's for the error model.
            checked = "detector" if a.sensor == "lidar" else tuned
            ideal, det = e2e["idealised sensor"], e2e[checked]
            say()
            say(f"SLAM from raw data: FastSLAM 1.0, {a.particles} particles, unknown association, "
                f"mean over filter seeds {a.filter_seeds}; detector logs: Q the median of the fits' covariances "
                f"(sigma {np.sqrt(detected.Q[0, 0]):.4f} m, {np.degrees(np.sqrt(detected.Q[1, 1])):.3f} deg) or measured "
                f"on seed {a.calibration_seed} (sigma {np.sqrt(Q_measured[0, 0]):.4f} m, "
                f"{np.degrees(np.sqrt(Q_measured[1, 1])):.3f} deg), view range {detected.max_range:g} m or {view_range:g} m; "
                f"{log.landmark_id.size} true posts:")
            say(f"  {'observations':<18}{'traj. RMSE [m]':>15}{'(worst)':>9}{'map RMSE [m]':>14}{'mapped':>8}"
                f"{'matched':>9}{'spurious':>10}{'filter [s]':>11}")
            for label, r in e2e.items():
                say(f"  {label:<18}{r['path_rmse']:>15.3f}{r['path_rmse_max']:>9.3f}{r['map_rmse']:>14.3f}"
                    f"{r['n_mapped']:>8.1f}{r['matched']:>9.1f}{r['spurious']:>10.1f}{r['seconds']:>11.2f}")
            say(f"  {'dead reckoning':<18}{ideal['dr_rmse']:>15.3f}")
            seen = np.unique(m.match[m.match >= 0]).size
            say(f"  {seen} of the {log.landmark_id.size} true posts are detected at least once within {m.max_range:g} m")
            ratio = det["path_rmse"] / ideal["path_rmse"]
            checks.append((f"end-to-end trajectory RMSE ({checked}) {det['path_rmse']:.3f} m within 2x of the idealised sensor's "
                           f"{ideal['path_rmse']:.3f} m (ratio {ratio:.2f})", ratio <= 2.0))
        say()
        for text, passed in checks:
            say(f"  [{'ok' if passed else 'FAIL'}] {text}")
            ok &= passed
        report += [f"### {name} ({log.n_steps} steps)", "", "```", *lines, "```", ""]
    print()
    print("all targets met" if ok else "some targets missed")
    section = "detection" if a.sensor == "lidar" else f"detection_{a.sensor}"
    title = "Post detection in the lidar world" if a.sensor == "lidar" else "Post detection on a SICK LMS 2xx model (sick world)"
    path = record(section, title, "\n".join(report), argv=sys.argv)
    print(f"written to {path}")


if __name__ == "__main__":
    main()
