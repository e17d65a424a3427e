"""The kit's main demo: the reference FastSLAM in the PyBullet world (or on a real data set).

``fastslam demo`` records the default loop world when no log is given, runs
the filter with a progress bar, prints the metrics next to dead reckoning, and
writes a plot, an animation, the log and the metrics to an output folder.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sim.log import Log, load_log, save_log
from solutions.evaluate import RunScore, format_score, score_run
from solutions.fastslam import FastSLAM, FastSLAMConfig, FastSLAMResult, chi2_gate, run_fastslam

__all__ = ["DemoOptions", "OutputFolder", "load_source", "run_demo"]

MARKER = ".fastslam-demo"


class DemoError(RuntimeError):
    """A demo that cannot run as asked; the message says why."""


@dataclass(frozen=True)
class DemoOptions:
    """What the demo runs and where it writes."""

    scenario: str = "loop"
    log: str | None = None
    dataset: str | None = None
    data_root: str | None = None
    robot: int = 1
    mrclam_dataset: int = 6
    particles: int = 100
    variant: str = "1.0"
    map_backend: str = "dense"
    association: str = "known"
    seed: int = 0
    out: str = "fastslam-demo"
    force: bool = False
    gui: bool = False
    animation: bool = True
    frames: int = 150
    progress: bool = True


class OutputFolder:
    """The demo's output folder: never overwrites files it did not write itself.

    A folder the demo made holds a marker file; an existing non-empty folder
    without it is only used with ``force``.
    """

    def __init__(self, path: str | Path, force: bool = False):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise DemoError(f"output path {self.path} exists and is not a folder")
        if self.path.is_dir() and any(self.path.iterdir()) and not (self.path / MARKER).exists() and not force:
            raise DemoError(f"output folder {self.path} holds files the demo did not write; choose another --out or pass --force")

    def create(self) -> None:
        """Make the folder (once the run's input is known to be good)."""
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / MARKER).write_text("written by `fastslam demo`; files here are replaced by the next run\n")

    def __truediv__(self, name: str) -> Path:
        return self.path / name


def load_source(opts: DemoOptions, say=print) -> Log:
    """The log the demo runs on: a given file, a data set, or a fresh recording."""
    if sum(x is not None for x in (opts.log, opts.dataset)) > 1:
        raise DemoError("give at most one of --log and --dataset")
    if opts.log is not None:
        return load_log(opts.log)
    if opts.dataset is not None:
        from sim.datasets import load_dataset

        kwargs = {"mrclam": dict(dataset=opts.mrclam_dataset, robot=opts.robot)}.get(opts.dataset, {})
        log = load_dataset(opts.dataset, opts.data_root, **kwargs)
        if opts.association == "known" and not np.any(log.obs_id >= 0):
            raise DemoError(f"the {opts.dataset} data set has no landmark ids; run it with --association ml")
        return log
    from sim.record import record
    from sim.scenario import load_scenario

    scenario = load_scenario(opts.scenario)
    say(f"recording scenario '{scenario.name}' (seed {opts.seed}) in PyBullet ...")
    return record(scenario, seed=opts.seed, gui=opts.gui, progress=opts.progress)


def run_demo(opts: DemoOptions, say=print) -> tuple[Log, FastSLAMResult, RunScore, OutputFolder]:
    """Run the demo end to end; returns what it computed and where it wrote."""
    out = OutputFolder(opts.out, opts.force)
    log = load_source(opts, say)
    out.create()
    if opts.log is None:
        save_log(log, out / "log.npz", overwrite=True)
    say(f"log: {log.source}, {log.n_steps} steps, {log.n_observations} observations, {len(log.landmark_id)} true landmarks")
    real = not log.source.startswith(("sim", "synthetic"))
    config = FastSLAMConfig(
        n_particles=opts.particles,
        variant=opts.variant,
        gate=chi2_gate(0.999) if real else None,
        map_backend=opts.map_backend,
        association=opts.association,
    )
    frames = []
    every = max(1, log.n_steps // max(opts.frames, 1)) if opts.animation else 0

    def take_frame(k: int, slam: FastSLAM) -> None:
        if every and (k % every == 0 or k == log.n_steps - 1):
            from sim.animation import Frame

            _, mu, Sigma = slam.landmarks(slam.best())
            w = np.exp(slam.log_w)
            frames.append(Frame(k, slam.pose, w, mu, Sigma, slam.mean_and_cov()[0]))

    result = run_fastslam(log, config, rng=opts.seed, progress=opts.progress, callback=take_frame)
    score = score_run(log, result)
    say("")
    say(format_score(score, f"FastSLAM {opts.variant} (M={opts.particles})"))
    (out / "metrics.json").write_text(json.dumps({"source": log.source, "config": asdict(config), "score": asdict(score)}, indent=2, default=float))
    _write_figures(log, result, frames, out, say)
    return log, result, score, out


def _write_figures(log: Log, result: FastSLAMResult, frames: list, out: OutputFolder, say) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.plotting import plot_errors_over_time, plot_estimate

    fig, axes = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.6, 1]})
    plot_estimate(axes[0], log, result.path, result.landmark_mu, result.landmark_Sigma, dead_reckoning=log.dead_reckoning())
    axes[0].set_title(f"{log.source}: FastSLAM {result.config.variant}, M = {result.config.n_particles}")
    if log.has_truth:
        err = {
            "FastSLAM": np.linalg.norm(result.path[:, :2] - log.truth[:, :2], axis=1),
            "dead reckoning": np.linalg.norm(log.dead_reckoning()[:, :2] - log.truth[:, :2], axis=1),
        }
        plot_errors_over_time(axes[1], log.t - log.t[0], err, ylabel="position error [m]")
        axes[1].set(title="position error against the truth", xlabel="t [s]")
    else:
        axes[1].plot(log.t - log.t[0], result.n_eff)
        axes[1].set(title="effective sample size", xlabel="t [s]", ylabel="N_eff")
    fig.tight_layout()
    fig.savefig(out / "estimate.png", dpi=110)
    plt.close(fig)
    say(f"\nwrote {out / 'estimate.png'}")
    if frames:
        from sim.animation import animate_run

        path = animate_run(log, frames, out=out / "animation.gif", interval_ms=80, title=f"FastSLAM {result.config.variant}")
        say(f"wrote {path}")
    say(f"wrote {out / 'metrics.json'}")


def main_demo(opts: DemoOptions) -> int:
    try:
        run_demo(opts)
    except (DemoError, FileNotFoundError, ValueError) as e:
        print(f"fastslam demo: {e}", file=sys.stderr)
        return 2
    return 0
