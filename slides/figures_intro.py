"""The figures of the introduction and session 1 (the basic filter), registered in :data:`slides.figkit.FIGURES`."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Arc, FancyArrowPatch, Wedge

from sim.geometry import apply_motion, point_from_range_bearing, range_bearing
from sim.metrics import ate, distinct_ancestors, nees, nees_summary
from sim.plotting import (
    PALETTE,
    plot_errors_over_time,
    plot_estimate,
    plot_landmarks,
    plot_observations,
    plot_particles,
    plot_robot,
    plot_scan,
    plot_trajectory,
    plot_world,
)
from sim.synthetic import SyntheticWorld, simulate
from solutions.fastslam import FastSLAM, FastSLAMConfig, run_fastslam
from solutions.models import ekf_update, landmark_init, low_variance_resample, normalize_log_weights, sample_motion

from slides.figkit import FULL, HALF, FigureContext, _fig, _zoom, figure


# ======================================================== deck 00: introduction
@figure("slam_problem")
def fig_slam_problem(ctx: FigureContext) -> Figure:
    """The SLAM problem: true path and map, the drifting odometry, one step's observations."""
    log = ctx.log()
    fig, ax = _fig(*HALF)
    plot_world(ax, log)
    plot_trajectory(ax, log.truth, label="true path $x_{1:t}$", color=PALETTE.truth, lw=1.4)
    plot_trajectory(ax, log.dead_reckoning(), label="odometry only (dead reckoning)", color=PALETTE.dead_reckoning, ls="--", lw=1.6)
    k = int(np.argmax(np.diff(log.obs_index)[: log.n_steps // 2]))
    z, _ = log.observations(k)
    plot_observations(ax, log.truth[k], z, lw=1.4, label="observations $z_t$")
    extent = float(np.ptp(log.landmark_xy, axis=0).max()) if len(log.landmark_xy) else 10.0
    plot_robot(ax, log.truth[k], 0.05 * extent, facecolor="white", edgecolor=PALETTE.truth, lw=2)
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    ax.set_title("unknown: the path and the map")
    return fig


@figure("sensors")
def fig_sensors(ctx: FigureContext) -> Figure:
    """What the robot senses at one step: landmark range-bearing pairs (and the lidar scan)."""
    log = ctx.log()
    counts = np.diff(log.obs_index)
    steps = np.arange(log.n_steps)
    if log.scans is not None and len(log.scans.step):
        cand = log.scans.step
        k = int(cand[np.argmax(counts[cand])])
    else:
        k = int(steps[np.argmax(counts)])
    pose = log.truth[k] if np.isfinite(log.truth[k]).all() else log.dead_reckoning()[k]
    fig, ax = _fig(*HALF)
    plot_world(ax, log)
    rng_max = log.max_range if np.isfinite(log.max_range) else 10.0
    fov = min(log.fov, 2 * np.pi)
    wedge = Wedge(pose[:2], rng_max, np.degrees(pose[2] - fov / 2), np.degrees(pose[2] + fov / 2),
                  facecolor=PALETTE.observations, alpha=0.08, edgecolor="none", label="landmark sensor field of view")
    ax.add_patch(wedge)
    if log.scans is not None:
        i = int(np.flatnonzero(log.scans.step == k)[0]) if k in set(log.scans.step.tolist()) else 0
        plot_scan(ax, pose, log.scans.angles, log.scans.ranges[i], log.scans.hit_id[i], s=5)
    z, _ = log.observations(k)
    plot_observations(ax, pose, z, lw=1.6, label="landmark observations $(r, \\phi)$")
    plot_robot(ax, pose, 0.08 * rng_max, facecolor="white", edgecolor=PALETTE.truth, lw=2)
    _zoom(ax, np.vstack([pose[None, :2] + rng_max * np.array([[-1, -1], [1, 1]])]), margin=0.02)
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    ax.set_title(f"step {k}: {len(z)} landmarks seen")
    return fig


@figure("particle_filter")
def fig_particle_filter(ctx: FigureContext) -> Figure:
    """A particle filter in 1D: samples from the proposal, importance weights, resampling."""
    rng = ctx.rng("particle_filter")
    M = 30
    x = rng.normal(0.0, 1.5, M)
    z, sigma = 1.6, 0.45
    log_w = -0.5 * ((z - x) / sigma) ** 2
    w = np.exp(normalize_log_weights(log_w))
    idx = low_variance_resample(log_w, rng)
    grid = np.linspace(-4.5, 4.5, 400)
    fig, axes = _fig(5.8, 5.2, 3, 1, sharex=True)
    prior = np.exp(-0.5 * (grid / 1.5) ** 2)
    lik = np.exp(-0.5 * ((z - grid) / sigma) ** 2)
    post = prior * lik
    a = axes[0]
    a.plot(grid, prior / prior.max(), color=PALETTE.dead_reckoning, lw=2, label="proposal (prediction)")
    a.plot(x, np.zeros(M), "|", ms=22, mew=2, color=PALETTE.particles, label="samples $x^{[m]}$")
    a.set_title("1. sample from the proposal", loc="left")
    b = axes[1]
    b.plot(grid, lik / lik.max(), color=PALETTE.observations, lw=2, label="likelihood $p(z \\mid x)$")
    b.vlines(x, 0, w / w.max(), color=PALETTE.estimate, lw=2.5, label="weights $w^{[m]}$")
    b.set_title("2. weight by the measurement likelihood", loc="left")
    c = axes[2]
    c.plot(grid, post / post.max(), color=PALETTE.truth, lw=2, label="posterior")
    vals, counts = np.unique(x[idx], return_counts=True)
    c.vlines(vals, 0, counts / counts.max(), color=PALETTE.estimate, lw=2.5, label="copies after resampling")
    c.set_title("3. resample in proportion to the weights", loc="left")
    for ax in axes:
        ax.set_yticks([])
        ax.set_ylim(-0.1, 1.15)
        ax.legend(loc="upper left", fontsize=10, frameon=False)
        ax.grid(False)
        ax.title.set_fontsize(12)
    c.set_xlabel("state $x$")
    return fig


@figure("rao_blackwell")
def fig_rao_blackwell(ctx: FigureContext) -> Figure:
    """Three particles, each with its own path and its own small landmark EKFs."""
    log = ctx.log()
    n = min(log.n_steps, 150)
    short = log.head(n)
    grabbed: dict[str, Any] = {}

    def grab(k: int, slam: FastSLAM) -> None:
        if k == n - 1:
            grabbed["maps"] = [slam.landmarks(i) for i in range(slam.n_particles)]

    alpha = tuple(3.0 * np.asarray(log.alpha) + np.array([0.002, 0.0005, 0.002, 0.0005]))
    Q = tuple(map(tuple, 9.0 * np.asarray(log.Q)))  # exaggerated, so that the ellipses show
    cfg = FastSLAMConfig(n_particles=3, resample_threshold=0.0, alpha=alpha, Q=Q)
    res = run_fastslam(short, cfg, ctx.rng("rao_blackwell"), callback=grab)
    fig, ax = _fig(*HALF)
    plot_world(ax, short)
    plot_trajectory(ax, short.truth, label="truth", color=PALETTE.truth, lw=1.0)
    colours = [PALETTE.estimate, PALETTE.landmarks, PALETTE.observations]
    for i, col in enumerate(colours):
        path = res.particles[:, i].astype(float)
        plot_trajectory(ax, path, label=f"particle {i + 1}: path + map", color=col, lw=1.6)
        _, mu, Sigma = grabbed["maps"][i]
        plot_landmarks(ax, mu, Sigma, n_sigma=2.0, color=col, label=None)
    pts = np.vstack([short.truth[:, :2], res.particles[:, :, :2].reshape(-1, 2)] + [m[1] for m in grabbed["maps"]])
    _zoom(ax, pts, margin=0.05)
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    ax.set_title(f"$M = 3$ particles after {n} steps (no resampling)")
    return fig


@figure("world_view")
def fig_world_view(ctx: FigureContext) -> Figure:
    """The PyBullet world from above at an angle (:func:`sim.record.render_scenario`), else its top view."""
    render = None
    if ctx.world_used == "pybullet":
        render = getattr(importlib.import_module("sim.record"), "render_scenario", None)
    if render is not None:
        from sim.record import build_world
        from sim.scenario import load_scenario

        scenario = load_scenario(ctx.scenario)
        images = [np.asarray(render(scenario, width=1120, height=620))]
        # A close-up of the Husky at its start pose, from behind and above.
        x, y, th = np.asarray(scenario.start, dtype=float)[:3]
        world, _ = build_world(scenario)
        with world:
            eye = (x - 5.0 * np.cos(th), y - 5.0 * np.sin(th), 2.4)
            target = (x + 4.0 * np.cos(th), y + 4.0 * np.sin(th), 0.4)
            images.append(np.asarray(world.render(1120, 620, eye=eye, target=target, fov=55.0, far=200.0)))
        fig = Figure(figsize=HALF, layout="constrained")
        axes = fig.subplots(2, 1)
        for ax, image, title in zip(axes, images, ["the loop scenario", "the Husky at its start"]):
            ax.imshow(image)
            ax.set_axis_off()
            ax.set_title(title, fontsize=12)
        return fig
    ctx.notes.append("world_view: no 3D render (synthetic world, or sim.record has no render_scenario); drew the top view")
    log = ctx.log()
    fig, ax = _fig(*HALF)
    plot_world(ax, log)
    plot_trajectory(ax, log.truth, label="the robot's path", color=PALETTE.truth, lw=1.2)
    fig.legend(loc="outside lower center", ncols=2, fontsize=11, frameon=False)
    ax.set_title(f"top view: {ctx.source_label()}", fontsize=12)
    return fig


# ================================================= deck 01: the basic filter
@figure("motion_cloud")
def fig_motion_cloud(ctx: FigureContext) -> Figure:
    """Particles spreading under the odometry motion model, for two noise settings."""
    M = 400
    u = np.array([[0.0, 0.5, 0.0]] * 4 + [[0.25, 0.5, 0.0]] * 6)
    settings = [
        ("rotation noise dominates", (0.03, 0.02, 0.005, 0.0005)),
        ("translation noise dominates", (0.003, 0.001, 0.06, 0.0005)),
    ]
    fig, axes = _fig(*FULL, 1, 2, sharex=True, sharey=True)
    for ax, (title, alpha) in zip(axes, settings):
        rng = ctx.rng("motion_cloud" + title)
        pose = np.zeros((M, 3))
        exact = [np.zeros(3)]
        for k, uk in enumerate(u):
            pose = sample_motion(pose, uk, alpha, rng)
            exact.append(apply_motion(exact[-1], uk))
            if k in (1, 4, 7, 9):
                plot_particles(ax, pose, s=5, alpha=0.5, label="particles $x_t^{[m]}$" if k == 1 else None)
        exact = np.array(exact)
        plot_trajectory(ax, exact, label="odometry $u_t$ without noise", color=PALETTE.truth, lw=1.5, marker="o", ms=3)
        for p in exact[[0, -1]]:
            plot_robot(ax, p, 0.35, facecolor="white", edgecolor=PALETTE.truth)
        a = ", ".join(f"{v:g}" for v in alpha)
        ax.set_title(f"{title}\n$\\alpha$ = ({a})", fontsize=12)
        ax.set_aspect("equal")
        ax.legend(loc="upper left", fontsize=10, framealpha=0.9)
    return fig


@figure("measurement_model")
def fig_measurement_model(ctx: FigureContext) -> Figure:
    """The range-bearing model: range r and bearing phi of landmark mu from pose x."""
    pose = np.array([1.0, 1.0, np.radians(25.0)])
    mu = np.array([5.0, 3.6])
    r, phi = range_bearing(pose, mu)
    fig, ax = _fig(5.2, 3.6)
    ax.grid(False)
    plot_robot(ax, pose, 0.9, facecolor="white", edgecolor=PALETTE.truth, lw=2)
    head = point_from_range_bearing(pose, [2.2, 0.0])
    ax.add_patch(FancyArrowPatch(pose[:2], head, arrowstyle="-|>", mutation_scale=18, color=PALETTE.truth, lw=1.5))
    ax.plot([pose[0], mu[0]], [pose[1], mu[1]], color=PALETTE.observations, lw=2.5)
    ax.plot([pose[0], mu[0]], [pose[1], pose[1]], color=PALETTE.structure, ls=":", lw=1.5)
    ax.plot([mu[0], mu[0]], [pose[1], mu[1]], color=PALETTE.structure, ls=":", lw=1.5)
    ax.plot(*mu, "o", ms=14, color=PALETTE.true_landmarks)
    ax.plot([pose[0], pose[0] + 2.0], [pose[1], pose[1]], color=PALETTE.structure, lw=1)
    ax.add_patch(Arc(pose[:2], 2.6, 2.6, theta1=0, theta2=np.degrees(pose[2]), color=PALETTE.truth, lw=1.2))
    ax.add_patch(Arc(pose[:2], 3.6, 3.6, theta1=np.degrees(pose[2]), theta2=np.degrees(pose[2] + phi), color=PALETTE.observations, lw=2))
    mid = 0.5 * (pose[:2] + mu)
    ax.text(mid[0] - 0.3, mid[1] + 0.35, "$r$", fontsize=20, color=PALETTE.observations)
    a = pose[2] + phi / 2
    ax.text(pose[0] + 2.05 * np.cos(a), pose[1] + 2.05 * np.sin(a), "$\\phi$", fontsize=20, color=PALETTE.observations)
    ax.text(pose[0] + 1.45, pose[1] + 0.12, "$\\theta$", fontsize=17)
    ax.text(0.5 * (pose[0] + mu[0]), pose[1] - 0.45, "$\\delta_x$", fontsize=17, ha="center")
    ax.text(mu[0] + 0.15, 0.5 * (pose[1] + mu[1]), "$\\delta_y$", fontsize=17)
    ax.text(mu[0] + 0.3, mu[1] + 0.2, "landmark $\\mu = (\\mu_x, \\mu_y)$", fontsize=13)
    ax.text(pose[0] - 0.2, pose[1] - 0.75, "pose $x = (x, y, \\theta)$", fontsize=13)
    ax.set_xlim(0, 8.2)
    ax.set_ylim(-0.2, 4.6)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)
    return fig


@figure("landmark_init")
def fig_landmark_init(ctx: FigureContext) -> Figure:
    """Initialising a landmark from one measurement: the true spread of g(x, z) and the EKF's ellipse."""
    rng = ctx.rng("landmark_init")
    pose = np.array([0.0, 0.0, 0.0])
    z = np.array([4.0, 0.35])
    Q = np.diag([0.15**2, 0.25**2])
    zs = z + rng.standard_normal((3000, 2)) @ np.sqrt(Q)
    pts = point_from_range_bearing(pose, zs)
    mu, Sigma = landmark_init(pose, z, Q)
    fig, ax = _fig(5.6, 4.4)
    ax.scatter(pts[:, 0], pts[:, 1], s=3, color=PALETTE.particles, alpha=0.5, lw=0, label="$g(x, z)$ for $z \\sim \\mathcal{N}(z, Q)$")
    plot_landmarks(ax, mu[None], Sigma[None], n_sigma=2.0, label="$\\mu = g(x, z)$, $2\\sigma$ ellipse of $\\Sigma$")
    plot_robot(ax, pose, 0.5, facecolor="white", edgecolor=PALETTE.truth, lw=2)
    plot_observations(ax, pose, z[None], lw=1.5)
    ax.set_aspect("equal")
    _zoom(ax, np.vstack([pts, pose[None, :2]]), margin=0.04)
    ax.legend(loc="upper left", fontsize=10, framealpha=0.9)
    ax.set_title("$\\Sigma = H_m^{-1} Q H_m^{-T}$: the linearised spread", fontsize=13)
    return fig


@figure("ekf_updates")
def fig_ekf_updates(ctx: FigureContext) -> Figure:
    """A landmark EKF's covariance ellipse shrinking over updates from known poses."""
    rng = ctx.rng("ekf_updates")
    landmark = np.array([5.0, 2.5])
    Q = np.diag([0.35**2, 0.1**2])
    n = 30
    poses = np.stack([np.linspace(0.0, 9.0, n), np.zeros(n), np.zeros(n)], axis=-1)
    z = range_bearing(poses, landmark) + rng.standard_normal((n, 2)) @ np.sqrt(Q)
    mu, Sigma = landmark_init(poses[0], z[0], Q)
    hist = [(mu, Sigma)]
    for k in range(1, n):
        mu, Sigma, _ = ekf_update(mu, Sigma, poses[k], z[k], Q)
        hist.append((mu, Sigma))
    fig, (ax, bx) = _fig(*FULL, 1, 2, width_ratios=[1.6, 1.0])
    show = [0, 1, 3, 9, 29]
    greys = np.linspace(0.25, 1.0, len(show))
    for g, k in zip(greys, show):
        m, S = hist[k]
        col = (0.84 * g + (1 - g) * 1.0, 0.37 * g + (1 - g) * 1.0, 0.0 + (1 - g) * 1.0)
        plot_landmarks(ax, m[None], S[None], color=col, label=f"after {k + 1} measurement{'s' if k else ''}")
    ax.plot(*landmark, "o", color=PALETTE.true_landmarks, ms=9, label="true landmark", zorder=1)
    plot_trajectory(ax, poses, color=PALETTE.truth, marker=".", ms=5, lw=1, label="known poses")
    plot_observations(ax, poses[0], z[:1], lw=1)
    plot_observations(ax, poses[-1], z[-1:], lw=1)
    ax.set_aspect("equal")
    ax.set_xlim(-0.5, 9.5)
    ax.set_ylim(-0.8, 4.4)
    ax.legend(loc="upper left", fontsize=9, ncols=2, framealpha=0.9)
    ax.set_title("the landmark's $2\\sigma$ ellipse", fontsize=13)
    sd = np.array([np.sqrt(np.linalg.eigvalsh(S)) for _, S in hist])
    k = np.arange(1, n + 1)
    bx.semilogy(k, sd[:, 1], color=PALETTE.landmarks, lw=2, label="major axis $\\sigma$")
    bx.semilogy(k, sd[:, 0], color=PALETTE.landmarks, lw=2, ls="--", label="minor axis $\\sigma$")
    bx.set_xlabel("number of measurements")
    bx.set_ylabel("standard deviation [m]")
    bx.legend(fontsize=10)
    bx.set_title("uncertainty shrinks", fontsize=13)
    return fig


@figure("importance_weights")
def fig_importance_weights(ctx: FigureContext) -> Figure:
    """Weights from one observation of a mapped landmark, and the set after low-variance resampling."""
    rng = ctx.rng("importance_weights")
    M = 400
    alpha = (0.01, 0.004, 0.03, 0.0005)
    pose = np.zeros((M, 3))
    for uk in [[0.0, 0.6, 0.0]] * 4 + [[0.05, 0.6, 0.0]] * 2:
        pose = sample_motion(pose, uk, alpha, rng)
    true = np.array([3.55, 0.25, 0.08])
    landmark = np.array([5.2, 2.6])
    Sigma = np.eye(2) * 0.05**2
    Q = np.diag([0.08**2, 0.04**2])
    z = range_bearing(true, landmark)
    _, _, ll = ekf_update(np.broadcast_to(landmark, (M, 2)), np.broadcast_to(Sigma, (M, 2, 2)), pose, np.broadcast_to(z, (M, 2)), Q)
    w = np.exp(normalize_log_weights(ll))
    n_eff = 1.0 / np.sum(w**2)
    idx = low_variance_resample(ll, rng)
    fig, axes = _fig(11.5, 3.6, 1, 2, sharex=True, sharey=True)
    titles = ["weights $w^{[m]} \\propto \\mathcal{N}(z;\\, \\hat z^{[m]},\\, S)$", "after low-variance resampling"]
    for ax, title in zip(axes, titles):
        plot_observations(ax, true, z[None], lw=1.8, label=f"observation $z$ of a landmark {z[0]:.1f} m away")
        plot_robot(ax, true, 0.35, facecolor="none", edgecolor=PALETTE.truth, lw=2)
        ax.set_title(title, fontsize=13)
        ax.set_aspect("equal")
    order = np.argsort(w)
    sc = axes[0].scatter(pose[order, 0], pose[order, 1], c=w[order], cmap="viridis", s=6 + 40 * w[order] / w.max(), lw=0, zorder=3)
    fig.colorbar(sc, ax=axes[0], shrink=0.9, label="weight", pad=0.01)
    axes[0].text(0.02, 0.04, f"$N_{{eff}}$ = {n_eff:.0f} of $M$ = {M}", transform=axes[0].transAxes, fontsize=12)
    vals, counts = np.unique(idx, return_counts=True)
    axes[1].scatter(pose[vals, 0], pose[vals, 1], s=8 * counts, color=PALETTE.estimate, lw=0, alpha=0.7, zorder=3,
                    label="particles kept (area = copies)")
    axes[1].text(0.02, 0.04, f"{len(vals)} distinct particles kept", transform=axes[1].transAxes, fontsize=12)
    axes[1].legend(loc="upper left", fontsize=10, framealpha=0.9)
    _zoom(axes[0], pose[:, :2], margin=0.05)
    return fig


@figure("resampling")
def fig_resampling(ctx: FigureContext) -> Figure:
    """Resampling frequencies: both resamplers match M w on average, low variance spreads far less."""
    rng = ctx.rng("resampling")
    M = 10
    w = rng.dirichlet(np.full(M, 1.2))
    log_w = np.log(w)
    draws = 4000
    lv = np.array([np.bincount(low_variance_resample(log_w, rng), minlength=M) for _ in range(draws)])
    mn = np.array([np.bincount(rng.choice(M, M, p=w), minlength=M) for _ in range(draws)])
    fig, (ax, bx) = _fig(*FULL, 1, 2)
    i = np.arange(M)
    ax.bar(i - 0.2, lv.mean(0), 0.4, yerr=lv.std(0), color=PALETTE.estimate, capsize=3, label="low variance")
    ax.bar(i + 0.2, mn.mean(0), 0.4, yerr=mn.std(0), color=PALETTE.dead_reckoning, capsize=3, label="multinomial")
    ax.plot(i, M * w, "k_", ms=24, mew=2.5, label="$M\\,w^{[i]}$")
    ax.set_xticks(i, [str(k + 1) for k in i])
    ax.set_xlabel("particle $i$")
    ax.set_ylabel(f"copies (mean $\\pm$ std, {draws} draws)")
    ax.legend(fontsize=10)
    ax.set_title(f"$M = {M}$ particles, random weights", fontsize=13)
    ax.grid(axis="x", visible=False)
    distinct_lv = (lv > 0).sum(1)
    distinct_mn = (mn > 0).sum(1)
    n = np.arange(1, M + 1)
    bx.bar(n - 0.2, np.bincount(distinct_lv, minlength=M + 1)[1:] / draws, 0.4, color=PALETTE.estimate, label="low variance")
    bx.bar(n + 0.2, np.bincount(distinct_mn, minlength=M + 1)[1:] / draws, 0.4, color=PALETTE.dead_reckoning, label="multinomial")
    bx.set_xticks(n)
    bx.grid(axis="x", visible=False)
    bx.set_xlabel("distinct particles kept")
    bx.set_ylabel("fraction of draws")
    bx.legend(fontsize=10)
    bx.set_title("diversity kept by one resampling", fontsize=13)
    return fig


@figure("run_map")
def fig_run_map(ctx: FigureContext) -> Figure:
    """The whole run: truth, dead reckoning, the best particle's path and map with ellipses."""
    log, res = ctx.log(), ctx.run()
    fig, ax = _fig(6.2, 5.6)
    plot_estimate(ax, log, res.path, res.landmark_mu, res.landmark_Sigma, dead_reckoning=log.dead_reckoning(), legend=False)
    fig.legend(loc="outside lower center", ncols=3, fontsize=10, frameon=False)
    if len(res.landmark_mu):
        # Zoom on the landmark nearest the start, so that the ellipses show.
        j = int(np.argmin(np.hypot(*(res.landmark_mu - log.initial_pose[:2]).T)))
        c = res.landmark_mu[j]
        half = max(0.5, 4.0 * float(np.sqrt(np.linalg.eigvalsh(res.landmark_Sigma[j])[-1])))
        ins = ax.inset_axes([0.36, 0.3, 0.3, 0.4])
        plot_world(ins, log)
        plot_trajectory(ins, log.truth, color=PALETTE.truth, lw=1.0)
        plot_trajectory(ins, res.path, color=PALETTE.estimate, lw=1.2)
        plot_landmarks(ins, res.landmark_mu, res.landmark_Sigma, n_sigma=2.0, label=None)
        ins.set_xlim(c[0] - half, c[0] + half)
        ins.set_ylim(c[1] - half, c[1] + half)
        ins.set_xlabel("")
        ins.set_ylabel("")
        ins.tick_params(labelsize=8)
        ins.set_title(f"zoom: $\\pm${half:.1f} m", fontsize=9)
        ax.indicate_inset_zoom(ins, edgecolor=PALETTE.structure)
    ax.set_title(f"FastSLAM 1.0, $M$ = {res.config.n_particles}: best particle", fontsize=13)
    return fig


@figure("run_over_time")
def fig_run_over_time(ctx: FigureContext) -> Figure:
    """N_eff with the resampling threshold and steps; position errors of the estimate and dead reckoning."""
    log, res = ctx.log(), ctx.run()
    M = res.config.n_particles
    k = np.arange(log.n_steps)
    fig, (ax, bx) = _fig(*FULL, 2, 1)
    first = min(log.n_steps, 200)
    ax.plot(k[:first], res.n_eff[:first], color=PALETTE.estimate, lw=1.4, marker=".", ms=3, label="$N_{eff}$ after the weight update")
    ax.axhline(res.config.resample_threshold * M, color=PALETTE.landmarks, ls="--", lw=1.5,
               label=f"threshold {res.config.resample_threshold:g} $M$")
    r = np.flatnonzero(res.resampled[:first])
    ax.plot(r, np.full(len(r), 1.06 * M), "|", color=PALETTE.truth, ms=8,
            label=f"resampled (in {res.resampled.mean():.0%} of all steps)")
    ax.set_xlabel(f"step (the first {first})")
    ax.set_ylim(0, 1.14 * M)
    ax.set_ylabel("$N_{eff}$")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=11, frameon=False)
    e_path = ate(res.path, log.truth)
    e_mean = ate(res.mean, log.truth)
    e_dr = ate(log.dead_reckoning(), log.truth)
    plot_errors_over_time(
        bx, k, {"dead reckoning": e_dr.errors_xy, "estimate": e_path.errors_xy, "weighted mean": e_mean.errors_xy},
        ylabel="position error [m]", colors={"weighted mean": PALETTE.particles}, legend=False,
    )
    bx.legend(
        [f"dead reckoning\n(RMSE {e_dr.rmse_xy:.2f} m)", f"best particle's path\n(RMSE {e_path.rmse_xy:.2f} m)",
         f"weighted mean\n(RMSE {e_mean.rmse_xy:.2f} m)"],
        loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=11, frameon=False,
    )
    bx.set_xlabel("step (the whole run)")
    return fig


# ------------------------------------------------ deck 01: consistency (Bailey, Nieto, Nebot 2006)
#: Lags at which the consistency figure counts the particles' distinct ancestors [s]; ``inf``: the start.
ANCESTOR_LAGS = (10.0, 30.0, np.inf)
#: The M sweep of :func:`fig_nees_vs_particles`: a short synthetic run per seed, both proposals.
SWEEP_WORLD = SyntheticWorld(n_steps=100)
SWEEP_M = (10, 30, 100)
SWEEP_SEEDS = 3


def _pose_nees(log: Any, res: Any) -> np.ndarray:
    """3-dof NEES per step of the weighted particle mean with the particles' covariance.

    ``nan`` at step 0: the start pose is given, every particle sits on it and the
    covariance is zero (regularised here so that it can be inverted).
    """
    v = nees(res.mean, res.cov + 1e-12 * np.eye(3), log.truth)
    v[0] = np.nan
    return v


@figure("nees_over_time")
def fig_nees_over_time(ctx: FigureContext) -> Figure:
    """The result run's pose NEES against the per-step 99 % chi-square interval, and its distinct ancestors."""
    log, res = ctx.log(), ctx.run()
    M = res.config.n_particles
    v = _pose_nees(log, res)
    s = nees_summary(v, 3, 0.99)
    lo, hi = s.bounds
    anc = distinct_ancestors(res.parents, log.t, ANCESTOR_LAGS)
    t = log.t - log.t[0]
    fig, (ax, bx) = _fig(*FULL, 2, 1, sharex=True)
    ax.axhspan(lo, hi, color=PALETTE.true_landmarks, alpha=0.15, lw=0, label=f"99 % interval of $\\chi^2_3$ [{lo:.2g}, {hi:.3g}]")
    ax.semilogy(t, v, color=PALETTE.estimate, lw=1.0, label="pose NEES $e^T P^{-1} e$")
    ax.axhline(3.0, color=PALETTE.true_landmarks, lw=1.2, ls="--", label="3: its mean if consistent")
    ax.set_ylabel("NEES")
    ax.set_title(
        f"FastSLAM {res.config.variant}, $M$ = {M}: {s.inside:.0%} of the steps inside, "
        f"{s.above:.0%} above (median NEES {s.median:.3g})", fontsize=13,
    )
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=11, frameon=False)
    # Longest lag first and widest, so that the shorter lags stay visible where they coincide.
    colours = [PALETTE.truth, PALETTE.landmarks, PALETTE.particles]
    for row, lag, col, lw in zip(anc[::-1], ANCESTOR_LAGS[::-1], colours, [3.2, 2.2, 1.4]):
        bx.semilogy(t, row, color=col, lw=lw, label="at the start" if np.isinf(lag) else f"{lag:g} s back")
    bx.set_ylim(0.8, 1.25 * M)
    bx.set_ylabel("distinct ancestors")
    bx.set_xlabel(f"time [s]   ({ctx.source_label()}, seed {ctx.seed})")
    bx.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=11, frameon=False,
              title=f"of the $M$ = {M} particles,", title_fontsize=11)
    return fig


@figure("nees_vs_particles")
def fig_nees_vs_particles(ctx: FigureContext) -> Figure:
    """The fraction of steps inside the 99 % NEES interval against M, both proposals, both halves of a short run."""
    w = SWEEP_WORLD
    half = w.n_steps // 2
    parts = {f"steps 1-{half - 1}": slice(1, half), f"steps {half}-{w.n_steps - 1}": slice(half, None)}
    inside = {var: np.empty((len(parts), len(SWEEP_M), SWEEP_SEEDS)) for var in ("1.0", "2.0")}
    for j in range(SWEEP_SEEDS):
        log = simulate(w, ctx.rng(f"nees_vs_particles world {j}"))
        for variant, frac in inside.items():
            for i, M in enumerate(SWEEP_M):
                cfg = FastSLAMConfig(n_particles=M, variant=variant, keep_history=False)
                v = _pose_nees(log, run_fastslam(log, cfg, ctx.rng(f"nees_vs_particles filter {j}")))
                for p, steps in enumerate(parts.values()):
                    frac[p, i, j] = nees_summary(v[steps], 3, 0.99).inside
    fig, ax = _fig(*HALF)
    colours = {"1.0": PALETTE.dead_reckoning, "2.0": PALETTE.estimate}
    shift = {"1.0": 0.96, "2.0": 1.04}  # side by side, so that the error bars do not hide each other
    for variant, frac in inside.items():
        for p, (part, ls, marker) in enumerate(zip(parts, ["-", "--"], ["o", "s"])):
            se = frac[p].std(axis=1, ddof=1) / np.sqrt(SWEEP_SEEDS)
            ax.errorbar(np.multiply(SWEEP_M, shift[variant]), frac[p].mean(axis=1), yerr=se, color=colours[variant],
                        lw=2, ls=ls, marker=marker, capsize=4, label=f"FastSLAM {variant}, {part}")
    ax.axhline(0.99, color=PALETTE.true_landmarks, ls=":", lw=2)
    ax.text(SWEEP_M[0], 1.0, "0.99: a consistent filter", color=PALETTE.true_landmarks, fontsize=11, va="bottom")
    ax.set_xscale("log")
    ax.set_xticks(SWEEP_M, [str(M) for M in SWEEP_M])
    ax.minorticks_off()
    ax.set_ylim(-0.02, 1.08)
    ax.set_xlabel("particles $M$")
    ax.set_ylabel("fraction of steps inside the 99 % interval")
    fig.legend(loc="outside lower center", ncols=2, fontsize=10, frameon=False)
    ax.set_title(
        f"synthetic world: {w.n_steps} steps ({w.n_steps * w.speed:.0f} m), {w.n_landmarks} landmarks,\n"
        f"{SWEEP_SEEDS} seeds: mean $\\pm$ standard error", fontsize=12,
    )
    return fig
