"""Benchmark of the reference FastSLAM: accuracy, real data and speed.

Usage::

    python benchmarks/bench_fastslam.py              # everything (a few minutes)
    python benchmarks/bench_fastslam.py accuracy     # loop world, 10 seeds
    python benchmarks/bench_fastslam.py accuracy --odometry-noise 4   # the same with 4x noisier wheels
    python benchmarks/bench_fastslam.py accuracy --many-particles 1000   # and 1.0 and 2.0 with M=1000 (slow)
    python benchmarks/bench_fastslam.py accuracy --seeds 20 --figures FOLDER   # and the consistency figures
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

from sim.metrics import distinct_ancestors, format_table, nees, nees_summary, summarize_runs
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


#: Lags at which path degeneracy is counted [s]: ``inf`` is the start of the run.
ANCESTOR_LAGS = (10.0, 60.0, np.inf)


def consistency(log, result) -> dict[str, float]:
    """NEES of the weighted mean against the per-step 99 % chi-square interval, and path degeneracy.

    Returns ``mean_nees``, ``median_nees``, ``inside`` (fraction of steps inside the 99 % interval), the
    step times ``t (T,)``, the NEES per step ``nees (T,)``, and per lag of :data:`ANCESTOR_LAGS` ``ancestors (L, T)``: the distinct
    ancestors of each step's particles that long before (needs ``keep_history``).
    """
    v = nees(result.mean, result.cov + 1e-12 * np.eye(3), log.truth)
    s = nees_summary(v, 3, 0.99)
    anc = distinct_ancestors(result.parents, log.t, ANCESTOR_LAGS)
    return dict(mean_nees=s.mean, median_nees=s.median, inside=s.inside, t=log.t, nees=v, ancestors=anc)


def nan_median(a, axis: int | None = None):
    """Median of the finite values (along ``axis``); ``nan`` where there are none, without a warning."""
    a = np.asarray(a, dtype=float)
    if axis is None:
        a = a[np.isfinite(a)]
        return float(np.median(a)) if a.size else float("nan")
    a = np.moveaxis(a, axis, -1)
    return np.array([nan_median(row) for row in a.reshape(-1, a.shape[-1])]).reshape(a.shape[:-1])


def consistency_table(runs: dict[str, list[dict]], title: str) -> str:
    """Plain-text table of :func:`consistency` over seeds, one row per filter."""
    head = f"{'':<22}  {'mean NEES':>10}  {'median NEES':>11}  {'inside 99%':>10}  {'ancestors 10 s back':>19}  {'60 s back':>9}  {'start (end of run)':>18}"
    lines = [title, head]
    for name, cs in runs.items():
        a10, a60 = (float(np.mean([nan_median(c["ancestors"][i]) for c in cs])) for i in (0, 1))
        a0 = float(np.mean([c["ancestors"][2, -1] for c in cs]))
        lines.append(f"{name:<22}  {np.mean([c['mean_nees'] for c in cs]):>10.3g}  {np.mean([c['median_nees'] for c in cs]):>11.3g}"
                     f"  {np.mean([c['inside'] for c in cs]):>10.3f}  {a10:>19.1f}  {a60:>9.1f}  {a0:>18.1f}")
    lines.append("NEES: 3-dof pose NEES of the weighted particle mean with the particles' covariance (mean over seeds of each"
                 " run's mean and median; 3 and 2.37 if consistent); inside 99%: fraction of steps inside the two-sided 99 %"
                 " chi-square interval of one NEES value (0.99 if consistent); ancestors: distinct ancestors of a step's"
                 " particles that long before (median over steps, mean over seeds; at the start: of the last step's particles)")
    return "\n".join(lines)


def consistency_figures(folder: str, runs: dict[str, list[dict]], title: str) -> list[str]:
    """Save the figures of a consistency slide (Bailey, Nieto, Nebot, ICRA 2006) under ``folder``; returns the paths.

    ``nees_over_time.png``: the NEES averaged over seeds against time, with the 95 % interval of an average of
    that many runs; ``ancestors_over_time.png``: the distinct ancestors 10 s back and at the start. Runs of
    different lengths are cut to the shortest (their steps share one clock).
    """
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sim.metrics import nees_bounds

    os.makedirs(folder, exist_ok=True)
    T = min(len(c["t"]) for cs in runs.values() for c in cs)
    t = next(iter(runs.values()))[0]["t"][:T]

    def stack(cs: list[dict], key: str, row: int | None = None) -> NDArray[np.float64]:
        """``(runs, T)``: one quantity of every run, cut to ``T`` steps."""
        return np.stack([(c[key] if row is None else c[key][row])[:T] for c in cs])

    paths = []
    fig, ax = plt.subplots(figsize=(8, 4.5))
    R = min(len(cs) for cs in runs.values())
    lo, hi = nees_bounds(3, R, 0.95)
    ax.axhspan(lo, hi, color="0.85", label=f"95 % interval of the mean of {R} runs")
    ax.axhline(3.0, color="k", lw=0.8, ls="--", label="expected (3)")
    for name, cs in runs.items():
        v = np.mean(stack(cs, "nees"), axis=0)  # nan where a run has no truth
        ax.plot(t, v, lw=1.0, label=name)
    ax.set_yscale("log")
    ax.set_ylim(bottom=0.1)  # the first steps, where the particles still sit at the known start, are far below
    ax.set_xlabel("t [s]")
    ax.set_ylabel("pose NEES (mean over runs)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    paths.append(os.path.join(folder, "nees_over_time.png"))
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, cs in runs.items():
        (line,) = ax.plot(t, nan_median(stack(cs, "ancestors", 0), axis=0), lw=1.0, label=f"{name}: 10 s back")
        ax.plot(t, np.median(stack(cs, "ancestors", 2), axis=0), lw=1.0, ls="--", color=line.get_color(), label=f"{name}: at the start")
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distinct ancestors (median over runs)")
    ax.set_title(f"path degeneracy: {title}", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(os.path.join(folder, "ancestors_over_time.png"))
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def accuracy(seeds: int = 10, scenario: str = "loop", odometry_noise: float = 1.0, many_particles: int | None = None,
             figures: str | None = None) -> None:
    """Trajectory and map RMSE of 1.0 and 2.0 (M=100 and M=10) over seeds, against dead reckoning; consistency.

    ``many_particles``: also FastSLAM 1.0 and 2.0 with that many particles, to show how far M=100 is from what
    the data allow (the error left when particles are plentiful) and what consistency would take.
    ``figures``: a folder to save the consistency figures in (:func:`consistency_figures`).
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
        runs += [(f"FastSLAM {v}, M={many_particles}", FastSLAMConfig(many_particles, v)) for v in ("1.0", "2.0")]
    rows: dict[str, list] = {"dead reckoning": [], **{name: [] for name, _ in runs}}
    maps: dict[str, list] = {k: [] for k in rows if k != "dead reckoning"}
    cons: dict[str, list] = {k: [] for k in maps}
    t_rec, narrowing = [], []
    for seed in range(seeds):
        t0 = time.perf_counter()
        log = record(sc, seed=seed)
        t_rec.append(time.perf_counter() - t0)
        narrowing.append(proposal_narrowing(log))
        for name, cfg in runs:
            res = run_fastslam(log, cfg, rng=seed)
            s = score_run(log, res)
            rows[name].append(s.path_rmse)
            maps[name].append(s.map_rmse)
            cons[name].append(consistency(log, res))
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
    out()
    out(consistency_table(cons, f"consistency ({seeds} seeds)"))
    if figures:
        for path in consistency_figures(figures, cons, f"{scenario} world{noise}, {seeds} seeds"):
            print(f"saved {path}")
    key = "fastslam.accuracy" if odometry_noise == 1.0 else f"fastslam.accuracy.wheels-x{odometry_noise:g}"
    out.record(key, f"FastSLAM accuracy: {scenario} world{noise}")


#: The filters run on MR.CLAM: (label, M, variant, Q factor); known association, outlier gate chi2(0.999), Huber tail.
REAL_RUNS = (
    ("1.0 M=100", 100, "1.0", 1.0),
    ("2.0 M=20 Qx4", 20, "2.0", 4.0),
)


def real(root: str | None = None, seeds: int = 4, robots: tuple[int, ...] = (1, 2, 3, 4, 5)) -> None:
    """MR.CLAM Dataset 6 (known association, outlier gate): raw and aligned RMSE, rotation, consistency; Freiburg.

    Three loaders per robot: the records as logged (``alpha`` and ``Q`` estimated on the robot's own truth),
    calibrated in sample (:func:`sim.datasets.mrclam.calibrate_mrclam` on the robot itself) and held apart
    (calibrated on the other robots of the data set: the honest figure).
    """
    from sim.datasets import dataset_folder, load_dataset
    from sim.datasets.mrclam import calibrate_mrclam
    from sim.metrics import ate

    out = Printed()
    folder = dataset_folder("mrclam", root, dataset=6)
    out(f"\nMR.CLAM Dataset 6, known association, outlier gate chi2(0.999), Huber tail; {seeds} filter seeds per robot")
    out("  as logged: the records unchanged, alpha and Q estimated on the robot's own Vicon truth (in sample)")
    out("  in sample: calibrate_mrclam (command delay, odometry scale, range reading, alpha, Q) on the robot itself")
    out("  held apart: calibrate_mrclam on the other robots (the robot scored is not used)")
    out("  raw: position RMSE of the final best particle's path, no alignment; aligned: after the best rigid fit;")
    out("  rotation: of that fit, per seed [deg]; NEES, inside 99%, ancestors: see the consistency table of the accuracy part")
    out(f"{'robot':>5}  {'loader':>10}  {'filter':>13}  {'DR RMSE':>8}  {'raw RMSE':>13}  {'aligned':>7}  {'rotation per seed [deg]':>28}"
        f"  {'map':>6}  {'mean NEES':>9}  {'inside 99%':>10}  {'anc. 10 s':>9}  {'60 s':>5}")
    summary: dict[tuple[str, str], dict[str, list]] = {}
    calibrations = []
    for robot in robots:
        others = [r for r in (1, 2, 3, 4, 5) if r != robot]
        loaders = (
            ("as logged", {}),
            ("in sample", calibrate_mrclam(folder, [robot])),
            ("held apart", calibrate_mrclam(folder, others)),
        )
        for name, cal in loaders:
            kw = cal if isinstance(cal, dict) else cal.loader_options()
            if not isinstance(cal, dict):
                calibrations.append(cal)
            log = load_dataset("mrclam", root, dataset=6, robot=robot, **kw)
            for label, M, variant, q in REAL_RUNS:
                agg = summary.setdefault((name, label), {"raw": [], "rot": [], "nees": [], "inside": []})
                raw, al, rot, mp, cs = [], [], [], [], []
                for seed in range(seeds):
                    cfg = FastSLAMConfig(M, variant, gate=chi2_gate(0.999), Q=tuple(map(tuple, q * log.Q)))
                    res = run_fastslam(log, cfg, rng=seed)
                    s = score_run(log, res)
                    fit = ate(res.path, log.truth, align="rigid")
                    raw.append(s.path_rmse)
                    al.append(s.path_rmse_aligned)
                    rot.append(float(np.degrees(np.arctan2(fit.R[1, 0], fit.R[0, 0]))))
                    mp.append(s.map_rmse)
                    cs.append(consistency(log, res))
                agg["raw"] += raw
                agg["rot"] += rot
                agg["nees"] += [c["mean_nees"] for c in cs]
                agg["inside"] += [c["inside"] for c in cs]
                rots = " ".join(f"{r:+.1f}" for r in rot)
                a10, a60 = (np.mean([nan_median(c["ancestors"][i]) for c in cs]) for i in (0, 1))
                out(f"{robot:>5}  {name:>10}  {label:>13}  {s.dr_rmse:>7.3f}m  {np.mean(raw):>6.3f}+-{np.std(raw):.3f}  {np.mean(al):>6.3f}m"
                    f"  {rots:>28}  {np.mean(mp):>5.3f}m  {np.mean([c['mean_nees'] for c in cs]):>9.3g}"
                    f"  {np.mean([c['inside'] for c in cs]):>10.3f}  {a10:>9.1f}  {a60:>5.1f}")
    out(f"\nover robots {', '.join(map(str, robots))} x {seeds} seeds (goal: raw RMSE <= 0.35 m on average, |rotation| <= 3 deg on every run)")
    out(f"{'loader':>10}  {'filter':>13}  {'raw RMSE':>9}  {'mean |rot|':>10}  {'max |rot|':>9}  {'runs <= 3 deg':>13}  {'mean NEES':>9}  {'inside 99%':>10}")
    for (name, label), agg in summary.items():
        r = np.abs(agg["rot"])
        out(f"{name:>10}  {label:>13}  {np.mean(agg['raw']):>8.3f}m  {np.mean(r):>9.1f}d  {np.max(r):>8.1f}d  {np.sum(r <= 3.0):>6}/{len(r):<6}"
            f"  {np.mean(agg['nees']):>9.3g}  {np.mean(agg['inside']):>10.3f}")
    out("\ncalibrations (calibrate_mrclam): delay [s], odometry scale (v, omega), range as depth, range scale, alpha, Q std (m, rad)")
    for c in calibrations:
        out(f"  {c.fitted_on:<34} {c.command_delay:.2f}  ({c.odometry_scale[0]:.3f}, {c.odometry_scale[1]:.3f})  {c.range_is_depth!s:<5}"
            f"  {c.range_scale:.4f}  ({', '.join(f'{x:.4f}' for x in c.alpha)})  ({np.sqrt(c.Q[0][0]):.4f}, {np.sqrt(c.Q[1][1]):.4f})")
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
                   help="accuracy: also FastSLAM 1.0 and 2.0 with M particles (e.g. 1000: the error left when particles are plentiful)")
    p.add_argument("--figures", default=None, metavar="FOLDER",
                   help="accuracy: save the consistency figures (NEES and path degeneracy over time) in FOLDER")
    a = p.parse_args()
    if not a.odometry_noise > 0:
        p.error(f"--odometry-noise must be positive, got {a.odometry_noise}")
    if a.many_particles is not None and a.many_particles < 1:
        p.error(f"--many-particles must be positive, got {a.many_particles}")
    parts = a.parts or ["speed", "accuracy", "real"]
    if "speed" in parts:
        speed()
    if "accuracy" in parts:
        accuracy(a.seeds or 10, odometry_noise=a.odometry_noise, many_particles=a.many_particles, figures=a.figures)
    if "real" in parts:
        real(a.data_root, a.seeds or 4, tuple(a.robots))


if __name__ == "__main__":
    main()
