"""Every lesson figure shows what it says it shows: checked on the drawn artists.

The figure functions are the ones the lesson notebooks call
(:mod:`sim.course.lesson1_plots`, :mod:`sim.course.tree_plots`,
:mod:`sim.course.association_plots`, :mod:`sim.course.detection_plots`,
:mod:`sim.plotting`, the animation), drawn
here on small synthetic data and checked with :mod:`sim.course.figure_checks`:
no legend over data or labels, every ellipse and point inside the axes,
labelled axes, distinguishable legend entries, readable text; plus the
property each figure is about (ellipses grow with range, shrink with
measurements, a banana of good particles, shared tree nodes darker, clutter
apart, detections on the posts, no landmark circle cut by a close-up's
crop, ...). The first tests show that
each check fails on a figure that has the fault.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, PathCollection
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
from sim.geometry import to_world
from sim.synthetic import SyntheticWorld, simulate
from solutions.models import ekf_update, landmark_init, sample_motion, update_landmarks


def figure(w: float = 6.0, h: float = 4.0, dpi: float = 80.0, n: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=(w, h), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, n, i + 1) for i in range(n)]


@pytest.fixture(scope="module")
def log():
    return simulate(SyntheticWorld(n_landmarks=12, n_steps=80), rng=1)


@pytest.fixture(scope="module")
def trunks(log):
    """The synthetic run in a park: trunks of radius 0.3 m on a jittered 1.5 m grid (a crop edge meets some)."""
    from dataclasses import replace

    g = np.arange(-21.0, 21.1, 1.5)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2) + np.random.default_rng(9).uniform(-0.3, 0.3, (len(g) ** 2, 2))
    return replace(log, landmark_xy=xy, landmark_id=np.arange(len(xy)), world={"landmark_radius": 0.3})


def _cut_circles(ax) -> int:
    """How many landmark circles of ``ax`` its limits cut (the count in outside_limits' sentence)."""
    found = outside_limits(ax.get_figure())
    return sum(int(p.split(" of ")[0]) for p in found if "ellipses" in p)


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


# ------------------------------------------------------------ lesson 2's trees, park and costs
def test_shared_trees_colour_nodes_by_how_many_maps_hold_them():
    from sim.course.tree_plots import plot_shared_trees, tree_layout
    from sim.treemaps import NodeStore, balanced_tree
    from solutions.tree import path_copy

    rng = np.random.default_rng(1)
    store = NodeStore()
    root, depth = balanced_tree(store, rng.normal(size=(8, 2)), np.tile(np.eye(2), (8, 1, 1)))
    leaves = store.add_leaves(rng.normal(size=(2, 2)), np.tile(np.eye(2), (2, 1, 1)))
    roots, rows = path_copy(store.child, np.full(2, root), 5, leaves, depth, store.n_nodes)
    created = set(store.add_nodes(rows).tolist())
    roots = np.array([roots[0], roots[0], roots[1], root])  # an updated map twice (resampled), another, the original
    fig, (ax,) = figure(10, 4, dpi=100)
    artists = plot_shared_trees(ax, store.child, roots, depth, highlight=created)
    assert figure_problems(fig) == []
    assert not ax.get_legend().get_window_extent().overlaps(ax.bbox)  # the tree spans the axes: its legend beside it
    nodes, _ = tree_layout(store.child, roots, depth)
    dots = [a for a in artists if isinstance(a, PathCollection)]
    shade = {}  # share count -> darkness of the nodes drawn with it
    for d in dots:
        (x, y), = d.get_offsets()
        (owners,) = [o for nx, ny, o in nodes.values() if np.isclose(nx, x) and np.isclose(ny, y)]
        shade.setdefault(len(owners), set()).add(round(1 - float(np.mean(d.get_facecolor()[0][:3])), 3))
    assert sorted(shade) == [1, 2, 4] and all(len(v) == 1 for v in shade.values())  # one colour per share count
    assert max(shade[1]) < max(shade[2]) < max(shade[4])  # the more maps share a node, the darker
    ringed = [d for d in dots if tuple(np.round(d.get_edgecolor()[0][:3], 2)) == (0.84, 0.37, 0.0)]
    assert len(ringed) == len(created) == 2 * depth  # the new path of each updated map outlined


def test_park_close_up_cuts_no_trunk(trunks):
    from sim.course.tree_plots import plot_park_run

    rng = np.random.default_rng(10)
    est = trunks.truth + rng.normal(0, 0.05, trunks.truth.shape)
    fig, (ax,) = figure(9, 5)
    plot_park_run(ax, trunks, estimate=est, dead_reckoning=trunks.dead_reckoning(),
                  mapped=trunks.landmark_xy[::7] + 0.05, margin=2.0)
    assert figure_problems(fig) == []
    assert _cut_circles(ax) == 0
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    path = trunks.truth[:, :2]
    assert (path.min(axis=0) - 2.0 >= [x0, y0]).all() and (path.max(axis=0) + 2.0 <= [x1, y1]).all()
    assert (x1 - x0) * (y1 - y0) < 0.8 * np.ptp(trunks.landmark_xy, axis=0).prod()  # a close-up, not the park
    fig, (ax,) = figure(9, 5)
    plot_park_run(ax, trunks)  # the whole park: every trunk shown
    assert figure_problems(fig, all_points=True) == []


def test_cost_figures_show_their_trends():
    from sim.course.tree_plots import plot_copy_cost, plot_node_counts, plot_scaling, plot_tree_depth

    N = np.array([100.0, 1000.0, 10000.0])
    fig, (ax,) = figure(6, 3.5)
    measured, line = plot_copy_cost(ax, N, [2e-5, 1.5e-4, 1.6e-3], 100)
    assert figure_problems(fig, all_points=True) == []
    assert np.allclose(line.get_ydata() / N, line.get_ydata()[-1] / N[-1])  # proportional to N
    assert np.isclose(line.get_ydata()[-1], measured.get_ydata()[-1])  # through the largest map
    depths = np.ceil(np.log2(np.maximum(np.arange(1, 41), 2))).astype(int)
    fig, (ax,) = figure(6, 3)
    stair, ref = plot_tree_depth(ax, depths)[:2]
    assert figure_problems(fig, all_points=True) == []
    assert np.all(stair.get_ydata() >= ref.get_ydata() - 1e-9) and np.all(stair.get_ydata() <= ref.get_ydata() + 1)
    fig, (ax,) = figure(6, 3.5)
    plot_node_counts(ax, np.arange(30) * 500 + 1000, np.full(30, 900))
    assert figure_problems(fig, all_points=True) == []
    fig, axes = figure(11, 4, n=2)
    results = np.column_stack([N * 1e-6, np.full(3, 2e-3), N * 5e3, np.full(3, 3e5)])
    arts = plot_scaling(axes, N, results, title="M = 100")
    assert figure_problems(fig, all_points=True) == []
    assert all(len(a.get_legend().get_texts()) == 2 for a in axes)
    for dense, tree in ((arts[0], arts[1]), (arts[2], arts[3])):  # the dense curve climbs, the tree's far less
        rise = [np.log10(a.get_ydata()[-1] / a.get_ydata()[0]) for a in (dense, tree)]
        assert rise[0] > 1.5 and abs(rise[1]) < 0.5 and tree.get_ydata()[-1] < dense.get_ydata()[-1]


# ------------------------------------------------------------ lesson 3's association pictures
def test_scan_overview_draws_clutter_apart_and_crops_no_post(trunks):
    from dataclasses import replace

    from matplotlib.colors import to_hex

    from sim.course.association_plots import plot_scan_overview

    rng = np.random.default_rng(11)
    obs_id = np.where(rng.random(trunks.obs_id.shape) < 0.2, -1, trunks.obs_id)  # a fifth of it clutter
    run = replace(trunks, obs_id=obs_id)
    k = int(np.argmax(np.diff(run.obs_index)))
    fig, axes = figure(12, 5, n=2)
    plot_scan_overview(axes, run, k, half_width=4.0)
    assert figure_problems(fig) == []
    assert _cut_circles(axes[1]) == 0
    left = {c.get_label(): to_hex(c.get_facecolor()[0]) for c in axes[0].collections if c.get_label()[:1] != "_"}
    assert left["clutter"] != left["observations of landmarks"]
    z_k, id_k = run.observations(k)
    rays = [ln for ln in axes[1].lines if len(ln.get_xdata()) == 2]
    colours = [to_hex(ln.get_color()) for ln in rays]
    assert len(rays) == len(z_k) and np.sum(id_k < 0) > 0
    assert {colours[i] for i in np.flatnonzero(id_k < 0)} == {left["clutter"]}
    assert {colours[i] for i in np.flatnonzero(id_k >= 0)} == {left["observations of landmarks"]}
    ends = np.concatenate([np.column_stack([ln.get_xdata(), ln.get_ydata()]) for ln in rays])
    (x0, x1), (y0, y1) = axes[1].get_xlim(), axes[1].get_ylim()
    assert np.all((ends >= [x0, y0]) & (ends <= [x1, y1]))  # every ray whole in the close-up


def test_association_regions_favour_the_uncertain_landmark():
    from sim.course.association_plots import plot_association_regions, plot_new_landmark_regions
    from solutions.association import AssociationConfig, associate, association_log_likelihoods

    Q = np.diag([0.1**2, 0.02**2])
    lm = np.array([[[5.0, -0.6], [5.0, 0.6]]])
    Sig = np.array([[np.eye(2) * 0.02**2, np.diag([0.3**2, 0.5**2])]])
    gx, gy = np.meshgrid(np.linspace(3.5, 6.5, 61), np.linspace(-1.8, 2.2, 81))
    z = range_bearing(np.zeros(3), np.column_stack([gx.ravel(), gy.ravel()]))
    gate = AssociationConfig().gate
    ll, _ = association_log_likelihoods(np.zeros((1, 3)), lm, Sig, np.ones((1, 2), bool), z, Q, gate)
    pick = np.where(np.isfinite(ll[0]).any(axis=1), np.argmax(ll[0], axis=1), -1).reshape(gx.shape)
    fig, (ax,) = figure(6, 5)
    plot_association_regions(ax, gx, gy, pick, lm[0], Sig[0])
    assert figure_problems(fig) == []
    assert not ax.get_legend().get_window_extent().overlaps(ax.bbox)  # the regions fill the axes: the legend is off them
    assert np.sum(pick == 1) > 2 * np.sum(pick == 0)  # the uncertain landmark wins the larger region
    assert np.any((pick == 1) & (gy < -0.1))  # past the Euclidean boundary (y = 0)
    lm2 = np.array([[[6.0, -0.5], [6.0, 0.5]]])
    gx, gy = np.meshgrid(np.linspace(4.5, 7.5, 61), np.linspace(-1.6, 1.6, 65))
    z = range_bearing(np.zeros(3), np.column_stack([gx.ravel(), gy.ravel()]))
    ll, _ = association_log_likelihoods(np.zeros((1, 3)), lm2, np.tile(np.eye(2) * 0.1**2, (1, 2, 1, 1)),
                                        np.ones((1, 2), bool), z, Q, gate)
    picks = [associate(ll.reshape(-1, 1, 2), lp0)[:, 0].reshape(gx.shape) for lp0 in (-12.0, -4.0, 0.0)]
    fig, axes = figure(12, 4, n=3)
    plot_new_landmark_regions(axes, gx, gy, picks, lm2[0], (-12.0, -4.0, 0.0))
    assert figure_problems(fig) == []
    new = [float(np.mean(p < 0)) for p in picks]
    assert new[0] <= new[1] < new[2] and new[0] < new[2] - 0.05  # the grey region grows with log p0
    assert [t.get_title() for t in axes] == [f"log p0 = {v:g}: {n:.0%} new" for v, n in zip((-12, -4, 0), new)]


def test_existence_history_ends_the_phantom_at_the_threshold():
    from sim.course.association_plots import plot_existence_history
    from solutions.association import ExistenceConfig

    ex = ExistenceConfig()
    hits = np.random.default_rng(7).random(40) < 0.85
    real = np.minimum(np.cumsum(np.where(hits, ex.hit, ex.miss)), ex.max_odds)
    phantom = ex.hit + ex.miss * np.arange(40)
    history = np.column_stack([real, np.where(phantom >= ex.remove_below, phantom, np.nan)])  # removed below
    fig, (ax,) = figure(6, 3.5)
    post_line, phantom_line = plot_existence_history(ax, history, ex.remove_below, ["real post", "phantom"])[:2]
    assert figure_problems(fig, all_points=True) == []
    drawn = phantom_line.get_ydata()
    last = drawn[np.isfinite(drawn)][-1]
    assert np.isnan(drawn[-1]) and ex.remove_below <= last < ex.remove_below + ex.hit  # it stops at the line
    assert np.nanmax(post_line.get_ydata()) > ex.confirm  # the real post climbs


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


def test_association_run_and_panels(log):
    from sim.course.association_plots import plot_association_panels, plot_association_run

    rng = np.random.default_rng(12)
    slot = log.obs_id.copy()
    M = 6
    assoc = np.tile(slot, (M, 1))
    late = log.t[log.obs_step()] > log.t[-1] - 2.0
    assoc[1:, late] = np.where(rng.random((M - 1, late.sum())) < 0.3, -1, slot[late])  # they disagree lately
    N = len(log.landmark_xy)
    fig, axes = figure(12, 5, n=2)
    plot_association_run(axes, log, log.truth, log.landmark_xy + 0.05, np.tile(0.02 * np.eye(2), (N, 1, 1)), slot,
                         title="run")
    assert figure_problems(fig) == []
    fig = Figure(figsize=(12, 10), dpi=80, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, height_ratios=[1, 1, 1.1])
    plot_association_panels(axes, log, assoc, np.linspace(0, -1, M), 0, recent=2.0)
    assert figure_problems(fig) == []
    whole, recent = (a.get_images()[0].get_array() for a in axes[:2])
    assert np.all(whole[:, : whole.shape[1] // 2] == whole[0, : whole.shape[1] // 2])  # rows agree early on
    assert np.any(recent != recent[0])  # and differ in the last seconds
    assert axes[1].get_images()[0].get_extent()[0] >= log.t[-1] - 2.0  # the middle panel: only those seconds


# ------------------------------------------------------------ lesson 4's scans and detections
@pytest.fixture(scope="module")
def lidar(log):
    """A scan from the synthetic log's pose 0: three posts (one at the edge of the 9 x 7 m close-up) and a wall."""
    from dataclasses import replace

    from sim.course.checks.lesson4 import ANGLES, SIGMA, cast_scan
    from sim.log import LidarScans

    posts = np.array([[4.0, 1.0, 0.3], [-3.0, -2.0, 0.2], [6.9, -1.0, 0.3]])  # robot frame: x, y, radius
    r, hit = cast_scan([tuple(p) for p in posts], [(-6.0, 6.0, 9.0, 6.0)], max_range=12.0)
    r = np.where(np.isfinite(r), r + np.random.default_rng(13).normal(0, SIGMA, r.shape), r)
    hit_id = np.where(hit >= 0, hit, -2).astype(np.int32)
    scans = LidarScans(step=np.array([0]), angles=ANGLES, ranges=r[None].astype(np.float32), hit_id=hit_id[None],
                       max_range=12.0, min_range=0.1, sigma=SIGMA)
    world = {"landmark_radius": posts[:, 2].tolist(), "walls": [[*to_world(log.truth[0], [-6.0, 6.0]),
                                                                 *to_world(log.truth[0], [9.0, 6.0])]]}
    run = replace(log, landmark_xy=to_world(log.truth[0], posts[:, :2]), landmark_id=np.arange(3), world=world,
                  scans=scans)
    return run, scans


def test_scan_views_put_the_posts_dips_in_their_colour(lidar):
    from matplotlib.colors import to_hex

    from sim.course.detection_plots import plot_scan_views
    from sim.plotting import PALETTE

    run, scans = lidar
    fig, axes = figure(13, 5, n=2)
    plot_scan_views(axes, run, scans, 0)
    assert figure_problems(fig, all_points=True) == []
    posts = [ln for ln in axes[1].lines if ln.get_label() == "posts"][0]
    post = scans.hit_id[0] >= 0
    assert to_hex(posts.get_color()) == to_hex(PALETTE.scan_landmark)
    assert len(posts.get_ydata()) == post.sum() and np.allclose(posts.get_ydata(), scans.ranges[0][post])


def test_segments_differ_from_their_neighbours(lidar):
    from matplotlib.colors import to_hex

    from sim.course.detection_plots import plot_segments
    from solutions.detection.config import DetectorConfig
    from solutions.detection.segments import scan_points, segment_scan

    _, scans = lidar
    r = np.where(scans.ranges[0] < 11.0, scans.ranges[0], np.inf)  # the close-up's 11 m
    segs = segment_scan(r, DetectorConfig(), circular=True)
    fig, (ax,) = figure(7, 6)
    plot_segments(ax, scan_points(scans.angles, r), segs)
    assert figure_problems(fig, all_points=True) == []
    drawn = [to_hex(ln.get_color()) for ln in ax.lines if ln.get_linestyle() == "-"]
    assert len(drawn) >= 4 and all(a != b for a, b in zip(drawn, drawn[1:]))  # neighbours in different colours


def test_circle_fits_show_the_kasa_bias():
    from sim.course.checks.lesson4 import ANGLES, SIGMA, cast_scan
    from sim.course.detection_plots import plot_circle_fits
    from solutions.detection.config import DetectorConfig
    from solutions.detection.fits import fit_circle, fit_circle_kasa
    from solutions.detection.segments import scan_points

    rng = np.random.default_rng(3)
    r_exact, _ = cast_scan([(4.0, 0.0, 0.2)])
    on = np.flatnonzero(np.isfinite(r_exact))
    fits = []
    for _ in range(60):
        p = scan_points(ANGLES[on], r_exact[on] + SIGMA * rng.standard_normal(on.size))
        c0, R0 = fit_circle_kasa(p)
        fit = fit_circle(p, sigma=SIGMA, radius_prior=DetectorConfig().radius_prior, algebraic="kasa")
        fits.append((*c0, R0, *fit.centre, fit.radius))
    fits = np.array(fits)
    fig, axes = figure(11, 4, n=2)
    plot_circle_fits(axes, fits, [4.0, 0.0], 0.2, on.size)
    assert figure_problems(fig, all_points=True) == []
    kasa, geo = np.median(fits[:, 2]), np.median(fits[:, 5])
    assert abs(geo - 0.2) < abs(kasa - 0.2)  # the geometric fit's radii centre on the truth
    (x0, x1) = axes[1].get_xlim()
    assert x0 <= 0.0 and x1 >= max(0.5, fits[:, [2, 5]].max())  # every radius drawn


def test_detections_sit_on_the_posts_and_no_circle_is_cut(lidar):
    from sim.course.detection_plots import plot_detections
    from solutions.detection.config import DetectorConfig
    from solutions.detection.detector import detect

    run, scans = lidar
    pose = run.truth[0]
    z, _, radii, _ = detect(scans.angles, scans.ranges[0], DetectorConfig(), sigma=scans.sigma)
    fig, (ax,) = figure(8, 6)
    plot_detections(ax, run, pose, scans.angles, scans.ranges[0], scans.hit_id[0], z, radii)
    assert figure_problems(fig) == []
    assert _cut_circles(ax) == 0
    (cross,) = [ln for ln in ax.lines if ln.get_label().endswith("detections")]
    xy = np.column_stack([cross.get_xdata(), cross.get_ydata()])
    d = np.linalg.norm(xy[:, None] - run.landmark_xy[None], axis=-1)
    assert len(xy) == 3 and np.all(d.min(axis=1) < 0.1)  # every detection on a post
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= pose[0] - 9 and x1 >= pose[0] + 9 and y0 <= pose[1] - 7 and y1 >= pose[1] + 7


def test_detection_quality_curves_are_distinct_and_bounded():
    from sim.course.detection_plots import plot_detection_quality

    rng = np.random.default_rng(14)
    bins = np.array([0.0, 2.0, 4.0, 6.0, 8.0, np.inf])
    errors = np.abs(rng.normal(0, 0.03, 200))
    fig, axes = figure(11, 4, n=2)
    arts = plot_detection_quality(axes, bins, [0.99, 0.98, 0.95, 0.9, 0.7], [1.0, 0.97, 0.9, 0.8, 0.3], errors,
                                  float(np.median(errors)))
    assert figure_problems(fig, all_points=True) == []
    assert np.isclose(arts[0].get_xdata()[-1], 9.0)  # the open bin drawn 1 m past its start
    assert sum(p.get_height() for p in arts[-1]) == np.sum(100 * errors <= 15)
