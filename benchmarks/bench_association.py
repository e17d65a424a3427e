"""Benchmark of unknown data association (lesson 3) on the ambiguous world.

Usage::

    python benchmarks/bench_association.py                # 10 seeds, M=100 (a few minutes)
    python benchmarks/bench_association.py --seeds 3 -M 50
    python benchmarks/bench_association.py --variant 2.0   # FastSLAM 2.0, both with known and unknown association
    python benchmarks/bench_association.py --first-seed 10     # seeds 10-19
    python benchmarks/bench_association.py --confirmed-margin none   # one round over all landmarks
    python benchmarks/bench_association.py --sample   # associations drawn in proportion to the likelihoods
    python benchmarks/bench_association.py --confirm 3 6   # landmarks confirmed at 3 log-odds, capped at 6
    python benchmarks/bench_association.py --weigh-tentative   # tentative landmarks weigh by their likelihood
    python benchmarks/bench_association.py --seeds 20 --filter-seeds 3   # 60 runs: 3 filter seeds per world
    python benchmarks/bench_association.py --no-clutter   # the same runs without their false detections
    python benchmarks/bench_association.py --part lesson3 --seeds 6   # lesson 3's filter, as the notebook runs it
    python benchmarks/bench_association.py --part all

Each part writes its section of ``benchmarks/RESULTS.md`` (``association.ambiguous``,
``association.lesson3``), stamped with the command. Victoria Park has a benchmark of
its own (``benchmarks/bench_victoria.py``).

Part ``ambiguous`` (the default): for each seed the ambiguous scenario is
recorded (recording seed = filter seed, unless ``--filter-seeds`` asks for
more) and the kit's FastSLAM 1.0 (2.0 with ``--variant 2.0``) runs twice on
it: with the known ids and with maximum-likelihood association. Reported, per
run and as mean +- std over the runs:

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
else, to measure what clutter costs.

Part ``lesson3``: lesson 3's own filter (:func:`solutions.lesson3.run_filter`:
one round over each particle's whole map, every pairing weighed by its
likelihood) on the ambiguous world as the lesson uses it: the first 70 s with
M=20 (what the hidden checks grade, on other seeds) and the whole log with
M=30 (the notebook's run). The reported map is the landmarks at
``ExistenceConfig.confirm`` or above. ``--confirm`` applies here too.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from results import record
from sim.log import UNKNOWN_ID
from sim.metrics import association_metrics, ate, format_table, map_error, summarize_runs
from sim.record import record as record_log
from sim.scenario import load_scenario
from solutions.association import AssociationConfig, ExistenceConfig
from solutions.fastslam import FastSLAMConfig, run_fastslam
from solutions.lesson3 import run_filter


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
    p.add_argument("--part", choices=["ambiguous", "lesson3", "all"], default="ambiguous")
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
    p.add_argument("--weigh-tentative", action="store_true", help="ExistenceConfig.weigh_tentative")
    a = p.parse_args()
    if a.seeds < 1 or a.particles < 1 or a.filter_seeds < 1:
        p.error("--seeds, --filter-seeds and --particles must be positive")
    if a.first_seed < 0:
        p.error("--first-seed must not be negative")
    try:
        existence = ExistenceConfig(weigh_tentative=a.weigh_tentative)
        if a.confirm is not None:
            existence = replace(existence, confirm=a.confirm[0], max_odds=a.confirm[1])
    except ValueError as e:
        p.error(f"--confirm: {e}")
    da = AssociationConfig(confirmed_margin=a.confirmed_margin, sample=a.sample)
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    # Runs with other settings than the reference's get sections of their own.
    changed = [f.replace("_", "-") for f in ("variant", "scenario", "confirmed_margin", "sample", "no_clutter", "confirm",
                                             "weigh_tentative") if getattr(a, f) != p.get_default(f)]
    suffix = "".join(f".{c}" for c in changed)
    if a.part in ("ambiguous", "all"):
        body = ambiguous(a.scenario, seeds, a.particles, da, a.filter_seeds, not a.no_clutter, existence, a.variant)
        record(f"association.ambiguous{suffix}", "Unknown data association on the ambiguous world (the kit's filter)"
               + (f", {', '.join(changed)} changed" if changed else ""), body)
    if a.part in ("lesson3", "all"):
        body = lesson3(a.scenario, seeds, existence)
        record(f"association.lesson3{suffix}", "Lesson 3's filter on the ambiguous world"
               + (f", {', '.join(changed)} changed" if changed else ""), body)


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


_COLUMNS = ("correct", "wrong", "false new", "count / true", "RMSE ml", "RMSE known", "RMSE ratio", "drift ml", "drift known",
            "nearest ml", "seconds ml")


def ambiguous(scenario: str, seeds: range, particles: int, da: AssociationConfig, filter_seeds: int = 1, clutter: bool = True,
              existence: ExistenceConfig = ExistenceConfig(), variant: str = "1.0") -> str:
    """The ambiguous world over seeds: association accuracy, map count, RMSE against known association (Markdown)."""
    sc = load_scenario(scenario)
    cols: dict[str, list[float]] = {k: [] for k in _COLUMNS}
    head = (f"{scenario} world, FastSLAM {variant} with M={particles}, seeds {seeds.start}-{seeds.stop - 1}"
            f" x {filter_seeds} filter seed(s), confirmed_margin={da.confirmed_margin}, sampled association={da.sample}"
            f", confirmed at {existence.confirm:g} (capped at {existence.max_odds:g}), weigh_tentative={existence.weigh_tentative}"
            + ("" if clutter else ", false detections removed"))
    print(head)
    lines = ["| run | obs | clutter | correct | wrong | dup | mapped | true | RMSE ml [m] | known [m] | drift ml [m] "
             "| known [m] | nearest [m] | time [s] | matched within 1 m | spurious |", "|" + "---|" * 16]
    print(lines[0])
    for seed in seeds:
        log = record_log(sc, seed=seed)
        if not clutter:
            log = log.select_observations(log.obs_id != UNKNOWN_ID)
        back = revisit(log.truth)
        seen = np.unique(log.obs_id[log.obs_id >= 0])
        truth_xy = log.landmark_xy[np.isin(log.landmark_id, seen)]
        for j in range(filter_seeds):
            rng = seed + 1000 * j
            known = run_fastslam(log, FastSLAMConfig(particles, variant, keep_history=True), rng=rng)
            t0 = time.perf_counter()
            ml = run_fastslam(log, FastSLAMConfig(particles, variant, association="ml", keep_history=True, da=da,
                                                  existence=existence), rng=rng)
            secs = time.perf_counter() - t0
            am = association_metrics(log.obs_id, ml.obs_slot)
            me = map_error(ml.landmark_mu, truth_xy, max_distance=1.0)
            e_ml, e_known = ate(ml.path, log.truth).rmse_xy, ate(known.path, log.truth).rmse_xy
            n_est = len(ml.landmark_mu)
            d_ml, d_known = (float(np.mean(np.hypot(*(r.mean[back] - log.truth[back])[:, :2].T))) for r in (ml, known))
            k_back = back.stop - 1  # the last step before the return
            nearest = float(np.hypot(*(ml.particles[k_back, :, :2] - log.truth[k_back, :2]).T).min())
            for k, v in zip(_COLUMNS, (am.correct, am.wrong, am.false_new, n_est / len(seen), e_ml, e_known, e_ml / e_known,
                                       d_ml, d_known, nearest, secs)):
                cols[k].append(v)
            run = f"{seed}" if filter_seeds == 1 else f"{seed}/{j}"
            lines.append(f"| {run} | {am.n_observations} | {am.n_clutter} | {am.correct:.3f} | {am.wrong:.3f} "
                         f"| {am.false_new:.3f} | {n_est} | {len(seen)} | {e_ml:.3f} | {e_known:.3f} | {d_ml:.2f} "
                         f"| {d_known:.2f} | {nearest:.2f} | {secs:.1f} | {me.n_matched} | {me.n_spurious} |")
            print(lines[-1], flush=True)
    lost = "the loop did not close: under 80 % correct"
    rows = {k: summarize_runs(v, failure=(lambda x: x < 0.8) if k == "correct" else None,
                              failure_description=lost if k == "correct" else None) for k, v in cols.items()}
    e_ml, e_known = np.mean(cols["RMSE ml"]), np.mean(cols["RMSE known"])
    summary = (format_table(rows, title="summary over runs") + f"\nmean trajectory RMSE: {e_ml:.3f} m with unknown "
               f"association, {e_known:.3f} m with known (ratio of the means {e_ml / e_known:.2f})")
    print("\n" + summary)
    return "\n".join([head, "", *lines, "", "```", summary, "```"])


def lesson3(scenario: str, seeds: range, existence: ExistenceConfig) -> str:
    """Lesson 3's filter on the ambiguous world, as the lesson grades it and as its notebook runs it (Markdown)."""
    sc = load_scenario(scenario)
    head = (f"{scenario} world, lesson 3's run_filter (default AssociationConfig), confirmed at {existence.confirm:g}, "
            f"capped at {existence.max_odds:g}; worlds {seeds.start}-{seeds.stop - 1}, filter seed = world")
    print(head)
    lines = ["| world | steps | M | correct | wrong | dup | ATE [m] | reported | true | matched within 1 m | time [s] |",
             "|" + "---|" * 11]
    print(lines[0])
    cols: dict[str, dict[str, list[float]]] = {}
    for seed in seeds:
        full = record_log(sc, seed=seed)
        for what, steps, M in (("the first 70 s", 700, 20), ("the whole log", full.n_steps, 30)):
            log = full.head(min(steps, full.n_steps))
            seen = np.unique(log.obs_id[log.obs_id >= 0])
            t0 = time.perf_counter()
            est, _, final, assoc = run_filter(log, M, np.random.default_rng(seed), existence=existence)
            secs = time.perf_counter() - t0
            best = int(np.argmax(final[1]))
            am = association_metrics(log.obs_id, assoc[best])
            reported = final[4][best] & (final[5][best] >= existence.confirm)
            me = map_error(final[2][best][reported], log.landmark_xy[np.isin(log.landmark_id, seen)], max_distance=1.0)
            err = ate(est, log.truth).rmse_xy
            c = cols.setdefault(f"{what}, M={M}", {"correct": [], "ATE": []})
            c["correct"].append(am.correct)
            c["ATE"].append(err)
            lines.append(f"| {seed} | {log.n_steps} | {M} | {am.correct:.3f} | {am.wrong:.3f} | {am.false_new:.3f} | {err:.3f} "
                         f"| {int(reported.sum())} | {len(seen)} | {me.n_matched} | {secs:.1f} |")
            print(lines[-1], flush=True)
    out = [head, "", *lines, ""]
    for what, c in cols.items():
        out.append(f"- {what}: correct {np.mean(c['correct']):.3f} +- {np.std(c['correct']):.3f}, "
                   f"ATE {np.mean(c['ATE']):.3f} +- {np.std(c['ATE']):.3f} m over {len(c['ATE'])} worlds")
    print("\n".join(out[-len(cols):]))
    return "\n".join(out)


if __name__ == "__main__":
    main()
