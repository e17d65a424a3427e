"""The figures of session 4 (landmark detection), made by the reference code.

Registered in :data:`slides.figkit.FIGURES` on import (:mod:`slides.figures`
imports this module). The scan and result figures record the first
:data:`DURATION` seconds of the ``lidar`` scenario once per build; the
detector figures use the kit's detector (:mod:`solutions.detection`, the
functions of lesson 4), the SLAM figures also FastSLAM with unknown association. Without PyBullet there are no lidar
scans: the scan figures then show a synthetic scan from the self-checks' ray
caster, and the metrics and SLAM figures say that they need the world.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from sim.course.checks import lesson4 as scans4
from sim.log import Log
from sim.metrics import log_detection_metrics
from sim.plotting import PALETTE, plot_estimate, plot_scan, plot_world
from slides.figkit import FULL, FigureContext, _fig, figure
from solutions import detection
from solutions.evaluate import score_run
from solutions.fastslam import FastSLAMConfig, run_fastslam

__all__ = ["lidar_log"]

#: Seconds of the lidar scenario in the figures (600 scans), and the scan shown.
DURATION = 60.0
SEED = 1
SCAN = 120
N_PARTICLES = 20
CFG = detection.DetectorConfig()


def lidar_log(ctx: FigureContext) -> Log | None:
    """The lidar world's log of the figures (recorded once per build); ``None`` without PyBullet."""
    if "lidar" not in ctx._cache:
        if ctx.world_used == "pybullet":
            from sim.record import record
            from sim.scenario import load_scenario

            ctx._cache["lidar"] = record(load_scenario("lidar"), seed=SEED, duration=DURATION)
        else:
            ctx.notes.append("session 4: synthetic world (no PyBullet): no lidar scans; the scan figures show a "
                             "synthetic scan, the metrics and SLAM figures are placeholders")
            ctx._cache["lidar"] = None
    return ctx._cache["lidar"]


def _scan(ctx: FigureContext):
    """(pose, angles, ranges, hit ids, log or None) of the scan the figures show."""
    log = lidar_log(ctx)
    if log is not None:
        s = log.scans
        return log.truth[s.step[SCAN]], s.angles, s.ranges[SCAN].astype(float), s.hit_id[SCAN], log
    rng = ctx.rng("det_scan")
    posts = [(3.0, 1.0, 0.2), (-2.0, 4.0, 0.3), (2.0, -2.0, 0.1), (5.5, 3.0, 0.2), (-4.0, -1.0, 0.3)]
    walls = [scans4.wall_segment(8.0, 0.3, 20.0), scans4.wall_segment(7.0, 0.3 + np.pi, 20.0)]
    walls += scans4.box_sides(-3.0, -3.0, 1.0, 1.0, 0.4)
    r, hit = scans4.cast_scan(posts, walls)
    r = np.where(np.isfinite(r), r + scans4.SIGMA * rng.standard_normal(r.shape), np.inf)
    hit = np.where(hit >= 0, hit, np.where(hit == -2, -2, -3))
    return np.zeros(3), scans4.ANGLES, r, hit, None


def _placeholder(text: str) -> Figure:
    fig, ax = _fig(*FULL)
    ax.text(0.5, 0.5, text, ha="center", va="center", fontsize=16, transform=ax.transAxes)
    ax.set_axis_off()
    return fig


# ======================================================= deck 04: landmark detection
@figure("det_scan")
def fig_det_scan(ctx: FigureContext) -> Figure:
    """One lidar scan coloured by what each beam hit, in the world and as range against angle."""
    pose, angles, r, hit, log = _scan(ctx)
    fig, axes = _fig(*FULL, 1, 2)
    if log is not None:
        plot_world(axes[0], log)
    plot_scan(axes[0], pose, angles, r, hit, s=7)
    axes[0].plot(*pose[:2], "k^", ms=10)
    axes[0].set_aspect("equal")
    axes[0].legend(loc="upper right", fontsize=10, markerscale=2)
    axes[0].set_title("coloured by what each beam hit", fontsize=12)
    post = hit >= 0
    axes[1].plot(np.degrees(angles), r, ".", ms=3, color=PALETTE.scan_structure, label="walls, boxes")
    axes[1].plot(np.degrees(angles[post]), r[post], ".", ms=6, color=PALETTE.scan_landmark, label="posts")
    axes[1].set_xlabel("beam angle [deg]")
    axes[1].set_ylabel("range [m]")
    axes[1].legend(fontsize=11)
    axes[1].set_title("what the detector gets: 360 ranges", fontsize=12)
    return fig


@figure("det_segments")
def fig_det_segments(ctx: FigureContext) -> Figure:
    """The segments of the scan (robot frame), and the detector's verdict on each."""
    _, angles, r, _, _ = _scan(ctx)
    pts = detection.scan_points(angles, r)
    report = detection.explain_segments(angles, r, CFG, sigma=scans4.SIGMA)
    fig, axes = _fig(*FULL, 1, 2)
    colours = {"": PALETTE.scan_landmark, "too_few_points": "0.7", "too_large": PALETTE.scan_structure,
               "straight": PALETTE.estimate, "corner": PALETTE.dead_reckoning}
    for j, ((s0, s1), v, c, R) in enumerate(zip(report.segment, report.reason, report.centre, report.radius)):
        p = pts[np.arange(s0, s1) % len(pts)]
        axes[0].plot(*p.T, ".-", ms=4, lw=1, color=f"C{j % 10}")
        axes[1].plot(*p.T, ".", ms=5, color=colours.get(v, PALETTE.observations))
        if v == "":
            axes[1].add_patch(Circle(c, R, fill=False, lw=1.5, color=PALETTE.truth))
    for v, col in colours.items():
        axes[1].plot([], [], ".", ms=10, color=col, label=v or "post")
    axes[1].plot([], [], ".", ms=10, color=PALETTE.observations, label="other rules")
    for ax in axes:
        ax.plot(0, 0, "k^", ms=10)
        ax.set_aspect("equal")
        ax.set_xlim(-10, 10)
        ax.set_ylim(-9, 9)
    axes[0].set_title(f"{len(report.segment)} segments, cut at range jumps", fontsize=12)
    axes[1].set_title("the first rule that rejects each segment", fontsize=12)
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=10, frameon=False)
    return fig


@figure("det_kasa")
def fig_det_kasa(ctx: FigureContext) -> Figure:
    """Kasa's algebraic fit against the geometric fit with a radius prior, on a post at 4 m hit by 5 beams."""
    rng = ctx.rng("det_kasa")
    true_c, true_R = np.array([4.0, 0.0]), 0.2
    r_exact, _ = scans4.cast_scan([(*true_c, true_R)])
    on = np.flatnonzero(np.isfinite(r_exact))
    fits = []
    for _ in range(400):
        p = detection.scan_points(scans4.ANGLES[on], r_exact[on] + scans4.SIGMA * rng.standard_normal(on.size))
        c0, R0 = detection.fit_circle_kasa(p)
        fit = detection.fit_circle(p, sigma=scans4.SIGMA, radius_prior=CFG.radius_prior, algebraic="kasa")
        fits.append((*c0, R0, *fit.centre, fit.radius))
    fits = np.array(fits)
    fig, axes = _fig(*FULL, 1, 2)
    axes[0].plot(fits[:, 0], fits[:, 1], ".", ms=4, color=PALETTE.dead_reckoning, label="Kasa (algebraic)")
    axes[0].plot(fits[:, 3], fits[:, 4], ".", ms=4, color=PALETTE.estimate, label="geometric, radius prior")
    axes[0].plot(*true_c, "k+", ms=16, mew=2, label="true centre")
    axes[0].set_xlabel("x [m] (along the beams)")
    axes[0].set_ylabel("y [m]")
    axes[0].legend(fontsize=10)
    axes[0].set_title(f"centres, {on.size} beams, 2 cm noise", fontsize=12)
    axes[1].hist(fits[:, 2], bins=40, range=(0, 0.5), alpha=0.7, color=PALETTE.dead_reckoning, label="Kasa")
    axes[1].hist(fits[:, 5], bins=40, range=(0, 0.5), alpha=0.7, color=PALETTE.estimate, label="geometric")
    axes[1].axvline(true_R, color="k", lw=2)
    axes[1].set_xlabel("radius [m]")
    axes[1].legend(fontsize=10)
    axes[1].set_title(f"median radius: Kasa {np.median(fits[:, 2]):.2f} m, geometric {np.median(fits[:, 5]):.2f} m "
                      f"(true {true_R} m)", fontsize=12)
    return fig


@figure("det_metrics")
def fig_det_metrics(ctx: FigureContext) -> Figure:
    """Precision, recall and centre error of the kit's detector against range, on the recorded drive."""
    log = lidar_log(ctx)
    if log is None:
        return _placeholder("detection metrics need the PyBullet lidar world")
    m = log_detection_metrics(detection.detect_log(log, CFG))
    edges = m.bins.copy()
    edges[-1] = edges[-2] + 2.0
    mid = 0.5 * (edges[:-1] + edges[1:])
    fig, axes = _fig(*FULL, 1, 2)
    axes[0].plot(mid, m.bin_precision, "o-", color=PALETTE.estimate, label="precision")
    axes[0].plot(mid, m.bin_recall, "s-", color=PALETTE.dead_reckoning, label="recall")
    axes[0].set_ylim(0.8, 1.01)
    axes[0].set_xlabel("range [m]")
    axes[0].legend(fontsize=11)
    axes[0].set_title(f"all within 8 m: precision {m.precision:.3f}, recall {m.recall:.3f}", fontsize=12)
    axes[1].hist(100 * m.errors, bins=40, range=(0, 12), color=PALETTE.estimate)
    axes[1].set_xlabel("centre error [cm]")
    axes[1].set_title(f"median {100 * m.median_error:.1f} cm; NEES {m.mean_nees:.2f} (2 if honest)", fontsize=12)
    return fig


@figure("det_slam")
def fig_det_slam(ctx: FigureContext) -> Figure:
    """FastSLAM with unknown association on the idealised sensor and on the detected posts, same drive."""
    log = lidar_log(ctx)
    if log is None:
        return _placeholder("SLAM from raw data needs the PyBullet lidar world")
    cfg = FastSLAMConfig(n_particles=N_PARTICLES, association="ml")
    fig, axes = _fig(*FULL, 1, 2)
    for ax, (name, L) in zip(axes, (("idealised landmark sensor", log), ("posts detected in the lidar scans", detection.detect_log(log, CFG)))):
        res = run_fastslam(L, cfg, ctx.rng(f"det_slam {name}"))
        s = score_run(L, res)
        plot_estimate(ax, log, res.path, res.landmark_mu, res.landmark_Sigma, dead_reckoning=log.dead_reckoning(), legend=False)
        ax.set_title(f"{name}\npath RMSE {s.path_rmse:.3f} m, map RMSE {s.map_rmse:.3f} m, {s.n_mapped} landmarks", fontsize=12)
    return fig
