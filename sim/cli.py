"""Command line of the PyBullet world: ``python -m sim record | show | render``.

::

    python -m sim record loop --seed 0 --out loop-0.npz     # simulate and save a log
    python -m sim show loop-0.npz --out loop-0.png          # plot a log
    python -m sim render lidar --out lidar.png              # a 3D picture of a world

The kit's main ``fastslam`` command reuses these subcommands through
:func:`add_subcommands`. Expected failures (an unknown scenario, a malformed
file, an existing output) print one line on stderr and exit with status 1;
bad arguments exit with status 2 (argparse); no traceback either way.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Sequence

__all__ = ["add_subcommands", "build_parser", "main"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 1, 2


class CommandError(Exception):
    """An expected failure of a subcommand; its message is shown as is."""


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _int_in(lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in {lo}..{hi}, got {v}")
        return v

    return parse


def _output_path(out: str, suffix: str, force: bool) -> Path:
    path = Path(out)
    if path.suffix != suffix:
        path = path.with_name(path.name + suffix)
    if path.exists() and not force:
        raise CommandError(f"{path} exists; pass --force to replace it")
    if path.is_dir():
        raise CommandError(f"{path} is a directory")
    return path


def _make_parent(path: Path) -> None:
    """Create the folder that will hold ``path``."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)


# ---------------------------------------------------------------- commands
def _cmd_record(args: argparse.Namespace) -> int:
    from sim.log import save_log
    from sim.record import record
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = _output_path(args.out, ".npz", args.force)  # fail before a long recording
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    log = record(scenario, args.seed, duration=args.duration, progress=progress, gui=args.gui)
    path = save_log(log, out, overwrite=args.force)
    print(
        f"recorded {scenario.name!r} (seed {args.seed}): {log.n_steps} steps, {log.t[-1]:.1f} s, "
        f"{log.n_observations} observations{', ' + str(log.scans.step.size) + ' lidar scans' if log.scans else ''} -> {path}"
    )
    return EXIT_OK


def _draw_log(log: "object", step: int | None, path: Path) -> int:
    import numpy as np
    from matplotlib.figure import Figure

    from sim.plotting import plot_observations, plot_robot, plot_scan, plot_trajectory, plot_world

    k = log.n_steps // 2 if step is None else step
    if not 0 <= k < log.n_steps:
        raise CommandError(f"--step must be in 0..{log.n_steps - 1}, got {k}")
    has_truth = log.has_truth
    pose_k = log.truth[k] if has_truth and np.isfinite(log.truth[k]).all() else log.dead_reckoning()[k]
    scans = log.scans
    n_panels = 2 if scans is not None and scans.step.size else 1
    fig = Figure(figsize=(7.0 * n_panels, 6.0), layout="constrained")
    axes = fig.subplots(1, n_panels, squeeze=False)[0]
    ax = axes[0]
    plot_world(ax, log)
    if has_truth:
        plot_trajectory(ax, log.truth, label="ground truth", color="k", lw=1.2)
    plot_trajectory(ax, log.dead_reckoning(), label="dead reckoning", color="#E69F00", lw=1.0)
    z, _ = log.observations(k)
    plot_observations(ax, pose_k, z)
    plot_robot(ax, pose_k, size=0.5)
    ax.set_title(f"{log.source}: {log.n_steps} steps; observations at step {k} (t = {log.t[k]:.1f} s)")
    ax.legend(loc="best", fontsize=8)
    if n_panels == 2:
        j = int(np.argmin(np.abs(scans.step - k)))
        ks = int(scans.step[j])
        pose_s = log.truth[ks] if has_truth else log.dead_reckoning()[ks]
        ax2 = axes[1]
        plot_world(ax2, log)
        plot_scan(ax2, pose_s, scans.angles, scans.ranges[j], scans.hit_id[j])
        plot_robot(ax2, pose_s, size=0.5)
        r = float(min(scans.max_range, 25.0))
        ax2.set_xlim(pose_s[0] - r, pose_s[0] + r)
        ax2.set_ylim(pose_s[1] - r, pose_s[1] + r)
        ax2.set_title(f"lidar scan at step {ks} ({scans.angles.size} beams)")
        ax2.legend(loc="upper right", fontsize=8)
    _make_parent(path)
    fig.savefig(path, dpi=110)
    return EXIT_OK


def _cmd_show(args: argparse.Namespace) -> int:
    from sim.log import load_log

    log = load_log(args.log)
    out = _output_path(args.out, ".png", True)
    _draw_log(log, args.step, out)
    print(f"drew {args.log} -> {out}")
    return EXIT_OK


def _cmd_render(args: argparse.Namespace) -> int:
    import matplotlib.image

    from sim.record import render_scenario
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = _output_path(args.out, ".png", True)
    image = render_scenario(scenario, args.width, args.height)
    _make_parent(out)
    matplotlib.image.imsave(out, image)
    print(f"rendered {scenario.name!r} ({args.width} x {args.height}) -> {out}")
    return EXIT_OK


def _guarded(prog: str, command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Run ``command``, turning expected errors into one line on stderr and exit status 1."""

    def run(args: argparse.Namespace) -> int:
        from sim.log import LogError
        from sim.scenario import ScenarioError
        from sim.world import WorldError

        try:
            return command(args)
        except (CommandError, ScenarioError, LogError, WorldError, OSError) as e:
            msg = str(e) if not isinstance(e, OSError) or not e.filename else f"{e.filename}: {e.strerror or e}"
            print(f"{prog}: error: {msg}", file=sys.stderr)
            return EXIT_ERROR
        except KeyboardInterrupt:
            print(f"{prog}: interrupted", file=sys.stderr)
            return 130

    return run


# ------------------------------------------------------------------ parser
def add_subcommands(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add the ``record``, ``show`` and ``render`` subcommands to an argparse subparsers object.

    Each subcommand sets ``func`` on the parsed namespace: call
    ``args.func(args)``; it returns the exit status (0 success, 1 an expected
    error, already reported on stderr as one line).
    """
    from sim.scenario import list_scenarios

    names = ", ".join(list_scenarios())
    rec = subparsers.add_parser(
        "record",
        help="simulate a scenario in PyBullet and save the log",
        description=f"Simulate SCENARIO in PyBullet and save the run as a log file (.npz). Shipped scenarios: {names}.",
    )
    rec.add_argument("scenario", metavar="SCENARIO", help=f"a shipped scenario ({names}) or the path of a .toml file")
    rec.add_argument("--seed", type=_int_in(0, 2**63 - 1), default=0, help="seed of the sensor noise (default: 0)")
    rec.add_argument("--out", required=True, metavar="FILE", help="output log file (.npz is appended if missing)")
    rec.add_argument("--force", action="store_true", help="replace FILE if it exists")
    rec.add_argument("--gui", action="store_true", help="show the run in the PyBullet GUI, in real time (needs a display)")
    rec.add_argument("--duration", type=_positive_float, metavar="S", help="record at most S seconds (default: the scenario's)")
    rec.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="show a progress bar (default: when stderr is a terminal)")
    rec.set_defaults(func=_guarded(rec.prog, _cmd_record))

    show = subparsers.add_parser(
        "show",
        help="plot a log: world, truth vs dead reckoning, observations, lidar scan",
        description="Plot a log: the world, ground truth and dead reckoning, the observations at one step, "
        "and the lidar scan nearest to that step if the log has scans.",
    )
    show.add_argument("log", metavar="LOG", help="a log file (.npz)")
    show.add_argument("--out", required=True, metavar="PNG", help="output picture (.png is appended if missing)")
    show.add_argument("--step", type=_int_in(0, 2**31), metavar="K", help="step whose observations are drawn (default: the middle one)")
    show.set_defaults(func=_guarded(show.prog, _cmd_show))

    ren = subparsers.add_parser(
        "render",
        help="render a 3D picture of a scenario's world (headless)",
        description="Render the world of SCENARIO with the robot at its start, seen from above at an angle "
        "(PyBullet's TinyRenderer, no display needed).",
    )
    ren.add_argument("scenario", metavar="SCENARIO", help=f"a shipped scenario ({names}) or the path of a .toml file")
    ren.add_argument("--out", required=True, metavar="PNG", help="output picture (.png is appended if missing)")
    ren.add_argument("--width", type=_int_in(16, 4096), default=960, help="width in pixels (default: 960)")
    ren.add_argument("--height", type=_int_in(16, 4096), default=640, help="height in pixels (default: 640)")
    ren.set_defaults(func=_guarded(ren.prog, _cmd_render))


def build_parser(prog: str = "python -m sim") -> argparse.ArgumentParser:
    """The argument parser of ``python -m sim``."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="The FastSLAM kit's PyBullet world: record scenarios into logs, plot logs, render worlds.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_subcommands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help or a usage error (already printed by argparse)
        return int(e.code) if isinstance(e.code, int) else EXIT_USAGE
    if getattr(args, "func", None) is None:
        parser.print_usage(sys.stderr)
        print(f"{parser.prog}: error: give a command: record, show or render (see --help)", file=sys.stderr)
        return EXIT_USAGE
    return int(args.func(args))
