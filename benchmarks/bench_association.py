"""Benchmark of unknown data association (lesson 3's reference) on the ambiguous world.

Usage::

    python benchmarks/bench_association.py                # 10 seeds, M=100 (a few minutes)
    python benchmarks/bench_association.py --seeds 3 -M 50
    python benchmarks/bench_association.py --variant 2.0   # FastSLAM 2.0, both with known and unknown association
    python benchmarks/bench_association.py --first-seed 10     # seeds 10-19
    python benchmarks/bench_association.py --confirmed-margin none   # one round over all landmarks
    python benchmarks/bench_association.py --sample   # associations drawn in proportion to the likelihoods
    python benchmarks/bench_association.py --confirm 3 6   # landmarks confirmed at 3 log-odds, capped at 6
    python benchmarks/bench_association.py --seeds 20 --filter-seeds 3   # 60 runs: 3 filter seeds per world
    python benchmarks/bench_association.py --no-clutter   # the same runs without their false detections
    python benchmarks/bench_association.py --seeds 20 --filter-seeds 2 --oracle   # what clutter-begun landmarks cost
    python benchmarks/bench_association.py --part victoria   # Victoria Park, whole run, M=100
    python benchmarks/bench_association.py --part victoria --filter-seeds 3 --confirmed-margin 2
    python benchmarks/bench_association.py --part all

For each seed the ambiguous scenario is recorded (recording seed = filter
seed, unless ``--filter-seeds`` asks for more) and FastSLAM 1.0 (2.0 with
``--variant 2.0``) runs twice on it: with the known ids and with
maximum-likelihood association. Reported, as mean +- std over the runs:

- the share of real observations that the final best particle's lineage
  associated correctly / wrongly / to a duplicate ("false new") landmark
  (:func:`sim.metrics.association_metrics`);
- the final landmark count of the reported map against the true count of
  landmarks seen (spurious landmarks removed by the existence estimate);
- trajectory RMSE with unknown association against known association (both
  the final best particle's path), per run and as the ratio of the means;
- "drift": the error of each filter's mean pose in the 10 s before the robot
  first returns to its start, where the loop must close. Unknown association
  closes it only when that drift is well below the 0.6-1.5 m spacing of the
  post pairs; the known-association filter needs no such luck;
- "nearest": how far the particle nearest to the truth is at the last of
  those steps (unknown association). The cloud is much narrower than its
  error: after a long first lap every particle descends from one path
  (FastSLAM's path degeneracy), so when even the nearest particle is more
  than a few tenths of a metre off, few sightings of the old landmarks fall
  within their gates, and the loop often stays open.

Whether a loop closes is chaotic in the filter's random draws: the same world
with another filter seed often flips it. ``--filter-seeds K`` runs each world
with K filter seeds (seed, seed + 1000, ...) so that a comparison of settings
rests on enough runs; ``--no-clutter`` removes the false detections from each
recorded log (:meth:`sim.log.Log.select_observations`), keeping everything
else, to measure what clutter costs. ``--oracle`` runs :class:`ClutterOracle` instead of the reference:
told the true ids, it lets no real sighting pair with a landmark that a false detection began, which
measures how much of that cost comes from such pairings (a diagnostic: no filter knows the ids).

Part ``victoria``: FastSLAM 1.0 (or 2.0) with maximum-likelihood association on the
whole Victoria Park run (``../shared/data/victoria_park``; skipped with a
message when absent), with the loader's noise model and range cut-off and
the demo's gate; prints the best particle's path RMSE against the GPS (also
after rigid alignment), dead reckoning's, the run time and the number of
landmarks in the reported map. ``--filter-seeds K`` runs it K times (filter
seeds 0, 1000, ...) and ``--confirmed-margin`` applies here too, so that a
change of the association can be weighed on both worlds.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from sim.log import UNKNOWN_ID
from sim.metrics import association_metrics, ate, format_table, map_error, summarize_runs
from sim.record import record
from sim.scenario import load_scenario
from solutions.association import AssociationConfig
from solutions.fastslam import ExistenceConfig, FastSLAM, FastSLAMConfig, run_fastslam


def victoria(particles: int = 100, seed: int = 0, confirmed_margin: float | None = AssociationConfig().confirmed_margin,
             existence: ExistenceConfig = ExistenceConfig(), variant: str = "1.0") -> None:
    """The whole Victoria Park run with unknown association: path RMSE vs GPS, time, landmarks."""
    from sim.datasets import MissingDataError, load_dataset
    from solutions.evaluate import score_run
    from solutions.fastslam import chi2_gate

    try:
        log = load_dataset("victoria_park")
    except MissingDataError as e:
        print(f"Victoria Park skipped: {e}")
        return
    print(f"Victoria Park, FastSLAM {variant} with ML association, M={particles}, seed {seed}, confirmed_margin={confirmed_margin}, "
          f"confirmed at {existence.confirm:g}: {log.n_steps} steps, "
          f"{log.n_observations} detections within {log.max_range:g} m", flush=True)
    t0 = time.perf_counter()
    da = replace(AssociationConfig(), confirmed_margin=confirmed_margin)
    res = run_fastslam(log, FastSLAMConfig(particles, variant, gate=chi2_gate(0.999), association="ml", da=da, existence=existence), rng=seed)
    secs = time.perf_counter() - t0
    s = score_run(log, res)
    print(f"path RMSE vs GPS {s.path_rmse:.2f} m (rigidly aligned {s.path_rmse_aligned:.2f} m), final {s.path_final:.2f} m; "
          f"dead reckoning {s.dr_rmse:.2f} m (aligned {s.dr_rmse_aligned:.2f} m)")
    print(f"run time {secs:.1f} s, {len(res.landmark_mu)} landmarks mapped")


def _margin(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number or 'none', got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must not be negative, got {text!r}")
    return value


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--part", choices=["ambiguous", "victoria", "all"], default="ambiguous")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("-M", "--particles", type=int, default=100)
    p.add_argument("--variant", choices=["1.0", "2.0"], default="1.0", help="FastSLAM 1.0 or 2.0, for both filters (default: 1.0)")
    p.add_argument("--scenario", default="ambiguous")
    p.add_argument("--confirmed-margin", type=_margin, default=AssociationConfig().confirmed_margin, metavar="MARGIN",
                   help="AssociationConfig.confirmed_margin, or 'none' for one round over all landmarks "
                        f"(default: the reference's, {AssociationConfig().confirmed_margin})")
    p.add_argument("--sample", action="store_true",
                   help="AssociationConfig.sample: draw the associations in proportion to the likelihoods")
    p.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    p.add_argument("--filter-seeds", type=int, default=1, help="filter seeds per world: seed, seed + 1000, ...")
    p.add_argument("--no-clutter", action="store_true", help="remove the false detections from each recorded log")
    p.add_argument("--confirm", type=float, nargs=2, metavar=("CONFIRM", "MAX"), default=None,
                   help="ExistenceConfig.confirm and .max_odds (default: the reference's, "
                        f"{ExistenceConfig().confirm:g} and {ExistenceConfig().max_odds:g})")
    p.add_argument("--oracle", action="store_true",
                   help="diagnostic: run ClutterOracle, which never lets a real sighting feed a landmark begun by clutter")
    a = p.parse_args()
    if a.seeds < 1 or a.particles < 1 or a.filter_seeds < 1:
        p.error("--seeds, --filter-seeds and --particles must be positive")
    if a.first_seed < 0:
        p.error("--first-seed must not be negative")
    existence = ExistenceConfig()
    if a.confirm is not None:
        try:
            existence = replace(existence, confirm=a.confirm[0], max_odds=a.confirm[1])
        except ValueError as e:
            p.error(f"--confirm: {e}")
    if a.part in ("ambiguous", "all"):
        ambiguous(a.scenario, range(a.first_seed, a.first_seed + a.seeds), a.particles, a.confirmed_margin, a.sample,
                  a.filter_seeds, not a.no_clutter, a.oracle, existence, a.variant)
    if a.part in ("victoria", "all"):
        for j in range(a.filter_seeds):
            victoria(a.particles, 1000 * j, a.confirmed_margin, existence, a.variant)


class ClutterOracle(FastSLAM):
    """A diagnostic, not a filter: FastSLAM told the true ids, so that no real sighting pairs with a landmark
    that a false detection began (in any particle); clutter sightings and everything else are as in the
    reference. How much better this does than the reference is what those pairings cost."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._ids = np.zeros(0, dtype=np.int64)
        self._by_clutter = np.zeros((self.n_particles, 0), dtype=bool)  # (M, slots): begun by a false detection

    def update(self, u, z, ids) -> int:
        self._ids = np.asarray(ids).reshape(-1)
        before = self.n_slots.copy()
        n = super().update(u, z, ids)
        grow = int(self.n_slots.max()) - self._by_clutter.shape[1]
        if grow > 0:
            self._by_clutter = np.pad(self._by_clutter, ((0, 0), (0, grow)))
        slots = self.last_slots
        if slots is not None and slots.size:
            m, k = np.nonzero(slots >= before[:, None])  # the landmarks this scan began
            self._by_clutter[m, slots[m, k]] = self._ids[k] == UNKNOWN_ID
        return n

    def resample(self, idx) -> None:
        super().resample(idx)
        self._by_clutter = self._by_clutter[idx]

    def _allowed_pairings(self, cand, ll, d2):
        if not cand.size or not self._by_clutter.shape[1]:
            return ll, d2
        begun = np.take_along_axis(self._by_clutter, np.maximum(cand, 0), axis=1) & (cand >= 0)  # (M, C)
        block = (self._ids != UNKNOWN_ID)[None, :, None] & begun[:, None, :]
        return np.where(block, -np.inf, ll), np.where(block, np.inf, d2)


def revisit(truth: np.ndarray, near: float = 3.0, away: float = 10.0, seconds_steps: int = 100) -> slice:
    """Steps just before the robot first comes back to where it started (the first loop closure).

    The first return within ``near`` metres of the start after having been
    ``away`` metres from it; the slice holds the ``seconds_steps`` steps
    before it (10 s at 10 Hz). Whether unknown association closes the loop
    hinges on the filter's drift there, reported as "drift".
    """
    d = np.hypot(*(truth[:, :2] - truth[0, :2]).T)
    left = np.flatnonzero(d > away)
    if not left.size:
        return slice(len(truth) - seconds_steps, len(truth))
    back = left[0] + int(np.argmax(d[left[0]:] < near))
    return slice(max(back - seconds_steps, 0), back)


def ambiguous(scenario: str, seeds: range, particles: int, confirmed_margin: float | None = AssociationConfig().confirmed_margin, sample: bool = False,
              filter_seeds: int = 1, clutter: bool = True, oracle: bool = False, existence: ExistenceConfig = ExistenceConfig(),
              variant: str = "1.0") -> None:
    """The ambiguous world over seeds: association accuracy, map count, RMSE against known association."""
    da = replace(AssociationConfig(), confirmed_margin=confirmed_margin, sample=sample)
    sc = load_scenario(scenario)
    cols: dict[str, list[float]] = {k: [] for k in ("correct", "wrong", "false new", "count / true", "RMSE ml", "RMSE known", "RMSE ratio",
                                                     "drift ml", "drift known", "nearest ml", "seconds ml")}
    print(f"{scenario} world, FastSLAM {variant} with M={particles}, seeds {seeds.start}-{seeds.stop - 1}"
          f" x {filter_seeds} filter seed(s), confirmed_margin={confirmed_margin}, sampled association={sample}"
          f", confirmed at {existence.confirm:g} (capped at {existence.max_odds:g})"
          + ("" if clutter else ", false detections removed")
          + (", ClutterOracle (told the true ids: not a filter)" if oracle else ""))
    print(f"{'seed':>6}  {'obs':>5}  {'clutter':>7}  {'correct':>7}  {'wrong':>6}  {'dup':>6}  {'mapped':>6}  {'true':>4}  {'RMSE ml':>7}  {'known':>6}"
          f"  {'drift ml':>8}  {'known':>6}  {'nearest':>7}  {'time':>5}")
    for seed in seeds:
        log = record(sc, seed=seed)
        if not clutter:
            log = log.select_observations(log.obs_id != UNKNOWN_ID)
        back = revisit(log.truth)
        seen = np.unique(log.obs_id[log.obs_id >= 0])
        truth_xy = log.landmark_xy[np.isin(log.landmark_id, seen)]
        for j in range(filter_seeds):
            rng = seed + 1000 * j
            known = run_fastslam(log, FastSLAMConfig(particles, variant, keep_history=True), rng=rng)
            t0 = time.perf_counter()
            ml = run_fastslam(log, FastSLAMConfig(particles, variant, association="ml", keep_history=True, da=da, existence=existence), rng=rng,
                              filter_class=ClutterOracle if oracle else None)
            secs = time.perf_counter() - t0
            am = association_metrics(log.obs_id, ml.obs_slot)
            me = map_error(ml.landmark_mu, truth_xy, max_distance=1.0)
            e_ml, e_known = ate(ml.path, log.truth).rmse_xy, ate(known.path, log.truth).rmse_xy
            n_est = len(ml.landmark_mu)
            d_ml, d_known = (float(np.mean(np.hypot(*(r.mean[back] - log.truth[back])[:, :2].T))) for r in (ml, known))
            k_back = back.stop - 1  # the last step before the return
            nearest = float(np.hypot(*(ml.particles[k_back, :, :2] - log.truth[k_back, :2]).T).min())
            for k, v in zip(cols, (am.correct, am.wrong, am.false_new, n_est / len(seen), e_ml, e_known, e_ml / e_known, d_ml, d_known, nearest, secs)):
                cols[k].append(v)
            run = f"{seed}" if filter_seeds == 1 else f"{seed}/{j}"
            print(f"{run:>6}  {am.n_observations:>5}  {am.n_clutter:>7}  {am.correct:>7.3f}  {am.wrong:>6.3f}  {am.false_new:>6.3f}  {n_est:>6}  {len(seen):>4}"
                  f"  {e_ml:>6.3f}m  {e_known:>5.3f}m  {d_ml:>7.2f}m  {d_known:>5.2f}m  {nearest:>6.2f}m  {secs:>4.1f}s"
                  f"  (matched {me.n_matched}, spurious {me.n_spurious})", flush=True)
    lost = "the loop did not close: under 80 % correct"
    rows = {k: summarize_runs(v, failure=(lambda c: c < 0.8) if k == "correct" else None,
                              failure_description=lost if k == "correct" else None) for k, v in cols.items()}
    print(format_table(rows, title="\nsummary over runs"))
    e_ml, e_known = np.mean(cols["RMSE ml"]), np.mean(cols["RMSE known"])
    print(f"mean trajectory RMSE: {e_ml:.3f} m with unknown association, {e_known:.3f} m with known (ratio of the means"
          f" {e_ml / e_known:.2f}; the per-run ratio above is dominated by the runs whose known-association RMSE is small)")


if __name__ == "__main__":
    main()
