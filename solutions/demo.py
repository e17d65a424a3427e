"""The kit's main demo: the reference FastSLAM in the PyBullet world (or on a real data set).

``fastslam demo`` records the default loop world when no log is given, runs
the filter with a progress bar, prints the metrics next to dead reckoning, and
writes a plot, an animation, the log and the metrics to an output folder.

With ``--gui`` the reference filter also runs live while the world is
recorded: each step's odometry and observations go to the filter as soon as
they are recorded, and a :class:`sim.live.LiveView` draws its particles,
landmark estimates and path into the PyBullet window. That live filter has
the seed and configuration of the run made on the finished log for the
metrics and figures, which are therefore the same as without ``--gui``.

Nothing is half-written: the output folder is checked (and a file written in
its place) before any long work, the memory the run needs is estimated and
refused if it cannot fit, every file is written into a staging folder, and
only a finished run is moved into the output folder, while interrupts are
held, with its manifest (the marker file, :data:`MARKER`, a JSON list of the
run's files) written last. An interrupted or failed demo leaves the output
folder as it was.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np

from sim.cli import CommandError, Interrupted, check_writable_folder, deferred_interrupts, display_problem
from sim.log import Log, format_bytes, load_log, memory_available, save_log
from sim.world import DEFAULT_WINDOW
from solutions.association import chi2_gate
from solutions.cli import kept_message
from solutions.evaluate import RunScore, format_score, score_run
from solutions.fastslam import FastSLAM, FastSLAMConfig, FastSLAMResult, run_fastslam
from solutions.models import effective_sample_size

if TYPE_CHECKING:
    from sim.record import RecordedStep
    from sim.scenario import Scenario
    from sim.world import World

__all__ = ["DemoError", "DemoOptions", "OutputFolder", "load_source", "run_demo", "demo_memory", "check_log", "main_demo",
           "filter_config", "LiveFilter", "live_filter", "MARKER", "KIT_FILES"]

#: The demo's manifest in its output folder: written last, it lists the files of a complete run.
MARKER = ".fastslam-demo"
#: Every file the demo writes (the manifest last); ``--force`` replaces only these.
KIT_FILES = ("log.npz", "metrics.json", "estimate.png", "animation.gif", "estimate.tum", "truth.tum", MARKER)


class DemoError(CommandError):
    """A demo that cannot run as asked; the message says why."""


@dataclass(frozen=True)
class DemoOptions:
    """What the demo runs and where it writes.

    ``tum`` also writes the estimated path and the ground truth as TUM
    trajectories (``estimate.tum``, ``truth.tum``; :mod:`sim.trajectory_io`).
    ``gui`` shows the recording and the filter live; ``window`` [px],
    ``speed`` and ``camera`` (see :mod:`sim.live`) set its window and its
    start, and ``hold`` keeps the final view until space is pressed.
    """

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
    window: tuple[int, int] = DEFAULT_WINDOW
    speed: float = 1.0
    camera: str = "follow"
    hold: bool = True
    animation: bool = True
    frames: int = 150
    progress: bool = True
    tum: bool = False


class OutputFolder:
    """The demo's output folder: checked before any work, written only by :meth:`commit`.

    A folder the demo made holds its manifest (:data:`MARKER`); an existing
    non-empty folder without it is only used with ``force``, and then only
    the demo's own files (:data:`KIT_FILES`) in it are replaced. The folder
    (or the folder it will be made in) must be writable.

    Raises
    ------
    DemoError
        The path is a file or lies under a file, the folder holds files the
        demo did not write (without ``force``), a file of the demo's name in
        it is a folder, or the folder cannot be written.
    """

    def __init__(self, path: str | Path, force: bool = False):
        if not str(path).strip():
            raise DemoError("--out is empty; give a folder")
        self.path = Path(path)
        self.force = force
        self.committed = False
        if self.path.exists() and not self.path.is_dir():
            raise DemoError(f"output path {self.path} exists and is not a folder")
        self.existed = self.path.is_dir()
        self.ours = self.existed and (self.path / MARKER).exists()
        if self.existed and not self.ours and any(self.path.iterdir()) and not force:
            raise DemoError(f"output folder {self.path} holds files the demo did not write; choose another --out or pass --force")
        for name in KIT_FILES:
            p = self.path / name
            if self.existed and (p.exists() or p.is_symlink()) and not p.is_file():
                raise DemoError(f"{p} is not a regular file; the demo will not replace it")
        try:
            check_writable_folder(self.path)
        except CommandError as e:
            raise DemoError(str(e)) from None

    def kept(self) -> str:
        """What an interrupted or failed run leaves: the folder as it was."""
        return kept_message(str(self.path))

    @contextlib.contextmanager
    def staging(self) -> Iterator[Path]:
        """A fresh staging folder for the run's files, removed (with any folders made for it) unless committed."""
        made: list[Path] = []
        if self.existed:
            stage = self.path / f".fastslam-staging-{os.getpid()}"
        else:
            p = self.path.absolute().parent
            while not p.exists():
                made.append(p)
                p = p.parent
            self.path.absolute().parent.mkdir(parents=True, exist_ok=True)
            stage = self.path.absolute().parent / f".{self.path.name}.fastslam-staging-{os.getpid()}"
        try:
            stage.mkdir()
        except OSError as e:
            self._remove(None, made)
            raise DemoError(f"cannot write to {self.path}: {e.strerror or e}") from None
        self._stage, self._made = stage, made
        try:
            yield stage
        except BaseException:
            with deferred_interrupts():
                self._remove(stage, made)
            raise

    @staticmethod
    def _remove(stage: Path | None, made: list[Path]) -> None:
        if stage is not None and stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()

    def commit(self, stage: Path, keep: tuple[str | Path, ...] = ()) -> None:
        """Write the manifest into ``stage`` and move the run into the output folder, holding interrupts.

        A new folder appears at once (one rename); into an existing folder
        the old manifest is removed first, then each file is replaced (an old
        run's files that this run did not write are removed, in a folder the
        demo made, unless they are one of ``keep``, the run's input), and the
        new manifest is moved in last.
        """
        keep_paths = [Path(k) for k in keep if Path(k).exists()]
        files = {p.name: _digest(p) for p in sorted(stage.iterdir()) if p.is_file()}
        (stage / MARKER).write_text(json.dumps({"written_by": "fastslam demo", "complete": True, "files": files}, indent=1) + "\n")
        with deferred_interrupts():
            if not self.existed:
                if self.path.exists():
                    raise DemoError(f"output folder {self.path} appeared while the demo ran; run again to replace it")
                stage.rename(self.path)
                self.committed = True
                return
            marker = self.path / MARKER
            if marker.exists():
                marker.unlink()
            for name in KIT_FILES[:-1]:
                src, dst = stage / name, self.path / name
                if src.exists():
                    os.replace(src, dst)
                elif self.ours and dst.is_file() and not any(os.path.samefile(dst, k) for k in keep_paths):
                    dst.unlink()  # an earlier run's file: it does not belong to this run
            os.replace(stage / MARKER, marker)
            shutil.rmtree(stage, ignore_errors=True)
            self.committed = True

    def __truediv__(self, name: str) -> Path:
        return self.path / name


def _digest(path: Path) -> dict[str, object]:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return {"bytes": path.stat().st_size, "sha256": h.hexdigest()}


# ------------------------------------------------------------------ memory
def demo_memory(n_steps: int, n_particles: int, n_landmarks: int, max_obs_per_step: int, *,
                association: str = "known", frames: int = 0) -> dict[str, int]:
    """Estimated peak memory [bytes] of a demo run, by part (and ``"total"``).

    Parameters
    ----------
    n_steps : int
        ``T``, steps of the log.
    n_particles : int
        ``M``.
    n_landmarks : int
        ``N``, landmarks each particle's map holds at the end.
    max_obs_per_step : int
        Most observations in one step (the size of one update).
    association : {"known", "ml"}
    frames : int
        Animation frames kept.

    Returns
    -------
    dict of str to int
        ``history`` (the particles' poses, weights and parents of every step,
        20 bytes a particle a step), ``maps`` (dense maps: mean, covariance,
        flags and odds, 64 bytes a landmark a particle, three copies at once
        while growing and resampling), ``update`` (one step's per-particle
        work; under unknown association every observation against every
        landmark), ``frames`` and ``total``.
    """
    T, M, N, K = int(n_steps), int(n_particles), max(int(n_landmarks), 1), max(int(max_obs_per_step), 1)
    parts = {
        "history": T * M * 20 + T * 16 * 8,
        "maps": 3 * M * N * 64,
        "update": M * K * (N * 64 if association == "ml" else 256),
        "frames": int(frames) * (M * 4 * 8 + N * 6 * 8),
    }
    parts["total"] = sum(parts.values())
    return parts


def _check_memory(opts: DemoOptions, T: int, N: int, K: int, what: str) -> None:
    frames = min(opts.frames, T) if opts.animation else 0
    need = demo_memory(T, opts.particles, N, K, association=opts.association, frames=frames)
    available = memory_available()
    budget = available // 2
    if need["total"] > budget:
        per_particle = max(need["total"] / opts.particles, 1.0)
        fit = int(budget / per_particle)
        parts = ", ".join(f"{k} {format_bytes(v)}" for k, v in need.items() if k != "total" and v > 0.01 * need["total"])
        advice = f"use at most about {fit} particles (-M)" if fit >= 1 else "use a shorter log"
        raise DemoError(
            f"-M {opts.particles} on {what} would need about {format_bytes(need['total'])} of memory ({parts}); "
            f"{format_bytes(available)} are available: {advice}"
        )


# ------------------------------------------------------------------ inputs
def _ids_text(ids: np.ndarray, limit: int = 5) -> str:
    ids = np.asarray(ids)
    shown = ", ".join(str(int(i)) for i in ids[:limit])
    return shown + (f", ... ({ids.size} in all)" if ids.size > limit else "")


def check_log(log: Log, opts: DemoOptions, what: str, say: Callable[[str], None] = print) -> None:
    """Refuse a log the filter cannot run on as asked, and a run that would not fit in memory.

    Raises
    ------
    DemoError
        No observations at all; under known association no landmark ids,
        or ids none of which is one of the log's landmarks; too little memory.
    """
    if log.n_observations == 0:
        raise DemoError(f"{what} has no observations (no landmark sightings in its {log.n_steps} steps): FastSLAM has nothing to map")
    ids = np.unique(log.obs_id[log.obs_id >= 0])
    if opts.association == "known":
        if ids.size == 0:
            raise DemoError(f"{what} has no landmark ids (all {log.n_observations} observations are unidentified); run it with --association ml")
        if log.landmark_id.size:
            known = np.isin(ids, log.landmark_id)
            if not known.any():
                raise DemoError(
                    f"none of the landmark ids observed in {what} ({_ids_text(ids)}) is one of its "
                    f"{log.landmark_id.size} landmarks ({_ids_text(np.sort(log.landmark_id))})"
                )
            if not known.all():
                say(f"note: {int((~known).sum())} of the {ids.size} observed landmark ids are not among the log's landmarks "
                    f"({_ids_text(ids[~known])}); they are mapped but not scored")
        N = ids.size
    else:
        N = min(log.n_observations, max(200, 2 * int(log.landmark_id.size), 2 * int(ids.size)))
    K = int(np.max(np.diff(log.obs_index)))
    _check_memory(opts, log.n_steps, N, K, what)


def _dataset_kwargs(opts: DemoOptions) -> dict[str, int]:
    return {"mrclam": dict(dataset=opts.mrclam_dataset, robot=opts.robot)}.get(opts.dataset or "", {})


def load_source(opts: DemoOptions, say: Callable[[str], None] = print) -> Log:
    """The log the demo runs on (a given file, a data set, or a fresh recording), checked by :func:`check_log`."""
    if sum(x is not None for x in (opts.log, opts.dataset)) > 1:
        raise DemoError("give at most one of --log and --dataset")
    if opts.gui and (opts.log is not None or opts.dataset is not None):
        raise DemoError("--gui shows a recording; it does nothing with --log or --dataset")
    if opts.log is not None:
        log = load_log(opts.log)
        check_log(log, opts, str(opts.log), say)
        return log
    if opts.dataset is not None:
        from sim.datasets import load_dataset

        log = load_dataset(opts.dataset, opts.data_root, **_dataset_kwargs(opts))
        check_log(log, opts, f"the {opts.dataset} data set", say)
        return log
    from sim.cli import check_recording
    from sim.record import record
    from sim.scenario import load_scenario

    scenario = load_scenario(opts.scenario)
    if scenario.n_landmarks == 0:
        raise DemoError(f"scenario '{scenario.name}' has no landmarks: FastSLAM has nothing to map")
    check_recording(scenario, None, opts.gui)
    T = int(np.floor(scenario.duration * scenario.sensing_rate + 1e-9)) + 1
    _check_memory(opts, T, scenario.n_landmarks, scenario.n_landmarks, f"scenario '{scenario.name}'")
    say(f"recording scenario '{scenario.name}' (seed {opts.seed}) in PyBullet ...")
    live = live_filter(scenario, filter_config(opts, real=False), opts) if opts.gui else None
    log = record(scenario, seed=opts.seed, gui=opts.gui, window=opts.window, progress=opts.progress, live=live)
    check_log(log, opts, f"the recording of '{scenario.name}'", say)
    return log


def filter_config(opts: DemoOptions, real: bool) -> FastSLAMConfig:
    """The filter the demo runs; on ``real`` data a chi-square gate drops outlying sightings."""
    return FastSLAMConfig(
        n_particles=opts.particles,
        variant=opts.variant,
        gate=chi2_gate(0.999) if real else None,
        map_backend=opts.map_backend,
        association=opts.association,
    )


class LiveFilter:
    """The reference filter run on each step as it is recorded, its state shown in a :class:`sim.live.LiveView`.

    The filter has the demo's seed and makes the same calls as
    :func:`solutions.fastslam.run_fastslam` (an update, then resampling if
    needed, except after the final step), so that it goes through the same
    states as the run on the finished log.

    Attributes
    ----------
    n_eff : list of float
        The effective sample size of every step so far.
    slam : FastSLAM or None
        The filter (made at the first step, from its true pose).
    """

    def __init__(self, world: "World", scenario: "Scenario", config: FastSLAMConfig, opts: DemoOptions) -> None:
        from sim.live import LiveView

        sensor = scenario.landmark_sensor
        self.scenario, self.config = scenario, config
        self.rng = np.random.default_rng(opts.seed)
        self.view = LiveView(world, scenario.bounds(), ray_height=sensor.height, speed=opts.speed, camera=opts.camera,
                             hold=opts.hold)
        self.slam: FastSLAM | None = None
        self.n_eff: list[float] = []

    def __call__(self, step: "RecordedStep") -> None:
        from sim.live import FilterState

        sensor = self.scenario.landmark_sensor
        if self.slam is None:
            self.slam = FastSLAM(self.config, step.truth, self.scenario.alpha, sensor.Q, self.rng,
                                 max_range=sensor.max_range, fov=sensor.fov)
        slam = self.slam
        slam.update(step.u, step.z, step.ids)
        self.n_eff.append(effective_sample_size(slam.log_w))
        _, mu, Sigma = slam.landmarks(slam.best())
        state = FilterState(pose=slam.pose, weight=np.exp(slam.log_w), landmark_mu=mu, landmark_Sigma=Sigma,
                            estimate=slam.mean_and_cov()[0], n_eff=self.n_eff[-1])
        self.view.show(step.t, step.truth, step.z, step.ids, state, final=step.final)
        if not step.final:
            slam.resample_if_needed()


def live_filter(scenario: "Scenario", config: FastSLAMConfig, opts: DemoOptions) -> Callable[["World"], LiveFilter]:
    """The live consumer of :func:`sim.record.record` that runs ``config`` as the robot drives and shows it."""
    return lambda world: LiveFilter(world, scenario, config, opts)


# --------------------------------------------------------------------- run
def run_demo(opts: DemoOptions, say: Callable[[str], None] = print) -> tuple[Log, FastSLAMResult, RunScore, OutputFolder]:
    """Run the demo end to end; returns what it computed and where it wrote.

    Raises
    ------
    DemoError, sim.log.LogError, sim.scenario.ScenarioError, OSError
        Bad input or an output that cannot be written; the output folder is
        then as it was.
    Interrupted
        On Ctrl-C or SIGTERM, saying what was kept.
    """
    problem = display_problem() if opts.gui and opts.log is None and opts.dataset is None else None
    if problem:
        raise DemoError(f"--gui needs a display ({problem}); run without --gui")
    out = OutputFolder(opts.out, opts.force)
    try:
        with out.staging() as stage:
            log, result, score = _run_into(stage, opts, say)
            out.commit(stage, keep=(opts.log,) if opts.log is not None else ())
    except KeyboardInterrupt:
        if out.committed:  # the signal came while the finished run was moved into place
            raise Interrupted(f"the run had finished; its results are in {out.path}") from None
        raise Interrupted(out.kept()) from None
    for name in ("estimate.png", "animation.gif", "metrics.json", "estimate.tum", "truth.tum", "log.npz"):
        if (out / name).exists() and (name != "log.npz" or opts.log is None):
            say(f"wrote {out / name}")
    return log, result, score, out


def _run_into(stage: Path, opts: DemoOptions, say: Callable[[str], None]) -> tuple[Log, FastSLAMResult, RunScore]:
    log = load_source(opts, say)
    if opts.log is None:
        save_log(log, stage / "log.npz", overwrite=True)
    say(f"log: {log.source}, {log.n_steps} steps, {log.n_observations} observations, {len(log.landmark_id)} true landmarks")
    config = filter_config(opts, real=not log.source.startswith(("sim", "synthetic")))
    frames = []
    every = max(1, log.n_steps // max(opts.frames, 1)) if opts.animation else 0

    def take_frame(k: int, slam: FastSLAM) -> None:
        if every and (k % every == 0 or k == log.n_steps - 1):
            from sim.animation import Frame

            _, mu, Sigma = slam.landmarks(slam.best())
            w = np.exp(slam.log_w)
            frames.append(Frame(k, slam.pose, w, mu, Sigma, slam.mean_and_cov()[0]))

    try:
        result = run_fastslam(log, config, rng=opts.seed, progress=opts.progress, callback=take_frame)
        score = score_run(log, result)
    except (ValueError, FloatingPointError) as e:  # the filter or its scoring met values it cannot handle
        raise DemoError(f"the filter failed on {log.source}: {e}") from None
    say("")
    say(format_score(score, f"FastSLAM {opts.variant} (M={opts.particles})"))
    metrics = {"source": log.source, "config": asdict(config), "score": asdict(score)}
    (stage / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float))
    if opts.tum:
        from sim.trajectory_io import write_tum

        write_tum(stage / "estimate.tum", log.t, result.path, comment=f"FastSLAM {opts.variant} (M={opts.particles}, seed {opts.seed}) on {log.source}")
        if log.has_truth:
            write_tum(stage / "truth.tum", log.t, log.truth, comment=f"ground truth of {log.source}")
    _write_figures(log, result, frames, stage)
    return log, result, score


def _write_figures(log: Log, result: FastSLAMResult, frames: list, stage: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.plotting import plot_errors_over_time, plot_estimate

    fig, axes = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.6, 1]})
    try:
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
        fig.savefig(stage / "estimate.png", dpi=110)
    finally:
        plt.close(fig)
    if frames:
        from sim.animation import animate_run

        animate_run(log, frames, out=stage / "animation.gif", interval_ms=80, title=f"FastSLAM {result.config.variant}",
                    n_eff=result.n_eff, resampled=result.resampled)


def main_demo(opts: DemoOptions, prog: str = "fastslam demo") -> int:
    """Run the demo as the command line does: 0, or one line on stderr and the documented exit status (1, 130)."""
    from sim.cli import run_guarded

    def run() -> int:
        run_demo(opts)
        return 0

    return run_guarded(prog, run, kept_message(str(opts.out)))
