"""Scoring a FastSLAM run against its log: the numbers the demo and the benchmarks print."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.log import Log
from sim.metrics import ate, map_error, nees, nees_summary
from solutions.fastslam import FastSLAMResult

__all__ = ["RunScore", "score_run", "format_score"]


@dataclass(frozen=True)
class RunScore:
    """Accuracy of one run (``nan`` where the log has no truth to compare with).

    Attributes
    ----------
    path_rmse, mean_rmse, dr_rmse : float, [m]
        Position RMSE (no alignment) of the best particle's path, of the
        weighted mean and of dead reckoning.
    path_rmse_aligned, dr_rmse_aligned : float, [m]
        The same after the best rigid 2D alignment onto the truth.
    path_final, dr_final : float, [m]
        Position error at the last step with truth.
    heading_rmse : float, [rad]
        Heading RMSE of the best path.
    map_rmse : float, [m]
        Landmark position RMSE of the final best particle's map (matched by
        id; by assignment within 2 m under unknown association).
    n_mapped, n_true : int
    mean_nees : float
        Average 3-dof NEES of the weighted mean (about 3 if consistent).
    nees_inside : float
        Fraction of steps whose NEES is inside the two-sided 99 % chi-square
        interval (about 0.99 if consistent).
    seconds, us_per_update : float
        Filter wall time, and per particle-observation update.
    resample_fraction : float
        Fraction of steps that resampled.
    """

    path_rmse: float
    path_rmse_aligned: float
    mean_rmse: float
    dr_rmse: float
    dr_rmse_aligned: float
    path_final: float
    dr_final: float
    heading_rmse: float
    map_rmse: float
    n_mapped: int
    n_true: int
    mean_nees: float
    nees_inside: float
    seconds: float
    us_per_update: float
    resample_fraction: float


def score_run(log: Log, result: FastSLAMResult) -> RunScore:
    """Compare ``result`` with the truth of ``log`` (where it has any)."""
    nan = float("nan")
    dr = log.dead_reckoning()
    if log.has_truth:
        path, path_al = ate(result.path, log.truth), ate(result.path, log.truth, align="rigid")
        dr_e, dr_al = ate(dr, log.truth), ate(dr, log.truth, align="rigid")
        mean_e = ate(result.mean, log.truth)
        full = np.isfinite(log.truth).all(axis=1)
        if full.any():
            cov = result.cov[full] + 1e-12 * np.eye(3)
            v = nees(result.mean[full], cov, log.truth[full])
            mean_nees, nees_inside = float(np.mean(v)), nees_summary(v, 3, 0.99).inside
        else:
            mean_nees = nees_inside = nan
        scores = dict(
            path_rmse=path.rmse_xy, path_rmse_aligned=path_al.rmse_xy, mean_rmse=mean_e.rmse_xy,
            dr_rmse=dr_e.rmse_xy, dr_rmse_aligned=dr_al.rmse_xy, path_final=path.final_xy,
            dr_final=dr_e.final_xy, heading_rmse=path.rmse_theta, mean_nees=mean_nees,
            nees_inside=nees_inside,
        )
    else:
        scores = dict.fromkeys(
            ["path_rmse", "path_rmse_aligned", "mean_rmse", "dr_rmse", "dr_rmse_aligned", "path_final", "dr_final", "heading_rmse", "mean_nees", "nees_inside"], nan
        )
    map_rmse = nan
    if len(log.landmark_id) and len(result.landmark_id):
        if result.config.association == "ml":  # the filter's ids are its own: match by assignment
            map_rmse = map_error(result.landmark_mu, log.landmark_xy, max_distance=2.0).rmse
        else:
            known = np.isin(result.landmark_id, log.landmark_id)
            if known.any():
                map_rmse = map_error(result.landmark_mu[known], log.landmark_xy, result.landmark_id[known], log.landmark_id).rmse
    return RunScore(
        **scores,
        map_rmse=map_rmse,
        n_mapped=int(len(result.landmark_id)),
        n_true=int(len(log.landmark_id)),
        seconds=result.elapsed,
        us_per_update=1e6 * result.elapsed / max(result.n_updates, 1),
        resample_fraction=float(result.resampled.mean()),
    )


def format_score(score: RunScore, label: str = "FastSLAM") -> str:
    """A short plain-text table: the filter next to dead reckoning."""

    def f(x: float, unit: str = "m") -> str:
        return "-" if not np.isfinite(x) else f"{x:.3f} {unit}"

    rows = [
        ("", label, "dead reckoning"),
        ("trajectory RMSE", f(score.path_rmse), f(score.dr_rmse)),
        ("  after rigid alignment", f(score.path_rmse_aligned), f(score.dr_rmse_aligned)),
        ("final position error", f(score.path_final), f(score.dr_final)),
        ("heading RMSE", f(score.heading_rmse, "rad"), ""),
        ("map RMSE", f(score.map_rmse), ""),
        ("landmarks mapped / true", f"{score.n_mapped} / {score.n_true}", ""),
        ("mean pose NEES (3 = consistent)", "-" if not np.isfinite(score.mean_nees) else f"{score.mean_nees:.2f}", ""),
        ("steps in the 99 % NEES bound (99 % = consistent)",
         "-" if not np.isfinite(score.nees_inside) else f"{100 * score.nees_inside:.0f} %", ""),
        ("filter time", f"{score.seconds:.2f} s ({score.us_per_update:.2f} us/update)", ""),
    ]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"{a.ljust(w0)}  {b.ljust(w1)}  {c}".rstrip() for a, b, c in rows)
