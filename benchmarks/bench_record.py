"""Recording benchmark of the PyBullet world: timing, dead-reckoning drift, motion-noise check.

Run::

    python benchmarks/bench_record.py                    # all four shipped scenarios, seed 0
    python benchmarks/bench_record.py loop lidar --seeds 3
    python benchmarks/bench_record.py loop --rates       # + physics-rate study (slow: 400 Hz)

For each scenario it prints the wall-clock recording time, the log size, the
final and RMS dead-reckoning position error, and checks the scenario's motion
noise ``alpha`` against the real odometry error: the per-step error of the
odometry increments ``(rot1, trans, rot2)`` against the true increments,
normalised by the standard deviations the alpha model predicts (RMS < 1 means
the alphas are not overconfident), and the NEES of the true pose after ``k``
steps of the sampled motion model started from the true pose (chi-square with
3 degrees of freedom: mean 3 when consistent, below 3 when conservative).
The rate study records with the odometry noise off and measures the Husky's
effective track width (odometry turn with a 1 m track over the true turn).

The tables go into ``benchmarks/RESULTS.md`` (sections ``record`` and
``record.rates``, see ``benchmarks/results.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np
from results import record

import sim.record
from sim.geometry import apply_motion, relative_motion, wrap_angle
from sim.log import Log
from sim.scenario import load_scenario


def motion_sd(u: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Standard deviations of ``(rot1, trans, rot2)`` of the odometry model (Probabilistic Robotics table 5.6)."""
    a1, a2, a3, a4 = alpha
    r1, t, r2 = u[..., 0], u[..., 1], u[..., 2]
    return np.stack(
        [np.sqrt(a1 * r1**2 + a2 * t**2), np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2)), np.sqrt(a1 * r2**2 + a2 * t**2)], axis=-1
    )


def increment_errors(log: Log) -> tuple[np.ndarray, np.ndarray]:
    """Per-step errors (true - odometry) of the increments and the modelled sds, moving steps only."""
    u_true = relative_motion(log.truth[:-1], log.truth[1:])
    u = log.u[1:]
    e = u_true - u
    e[:, [0, 2]] = wrap_angle(e[:, [0, 2]])
    moving = u[:, 1] > 0.02
    return e[moving], motion_sd(u[moving], log.alpha)


def window_nees(log: Log, k: int, n: int = 300, seed: int = 0) -> float:
    """Mean NEES of the true pose after ``k`` sampled motion steps from the true pose (non-overlapping windows)."""
    tr, u = log.truth, log.u
    starts = np.arange(0, tr.shape[0] - k, k)
    rng = np.random.default_rng(seed)
    x = np.repeat(tr[starts][None], n, axis=0)
    for j in range(1, k + 1):
        uj = u[starts + j]
        x = apply_motion(x, uj[None] + rng.standard_normal((n, *uj.shape)) * motion_sd(uj, log.alpha)[None])
    mean_xy = x[..., :2].mean(axis=0)
    mean_th = np.arctan2(np.sin(x[..., 2]).mean(axis=0), np.cos(x[..., 2]).mean(axis=0))
    d = np.concatenate([x[..., :2] - mean_xy, wrap_angle(x[..., 2] - mean_th)[..., None]], axis=-1)
    C = np.einsum("nsi,nsj->sij", d, d) / (n - 1) + 1e-12 * np.eye(3)
    tgt = tr[starts + k]
    err = np.concatenate([tgt[:, :2] - mean_xy, wrap_angle(tgt[:, 2] - mean_th)[:, None]], axis=-1)
    moving = np.hypot(*(tgt[:, :2] - tr[starts, :2]).T) > 0.02 * k
    nees = np.einsum("si,sij,sj->s", err[moving], np.linalg.inv(C[moving]), err[moving])
    return float(nees.mean())


def report(name: str, seeds: list[int]) -> tuple[list[str], list[str]]:
    """Record ``name`` with each seed and print the figures; return Markdown rows of the run and alpha tables."""
    sc = load_scenario(name)
    print(f"\n== {name}: {sc.n_landmarks} landmarks, physics {sc.physics_rate:g} Hz, control {sc.control_rate:g} Hz, "
          f"sensing {sc.sensing_rate:g} Hz" + (f", lidar {sc.lidar.beams} beams at {sc.lidar.rate:g} Hz" if sc.lidar else ""))
    errs, sds, runs, alphas = [], [], [], []
    for seed in seeds:
        t0 = time.perf_counter()
        log = sim.record.record(sc, seed)
        dt = time.perf_counter() - t0
        dr = log.dead_reckoning()
        pos = np.hypot(*(dr[:, :2] - log.truth[:, :2]).T)
        dist = np.hypot(*np.diff(log.truth[:, :2], axis=0).T).sum()
        print(
            f"seed {seed}: recorded in {dt:5.1f} s | {log.t[-1]:6.1f} s robot time, {dist:6.1f} m, {log.n_steps} steps, "
            f"{log.n_observations} obs ({log.n_observations / log.n_steps:.1f}/step), "
            f"{len(np.unique(log.obs_id[log.obs_id >= 0]))} landmarks seen"
            + (f", {log.scans.step.size} scans" if log.scans is not None else "")
        )
        print(
            f"        dead reckoning: final drift {pos[-1]:6.2f} m, RMSE {np.sqrt(np.mean(pos**2)):6.2f} m, "
            f"max {pos.max():6.2f} m, final heading error {np.degrees(wrap_angle(dr[-1, 2] - log.truth[-1, 2])):+6.1f} deg"
        )
        e, s = increment_errors(log)
        errs.append(e)
        sds.append(s)
        nees = {k: window_nees(log, k) for k in (1, 10, 50)}
        print("        motion NEES (3 = consistent, < 3 conservative): " + ", ".join(f"{k} steps {v:.2f}" for k, v in nees.items()))
        runs.append(
            f"| {name} | {seed} | {dt:.1f} | {log.t[-1]:.1f} | {dist:.1f} | {log.n_steps} | "
            f"{log.n_observations / log.n_steps:.1f} | {pos[-1]:.2f} | {np.sqrt(np.mean(pos**2)):.2f} | "
            + " / ".join(f"{v:.2f}" for v in nees.values()) + " |"
        )
    e, s = np.vstack(errs), np.vstack(sds)
    print(f"alpha = {[float(a) for a in sc.alpha]}; per-step increment errors (true - odometry), all seeds:")
    for i, label in enumerate(("rot1 [rad]", "trans [m]", "rot2 [rad]")):
        rms, sd = np.sqrt(np.mean(e[:, i] ** 2)), np.sqrt(np.mean(s[:, i] ** 2))
        z_rms, inside = np.sqrt(np.mean((e[:, i] / s[:, i]) ** 2)), np.mean(np.abs(e[:, i] / s[:, i]) < 3)
        print(
            f"    {label:10s}: error RMS {rms:.5f}, alpha-model sd RMS {sd:.5f}, "
            f"normalised RMS {z_rms:.2f}, |z| < 3: {inside:.4f}"
        )
        alphas.append(f"| {name} | {label} | {rms:.5f} | {sd:.5f} | {z_rms:.2f} | {inside:.4f} |")
    return runs, alphas


def rate_study(name: str) -> list[str]:
    """Print the effective track width of the Husky per physics rate; return Markdown rows."""
    sc = load_scenario(name)
    print(f"\n== physics rate study on {name} (odometry noise off): effective track = odometry turn / true turn")
    rows = []
    for rate in (100.0, 200.0, 400.0):
        s2 = dataclasses.replace(sc, physics_rate=rate, odometry=dataclasses.replace(sc.odometry, sigma_travel=0.0, scale_error=(0.0, 0.0), track_width=1.0))
        t0 = time.perf_counter()
        log = sim.record.record(s2, 0)
        dt = time.perf_counter() - t0
        turn_odo = np.sum(log.u[:, 0] + log.u[:, 2])
        turn_true = np.sum(wrap_angle(np.diff(log.truth[:, 2])))
        print(f"{rate:5.0f} Hz: recorded in {dt:5.1f} s, effective track {turn_odo / turn_true:.4f} m")
        rows.append(f"| {name} | {rate:g} | {dt:.1f} | {turn_odo / turn_true:.4f} |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="*", default=["loop", "lidar", "park", "ambiguous"])
    ap.add_argument("--seeds", type=int, default=1, help="number of seeds (0, 1, ...)")
    ap.add_argument("--rates", action="store_true", help="also run the physics-rate study on the first scenario")
    args = ap.parse_args()
    runs, alphas = [], []
    for name in args.scenarios:
        r, a = report(name, list(range(args.seeds)))
        runs += r
        alphas += a
    record(
        "record",
        "Recording the PyBullet world: time, dead-reckoning drift, motion noise",
        "| scenario | seed | recording [s] | robot time [s] | distance [m] | steps | obs/step | final drift [m] "
        "| drift RMSE [m] | motion NEES 1 / 10 / 50 steps |\n|---|---|---|---|---|---|---|---|---|---|\n"
        + "\n".join(runs)
        + "\n\nPer-step odometry increment errors (true - odometry) against the scenario's alpha model, all seeds "
        "(normalised RMS < 1: the alphas are not overconfident; NEES 3 = consistent, < 3 conservative):\n\n"
        "| scenario | increment | error RMS | alpha-model sd RMS | normalised RMS | share within 3 sd |\n"
        "|---|---|---|---|---|---|\n" + "\n".join(alphas),
        argv=sys.argv,
    )
    if args.rates:
        rows = rate_study(args.scenarios[0])
        record(
            "record.rates",
            "Effective track width of the simulated Husky by physics rate",
            "Odometry noise off, odometry track 1 m: effective track = odometry turn / true turn "
            "(the geometric track is 0.571 m).\n\n"
            "| scenario | physics rate [Hz] | recording [s] | effective track [m] |\n|---|---|---|---|\n" + "\n".join(rows),
            argv=sys.argv,
        )


if __name__ == "__main__":
    main()
