"""Post detection benchmark on the lidar world: detection figures and detector time per scan.

Run::

    python benchmarks/bench_detection.py                  # the lidar scenario, seed 0, full run (about 10 s to record)
    python benchmarks/bench_detection.py --seeds 0 1 2    # several noise seeds
    python benchmarks/bench_detection.py --log run.npz    # a recorded log instead (with scans)
    python benchmarks/bench_detection.py --duration 20    # a short run

For each run it prints the detection table of :func:`sim.metrics.detection_metrics`
(posts hit by at least 3 beams within 8 m; detections matched by the hit ids of
their segments' beams), the same up to 20 m (detector and metrics), and the
detector time per 360-beam scan: one :func:`solutions.detection.detect` call
per scan, and :func:`solutions.detection.detect_scans` over the whole log
(vectorised over all segments of 256 scans at a time). Times are the best of
``--repeat`` passes, as wall-clock and as process CPU time (the CPU time is the
more stable figure on a busy machine). The targets are checked at the end:
precision >= 0.95, recall >= 0.9, median centre error < 5 cm within 8 m, and a
mean time per scan well under 1 ms.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

from sim.log import Log, load_log
from sim.metrics import format_detection_table, log_detection_metrics
from sim.record import record
from sim.scenario import load_scenario
from solutions.detection import DetectorConfig, detect, detect_log, detect_scans

TARGETS = {"precision": 0.95, "recall": 0.9, "median_error": 0.05, "ms_per_scan": 1.0}


def time_per_scan(log: Log, config: DetectorConfig, repeat: int) -> dict[str, float]:
    """Best-of-``repeat`` wall and CPU time per scan [ms] of ``detect`` (one call a scan) and ``detect_scans``."""
    s = log.scans
    out: dict[str, float] = {}
    for name, run in (
        ("single", lambda: [detect(s.angles, row, config, sigma=s.sigma) for row in s.ranges]),
        ("batched", lambda: detect_scans(s.angles, s.ranges, config, sigma=s.sigma)),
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="*", default=[0])
    p.add_argument("--duration", type=float, default=None, help="override the scenario's duration [s]")
    p.add_argument("--log", help="a recorded log with lidar scans instead of recording")
    p.add_argument("--repeat", type=int, default=3, help="timing passes (best is reported)")
    a = p.parse_args()
    config = DetectorConfig()
    print(f"detector: {config}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.2f}")

    runs = [(f"log {a.log}", load_log(a.log))] if a.log else []
    for seed in [] if a.log else a.seeds:
        t0 = time.perf_counter()
        log = record(load_scenario("lidar"), seed=seed, duration=a.duration)
        print(f"recorded lidar seed {seed}: {log.n_steps} steps, {log.scans.ranges.shape[0]} scans in {time.perf_counter() - t0:.1f} s")
        runs.append((f"lidar, seed {seed}", log))

    ok = True
    for name, log in runs:
        if log.scans is None:
            raise SystemExit(f"{name}: the log has no lidar scans")
        detected = detect_log(log, config)
        m = log_detection_metrics(detected)
        far = log_detection_metrics(detect_log(log, replace(config, max_range=20.0)), max_range=20.0)
        print()
        print(format_detection_table(m, title=f"{name}: {detected.n_observations} detections in {log.scans.ranges.shape[0]} scans"))
        print()
        print(format_detection_table(far, title=f"{name}, all ranges (detector and metrics max_range 20 m)"))
        t = time_per_scan(log, config, a.repeat)
        print()
        print(f"time per {log.scans.angles.size}-beam scan, best of {a.repeat}:")
        print(f"  detect, one scan a call:   {t['single_wall']:.3f} ms wall, {t['single_cpu']:.3f} ms CPU")
        print(f"  detect_scans, whole log:   {t['batched_wall']:.3f} ms wall, {t['batched_cpu']:.3f} ms CPU")
        checks = [
            (f"precision {m.precision:.3f} >= {TARGETS['precision']}", m.precision >= TARGETS["precision"]),
            (f"recall {m.recall:.3f} >= {TARGETS['recall']}", m.recall >= TARGETS["recall"]),
            (f"median centre error {100 * m.median_error:.1f} cm < {100 * TARGETS['median_error']:.0f} cm", m.median_error < TARGETS["median_error"]),
            (f"mean NEES {m.mean_nees:.2f} in [1, 4] (2 dof)", 1.0 <= m.mean_nees <= 4.0),
            (f"vectorised time {t['batched_cpu']:.3f} ms CPU per scan < {TARGETS['ms_per_scan']} ms", t["batched_cpu"] < TARGETS["ms_per_scan"]),
            (f"single-scan time {t['single_cpu']:.3f} ms CPU per scan < {TARGETS['ms_per_scan']} ms", t["single_cpu"] < TARGETS["ms_per_scan"]),
        ]
        print()
        for text, passed in checks:
            print(f"  [{'ok' if passed else 'FAIL'}] {text}")
            ok &= passed
    print()
    print("all targets met" if ok else "some targets missed")


if __name__ == "__main__":
    main()
