"""Benchmark of unknown data association (lesson 3's reference) on the ambiguous world.

Usage::

    python benchmarks/bench_association.py                # 10 seeds, M=100 (a few minutes)
    python benchmarks/bench_association.py --seeds 3 -M 50
    python benchmarks/bench_association.py --part victoria   # Victoria Park, whole run, M=100
    python benchmarks/bench_association.py --part all

For each seed the ambiguous scenario is recorded (recording seed = filter
seed) and FastSLAM 1.0 runs twice on it: with the known ids and with
maximum-likelihood association. Reported, as mean +- std over the seeds:

- the share of real observations that the final best particle's lineage
  associated correctly / wrongly / to a duplicate ("false new") landmark
  (:func:`sim.metrics.association_metrics`);
- the final landmark count of the reported map against the true count of
  landmarks seen (spurious landmarks removed by the existence estimate);
- trajectory RMSE with unknown association against known association.

Part ``victoria``: FastSLAM 1.0 with maximum-likelihood association on the
whole Victoria Park run (``../shared/data/victoria_park``; skipped with a
message when absent), with the loader's noise model and range cut-off and
the demo's gate; prints the best particle's path RMSE against the GPS (also
after rigid alignment), dead reckoning's, the run time and the number of
landmarks in the reported map.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from sim.metrics import association_metrics, ate, format_table, map_error, summarize_runs
from sim.record import record
from sim.scenario import load_scenario
from solutions.association import AssociationConfig
from solutions.fastslam import FastSLAMConfig, run_fastslam


def victoria(particles: int = 100, seed: int = 0) -> None:
    """The whole Victoria Park run with unknown association: path RMSE vs GPS, time, landmarks."""
    from sim.datasets import MissingDataError, load_dataset
    from solutions.evaluate import score_run
    from solutions.fastslam import chi2_gate

    try:
        log = load_dataset("victoria_park")
    except MissingDataError as e:
        print(f"Victoria Park skipped: {e}")
        return
    print(f"Victoria Park, FastSLAM 1.0 with ML association, M={particles}, seed {seed}: {log.n_steps} steps, "
          f"{log.n_observations} detections within {log.max_range:g} m", flush=True)
    t0 = time.perf_counter()
    res = run_fastslam(log, FastSLAMConfig(particles, gate=chi2_gate(0.999), association="ml"), rng=seed)
    secs = time.perf_counter() - t0
    s = score_run(log, res)
    print(f"path RMSE vs GPS {s.path_rmse:.2f} m (rigidly aligned {s.path_rmse_aligned:.2f} m), final {s.path_final:.2f} m; "
          f"dead reckoning {s.dr_rmse:.2f} m (aligned {s.dr_rmse_aligned:.2f} m)")
    print(f"run time {secs:.1f} s, {len(res.landmark_mu)} landmarks mapped")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--part", choices=["ambiguous", "victoria", "all"], default="ambiguous")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("-M", "--particles", type=int, default=100)
    p.add_argument("--scenario", default="ambiguous")
    p.add_argument("--confirmed-margin", type=float, default=None,
                   help="AssociationConfig.confirmed_margin (default: the reference's default, one round)")
    a = p.parse_args()
    if a.seeds < 1 or a.particles < 1:
        p.error("--seeds and --particles must be positive")
    if a.part in ("ambiguous", "all"):
        ambiguous(a.scenario, a.seeds, a.particles, a.confirmed_margin)
    if a.part in ("victoria", "all"):
        victoria(a.particles)


def ambiguous(scenario: str, seeds: int, particles: int, confirmed_margin: float | None = None) -> None:
    """The ambiguous world over seeds: association accuracy, map count, RMSE against known association."""
    a = argparse.Namespace(scenario=scenario, seeds=seeds, particles=particles)
    da = replace(AssociationConfig(), confirmed_margin=confirmed_margin)
    sc = load_scenario(a.scenario)
    cols: dict[str, list[float]] = {k: [] for k in ("correct", "wrong", "false new", "count / true", "RMSE ml", "RMSE known", "RMSE ratio", "seconds ml")}
    print(f"{a.scenario} world, FastSLAM 1.0 with M={a.particles}, {a.seeds} seeds, confirmed_margin={confirmed_margin}")
    print(f"{'seed':>4}  {'obs':>5}  {'clutter':>7}  {'correct':>7}  {'wrong':>6}  {'dup':>6}  {'mapped':>6}  {'true':>4}  {'RMSE ml':>7}  {'known':>6}  {'time':>5}")
    for seed in range(a.seeds):
        log = record(sc, seed=seed)
        known = run_fastslam(log, FastSLAMConfig(a.particles, keep_history=False), rng=seed)
        t0 = time.perf_counter()
        ml = run_fastslam(log, FastSLAMConfig(a.particles, association="ml", keep_history=True, da=da), rng=seed)
        secs = time.perf_counter() - t0
        am = association_metrics(log.obs_id, ml.obs_slot)
        seen = np.unique(log.obs_id[log.obs_id >= 0])
        truth_xy = log.landmark_xy[np.isin(log.landmark_id, seen)]
        me = map_error(ml.landmark_mu, truth_xy, max_distance=1.0)
        e_ml, e_known = ate(ml.path, log.truth).rmse_xy, ate(known.path, log.truth).rmse_xy
        n_est = len(ml.landmark_mu)
        for k, v in zip(cols, (am.correct, am.wrong, am.false_new, n_est / len(seen), e_ml, e_known, e_ml / e_known, secs)):
            cols[k].append(v)
        print(f"{seed:>4}  {am.n_observations:>5}  {am.n_clutter:>7}  {am.correct:>7.3f}  {am.wrong:>6.3f}  {am.false_new:>6.3f}  {n_est:>6}  {len(seen):>4}"
              f"  {e_ml:>6.3f}m  {e_known:>5.3f}m  {secs:>4.1f}s  (matched {me.n_matched}, spurious {me.n_spurious})", flush=True)
    lost = "the loop did not close: under 80 % correct"
    rows = {k: summarize_runs(v, failure=(lambda c: c < 0.8) if k == "correct" else None,
                              failure_description=lost if k == "correct" else None) for k, v in cols.items()}
    print(format_table(rows, title="\nsummary over seeds"))


if __name__ == "__main__":
    main()
