"""Benchmark of the reference FastSLAM: accuracy, real data and speed.

Usage::

    python benchmarks/bench_fastslam.py              # everything (a few minutes)
    python benchmarks/bench_fastslam.py accuracy     # loop world, 10 seeds
    python benchmarks/bench_fastslam.py accuracy --odometry-noise 4   # the same with 4x noisier wheels
    python benchmarks/bench_fastslam.py accuracy --many-particles 1000   # and 1.0 with M=1000 (slow)
    python benchmarks/bench_fastslam.py real         # MR.CLAM robots 1-5 and Freiburg
    python benchmarks/bench_fastslam.py real --robots 3 --seeds 1   # one robot, one filter seed (minutes)
    python benchmarks/bench_fastslam.py speed        # time per update vs particles and observations

Prints plain-text tables and writes each part's into ``benchmarks/RESULTS.md``
(sections ``fastslam.speed``, ``fastslam.accuracy`` (``.wheels-xK`` with
``--odometry-noise K``) and ``fastslam.real``; see ``benchmarks/results.py``).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray
from results import record

from sim.metrics import format_table, summarize_runs
from sim.synthetic import SyntheticWorld, simulate
from solutions.evaluate import score_run
from solutions.association import chi2_gate
from solutions.fastslam import FastSLAM, FastSLAMConfig, run_fastslam


class Printed:
    """Print lines and keep them, to record what a part of the benchmark printed as a section of RESULTS.md."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, text: str = "") -> None:
        print(text)
        self.lines.extend(str(text).splitlines() or [""])

    def record(self, key: str, title: str) -> None:
        record(key, title, "```\n" + "\n".join(self.lines).strip("\n") + "\n```", argv=sys.argv)


def noisier_odometry(sc, factor: float):
    """``sc`` with ``factor`` times the wheel noise, and the filter's motion noise ``alpha`` scaled to match."""
    alpha = np.asarray(sc.alpha) * factor**2  # alpha multiplies variances
    alpha.setflags(write=False)
    return replace(sc, odometry=replace(sc.odometry, sigma_travel=sc.odometry.sigma_travel * factor), alpha=alpha)


def proposal_narrowing(log) -> NDArray[np.float64]:
    """How much one step's measurements narrow the motion prior: median posterior / prior standard deviation.

    FastSLAM 2.0 gains over 1.0 only where this is well below 1. Computed at the true poses with a perfectly
    known map (landmark covariance zero), so the filter's own proposal narrows the prior less than this:
    ``P_post^-1 = P^-1 + sum_j H_x,j^T Q^-1 H_x,j`` over the step's sightings. Returns ``(3,)``: x, y, heading.
    """
    from sim.linalg import inv2
    from solutions.models import measurement_jacobians, motion_covariance

    xy = dict(zip(log.landmark_id.tolist(), log.landmark_xy))
    Q_inv, _ = inv2(np.asarray(log.Q, dtype=float))
    prev = np.vstack([log.initial_pose[None], log.truth[:-1]])
    ratios = []
    for k in range(log.n_steps):
        _, ids = log.observations(k)
        ids = ids[ids >= 0]
        P = motion_covariance(prev[k], log.u[k], log.alpha)
        if not len(ids) or np.linalg.eigvalsh(P)[0] < 1e-12:  # nothing seen, or no motion (a singular prior)
            continue
        _, H_x = measurement_jacobians(np.broadcast_to(log.truth[k], (len(ids), 3)), np.array([xy[i] for i in ids.tolist()]))
        info = np.linalg.inv(P) + np.einsum("kji,jl,klm->im", H_x, Q_inv, H_x)
        ratios.append(np.sqrt(np.diag(np.linalg.inv(info)) / np.diag(P)))
    return np.median(ratios, axis=0)


def accuracy(seeds: int = 10, scenario: str = "loop", odometry_noise: float = 1.0, many_particles: int | None = None) -> None:
    """Trajectory and map RMSE of 1.0 and 2.0 (M=100 and M=10) over seeds, against dead reckoning.

    ``many_particles``: also FastSLAM 1.0 with that many particles, to show how far M=100 is from what the
    data allow (the error left when particles are plentiful).
    """
    from sim.record import record
    from sim.scenario import load_scenario

    out = Printed()
    sc = load_scenario(scenario)
    if odometry_noise != 1.0:
        sc = noisier_odometry(sc, odometry_noise)
    runs = [
        ("FastSLAM 1.0, M=100", FastSLAMConfig(100, "1.0")),
        ("FastSLAM 2.0, M=10", FastSLAMConfig(10, "2.0")),
        ("FastSLAM 1.0, M=10", FastSLAMConfig(10, "1.0")),
        ("FastSLAM 2.0, M=100", FastSLAMConfig(100, "2.0")),
    ]
    if many_particles:
        runs.append((f"FastSLAM 1.0, M={many_particles}", FastSLAMConfig(many_particles, "1.0")))
    rows: dict[str, list] = {"dead reckoning": [], **{name: [] for name, _ in runs}}
    maps: dict[str, list] = {k: [] for k in rows if k != "dead reckoning"}
    t_rec, narrowing = [], []
    for seed in range(seeds):
        t0 = time.perf_counter()
        log = record(sc, seed=seed)
        t_rec.append(time.perf_counter() - t0)
        narrowing.append(proposal_narrowing(log))
        for name, cfg in runs:
            s = score_run(log, run_fastslam(log, cfg, rng=seed))
            rows[name].append(s.path_rmse)
            maps[name].append(s.map_rmse)
        rows["dead reckoning"].append(s.dr_rmse)
    dr = np.mean(rows["dead reckoning"])
    noise = "" if odometry_noise == 1.0 else f", wheel noise x{odometry_noise:g} (alpha x{odometry_noise**2:g})"
    out(f"\n{scenario} world{noise}, {seeds} seeds (recording seed = filter seed); recording took {np.mean(t_rec):.1f} s on average")
    out(f"sensor noise: sigma_range = {np.sqrt(log.Q[0, 0]):.3f} m, sigma_bearing = {np.sqrt(log.Q[1, 1]):.3f} rad")
    x, y, th = np.mean(narrowing, axis=0)
    out(f"one step's sightings narrow the motion prior to {x:.2f} (x), {y:.2f} (y), {th:.2f} (heading) of its standard "
          "deviation (median; true poses, exact map): FastSLAM 2.0's proposal gains over 1.0's only where these are well below 1")
    fail = 0.1 * dr
    out(format_table({k: summarize_runs(v, failure=fail, failure_description=f"RMSE > a tenth of dead reckoning's mean ({fail:.2f} m)") for k, v in rows.items()}, unit="m", title="trajectory RMSE (best particle, no alignment)"))
    out(format_table({k: summarize_runs(v) for k, v in maps.items()}, unit="m", title="\nmap RMSE (best particle, by id)"))
    if seeds > 1:
        out()
        for m in (10, 100):
            diff = np.subtract(rows[f"FastSLAM 2.0, M={m}"], rows["FastSLAM 1.0, M=100"])
            out(f"2.0 (M={m}) minus 1.0 (M=100), paired by seed: trajectory RMSE {diff.mean():+.3f} +- {diff.std(ddof=1) / np.sqrt(seeds):.3f} m"
                  f" (mean +- standard error; 2.0 lower in {np.sum(diff < 0)} of {seeds} seeds)")
    key = "fastslam.accuracy" if odometry_noise == 1.0 else f"fastslam.accuracy.wheels-x{odometry_noise:g}"
    out.record(key, f"FastSLAM accuracy: {scenario} world{noise}")


#: Calibration of the MR.CLAM Dataset 6 records (see :func:`sim.datasets.load_mrclam`): the commands
#: lag the motion by 0.2 s and overstate it by about 5 %, the logged ranges are camera depths, 3.9 % long.
MRCLAM_CALIBRATION = dict(command_delay=0.2, odometry_scale=(0.95, 0.95), range_is_depth=True, range_scale=1.039)


def real(root: str | None = None, seeds: int = 4, robots: tuple[int, ...] = (1, 2, 3, 4, 5)) -> None:
    """MR.CLAM Dataset 6 (known association, outlier gate): the gate's flat and Huber tails, Q inflated, 2.0; Freiburg."""
    from sim.datasets import load_dataset

    out = Printed()
    #: (label, M, variant, Q factor, gate tail)
    runs = (
        ("1.0 M=100 flat", 100, "1.0", 1.0, "flat"),
        ("1.0 M=100", 100, "1.0", 1.0, "huber"),
        ("1.0 M=100 Qx4", 100, "1.0", 4.0, "huber"),
        ("2.0 M=20 Qx4", 20, "2.0", 4.0, "huber"),
    )
    out(f"\nMR.CLAM Dataset 6, known association, outlier gate chi2(0.999); mean +- std over {seeds} filter seeds")
    out("  as logged: the records unchanged; calibrated: MRCLAM_CALIBRATION; Qx4: the estimated Q inflated 4x")
    out("  flat: the old gate (every particle beyond the gate gets the same weight); the others: Huber tail (gate_tail='huber', the default)")
    out("  map: landmark RMSE of the last configuration")
    head = "".join(f"  {r[0]:>14}" for r in runs)
    out(f"{'robot':>5}  {'loader':>10}  {'steps':>6}  {'obs':>5}  {'DR RMSE':>8}{head}  {'map':>7}")
    for robot in robots:
        for name, kw in (("as logged", {}), ("calibrated", MRCLAM_CALIBRATION)):
            log = load_dataset("mrclam", root, dataset=6, robot=robot, **kw)
            cells, dr, maps = [], 0.0, []
            for _, M, variant, q, tail in runs:
                rmse, mp = [], []
                for seed in range(seeds):
                    cfg = FastSLAMConfig(M, variant, gate=chi2_gate(0.999), gate_tail=tail, keep_history=False, Q=tuple(map(tuple, q * log.Q)))
                    s = score_run(log, run_fastslam(log, cfg, rng=seed))
                    rmse.append(s.path_rmse)
                    mp.append(s.map_rmse)
                    dr = s.dr_rmse
                cells.append(f"{np.mean(rmse):.3f}+-{np.std(rmse):.3f}")
                maps.append(float(np.mean(mp)))
            out(f"{robot:>5}  {name:>10}  {log.n_steps:>6}  {log.n_observations:>5}  {dr:>7.3f}m" + "".join(f"  {c:>14}" for c in cells) + f"  {maps[-1]:>6.3f}m")
    log = load_dataset("freiburg", root)
    out("\nFreiburg robot-mapping course data (no robot truth): map error against world.dat")
    for variant, M in (("1.0", 100), ("2.0", 20)):
        s = score_run(log, run_fastslam(log, FastSLAMConfig(M, variant), rng=0))
        out(f"  FastSLAM {variant} M={M}: map RMSE {s.map_rmse:.3f} m over {s.n_mapped} landmarks ({s.seconds:.2f} s)")
    out.record("fastslam.real", "FastSLAM on real data: MR.CLAM Dataset 6 (known association) and Freiburg")


def speed() -> None:
    out = Printed()
    out("\nspeed: time per step and per particle-observation update (FastSLAM 1.0, dense map)")
    out(f"{'M':>6}  {'obs/step':>8}  {'ms/step':>8}  {'us/update':>9}")
    for K in (5, 10, 40):
        world = SyntheticWorld(n_landmarks=K, n_steps=200, max_range=60.0, fov=2 * np.pi)
        log = simulate(world, rng=0)
        obs = log.n_observations / log.n_steps
        for M in (10, 100, 1000):
            res = run_fastslam(log, FastSLAMConfig(M, "1.0", keep_history=False), rng=0)
            out(f"{M:>6}  {obs:>8.1f}  {1e3 * res.elapsed / log.n_steps:>8.3f}  {1e6 * res.elapsed / res.n_updates:>9.3f}")
    # The update itself, without the per-step bookkeeping of run_fastslam.
    log = simulate(SyntheticWorld(n_landmarks=40, n_steps=200, max_range=60.0, fov=2 * np.pi), rng=0)
    for variant in ("1.0", "2.0"):
        f = FastSLAM(FastSLAMConfig(1000, variant), log.initial_pose, log.alpha, log.Q, np.random.default_rng(0))
        n, t = 0, 0.0
        for k in range(log.n_steps):
            z, ids = log.observations(k)
            t0 = time.perf_counter()
            n += f.update(log.u[k], z, ids)
            t += time.perf_counter() - t0
            f.resample_if_needed()
        out(f"FastSLAM {variant} update alone, M=1000, {log.n_observations / log.n_steps:.0f} obs/step: {1e6 * t / n:.3f} us per particle-observation")
    out.record("fastslam.speed", "FastSLAM speed: time per step and per particle-observation update")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("parts", nargs="*", choices=["accuracy", "real", "speed", []], default=[])
    p.add_argument("--seeds", type=int, default=None, help="filter seeds (default: accuracy 10, real 4)")
    p.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5], choices=range(1, 6), metavar="R",
                   help="real: the MR.CLAM robots (default 1 2 3 4 5)")
    p.add_argument("--data-root", default=None)
    p.add_argument("--odometry-noise", type=float, default=1.0, metavar="K",
                   help="accuracy: K times the loop world's wheel noise (and the filter's alpha K^2 times), default 1")
    p.add_argument("--many-particles", type=int, default=None, metavar="M",
                   help="accuracy: also FastSLAM 1.0 with M particles (e.g. 1000: the error left when particles are plentiful)")
    a = p.parse_args()
    if not a.odometry_noise > 0:
        p.error(f"--odometry-noise must be positive, got {a.odometry_noise}")
    if a.many_particles is not None and a.many_particles < 1:
        p.error(f"--many-particles must be positive, got {a.many_particles}")
    parts = a.parts or ["speed", "accuracy", "real"]
    if "speed" in parts:
        speed()
    if "accuracy" in parts:
        accuracy(a.seeds or 10, odometry_noise=a.odometry_noise, many_particles=a.many_particles)
    if "real" in parts:
        real(a.data_root, a.seeds or 4, tuple(a.robots))


if __name__ == "__main__":
    main()
