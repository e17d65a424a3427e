"""The figures of session 3 (data association), made by the reference code.

Registered in :data:`slides.figkit.FIGURES` on import (:mod:`slides.figures`
imports this module). The result figures record the first
:data:`DURATION` seconds of the ``ambiguous`` scenario (close pairs of posts,
clutter, missed detections) and run lesson 3's reference filter
(:func:`solutions.lesson3.run_filter`) on it once per build; with the
synthetic world (no PyBullet) they use a kinematic stand-in with clutter
added, so the slides still build.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from sim.course.association_plots import plot_association_history, plot_association_map
from sim.geometry import point_from_range_bearing, range_bearing
from sim.log import Log
from sim.metrics import association_metrics, ate
from sim.plotting import PALETTE, plot_estimate, plot_landmarks, plot_world
from slides.figkit import FULL, HALF, FigureContext, _fig, figure
from solutions import lesson3
from solutions.association import AssociationConfig, ExistenceConfig, associate, association_log_likelihoods, update_existence

__all__ = ["ambiguous_log", "ambiguous_run"]

#: Seconds of the ambiguous scenario shown in the result figures (one lap and its loop closure).
DURATION = 90.0
N_PARTICLES = 30
SEED = 102
Q_DEMO = np.diag([0.1**2, 0.02**2])


def ambiguous_log(ctx: FigureContext) -> Log:
    """The ambiguous world's log of the result figures (recorded once per build)."""
    if "ambiguous" not in ctx._cache:
        if ctx.world_used == "pybullet":
            from sim.record import record
            from sim.scenario import load_scenario

            ctx._cache["ambiguous"] = record(load_scenario("ambiguous"), seed=SEED, duration=DURATION)
        else:
            from sim.synthetic import simulate

            ctx.notes.append("session 3: synthetic world (no PyBullet): the ambiguous scenario's figures show the "
                             "kinematic world, without clutter")
            ctx._cache["ambiguous"] = simulate(rng=SEED)
    return ctx._cache["ambiguous"]


def ambiguous_run(ctx: FigureContext) -> tuple:
    """Lesson 3's reference filter on :func:`ambiguous_log` (run once per build)."""
    if "ambiguous_run" not in ctx._cache:
        ctx._cache["ambiguous_run"] = lesson3.run_filter(ambiguous_log(ctx), N_PARTICLES, ctx.rng("ambiguous_run"))
    return ctx._cache["ambiguous_run"]


def _grid(pose_lm: np.ndarray, Sigma: np.ndarray, xs: np.ndarray, ys: np.ndarray, log_p0: float):
    """The decision of one particle at the origin for an observation at every grid point: landmark index or -1."""
    gx, gy = np.meshgrid(xs, ys)
    z = range_bearing(np.zeros(3), np.column_stack([gx.ravel(), gy.ravel()]))
    N = len(pose_lm)
    ll, _ = association_log_likelihoods(np.zeros((1, 3)), pose_lm[None], Sigma[None], np.ones((1, N), bool), z, Q_DEMO,
                                        AssociationConfig().gate)
    pick = associate(ll.reshape(-1, 1, N), log_p0)[:, 0]
    return gx, gy, pick.reshape(gx.shape)


# ======================================================= deck 03: data association
@figure("da_scan")
def fig_da_scan(ctx: FigureContext) -> Figure:
    """One busy scan of the ambiguous world: detections of posts, clutter, and the posts in pairs."""
    log = ambiguous_log(ctx)
    counts = np.diff(log.obs_index)
    k = int(np.argmax(counts * (np.arange(log.n_steps) > 50)))
    z, ids = log.observations(k)
    pose = log.truth[k]
    fig, ax = _fig(*HALF)
    plot_world(ax, log)
    for zz, i in zip(z, ids):
        q = point_from_range_bearing(pose, zz)
        ax.plot([pose[0], q[0]], [pose[1], q[1]], color=PALETTE.dead_reckoning if i < 0 else PALETTE.observations, lw=1.6)
    ax.plot([], [], color=PALETTE.observations, lw=1.6, label="detection of a post")
    ax.plot([], [], color=PALETTE.dead_reckoning, lw=1.6, label="clutter (no post)")
    ax.plot(*pose[:2], "k^", ms=10)
    r = log.max_range if np.isfinite(log.max_range) else 10.0
    ax.set_xlim(pose[0] - 1.05 * r, pose[0] + 1.05 * r)
    ax.set_ylim(pose[1] - 1.05 * r, pose[1] + 1.05 * r)
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    ax.set_title(f"one scan: {len(z)} detections, no ids", fontsize=12)
    return fig


@figure("da_mahalanobis")
def fig_da_mahalanobis(ctx: FigureContext) -> Figure:
    """Where a well-known and an uncertain landmark claim an observation, by likelihood."""
    lm = np.array([[5.0, -0.6], [5.0, 0.6]])
    Sigma = np.array([np.eye(2) * 0.02**2, np.diag([0.3**2, 0.5**2])])
    gx, gy, pick = _grid(lm, Sigma, np.linspace(3.5, 6.5, 151), np.linspace(-1.8, 2.2, 201), log_p0=-1e9)
    fig, ax = _fig(*HALF)
    ax.contourf(gx, gy, pick, levels=[-1.5, -0.5, 0.5, 1.5], colors=["white", PALETTE.particles, PALETTE.dead_reckoning],
                alpha=0.55)
    plot_landmarks(ax, lm, Sigma, n_sigma=2.0, color=PALETTE.truth, label="landmarks, 2 sigma")
    ax.plot([3.5, 6.5], [0, 0], "k:", lw=1.2, label="Euclidean boundary")
    ax.set_aspect("equal")
    ax.grid(False)
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    ax.set_title("blue: the well-known landmark; orange: the uncertain one\n(white: outside both gates)", fontsize=12)
    return fig


@figure("da_threshold")
def fig_da_threshold(ctx: FigureContext) -> Figure:
    """Decisions around a pair of posts 1 m apart for three new-landmark thresholds."""
    lm = np.array([[6.0, -0.5], [6.0, 0.5]])
    Sigma = np.tile(np.eye(2) * 0.1**2, (2, 1, 1))
    fig, axes = _fig(FULL[0], 4.2, 1, 3)
    for ax, lp0 in zip(axes, (-12.0, -4.0, 0.0)):
        gx, gy, pick = _grid(lm, Sigma, np.linspace(4.5, 7.5, 151), np.linspace(-1.6, 1.6, 161), lp0)
        ax.contourf(gx, gy, pick, levels=[-1.5, -0.5, 0.5, 1.5], colors=["0.88", PALETTE.particles, PALETTE.dead_reckoning])
        ax.plot(*lm.T, "k+", ms=14, mew=2)
        ax.set_aspect("equal")
        ax.grid(False)
        ax.set_title(f"$\\log p_0 = {lp0:g}$", fontsize=13)
    axes[0].set_ylabel("grey: a new landmark", fontsize=12)
    return fig


@figure("da_existence")
def fig_da_existence(ctx: FigureContext) -> Figure:
    """Existence log-odds of a real post (detected 85 % of the time) and of a phantom seen once."""
    rng = ctx.rng("da_existence")
    ex = ExistenceConfig()
    mu = np.array([[[5.0, 1.0], [4.0, -1.5]]])
    exists, odds = np.array([[True, True]]), np.zeros((1, 2))
    hist, seen_real = [], []
    for k in range(40):
        seen = np.array([[rng.random() < 0.85, k == 0]])
        seen_real.append(bool(seen[0, 0]))
        odds, exists = update_existence(np.zeros((1, 3)), mu, exists, odds, seen & exists, 9.0, np.pi, ex.hit, ex.miss,
                                        ex.remove_below, ex.max_odds)
        hist.append(np.where(exists[0], odds[0], np.nan))
    hist = np.array(hist)
    fig, ax = _fig(*HALF)
    ax.plot(hist[:, 0], "o-", ms=4, color=PALETTE.estimate, label="real post ($p_D = 0.85$)")
    ax.plot(hist[:, 1], "s-", ms=5, color=PALETTE.dead_reckoning, label="phantom, seen once")
    missed = np.flatnonzero(~np.array(seen_real))
    ax.plot(missed, hist[missed, 0], "x", ms=9, mew=2, color=PALETTE.truth, label="post missed")
    ax.axhline(ex.remove_below, color="k", lw=1, ls="--", label=f"removed below {ex.remove_below:g}")
    ax.set_xlabel("scan")
    ax.set_ylabel("existence log-odds $\\ell$")
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    return fig


@figure("da_run")
def fig_da_run(ctx: FigureContext) -> Figure:
    """The reference filter with unknown association: map and path, and every decision of the best particle."""
    log = ambiguous_log(ctx)
    est, _, final, assoc = ambiguous_run(ctx)
    pose, log_w, mu, Sigma, exists, odds = final
    best = int(np.argmax(log_w))
    conf = exists[best] & (odds[best] >= ExistenceConfig().confirm)
    am = association_metrics(log.obs_id, assoc[best])
    fig, axes = _fig(*FULL, 1, 2)
    plot_estimate(axes[0], log, est, mu[best][conf], Sigma[best][conf], dead_reckoning=log.dead_reckoning(), legend=False)
    axes[0].set_title(f"path RMSE {ate(est, log.truth).rmse_xy:.2f} m (dead reckoning "
                      f"{ate(log.dead_reckoning(), log.truth).rmse_xy:.2f} m)", fontsize=12)
    plot_association_map(axes[1], log, assoc[best], clutter=False, s=10)
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=10, frameon=False, markerscale=2)
    axes[1].set_title(f"best particle: {am.correct:.0%} correct, {am.wrong:.1%} wrong, {am.false_new:.1%} duplicates",
                      fontsize=12)
    return fig


@figure("da_history")
def fig_da_history(ctx: FigureContext) -> Figure:
    """Which particle believed what: every particle's association history after the run."""
    log = ambiguous_log(ctx)
    _, _, final, assoc = ambiguous_run(ctx)
    fig, axes = _fig(FULL[0], 5.2, 2, 1)
    arts = plot_association_history(axes[0], log, assoc, final[1])
    axes[0].set_xlabel("")
    axes[0].set_title("the whole run: the survivors share one history", fontsize=12, loc="left")
    plot_association_history(axes[1], log, assoc, final[1], t_min=log.t[-1] - 5.0)
    axes[1].set_title("the last 5 s: the hypotheses still alive", fontsize=12, loc="left")
    fig.legend(handles=arts[1:], loc="outside lower center", ncols=3, fontsize=11, frameon=False)
    return fig
