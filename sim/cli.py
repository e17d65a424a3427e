"""Command line of the PyBullet world: ``python -m sim record | show | render``.

::

    python -m sim record loop --seed 0 --out loop-0.npz     # simulate and save a log
    python -m sim show loop-0.npz --out loop-0.png          # plot a log
    python -m sim render lidar --out lidar.png              # a 3D picture of a world

The kit's main ``fastslam`` command reuses these subcommands through
:func:`add_subcommands`, and its ``demo`` the helpers below.

Exit status (the same for ``fastslam``): 0 success; 1 bad input, a refused
overwrite or a failed step, reported as one line ``PROG COMMAND: what is
wrong`` on stderr; 2 a wrong command line (argparse's usage error); 130
interrupted (Ctrl-C, SIGINT, or SIGTERM), reported as ``PROG COMMAND:
interrupted`` and what was kept. No traceback in any of these cases.

Outputs are checked before any long work (an existing file is refused
without ``--force``; a folder, a file under a file or an unwritable folder
is refused outright) and written to a temporary name in their folder, then
renamed: an interrupted or failed command leaves no partial file, and
everything that existed before is as it was.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import tempfile
from pathlib import Path
from typing import Callable, Iterator, Sequence

__all__ = [
    "add_subcommands",
    "build_parser",
    "main",
    "CommandError",
    "Interrupted",
    "run_guarded",
    "deferred_interrupts",
    "check_output_file",
    "check_writable_folder",
    "write_atomically",
    "has_display",
    "display_problem",
    "EXIT_OK",
    "EXIT_ERROR",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

#: The longest recording ``--duration`` [s] (the scenarios' own limit).
MAX_DURATION = 7200.0


class CommandError(Exception):
    """An expected failure of a subcommand; its message is shown as is."""


class Interrupted(KeyboardInterrupt):
    """An interrupt (Ctrl-C, SIGINT, SIGTERM) that says what was kept, e.g. ``"nothing was written"``."""

    def __init__(self, kept: str = "nothing was written") -> None:
        super().__init__(kept)
        self.kept = kept


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs (a commit that must not stop half-way).

    A signal that arrives meanwhile is raised as :class:`KeyboardInterrupt`
    when the block has finished.
    """
    got: list[int] = []
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, lambda signum, frame: got.append(signum))
        except ValueError:  # not the main thread: nothing to hold
            pass
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if got:
        raise KeyboardInterrupt


def display_problem() -> str | None:
    """Why PyBullet's GUI cannot open a window here, or ``None`` if an X server answers.

    PyBullet's GUI talks to an X server (under Wayland through XWayland) and
    ends the whole process when it cannot reach one, so the server named by
    ``DISPLAY`` is probed first: its socket (``/tmp/.X11-unix/X<n>``, or
    Linux's abstract socket of that name, for ``:n``; TCP port ``6000 + n``
    for ``host:n``) must accept a connection.
    """
    display = os.environ.get("DISPLAY", "")
    if not display:
        return "DISPLAY is not set"
    host, _, rest = display.rpartition(":")
    number = rest.split(".", 1)[0]
    if not number.isdigit():
        return f"DISPLAY={display!r} is not a display name like ':0'"
    import socket

    if host in ("", "unix"):
        for address in (f"/tmp/.X11-unix/X{number}", f"\0/tmp/.X11-unix/X{number}"):
            try:
                with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                    sock.settimeout(2.0)
                    sock.connect(address)
                return None
            except OSError:
                continue
    else:
        try:
            with socket.create_connection((host, 6000 + int(number)), timeout=2.0):
                return None
        except OSError:
            pass
    return f"no X server answers on DISPLAY={display!r}"


def has_display() -> bool:
    """Whether a GUI window can be opened (an X server answers on ``DISPLAY``; see :func:`display_problem`)."""
    return display_problem() is None


def _os_message(e: OSError) -> str:
    if e.filename:
        return f"{e.filename}: {e.strerror or e}"
    return str(e)


def _error_types() -> tuple[type[BaseException], ...]:
    from sim.log import LogError
    from sim.scenario import ScenarioError
    from sim.world import WorldError

    return (CommandError, ScenarioError, LogError, WorldError, OSError)


def run_guarded(prog: str, command: Callable[[], int], kept: str = "nothing was written") -> int:
    """Run ``command()``, turning expected failures into one line on stderr and the documented exit status.

    SIGTERM is handled like Ctrl-C while the command runs. Returns 0 (or what
    ``command`` returns), 1 for a :class:`CommandError`, a malformed log,
    scenario or data set, a world that fails, an operating-system error or
    too little memory, and 130 for an interrupt. The interrupt's message says
    what was kept: the :class:`Interrupted` raised by the command, else
    ``kept`` (an interrupt before the command wrote anything).
    """
    try:
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    except ValueError:  # not the main thread
        previous = None
    expected: tuple[type[BaseException], ...] = (CommandError, OSError)
    try:
        try:
            expected = _error_types()  # imported here, where an interrupt is handled
            return int(command() or 0)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
    except KeyboardInterrupt as e:
        print(f"{prog}: interrupted; {e.kept if isinstance(e, Interrupted) else kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print(f"{prog}: out of memory (ask for less: fewer particles, a shorter run)", file=sys.stderr)
        return EXIT_ERROR
    except expected as e:
        msg = _os_message(e) if isinstance(e, OSError) else str(e)
        print(f"{prog}: {msg}", file=sys.stderr)
        return EXIT_ERROR


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and not p.is_symlink():
        p = p.parent
    return p


def check_writable_folder(folder: str | Path) -> None:
    """Check that ``folder`` exists or can be made, and that a file can be written in it.

    Raises
    ------
    CommandError
        If a part of the path is a file, or the nearest existing folder
        cannot be written (read-only, no permission).
    """
    folder = Path(folder)
    base = _existing_ancestor(folder)
    if not base.is_dir():
        raise CommandError(f"cannot write to {folder}: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".fastslam-probe-")
    except OSError as e:
        raise CommandError(f"cannot write to {folder}: folder {base} is not writable ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)


#: What a file the kit made starts with, by suffix: ``--force`` replaces only such files.
_KIT_MAGIC = {".png": (b"\x89PNG\r\n\x1a\n",), ".npz": (b"PK\x03\x04", b"PK\x05\x06")}
_KIND = {".png": "a PNG picture", ".npz": "an .npz archive"}


def check_output_file(out: str, suffix: str, force: bool) -> Path:
    """The output path for ``--out`` (``suffix`` appended if missing), checked before any work.

    Refuses an existing file unless ``force``; with ``force``, replaces only a
    file of the kind the command writes (a PNG picture, an ``.npz`` archive),
    never a folder or another file; refuses a path under a file and a folder
    that cannot be written.

    Raises
    ------
    CommandError
    """
    if not out.strip():
        raise CommandError("--out is empty; give a file name")
    given = Path(out)
    if given.is_dir():
        raise CommandError(f"--out {given} is a folder; give a file name (such as {given / ('out' + suffix)})")
    path = given if given.suffix == suffix else given.with_name(given.name + suffix)
    if path.is_dir():
        raise CommandError(f"{path} is a folder; give another --out")
    if path.exists() or path.is_symlink():
        if not force:
            raise CommandError(f"{path} exists; pass --force to replace it")
        if not path.is_file():
            raise CommandError(f"{path} exists and is not a regular file; not replacing it, even with --force")
        try:
            with open(path, "rb") as f:
                head = f.read(16)
        except OSError as e:
            raise CommandError(f"{path} exists and cannot be read ({e.strerror or e}); not replacing it") from None
        if head and not head.startswith(_KIT_MAGIC[suffix]):
            raise CommandError(f"{path} exists and is not {_KIND[suffix]}; not replacing it, even with --force")
    check_writable_folder(path.parent)
    return path


def write_atomically(path: Path, write: Callable[[Path], object], *, force: bool = False) -> Path:
    """Call ``write(tmp)`` with a temporary path beside ``path`` (same suffix), then rename it to ``path``.

    Folders missing on the way are made, and removed again (with the
    temporary file) if writing fails or is interrupted. Without ``force`` a
    file that appeared at ``path`` meanwhile is not replaced.
    """
    path = Path(path)
    made: list[Path] = []
    p = path.parent.absolute()
    while not p.exists():
        made.append(p)
        p = p.parent
    tmp = path.with_name(f".{path.stem}.part-{os.getpid()}{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        with deferred_interrupts():
            if not force and path.exists():
                raise CommandError(f"{path} appeared while this command ran; pass --force to replace it")
            tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    return path


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _duration(text: str) -> float:
    v = _positive_float(text)
    if v > MAX_DURATION:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_DURATION:g} s, got {text}")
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


def _out_arg(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file name, got an empty string")
    return text


# ---------------------------------------------------------------- commands
def check_recording(scenario: "object", duration: float | None, gui: bool) -> None:
    """Refuse, before any work, a recording that needs a display that is not there or more memory than there is.

    Raises
    ------
    CommandError
    """
    from sim.log import format_bytes, memory_available
    from sim.record import recording_memory

    problem = display_problem() if gui else None
    if problem:
        raise CommandError(f"--gui needs a display ({problem}); run without --gui")
    need, available = recording_memory(scenario, duration), memory_available()
    if need > available // 2:
        raise CommandError(
            f"recording {scenario.name!r} would need about {format_bytes(need)} of memory; "
            f"{format_bytes(available)} are available (record a shorter --duration)"
        )


def _cmd_record(args: argparse.Namespace) -> int:
    from sim.log import save_log
    from sim.record import record
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = check_output_file(args.out, ".npz", args.force)  # fail before a long recording
    check_recording(scenario, args.duration, args.gui)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    log = record(scenario, args.seed, duration=args.duration, progress=progress, gui=args.gui)
    path = write_atomically(out, lambda tmp: save_log(log, tmp, overwrite=True), force=args.force)
    print(
        f"recorded {scenario.name!r} (seed {args.seed}): {log.n_steps} steps, {log.t[-1]:.1f} s, "
        f"{log.n_observations} observations{', ' + str(log.scans.step.size) + ' lidar scans' if log.scans else ''} -> {path}"
    )
    return EXIT_OK


def _draw_log(log: "object", step: int | None) -> "object":
    """The figure of ``fastslam show``: the world, truth and dead reckoning, a step's observations, a scan."""
    import numpy as np
    from matplotlib.figure import Figure

    from sim.geometry import point_from_range_bearing
    from sim.plotting import legend_outside, plot_observations, plot_robot, plot_scan, plot_scan_fan, plot_trajectory, plot_world

    k = log.n_steps // 2 if step is None else step
    if not 0 <= k < log.n_steps:
        raise CommandError(f"--step must be in 0..{log.n_steps - 1}, got {k}")
    has_truth = log.has_truth
    dr = log.dead_reckoning()
    pose_k = log.truth[k] if has_truth and np.isfinite(log.truth[k]).all() else dr[k]
    scans = log.scans
    n_panels = 2 if scans is not None and scans.step.size else 1
    fig = Figure(figsize=(7.0 * n_panels, 6.0), layout="constrained")
    axes = fig.subplots(1, n_panels, squeeze=False)[0]
    ax = axes[0]
    plot_world(ax, log)
    if has_truth:
        plot_trajectory(ax, log.truth, label="ground truth", color="k", lw=1.2)
    plot_trajectory(ax, dr, label="dead reckoning", color="#E69F00", lw=1.0)
    z, _ = log.observations(k)
    plot_observations(ax, pose_k, z)
    plot_robot(ax, pose_k, size=0.5)
    ax.set_title(f"{log.source}: {log.n_steps} steps; observations at step {k} (t = {log.t[k]:.1f} s)")
    legend_outside(ax, "below")
    if n_panels == 2:
        j = int(np.argmin(np.abs(scans.step - k)))
        ks = int(scans.step[j])
        pose_s = log.truth[ks] if has_truth and np.isfinite(log.truth[ks]).all() else dr[ks]
        ax2 = axes[1]
        plot_world(ax2, log)
        plot_scan_fan(ax2, pose_s, scans.angles, scans.ranges[j], float(scans.max_range))
        plot_scan(ax2, pose_s, scans.angles, scans.ranges[j], None if scans.hit_id is None else scans.hit_id[j])
        plot_robot(ax2, pose_s, size=0.5)
        # Limits around what the scan reached (the returns and the sensor), not its nominal maximum range.
        ok = np.isfinite(scans.ranges[j])
        ends = point_from_range_bearing(pose_s, np.stack([scans.ranges[j][ok], scans.angles[ok]], axis=-1))
        pts = np.vstack([ends, pose_s[None, :2]])
        lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
        ax2.set_xlim(lo[0], hi[0])
        ax2.set_ylim(lo[1], hi[1])
        ax2.set_title(f"lidar scan at step {ks} ({scans.angles.size} beams)")
        legend_outside(ax2, "below")
    return fig


#: The data sets ``fastslam show --dataset`` names in its help (``sim.datasets.DATASETS``, defaults of ``load_dataset``).
SHOW_DATASETS = "freiburg, mrclam (data set 6, robot 1), victoria_park, intel_lab"


def _dataset_name(text: str) -> str:
    from sim.datasets import DATASETS

    if text not in DATASETS:
        raise argparse.ArgumentTypeError(f"unknown data set {text!r}; choose one of {', '.join(DATASETS)}")
    return text


def _cmd_show(args: argparse.Namespace) -> int:
    from sim.log import load_log

    if args.log is None and args.dataset is None:
        args.show_parser.error("the following arguments are required: LOG (or --dataset NAME)")
    if args.log is not None and args.dataset is not None:
        args.show_parser.error("give a log file (LOG) or --dataset NAME, not both")
    if args.data_root is not None and args.dataset is None:
        args.show_parser.error("--data-root applies only to --dataset")
    if args.dataset is not None:
        from sim.datasets import load_dataset

        out = check_output_file(args.out, ".png", args.force)
        log, what = load_dataset(args.dataset, args.data_root), f"the {args.dataset} data set"
    else:
        log, what = load_log(args.log), args.log
        out = check_output_file(args.out, ".png", args.force)
    fig = _draw_log(log, args.step)
    write_atomically(out, lambda tmp: fig.savefig(tmp, dpi=110, format="png"), force=args.force)
    print(f"drew {what} -> {out}")
    return EXIT_OK


def _cmd_render(args: argparse.Namespace) -> int:
    import matplotlib.image

    from sim.record import render_scenario
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = check_output_file(args.out, ".png", args.force)
    image = render_scenario(scenario, args.width, args.height)
    write_atomically(out, lambda tmp: matplotlib.image.imsave(tmp, image, format="png"), force=args.force)
    print(f"rendered {scenario.name!r} ({args.width} x {args.height}) -> {out}")
    return EXIT_OK


def _guarded(prog: str, command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """``command`` run by :func:`run_guarded` (one line on stderr and the documented exit status)."""

    def run(args: argparse.Namespace) -> int:
        return run_guarded(prog, lambda: command(args))

    return run


# ------------------------------------------------------------------ parser
def add_subcommands(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add the ``record``, ``show`` and ``render`` subcommands to an argparse subparsers object.

    Each subcommand sets ``func`` on the parsed namespace: call
    ``args.func(args)``; it returns the exit status (0 success, 1 an expected
    error, already reported on stderr as one line, 130 interrupted).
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
    rec.add_argument("--out", required=True, type=_out_arg, metavar="FILE", help="output log file (.npz is appended if missing)")
    rec.add_argument("--force", action="store_true", help="replace FILE if it exists (only an .npz archive)")
    rec.add_argument("--gui", action="store_true", help="show the run in the PyBullet GUI (needs a display; keys: space pause, +/- speed, c camera)")
    rec.add_argument("--duration", type=_duration, metavar="S", help=f"record at most S seconds, up to {MAX_DURATION:g} (default: the scenario's)")
    rec.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="show a progress bar (default: when stderr is a terminal)")
    rec.set_defaults(func=_guarded(rec.prog, _cmd_record))

    show = subparsers.add_parser(
        "show",
        help="plot a log: world, truth vs dead reckoning, observations, lidar scan",
        description="Plot a log (or a public data set, --dataset): the world, ground truth and dead reckoning, "
        "the observations at one step, and the lidar scan nearest to that step if the log has scans.",
    )
    show.add_argument("log", metavar="LOG", nargs="?", help="a log file (.npz)")
    show.add_argument("--dataset", metavar="NAME", type=_dataset_name, help=f"plot a public data set instead of a log file: {SHOW_DATASETS}")
    show.add_argument("--data-root", metavar="DIR", help="folder holding the data sets (default: $FASTSLAM_DATA or ../shared/data); with --dataset")
    show.add_argument("--out", required=True, type=_out_arg, metavar="PNG", help="output picture (.png is appended if missing)")
    show.add_argument("--force", action="store_true", help="replace PNG if it exists (only a PNG picture)")
    show.add_argument("--step", type=_int_in(0, 2**31), metavar="K", help="step whose observations are drawn (default: the middle one)")
    show.set_defaults(func=_guarded(show.prog, _cmd_show), show_parser=show)

    ren = subparsers.add_parser(
        "render",
        help="render a 3D picture of a scenario's world (headless)",
        description="Render the world of SCENARIO with the robot at its start, seen from above at an angle "
        "(PyBullet's TinyRenderer, no display needed).",
    )
    ren.add_argument("scenario", metavar="SCENARIO", help=f"a shipped scenario ({names}) or the path of a .toml file")
    ren.add_argument("--out", required=True, type=_out_arg, metavar="PNG", help="output picture (.png is appended if missing)")
    ren.add_argument("--force", action="store_true", help="replace PNG if it exists (only a PNG picture)")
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
