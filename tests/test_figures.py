"""Every lesson figure shows what it says it shows: checked on the drawn artists.

The figure functions are the ones the lesson notebooks call
(:mod:`sim.course.lesson1_plots`, :mod:`sim.plotting`, the animation), drawn
here on small synthetic data and checked with :mod:`sim.course.figure_checks`:
no legend over data or labels, every ellipse and point inside the axes,
labelled axes, distinguishable legend entries, readable text; plus the
property each figure is about (ellipses grow with range, shrink with
measurements, a banana of good particles, ...). The first tests show that
each check fails on a figure that has the fault.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure

from sim.animation import Frame, _build
from sim.course.figure_checks import (
    ellipse_sizes_px,
    empty_fraction,
    figure_problems,
    indistinguishable,
    legend_overlaps,
    outside_limits,
    small_text,
    unlabelled_axes,
)
from sim.course.lesson1_plots import plot_ekf_history, plot_initial_ellipses, plot_measurement_weights, plot_motion_cloud
from sim.geometry import range_bearing
from sim.plotting import plot_estimate, plot_landmarks, plot_n_eff
from sim.synthetic import SyntheticWorld, simulate
from solutions.models import ekf_update, landmark_init, sample_motion, update_landmarks


def figure(w: float = 6.0, h: float = 4.0, dpi: float = 80.0, n: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=(w, h), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, n, i + 1) for i in range(n)]


@pytest.fixture(scope="module")
def log():
    return simulate(SyntheticWorld(n_landmarks=12, n_steps=80), rng=1)


# ------------------------------------------------------------ the checks fail on faulty figures
def test_checks_find_a_legend_over_the_data():
    fig, (ax,) = figure()
    x = np.linspace(0, 1, 200)
    ax.plot(x, np.ones_like(x), label="flat")
    ax.plot(x, x, label="rising")
    ax.set(xlabel="x", ylabel="y")
    ax.legend(loc="upper left")
    assert legend_overlaps(fig)
    ax.get_legend().remove()
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0))
    assert legend_overlaps(fig) == []


def test_checks_find_clipped_ellipses_and_points():
    fig, (ax,) = figure()
    plot_landmarks(ax, [[0.0, 0.0], [0.9, 0.9]], np.tile(0.01 * np.eye(2), (2, 1, 1)))
    ax.set(xlim=(-1, 1), ylim=(-1, 1), xlabel="x", ylabel="y")
    assert outside_limits(fig) == ["1 of 2 ellipses in axes 1 are cut off by its limits"]
    ax.set(xlim=(-1, 0.5), ylim=(-1, 0.5))  # the second one wholly outside: not in view, not cut
    assert outside_limits(fig) == []
    assert outside_limits(fig, points=True) == ["2 of 4 plotted points of axes 1 lie outside its limits"]  # marker and centre
    ax.set(xlim=(-1, 2), ylim=(-1, 2))
    assert outside_limits(fig, points=True) == []


def test_checks_find_unlabelled_axes_and_lookalike_curves():
    fig, (ax,) = figure()
    ax.plot([0, 1], [0, 1], color="C0", label="after 1")
    ax.plot([0, 1], [1, 0], color="C0", label="after 12")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0))
    assert len(unlabelled_axes(fig)) == 2
    assert indistinguishable(fig) == ["in the legend of axes 1, 'after 1' and 'after 12' look the same"]


def test_checks_find_small_text_and_empty_axes():
    fig, (ax,) = figure(dpi=60)
    ax.plot([0, 0.1], [0, 0.1])
    ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="x", ylabel="y")
    ax.legend(["a"], fontsize="x-small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    assert small_text(fig, min_px=9)
    assert small_text(fig, min_px=4) == []
    assert empty_fraction(ax) > 0.95
    with pytest.raises(ValueError, match="unknown checks"):
        figure_problems(fig, skip=["colours"])


# ------------------------------------------------------------ lesson 1's figures
def test_motion_cloud(log):
    rng = np.random.default_rng(0)
    cloud = np.tile(log.initial_pose, (200, 1))
    clouds = []
    for k in range(1, 61):
        cloud = sample_motion(cloud, log.u[k], np.asarray(log.alpha) * 20, rng)
        if k % 20 == 0:
            clouds.append((float(log.t[k]), cloud))
    fig, (ax,) = figure(8, 4)
    plot_motion_cloud(ax, log.truth[:61], clouds)
    assert figure_problems(fig, all_points=True) == []
    spread = [np.linalg.eigvalsh(np.cov(c[:, :2].T))[-1] for _, c in clouds]
    assert spread[0] < spread[1] < spread[2]  # the clouds grow


def test_initial_ellipses_grow_with_range():
    z = np.column_stack([[2.0, 4.0, 6.0, 8.0], [0.6, 0.2, -0.2, -0.6]])
    mu, Sigma = landmark_init(np.zeros(3), z, np.diag([0.1**2, 0.05**2]))
    fig, (ax,) = figure(7, 4.5)
    plot_initial_ellipses(ax, np.zeros(3), mu, Sigma)
    assert figure_problems(fig, all_points=True) == []
    sizes = ellipse_sizes_px(ax)
    assert sizes.shape == (4,) and np.all(np.diff(sizes) > 0) and sizes[0] > 5  # growing, and the smallest visible
    assert sorted(t.get_text() for t in ax.texts) == ["2 m", "4 m", "6 m", "8 m"]


def test_ekf_history_shows_shrinking_distinct_ellipses():
    rng = np.random.default_rng(3)
    Q = np.diag([0.15**2, 0.04**2])
    m_true = np.array([4.0, 3.0])
    poses = np.column_stack([np.linspace(0, 8, 12), np.zeros(12), np.zeros(12)])
    mu, Sigma = landmark_init(poses[0], range_bearing(poses[0], m_true) + rng.normal(0, [0.15, 0.04]), Q)
    history = [(mu, Sigma)]
    for p in poses[1:]:
        mu, Sigma, _ = ekf_update(mu, Sigma, p, range_bearing(p, m_true) + rng.normal(0, [0.15, 0.04]), Q)
        history.append((mu, Sigma))
    fig, axes = figure(11, 4, n=2)
    plot_ekf_history(axes, poses, m_true, history, (0, 1, 3, 11))
    assert figure_problems(fig, all_points=True) == []
    zoom = axes[1]
    ells = [a for a in zoom.collections if isinstance(a, EllipseCollection)]
    colours = {tuple(np.round(e.get_edgecolor()[0], 3)) for e in ells}
    assert len(ells) == 4 and len(colours) == 4  # one colour per number of measurements
    sizes = ellipse_sizes_px(zoom)
    assert sizes[-1] < 0.5 * sizes[0] and sizes[-1] > 5  # shrunk, still visible in the close-up


def test_measurement_weights_show_a_banana():
    rng = np.random.default_rng(4)
    M = 1000
    P = np.column_stack([rng.normal(0, 0.5, (M, 2)), rng.normal(0, 0.1, M)])
    lm = np.array([[4.0, 1.0]])
    z = range_bearing(np.zeros(3), lm)
    _, _, ll = update_landmarks(P, np.tile(lm, (M, 1, 1)), np.tile(np.eye(2) * 0.05**2, (M, 1, 1, 1)),
                                np.ones((M, 1), bool), z, np.diag([0.05**2, 0.03**2]))
    w = np.exp(ll - ll.max())
    fig, (ax,) = figure(7, 5)
    plot_measurement_weights(ax, P, w, lm[0], np.zeros(3), float(z[0, 0]))
    assert figure_problems(fig, all_points=True) == []
    good = P[np.argsort(w)[-50:], :2] - lm[0]  # the 5 % heaviest particles
    r = np.hypot(good[:, 0], good[:, 1])
    across = np.arctan2(good[:, 1], good[:, 0]) * r.mean()  # arc length along the circle around the landmark
    assert np.std(r) < 0.1 and np.std(across) > 3 * np.std(r)  # a thin arc, not a blob


def test_n_eff_trace_is_readable():
    rng = np.random.default_rng(5)
    T, M = 600, 50
    v = M * np.exp(-rng.uniform(0, 1.2, T))
    fig, (ax,) = figure(6, 3.5)
    artists = plot_n_eff(ax, np.arange(T) * 0.1, v, M, threshold=0.5)
    assert figure_problems(fig, all_points=True) == []
    raw, smooth = artists[0].get_ydata(), artists[1].get_ydata()
    assert np.std(np.diff(smooth)) < 0.3 * np.std(np.diff(raw))  # the running mean is the readable curve
    ticks = [a for a in artists if getattr(a, "get_marker", lambda: None)() == "|"][0]
    assert len(ticks.get_xdata()) == int(np.sum(v < 0.5 * M))


def test_estimate_legend_is_beside_the_map(log):
    fig, (ax,) = figure(8, 5)
    Sigma = np.tile(0.05 * np.eye(2), (len(log.landmark_xy), 1, 1))
    plot_estimate(ax, log, log.truth, log.landmark_xy + 0.1, Sigma, dead_reckoning=log.dead_reckoning())
    assert figure_problems(fig, all_points=True) == []


# ------------------------------------------------------------ the animation
def test_animation_frame_shows_particles_and_ellipses(log):
    from dataclasses import replace

    walls = [[-30, -14, 30, -14], [30, -14, 30, 14], [30, 14, -30, 14], [-30, 14, -30, -14]]
    log = replace(log, world={**log.world, "walls": walls})  # a world wider than high
    rng = np.random.default_rng(6)
    N = len(log.landmark_xy)
    frames = [Frame(k, log.truth[k] + rng.normal(0, [0.05, 0.05, 0.01], (40, 3)), rng.uniform(0.5, 1, 40),
                    log.landmark_xy + 0.05, np.tile(np.diag([0.03, 0.01]), (N, 1, 1)), log.truth[k])
              for k in range(0, 80, 8)]
    with matplotlib.rc_context({"font.size": 9.0}):
        fig, draw, n = _build(log, frames, every=1, figsize=None, dpi=80.0, n_sigma=2.0, robot_size=None,
                              rays_from="estimate", title="run", local_radius=3.5, n_eff=None, resampled=None)
        draw(n - 1)
        fig.canvas.draw()
    main, close, cloud, neff = fig.axes
    assert legend_overlaps(fig) == [] and small_text(fig, min_px=9) == []
    renderer = fig.canvas.get_renderer()
    for t in fig.texts:  # the panel titles and the status line sit above the panels, not on them
        shown = t.get_visible()
        t.set_visible(True)  # the static ones are hidden behind their cached pixels
        extent = t.get_window_extent(renderer)
        t.set_visible(shown)
        assert not any(extent.overlaps(a.bbox) for a in fig.axes), t.get_text()
    parts = cloud.collections[0].get_offsets()
    (x0, x1), (y0, y1) = cloud.get_xlim(), cloud.get_ylim()
    inside = (parts[:, 0] > x0) & (parts[:, 0] < x1) & (parts[:, 1] > y0) & (parts[:, 1] < y1)
    assert inside.mean() > 0.9  # the particle panel holds the cloud
    cloud_px = np.ptp(cloud.transData.transform(parts), axis=0).max()
    assert cloud_px > 30  # and it is large enough to see its shape
    sizes = ellipse_sizes_px(close)
    (cx0, cx1), (cy0, cy1) = close.get_xlim(), close.get_ylim()
    near = [(cx0 < x < cx1) and (cy0 < y < cy1) for x, y in frames[-1].landmark_mu]
    assert any(near) and sizes.max() > max(10.0, 1.5 * ellipse_sizes_px(main).max())  # the close-up magnifies them


# ------------------------------------------------------------ fastslam show
def test_show_fills_the_scan_panel_and_draws_the_beam_fan(log):
    from dataclasses import replace

    from matplotlib.patches import Polygon

    from sim.cli import _draw_log
    from sim.log import LidarScans

    rng = np.random.default_rng(7)
    B, S = 180, 4
    ranges = rng.uniform(2.0, 6.0, (S, B)).astype(np.float32)
    ranges[:, ::17] = np.inf  # beams without a return
    scans = LidarScans(step=np.arange(S) * 20, angles=np.linspace(-np.pi, np.pi, B, endpoint=False), ranges=ranges,
                       hit_id=np.full((S, B), -1, np.int32), max_range=30.0, min_range=0.1, sigma=0.01)
    fig = _draw_log(replace(log, scans=scans), 40)
    assert figure_problems(fig) == []
    scan_ax = fig.axes[1]
    assert empty_fraction(scan_ax) < 0.35  # limits around the returns, not the 30 m nominal range
    fan = [p for p in scan_ax.patches if isinstance(p, Polygon) and p.get_label() == "area the beams crossed"]
    assert len(fan) == 1 and len(fan[0].get_xy()) >= B + 1


# ------------------------------------------------------------ lesson 3's association pictures
def test_association_pictures_are_labelled_and_keep_their_legends_off_the_data(log):
    from sim.course.association_plots import plot_association_history, plot_association_map, plot_confusion
    from sim.plotting import legend_outside

    rng = np.random.default_rng(8)
    slot = log.obs_id.copy()
    wrong = rng.random(slot.shape) < 0.05
    slot[wrong] = (slot[wrong] + 1) % len(log.landmark_id)  # a few wrong associations
    assoc = np.stack([slot, np.where(rng.random(slot.shape) < 0.1, -1, slot)])
    fig, (ax,) = figure(7, 5)
    plot_association_map(ax, log, slot, clutter=False)
    legend_outside(ax, markerscale=2)
    assert figure_problems(fig) == []
    assert {t.get_text().split(" (")[0] for t in ax.get_legend().get_texts()} >= {"correct", "wrong landmark"}
    fig, (top,) = figure(12, 4)
    plot_association_history(top, log, assoc, np.array([0.0, -1.0]))
    assert unlabelled_axes(fig) == []
    fig, (ax,) = figure(6, 5)
    plot_confusion(ax, log, slot)
    assert unlabelled_axes(fig) == []
