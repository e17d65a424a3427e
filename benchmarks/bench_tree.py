"""Map backends: time per step and memory against the number of landmarks.

Usage::

    python benchmarks/bench_tree.py                  # M = 100, N = 50 ... 10,000, and the memory at M = 1000
    python benchmarks/bench_tree.py --steps 50 --sizes 100 1000 10000 --memory-particles 200   # a quick run
    python benchmarks/bench_tree.py --plot out.png   # also a log-log plot of time per step against N

For each N the map is first filled with N landmarks (not timed); then
``--steps`` filter steps, each observing ``--obs`` random landmarks with
measurements consistent with the map, are timed for both backends, with the
usual resampling rule (N_eff < M / 2) and with resampling at every step.
Prints the tables and writes them into section ``tree`` of
``benchmarks/RESULTS.md`` (see ``benchmarks/results.py``).
"""

from __future__ import annotations

import argparse
import gc
import sys
import time

import numpy as np
from results import record

from sim.geometry import apply_motion, range_bearing
from solutions.fastslam import FastSLAM, FastSLAMConfig
from solutions.tree import TreeMap

ALPHA = np.array([0.01, 0.001, 0.01, 0.001])
Q = np.diag([0.1**2, 0.02**2])


def filled_filter(backend: str, M: int, N: int, threshold: float, seed: int = 0):
    """A filter whose particles have mapped ``N`` landmarks around the origin, and those landmarks."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(2.0, 8.0, N)
    phi = rng.uniform(-np.pi, np.pi, N)
    landmarks = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    f = FastSLAM(FastSLAMConfig(M, "1.0", resample_threshold=threshold, map_backend=backend), [0, 0, 0], ALPHA, Q, rng)
    z = range_bearing(np.zeros(3), landmarks)
    for start in range(0, N, 500):
        f.update([0, 0, 0], z[start : start + 500], np.arange(start, min(start + 500, N)))
    return f, landmarks


def time_steps(f: FastSLAM, landmarks: np.ndarray, K: int, steps: int, seed: int = 1) -> tuple[float, float]:
    """Mean time per step [s] and fraction of steps that resampled.

    The robot drives a slow circle around the origin; each step it observes
    ``K`` random landmarks from its true pose with the sensor noise.
    """
    rng = np.random.default_rng(seed)
    u = np.array([0.02, 0.05, 0.0])
    pose = np.zeros(3)
    n_resampled, total = 0, 0.0
    for _ in range(steps):
        pose = apply_motion(pose, u)
        ids = rng.choice(len(landmarks), K, replace=False)
        z = range_bearing(pose, landmarks[ids]) + rng.normal(0, [0.1, 0.02], (K, 2))
        t0 = time.perf_counter()
        f.update(u, z, ids)
        n_resampled += f.resample_if_needed() is not None
        total += time.perf_counter() - t0
    return total / steps, n_resampled / steps


def map_bytes(f: FastSLAM) -> int:
    if isinstance(f.map, TreeMap):
        f.map.compact()  # count only what the particles still refer to
    return f.map.nbytes()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-M", "--particles", type=int, default=100)
    p.add_argument("--obs", type=int, default=10, help="observations per step (default 10)")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--sizes", type=int, nargs="*", default=[50, 100, 300, 1000, 3000, 10000])
    p.add_argument("--memory-particles", type=int, default=1000)
    p.add_argument("--memory-landmarks", type=int, default=10000)
    p.add_argument("--plot", help="write a log-log plot of time per step against N")
    a = p.parse_args()

    lines: list[str] = []

    def emit(*new: str) -> None:
        lines.extend(new)
        print(*new, sep="\n")

    rows = []
    emit(f"Time per step [ms], M = {a.particles}, {a.obs} observations per step, {a.steps} steps.", "",
         "| N | dense | tree | tree / dense | dense, resampling every step | tree, resampling every step "
         "| steps resampled (N_eff < M/2) |",
         "|---:|---:|---:|---:|---:|---:|---:|")
    for N in a.sizes:
        out = []
        for threshold in (0.5, 1.0):
            for backend in ("dense", "tree"):
                f, lm = filled_filter(backend, a.particles, N, threshold)
                out.append(time_steps(f, lm, a.obs, a.steps))
                del f
                gc.collect()
        (td, fd), (tt, _), (tda, _), (tta, _) = out
        rows.append((N, td, tt, tda, tta))
        emit(f"| {N} | {1e3 * td:.3f} | {1e3 * tt:.3f} | {tt / td:.2f} | {1e3 * tda:.3f} | {1e3 * tta:.3f} | {fd:.0%} |")
    last = rows[-1]
    emit("")
    for n0 in [r for r in rows[:2] if r[0] < last[0]]:
        emit(f"Growth from N = {n0[0]} to N = {last[0]}: dense x{last[1] / n0[1]:.1f}, tree x{last[2] / n0[2]:.2f}"
             f" (resampling every step: dense x{last[3] / n0[3]:.1f}, tree x{last[4] / n0[4]:.2f}).")

    M, N = a.memory_particles, a.memory_landmarks
    emit("", f"Map memory at M = {M}, N = {N} after {a.steps} steps (the tree compacted first):", "",
         "| backend | MiB |", "|---|---:|")
    for backend in ("dense", "tree"):
        f, lm = filled_filter(backend, M, N, 0.5)
        time_steps(f, lm, a.obs, a.steps)
        emit(f"| {backend} | {map_bytes(f) / 2**20:.1f} |")
        del f
        gc.collect()
    print(f"wrote {record('tree', 'Map backends: time per step and memory', chr(10).join(lines), argv=sys.argv)}")

    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        r = np.array(rows)
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.loglog(r[:, 0], 1e3 * r[:, 1], "o-", label="dense arrays")
        ax.loglog(r[:, 0], 1e3 * r[:, 2], "s-", label="shared tree")
        ax.loglog(r[:, 0], 1e3 * r[:, 3], "o--", alpha=0.5, label="dense, resampling every step")
        ax.loglog(r[:, 0], 1e3 * r[:, 4], "s--", alpha=0.5, label="tree, resampling every step")
        ax.set(xlabel="landmarks in the map N", ylabel="time per step [ms]", title=f"FastSLAM 1.0, M = {a.particles}, {a.obs} obs/step")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=120)
        print(f"wrote {a.plot}")


if __name__ == "__main__":
    main()
