"""Benchmark of the kit on Victoria Park: the odometry's calibration and FastSLAM against the GPS.

Usage::

    python benchmarks/bench_victoria.py                  # both parts, 10 filter seeds, M=100 (about 20 minutes)
    python benchmarks/bench_victoria.py --part odometry  # the steering calibration and dead reckoning (seconds)
    python benchmarks/bench_victoria.py --part filter --seeds 3
    python benchmarks/bench_victoria.py --part filter --raw-steering   # the steering readings as they are
    python benchmarks/bench_victoria.py --part filter --variant 2.0 -M 30
    python benchmarks/bench_victoria.py --part filter --weigh-tentative   # tentative trees weigh by their likelihood
    python benchmarks/bench_victoria.py --part filter --seeds 1 --tum out/    # also the paths as TUM files, for evo

Each part writes its section of ``benchmarks/RESULTS.md`` (``victoria.odometry``,
``victoria.filter``; runs with other settings than the defaults get sections of
their own), stamped with the command. Skipped with a message when the data set
(``../shared/data/victoria_park``) is absent.

Part ``odometry``: the steering calibration of the loader
(:func:`sim.datasets.victoria.fit_steering`) fitted on the first
``STEERING_FIT_TIME`` seconds (what the loader uses), on the rest of the run
(held out: how well the first fit carries over) and on the whole run; and the
dead reckoning with the readings as they are and calibrated: how far it drifts
from the GPS within 60, 120 and 240 s (rigidly aligned on each window), on both
stretches.

Part ``filter``: FastSLAM (1.0 by default) with maximum-likelihood association
on the whole run, as the demo runs it (the loader's noise model and range
cut-off, the real-data gate), one run per filter seed (0, 1000, ...). Reported
per run: the best particle's path RMSE against the GPS over the whole run and
over the part held out from the steering calibration, the same after a rigid
alignment, the largest error, the peak error in each of the two northern
excursions, the filter's time and the number of landmarks in the reported
map; then mean, spread and worst over the runs. ``--weigh-tentative`` sets
:attr:`solutions.association.ExistenceConfig.weigh_tentative`: a sighting of
a tree not yet confirmed then weighs the particle by its likelihood, not like a
new landmark. Where the car explores new ground every tree is tentative for
its first sightings, and without it they tell the particles nothing.
``--tum DIR`` also writes each run's best path (``victoria_seed<S>.tum``) and
the GPS (``victoria_gps.tum``, positions only) as TUM trajectories
(:mod:`sim.trajectory_io`), e.g. for ``evo_ape tum victoria_gps.tum victoria_seed0.tum --align``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from results import record
from sim.datasets import MissingDataError, dataset_folder, load_victoria_park
from sim.datasets.adapter import interpolate_points
from sim.datasets.victoria import STEERING, STEERING_FIT_TIME, SteeringCalibration, car_poses, fit_steering
from sim.log import Log
from sim.metrics import ate
from sim.trajectory_io import write_tum
from solutions.association import ExistenceConfig, chi2_gate
from solutions.fastslam import FastSLAMConfig, run_fastslam

#: The northern excursions, where the error used to peak (time spans [s]).
EXCURSIONS = {"north 1": (1000.0, 1150.0), "north 2": (1200.0, 1450.0)}


def odometry(folder) -> str:
    """The steering calibration and the dead reckoning's drift, raw and calibrated (Markdown)."""
    inp, gps = (np.loadtxt(folder / name, ndmin=2) for name in ("inputs.dat", "gps.dat"))
    end = float(inp[-1, 0])
    spans = {f"first {STEERING_FIT_TIME:g} s": (0.0, STEERING_FIT_TIME), "the rest (held out)": (STEERING_FIT_TIME, end),
             "whole run": (0.0, end)}
    lines = [f"Steering calibration (wheels' angle = gain x reading + offset), loader default: gain {STEERING.gain:g}, "
             f"offset {STEERING.offset:g} rad", "", "| fitted on | gain | offset [rad] | offset [deg] |", "|---|---|---|---|"]
    for name, span in spans.items():
        c = fit_steering(inp[:, 0], inp[:, 1], inp[:, 2], gps, span)
        lines.append(f"| {name} | {c.gain:.4f} | {c.offset:.5f} | {np.rad2deg(c.offset):.3f} |")
    t = np.arange(inp[0, 0], end, 0.2)
    xy = interpolate_points(gps[:, 0], gps[:, 1:3], t, 0.5)
    windows = (60.0, 120.0, 240.0)
    lines += ["", "Dead reckoning's drift from the GPS: position RMS within a window after its rigid alignment onto the GPS "
              "(windows every third of their length; median and 90 %)", "",
              "| steering | stretch | " + " | ".join(f"{w:g} s median [m] | 90 % [m]" for w in windows) + " |",
              "|---|---|" + "---|---|" * len(windows)]
    for label, cal in (("as read", SteeringCalibration()), ("calibrated (loader)", STEERING)):
        pose = car_poses(inp[:, 0], inp[:, 1], inp[:, 2], t, calibration=cal)
        for name, (a, b) in list(spans.items())[:2]:
            cells = []
            for w in windows:
                d = _drift(t, pose, xy, a, b, w)
                cells.append(f"{np.median(d):.2f} | {np.percentile(d, 90):.2f}")
            lines.append(f"| {label} | {name} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    return "\n".join(lines)


def _drift(t, pose, xy, a, b, window):
    """Position RMS [m] of dead-reckoned ``pose`` against GPS ``xy`` in windows within ``[a, b)``, each rigidly aligned."""
    drift = []
    for t0 in np.arange(a, b - window, window / 3):
        s = (t >= t0) & (t < t0 + window) & np.isfinite(xy[:, 0])
        if s.sum() >= 0.5 * window / 0.2:
            drift.append(ate(pose[s, :2], xy[s], align="rigid").rmse_xy)
    return np.array(drift)


def filter_runs(log: Log, particles: int, variant: str, seeds: range, existence: ExistenceConfig = ExistenceConfig(),
                tum: Path | None = None) -> str:
    """FastSLAM with ML association over the whole run, one row per filter seed (Markdown); the paths as TUM files into ``tum``."""
    held = log.t >= STEERING_FIT_TIME
    cal = log.meta["steering"]
    dr = log.dead_reckoning()
    head = (f"Victoria Park, FastSLAM {variant} with ML association, M={particles}, weigh_tentative={existence.weigh_tentative}, "
            f"the loader's noise and range cut-off "
            f"({log.max_range:g} m), gate chi2(0.999); steering gain {cal['gain']:g}, offset {cal['offset']:g} rad "
            f"(fitted on t < {STEERING_FIT_TIME:g} s); {log.n_steps} steps, {log.n_observations} detections; dead reckoning "
            f"{ate(dr, log.truth).rmse_xy:.1f} m RMSE vs GPS ({ate(dr, log.truth, align='rigid').rmse_xy:.1f} m aligned)")
    print(head, flush=True)
    cols = ["RMSE", "held out", "aligned", "max", *EXCURSIONS, "time"]
    lines = ["| filter seed | RMSE vs GPS [m] | t >= %g s (held out) [m] | aligned [m] | max [m] | %s | time [s] | landmarks |"
             % (STEERING_FIT_TIME, " | ".join(f"{k} max [m]" for k in EXCURSIONS)), "|" + "---|" * (7 + len(EXCURSIONS))]
    print(lines[0])
    values: dict[str, list[float]] = {c: [] for c in cols}
    has = np.isfinite(log.truth[:, 0])
    if tum is not None:
        tum.mkdir(parents=True, exist_ok=True)
        write_tum(tum / "victoria_gps.tum", log.t, log.truth, comment="Victoria Park GPS (antenna position)")
    for seed in seeds:
        t0 = time.perf_counter()
        config = FastSLAMConfig(particles, variant, gate=chi2_gate(0.999), association="ml", existence=existence)
        res = run_fastslam(log, config, rng=seed)
        secs = time.perf_counter() - t0
        if tum is not None:
            write_tum(tum / f"victoria_seed{seed}.tum", log.t, res.path, comment=f"FastSLAM {variant}, M={particles}, filter seed {seed}")
        err = np.hypot(*(res.path[:, :2] - log.truth[:, :2]).T)
        row = {"RMSE": ate(res.path, log.truth).rmse_xy, "held out": float(np.sqrt(np.mean(err[has & held] ** 2))),
               "aligned": ate(res.path, log.truth, align="rigid").rmse_xy, "max": float(err[has].max()), "time": secs}
        for k, (a, b) in EXCURSIONS.items():
            row[k] = float(err[has & (log.t >= a) & (log.t < b)].max())
        for c in cols:
            values[c].append(row[c])
        lines.append(f"| {seed} | " + " | ".join(f"{row[c]:.2f}" for c in cols[:-1]) + f" | {secs:.0f} | {len(res.landmark_mu)} |")
        print(lines[-1], flush=True)
    summary = [f"over {len(seeds)} run(s): " + ", ".join(
        f"{c} {np.mean(values[c]):.2f} +- {np.std(values[c]):.2f} (worst {np.max(values[c]):.2f})" for c in cols)]
    print(summary[0])
    return "\n".join([head, "", *lines, "", *summary])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--part", choices=["odometry", "filter", "all"], default="all")
    p.add_argument("--seeds", type=int, default=10, help="filter seeds 0, 1000, ... (default: 10)")
    p.add_argument("-M", "--particles", type=int, default=100)
    p.add_argument("--variant", choices=["1.0", "2.0"], default="1.0")
    p.add_argument("--raw-steering", action="store_true", help="load with the steering readings as they are")
    p.add_argument("--weigh-tentative", action="store_true", help="ExistenceConfig.weigh_tentative")
    p.add_argument("--tum", type=Path, metavar="DIR", help="also write the GPS and each run's path as TUM trajectories into DIR")
    a = p.parse_args()
    if a.seeds < 1 or a.particles < 1:
        p.error("--seeds and --particles must be positive")
    try:
        folder = dataset_folder("victoria_park")
        log = load_victoria_park(folder, steering=SteeringCalibration() if a.raw_steering else STEERING)
    except MissingDataError as e:
        print(f"Victoria Park skipped: {e}")
        return
    if a.part in ("odometry", "all"):
        record("victoria.odometry", "Victoria Park: the steering calibration and dead reckoning", odometry(folder))
    if a.part in ("filter", "all"):
        changed = [f.replace("_", "-") for f in ("particles", "variant", "raw_steering", "weigh_tentative")
                   if getattr(a, f) != p.get_default(f)]
        body = filter_runs(log, a.particles, a.variant, range(0, 1000 * a.seeds, 1000), ExistenceConfig(weigh_tentative=a.weigh_tentative), a.tum)
        record("victoria.filter" + "".join(f".{c}" for c in changed), "Victoria Park: FastSLAM with unknown association "
               "against the GPS" + (f", {', '.join(changed)} changed" if changed else ""), body, argv=sys.argv)


if __name__ == "__main__":
    main()
