"""The figures of session 2 (landmark maps as shared trees), made by the reference code.

Registered in :data:`slides.figkit.FIGURES` on import (:mod:`slides.figures`
imports this module). The measured figures time the reference
filter (:class:`solutions.fastslam.FastSLAM`) with its two map backends, as
``benchmarks/bench_tree.py`` does, on a small grid of map sizes so that the
slide build stays fast.
"""

from __future__ import annotations

import time

import numpy as np
from matplotlib.figure import Figure

from sim.geometry import apply_motion, range_bearing
from sim.course.tree_plots import plot_shared_trees
from sim.treemaps import NodeStore, balanced_tree
from slides.figkit import FULL, HALF, FigureContext, _fig, figure
from solutions.tree import TreeMap, path_copy, resample_roots
from solutions.fastslam import FastSLAM, FastSLAMConfig

__all__ = ["measure_backends"]

ALPHA = np.array([0.01, 0.001, 0.01, 0.001])
Q = np.diag([0.1**2, 0.02**2])
SIZES = (100, 300, 1000, 3000, 10000)


def _small_trees(ctx: FigureContext, resample: bool) -> tuple[NodeStore, np.ndarray, int, set]:
    """Three particles sharing one map of 8 landmarks: each updates slot 5 (then resample to [0, 0, 2], update slot 1)."""
    rng = ctx.rng("small_trees")
    store = NodeStore()
    root, depth = balanced_tree(store, rng.normal(size=(8, 2)), np.tile(np.eye(2), (8, 1, 1)))
    roots = np.full(3, root)
    created: set = set()
    for slot in ((5, 1) if resample else (5,)):
        if slot == 1:
            roots = resample_roots(roots, np.array([0, 0, 2]))
        leaves = store.add_leaves(rng.normal(size=(3, 2)), np.tile(np.eye(2), (3, 1, 1)))
        roots, rows = path_copy(store.child, roots, slot, leaves, depth, store.n_nodes)
        created = set(store.add_nodes(rows).tolist())
    return store, roots, depth, created


@figure("tree_one")
def fig_tree_one(ctx: FigureContext) -> Figure:
    store = NodeStore()
    root, depth = balanced_tree(store, np.zeros((8, 2)), np.tile(np.eye(2), (8, 1, 1)))
    fig, ax = _fig(*HALF)
    plot_shared_trees(ax, store.child, [root], depth, labels=["one particle's map"], node_size=420)
    ax.set_title("8 landmarks, depth 3: the path to slot 6 = 110 is right, right, left", fontsize=11)
    return fig


@figure("tree_path_copy")
def fig_tree_path_copy(ctx: FigureContext) -> Figure:
    store, roots, depth, created = _small_trees(ctx, resample=False)
    fig, ax = _fig(*FULL)
    plot_shared_trees(ax, store.child, roots, depth, highlight=created, node_size=420)
    ax.set_title(f"3 particles each update slot 5: {len(created)} new nodes (orange rings), the rest is shared")
    return fig


@figure("tree_resampled")
def fig_tree_resampled(ctx: FigureContext) -> Figure:
    store, roots, depth, created = _small_trees(ctx, resample=True)
    fig, ax = _fig(*FULL)
    plot_shared_trees(ax, store.child, roots, depth, highlight=created, node_size=420)
    ax.set_title("then resampled to [0, 0, 2] (roots copied) and every particle updates slot 1")
    return fig


def _filled(backend: str, M: int, N: int, seed: int) -> tuple[FastSLAM, np.ndarray]:
    rng = np.random.default_rng(seed)
    r, phi = rng.uniform(2.0, 8.0, N), rng.uniform(-np.pi, np.pi, N)
    landmarks = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    # One particle maps the landmarks; the M particles of the measurement all descend from it
    # (resampling: M copies of its dense map, or M references to its tree).
    f = FastSLAM(FastSLAMConfig(1, "1.0", resample_threshold=1.0, map_backend=backend), [0, 0, 0], ALPHA, Q, rng)
    f.update([0, 0, 0], range_bearing(np.zeros(3), landmarks), np.arange(N))
    one = np.zeros(M, dtype=np.intp)
    f.map, f.pose, f.n_slots, f.log_w = f.map.take(one), f.pose[one], f.n_slots[one], np.full(M, -np.log(M))
    return f, landmarks


def measure_backends(ctx: FigureContext, M: int = 100, K: int = 10, steps: int = 8) -> dict:
    """Seconds per step (resampling every step) and map bytes of both backends for each N of :data:`SIZES`."""
    if "tree_measure" in ctx._cache:
        return ctx._cache["tree_measure"]
    out: dict = {"N": np.array(SIZES), "dense": [], "tree": [], "dense_bytes": [], "tree_bytes": []}
    for N in SIZES:
        for backend in ("dense", "tree"):
            f, landmarks = _filled(backend, M, N, ctx.seed)
            rng = np.random.default_rng([ctx.seed, N])
            u, pose, total = np.array([0.02, 0.05, 0.0]), np.zeros(3), 0.0
            for _ in range(steps):
                pose = apply_motion(pose, u)
                ids = rng.choice(N, K, replace=False)
                z = range_bearing(pose, landmarks[ids]) + rng.normal(0, [0.1, 0.02], (K, 2))
                t0 = time.perf_counter()
                f.update(u, z, ids)
                f.resample_if_needed()
                total += time.perf_counter() - t0
            out[backend].append(total / steps)
            if isinstance(f.map, TreeMap):
                f.map.compact()  # count only what the particles still refer to
            out[f"{backend}_bytes"].append(f.map.nbytes())
    ctx._cache["tree_measure"] = out = {k: np.asarray(v) for k, v in out.items()}
    return out


@figure("tree_time")
def fig_tree_time(ctx: FigureContext) -> Figure:
    m = measure_backends(ctx)
    fig, ax = _fig(*HALF)
    ax.loglog(m["N"], 1e3 * m["dense"], "o-", label="dense arrays")
    ax.loglog(m["N"], 1e3 * m["tree"], "s-", label="shared trees")
    ax.set_xlabel("landmarks N")
    ax.set_ylabel("time per step [ms]")
    ax.set_title("M = 100, 10 observations, resampling every step", fontsize=11)
    ax.legend()
    return fig


@figure("tree_memory")
def fig_tree_memory(ctx: FigureContext) -> Figure:
    m = measure_backends(ctx)
    fig, ax = _fig(*HALF)
    ax.loglog(m["N"], m["dense_bytes"] / 1e6, "o-", label="dense arrays")
    ax.loglog(m["N"], m["tree_bytes"] / 1e6, "s-", label="shared trees (compacted)")
    ax.set_xlabel("landmarks N")
    ax.set_ylabel("map memory [MB]")
    ax.set_title("M = 100, after 8 steps", fontsize=11)
    ax.legend()
    return fig


@figure("dense_copy_cost")
def fig_dense_copy_cost(ctx: FigureContext) -> Figure:
    Ns = np.array([100, 300, 1000, 3000, 10000, 30000])
    idx = np.sort(ctx.rng("dense_copy_cost").integers(0, 100, 100))
    times = []
    for N in Ns:
        mu, Sigma = np.zeros((100, N, 2)), np.zeros((100, N, 2, 2))
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            mu[idx], Sigma[idx]
            best = min(best, time.perf_counter() - t0)
        times.append(best)
    fig, ax = _fig(*HALF)
    ax.loglog(Ns, 1e3 * np.array(times), "o-", label="gather mu[idx], Sigma[idx]")
    ax.loglog(Ns, 1e3 * times[-1] * Ns / Ns[-1], "k:", lw=1, label="proportional to N")
    ax.set_xlabel("landmarks N")
    ax.set_ylabel("one resampling, M = 100 [ms]")
    ax.legend()
    return fig
