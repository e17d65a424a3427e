"""sim.plotting and sim.animation on the Agg backend with a tiny hand-made log."""

from __future__ import annotations

import subprocess
import sys

import matplotlib

matplotlib.use("Agg")  # headless; the kit's plotting never needs a GUI

import numpy as np
import pytest
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from PIL import Image

from sim.animation import Frame, animate_run, make_frame
from sim.geometry import range_bearing, relative_motion
from sim.log import LidarScans, Log, make_log
from sim.plotting import (
    PALETTE,
    confidence_to_n_sigma,
    covariance_ellipse,
    new_figure,
    plot_errors_over_time,
    plot_estimate,
    plot_landmarks,
    plot_nees,
    plot_observations,
    plot_particles,
    plot_robot,
    plot_scan,
    plot_trajectory,
    plot_world,
    robot_outline,
)


@pytest.fixture
def log() -> Log:
    """Twelve steps on an arc past three cylinders, with walls, a box and two lidar scans."""
    T = 12
    s = np.linspace(0.0, np.pi / 2, T)
    truth = np.column_stack([4 * np.cos(s), 4 * np.sin(s), s + np.pi / 2])
    u = np.vstack([np.zeros(3), relative_motion(truth[:-1], truth[1:])])
    lm = np.array([[2.0, 1.0], [0.5, 2.0], [5.0, 3.0]])
    steps, z, ids = [], [], []
    for k in range(T):
        for j in range(3):
            if k % (j + 1) == 0:
                steps.append(k)
                z.append(range_bearing(truth[k], lm[j]))
                ids.append(j)
    angles = np.linspace(-np.pi, np.pi, 8, endpoint=False)
    ranges = np.array([[1.0, 2.0, np.inf, 3.0, 1.5, np.inf, 2.5, 0.7]] * 2, dtype=np.float32)
    hit = np.array([[0, 1, -3, -2, -2, -3, -1, 2]] * 2, dtype=np.int32)
    scans = LidarScans(step=np.array([0, 5]), angles=angles, ranges=ranges, hit_id=hit, max_range=8.0, min_range=0.1, sigma=0.01)
    return make_log(
        source="test:arc", t=np.arange(T) * 0.5, u=u, initial_pose=truth[0], obs_step=steps, obs_z=z, obs_id=ids,
        alpha=[0.01, 0.01, 0.01, 0.01], Q=np.diag([0.01, 0.001]), truth=truth, landmark_id=[0, 1, 2], landmark_xy=lm,
        scans=scans,
        world={"walls": [[-1, -1, 6, -1], [6, -1, 6, 5]], "boxes": [[3.0, -0.2, 1.0, 0.5, 0.4]], "landmark_radius": [0.1, 0.2, 0.15]},
    )


@pytest.fixture
def ax():
    fig = Figure()
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def check_artists(ax, artists) -> None:
    """Every function returns a non-empty list of artists that belong to ``ax`` and render."""
    assert isinstance(artists, list) and artists
    assert all(isinstance(a, Artist) for a in artists)
    assert all(a.axes is ax for a in artists)
    ax.figure.canvas.draw()


def test_palette_is_an_immutable_tuple():
    assert isinstance(PALETTE, tuple)
    with pytest.raises(AttributeError):
        PALETTE.truth = "red"  # type: ignore[misc]
    assert len(set(PALETTE[:6])) == 6  # the main roles are distinguishable


def test_plot_world(ax, log):
    artists = plot_world(ax, log)
    check_artists(ax, artists)
    circles = [a for a in artists if isinstance(a, EllipseCollection)]
    assert len(circles) == 1 and len(circles[0].get_offsets()) == 3
    assert ax.get_aspect() == 1.0
    x0, x1 = ax.get_xlim()
    assert x0 <= -1 and x1 >= 6  # autoscaled to the walls


def test_plot_world_landmarks_as_markers_and_bad_radius(ax, log):
    from dataclasses import replace

    plain = replace(log, world={})
    check_artists(ax, plot_world(ax, plain))
    with pytest.raises(ValueError, match="landmark_radius"):
        plot_world(ax, replace(log, world={"landmark_radius": [0.1, 0.2]}))


def test_plot_trajectory_nan_gaps_and_points(ax, log):
    poses = log.truth.copy()
    poses[3:5] = np.nan
    poses[6] = np.nan  # step 5 is now isolated
    artists = plot_trajectory(ax, poses, label="truth", color=PALETTE.truth, lw=2)
    check_artists(ax, artists)
    assert len(artists) == 2  # the line and the isolated point
    np.testing.assert_allclose(artists[1].get_xdata(), [poses[5, 0]])
    assert artists[0].get_linewidth() == 2 and artists[0].get_label() == "truth"
    gps = log.truth.copy()
    gps[:, 2] = np.nan
    (pts,) = plot_trajectory(ax, gps)
    assert pts.get_linestyle() == "None" and pts.get_marker() == "."


def test_plot_robot_and_outline(ax):
    pose = np.array([1.0, 2.0, np.pi / 2])
    check_artists(ax, plot_robot(ax, pose, size=0.5, color="red"))
    v = robot_outline(pose, 1.0)
    np.testing.assert_allclose(v[0], [1.0, 2.6], atol=1e-12)  # the nose points along the heading


def test_plot_observations(ax, log):
    z, _ = log.observations(0)
    (lc,) = plot_observations(ax, log.truth[0], z)
    check_artists(ax, [lc])
    segs = lc.get_segments()
    assert len(segs) == len(z)
    # rays from the true pose end on the true landmarks
    np.testing.assert_allclose(np.array(segs)[:, 1], log.landmark_xy, atol=1e-9)
    check_artists(ax, plot_observations(ax, log.truth[0], np.zeros((0, 2))))


def test_plot_scan_colours_by_hit(ax, log):
    sc = log.scans
    artists = plot_scan(ax, log.truth[sc.step[0]], sc.angles, sc.ranges[0], sc.hit_id[0])
    check_artists(ax, artists)
    counts = {a.get_label(): len(a.get_offsets()) for a in artists}
    assert counts == {"scan: landmark": 3, "scan: structure": 2, "scan: other": 1}  # inf beams skipped
    assert len(plot_scan(ax, log.truth[0], sc.angles, sc.ranges[0])[0].get_offsets()) == 6


def test_covariance_ellipse():
    w, h, a = covariance_ellipse([0, 0], np.diag([4.0, 1.0]), 1.0)
    assert (w, h) == pytest.approx((4.0, 2.0)) and np.isclose(a % 180, 0) | np.isclose(a % 180, 180)
    phi = np.radians(30)
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    w, h, a = covariance_ellipse(np.zeros((5, 2)), np.tile(R @ np.diag([9.0, 1.0]) @ R.T, (5, 1, 1)), 2.0)
    np.testing.assert_allclose(w, 12.0)
    np.testing.assert_allclose(h, 4.0)
    np.testing.assert_allclose(a % 180, 30.0)
    assert confidence_to_n_sigma(0.95) == pytest.approx(2.4477, abs=1e-4)
    with pytest.raises(ValueError, match="symmetric"):
        covariance_ellipse([0, 0], [[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(ValueError, match="semi-definite"):
        covariance_ellipse([0, 0], [[1.0, 0.0], [0.0, -1.0]])


def test_plot_landmarks_one_collection_for_many(ax):
    rng = np.random.default_rng(0)
    N = 3000
    mu = rng.uniform(-50, 50, (N, 2))
    Sigma = np.tile(np.diag([0.2, 0.05]), (N, 1, 1))
    artists = plot_landmarks(ax, mu, Sigma, confidence=0.95)
    check_artists(ax, artists)
    ellipses = [a for a in artists if isinstance(a, EllipseCollection)]
    assert len(ellipses) == 1 and len(ellipses[0].get_offsets()) == N
    check_artists(ax, plot_landmarks(ax, np.zeros((0, 2)), np.zeros((0, 2, 2))))
    with pytest.raises(ValueError, match="Sigma"):
        plot_landmarks(ax, mu, Sigma[:-1])


def test_plot_particles(ax):
    rng = np.random.default_rng(1)
    pose = rng.normal(size=(100, 3))
    w = np.full(100, 1.0)
    w[0] = 50.0
    artists = plot_particles(ax, pose, w, headings=True)
    check_artists(ax, artists)
    sizes = artists[0].get_sizes()
    assert sizes[0] > sizes[1] and len(artists) == 2  # scatter and quiver
    check_artists(ax, plot_particles(ax, pose, w, color_by_weight=True))
    with pytest.raises(ValueError, match="linear weights"):
        plot_particles(ax, pose, np.log(w) - 10)


def test_plot_estimate(ax, log):
    est = log.truth + [0.1, -0.1, 0.02]
    artists = plot_estimate(ax, log, est, log.landmark_xy + 0.05, np.tile(0.01 * np.eye(2), (3, 1, 1)),
                            dead_reckoning=log.dead_reckoning(), title="run")
    check_artists(ax, artists)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    for name in ("truth", "dead reckoning", "estimate", "landmarks (estimate)", "landmarks (true)"):
        assert name in labels


def test_plot_nees_and_errors(ax, log):
    T = log.n_steps
    v = np.random.default_rng(2).chisquare(3, size=(4, T))
    v[:, 3] = np.nan
    artists = plot_nees(ax, v, (2.0, 4.0), t=log.t, n_dof=3)
    check_artists(ax, artists)
    check_artists(ax, plot_nees(ax, v[0], (1.0, 5.0)))
    artists = plot_errors_over_time(ax, log.t, {"estimate": np.ones(T), "dead reckoning": np.arange(T)}, ylabel="e [m]")
    check_artists(ax, artists)
    assert artists[0].get_color() == PALETTE.estimate
    with pytest.raises(ValueError, match="shape"):
        plot_errors_over_time(ax, log.t, {"x": np.ones(T + 1)})


def test_new_figure():
    import matplotlib.pyplot as plt

    fig, ax = new_figure()
    try:
        check_artists(ax, plot_robot(ax, [0, 0, 0]))
    finally:
        plt.close(fig)


def test_plotting_modules_leave_pyplot_alone():
    code = "import sys, sim.plotting, sim.animation; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------- animation
def frames_for(log: Log, n: int, rng: np.random.Generator) -> list[Frame]:
    frames = []
    for k in range(n):
        p = log.truth[k] + rng.normal(0, [0.05, 0.05, 0.01], size=(20, 3))
        N = min(3, 1 + k // 3)
        frames.append(Frame(step=k, particles=p, weights=rng.uniform(0.5, 1.0, 20), landmark_mu=log.landmark_xy[:N] + 0.05,
                            landmark_Sigma=np.tile(0.02 * np.eye(2), (N, 1, 1)), estimate=p.mean(axis=0)))
    return frames


def test_animation_writes_a_gif(tmp_path, log):
    frames = frames_for(log, 10, np.random.default_rng(0))
    out = animate_run(log, frames, interval_ms=50, out=tmp_path / "run.gif")
    assert out == tmp_path / "run.gif"
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 10
        assert im.info["duration"] == 50
        w, h = im.size
        assert 1.4 * h < w < 2.6 * h  # the map beside the close-ups and the time panel
    out = animate_run(log, frames, every=4, out=tmp_path / "sub.gif", fmt="gif", dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 4  # frames 0, 4, 8 and always the last one
        assert abs(im.size[0] - w / 2) <= 1 and abs(im.size[1] - h / 2) <= 1


def test_animation_ignores_savefig_rcparams(tmp_path, log):
    frames = frames_for(log, 3, np.random.default_rng(2))
    with matplotlib.rc_context({"savefig.dpi": 150, "savefig.bbox": "tight"}):
        out = animate_run(log, frames, out=tmp_path / "run.gif", figsize=(8, 4.5), dpi=50)
    with Image.open(out) as im:
        assert im.n_frames == 3 and im.size == (400, 225)
    with pytest.raises(ValueError, match="too small"):
        animate_run(log, frames, out=tmp_path / "tiny.gif", figsize=(4, 3))


def test_animation_html_and_validation(tmp_path, log):
    frames = frames_for(log, 4, np.random.default_rng(1))
    html = animate_run(log, frames)
    assert isinstance(html, str) and html.count("data:image/png") == 4
    path = animate_run(log, frames, out=tmp_path / "run.html")
    assert path.read_text(encoding="utf-8").count("data:image/png") == 4
    with pytest.raises(ValueError, match="needs a file name"):
        animate_run(log, frames, fmt="gif")
    with pytest.raises(ValueError, match="format"):
        animate_run(log, frames, out=tmp_path / "run.mp4")
    with pytest.raises(ValueError, match="increasing"):
        animate_run(log, frames[::-1])
    with pytest.raises(ValueError, match="beyond"):
        animate_run(log, [Frame(99, np.zeros((1, 3)), None, np.zeros((0, 2)), None, np.zeros(3))])
    with pytest.raises(ValueError, match="landmark_Sigma"):
        Frame(0, np.zeros((1, 3)), None, np.zeros((2, 2)), np.zeros((3, 2, 2)), np.zeros(3))


def test_frame_copies_and_freezes():
    pose = np.zeros((5, 3))
    f = Frame(0, pose, None, np.zeros((0, 2)), None, np.zeros(3))
    pose[0, 0] = 1.0
    assert f.particles[0, 0] == 0.0
    with pytest.raises(ValueError):
        f.particles[0, 0] = 2.0


def test_make_frame_takes_the_best_particles_map():
    M, N = 4, 3
    pose = np.arange(M * 3, dtype=float).reshape(M, 3) * 0.1
    log_w = np.array([-5.0, 0.0, -3.0, -9.0])
    mu = np.arange(M * N * 2, dtype=float).reshape(M, N, 2)
    Sigma = np.tile(np.eye(2), (M, N, 1, 1))
    exists = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1], [0, 0, 0]], dtype=bool)
    f = make_frame(7, pose, log_w, mu, Sigma, exists)
    np.testing.assert_array_equal(f.landmark_mu, mu[1, [0, 2]])
    assert f.landmark_Sigma.shape == (2, 2, 2) and f.step == 7
    assert f.weights.sum() == pytest.approx(1.0) and np.argmax(f.weights) == 1


def test_cached_background_renders_like_a_full_redraw(tmp_path, log, monkeypatch):
    import sim.animation

    frames = frames_for(log, 5, np.random.default_rng(3))
    fast = animate_run(log, frames, out=tmp_path / "fast.gif")
    monkeypatch.setattr(sim.animation, "_cache_background", lambda *args: None)
    full = animate_run(log, frames, out=tmp_path / "full.gif")
    with Image.open(fast) as a, Image.open(full) as b:
        for k in range(5):
            a.seek(k)
            b.seek(k)
            d = np.abs(np.asarray(a.convert("RGB"), int) - np.asarray(b.convert("RGB"), int)).max(axis=2)
            assert np.mean(d > 40) < 1e-3  # equal up to the GIF palette


@pytest.mark.slow
def test_animation_of_300_frames(tmp_path):
    rng = np.random.default_rng(4)
    T, N, M = 300, 40, 100
    s = np.linspace(0, 2 * np.pi, T)
    truth = np.column_stack([10 * np.cos(s), 6 * np.sin(s), s + np.pi / 2])
    lm = rng.uniform([-13, -9], [13, 9], size=(N, 2))
    steps, z = [], []
    for k in range(T):
        zk = range_bearing(truth[k], lm)
        vis = np.flatnonzero((zk[:, 0] < 6) & (np.abs(zk[:, 1]) < np.pi / 2))
        steps += [k] * len(vis)
        z += list(zk[vis])
    log = make_log(source="test:loop", t=np.arange(T) * 0.1, u=np.vstack([np.zeros(3), relative_motion(truth[:-1], truth[1:])]),
                   initial_pose=truth[0], obs_step=steps, obs_z=z, obs_id=np.zeros(len(z), int), alpha=[0.01] * 4,
                   Q=np.diag([0.01, 0.001]), truth=truth, landmark_id=np.arange(N), landmark_xy=lm,
                   world={"walls": [[-15, -10, 15, -10], [15, -10, 15, 10]], "landmark_radius": 0.2})
    frames = []
    for k in range(T):
        p = truth[k] + rng.normal(0, [0.2, 0.2, 0.05], size=(M, 3))
        frames.append(Frame(k, p, rng.uniform(0.1, 1, M), lm + 0.1, np.tile(np.diag([0.05, 0.02]), (N, 1, 1)), p.mean(0)))
    out = animate_run(log, frames, out=tmp_path / "loop.gif")
    with Image.open(out) as im:
        assert im.n_frames == T
