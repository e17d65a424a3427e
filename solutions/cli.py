"""``fastslam``: the course kit's command line (reference side).

Subcommands:
  demo     run the reference FastSLAM (records the default world if no log is given)
  record   record a scenario of the PyBullet world to a log file
  show     plot a log: world, truth vs dead reckoning, observations, a lidar scan
  render   render a picture of a scenario's 3D world
  export-html  a lesson notebook as one HTML page that works offline (math typeset, no network)

Exit status, the same for every subcommand (and for ``fastslam-course``):
0 success; 1 bad input, a refused overwrite or a failed step, with one line
``fastslam COMMAND: what is wrong`` on stderr; 2 a wrong command line
(argparse's usage error); 130 interrupted (Ctrl-C, SIGINT or SIGTERM),
printing ``fastslam COMMAND: interrupted`` and what was kept.
"""

from __future__ import annotations

import argparse
import signal
import sys

__all__ = ["main", "build_parser", "kept_message"]

#: Bounds of the demo's numeric options (``-M`` is bounded by a memory estimate instead).
MAX_FRAMES = 2000
MAX_SEED = 2**63 - 1
MRCLAM_DATASETS = range(1, 10)
MRCLAM_ROBOTS = range(1, 6)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fastslam",
        description="FastSLAM course kit: the PyBullet world, its logs and the reference filters.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run 'fastslam COMMAND --help' for the options of each command. Exit status: 0 success, "
        "1 bad input or a failed step (one line on stderr), 2 a wrong command line, 130 interrupted.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    d = sub.add_parser(
        "demo",
        help="run the reference FastSLAM and write metrics, a plot and an animation",
        description="Run the reference FastSLAM on a recorded PyBullet world (default: record the 'loop' scenario), "
        "a log file or a public data set; print its accuracy next to dead reckoning and write estimate.png, "
        "animation.gif, metrics.json (and the recorded log.npz) to the output folder. The folder is written "
        "only when the run has finished: an interrupted or failed demo leaves it as it was.",
    )
    src = d.add_mutually_exclusive_group()
    src.add_argument("--scenario", default="loop", help="shipped scenario name or .toml path to record (default: loop)")
    src.add_argument("--log", help="run on this log file instead of recording")
    src.add_argument("--dataset", choices=["freiburg", "mrclam", "victoria_park"], help="run on a public data set")
    d.add_argument("--data-root", help="folder holding the data sets (default: $FASTSLAM_DATA or ../shared/data); with --dataset")
    d.add_argument("--robot", type=_int_in(MRCLAM_ROBOTS.start, MRCLAM_ROBOTS.stop - 1), default=None,
                   help="MR.CLAM robot number 1-5 (default: 1); with --dataset mrclam")
    d.add_argument("--mrclam-dataset", type=_int_in(MRCLAM_DATASETS.start, MRCLAM_DATASETS.stop - 1), default=None,
                   help="MR.CLAM data set number 1-9 (default: 6); with --dataset mrclam")
    d.add_argument("-M", "--particles", type=_positive_int, default=100,
                   help="number of particles (default: 100; refused if the run would not fit in memory)")
    d.add_argument("--variant", choices=["1.0", "2.0"], default="1.0", help="FastSLAM 1.0 or 2.0 (default: 1.0)")
    d.add_argument("--map", dest="map_backend", choices=["dense", "tree"], default="dense", help="map storage: dense arrays or the shared tree of lesson 2 (default: dense)")
    d.add_argument("--association", choices=["known", "ml"], default="known", help="known landmark ids, or per-particle maximum-likelihood data association (default: known)")
    d.add_argument("--seed", type=_int_in(0, MAX_SEED), default=0, help="seed of the recording and of the filter (default: 0)")
    d.add_argument("--out", default="fastslam-demo", type=_nonempty, help="output folder (default: ./fastslam-demo)")
    d.add_argument("--force", action="store_true", help="write into an existing folder the demo did not make (only the demo's own files are replaced)")
    d.add_argument("--gui", action="store_true",
                   help="run the filter live in the PyBullet GUI while recording: rays, particles, landmark estimates, paths "
                   "(needs a display; keys in the window: space pause, +/- speed, c camera)")
    d.add_argument("--window", type=_window_size, default=None, metavar="WxH",
                   help="size of the GUI window in pixels (default: 1280x720); with --gui")
    d.add_argument("--speed", type=_speed, default=None,
                   help="speed factor at the start: 0.25, 0.5, 1, 2, 4, 8, 16 or max (default: 1, real time); with --gui")
    d.add_argument("--camera", choices=["follow", "above", "top", "free"], default=None,
                   help="camera at the start: close behind the robot, straight down on the robot, top-down on the "
                   "whole world, or free (default: follow); with --gui")
    d.add_argument("--no-hold", dest="hold", action="store_false",
                   help="close the GUI as soon as the recording ends (default: keep the final view until space is pressed)")
    d.add_argument("--no-animation", dest="animation", action="store_false", help="skip the animation")
    d.add_argument("--frames", type=_int_in(1, MAX_FRAMES), default=None, help=f"frames of the animation, 1-{MAX_FRAMES} (default: 150)")
    d.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    d.add_argument("--tum", action="store_true",
                   help="also write the estimated path and the ground truth as TUM trajectories (estimate.tum, truth.tum), e.g. for evo")
    d.set_defaults(demo_parser=d)
    try:
        from sim.cli import add_subcommands
    except ImportError:  # the world's CLI is optional for the demo
        pass
    else:
        add_subcommands(sub)
    from sim.course.export import add_subcommand as add_export_html

    add_export_html(sub)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _int_in(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer in {lo}..{hi}, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in {lo}..{hi}, got {value}")
        return value

    return parse


def _window_size(text: str) -> tuple[int, int]:
    from sim.world import check_window

    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels like 1280x720, got {text!r}") from None
    try:
        return check_window((width, height))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _speed(text: str) -> float:
    from sim.live import SPEEDS

    try:
        value = float("inf") if text.strip().lower() == "max" else float(text)
    except ValueError:
        value = float("nan")
    if value not in SPEEDS:
        allowed = ", ".join("max" if v == float("inf") else f"{v:g}" for v in SPEEDS)
        raise argparse.ArgumentTypeError(f"expected one of {allowed}, got {text!r}")
    return value


def _nonempty(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder name, got an empty string")
    return text


def _demo_options(args: argparse.Namespace) -> dict:
    """The demo's options (the fields of :class:`solutions.demo.DemoOptions`), refusing (as a usage error,
    exit status 2) options that the chosen source would ignore."""
    demo = args.demo_parser
    if args.dataset != "mrclam":
        for flag, value in (("--robot", args.robot), ("--mrclam-dataset", args.mrclam_dataset)):
            if value is not None:
                demo.error(f"{flag} applies only to --dataset mrclam")
    if args.data_root is not None and args.dataset is None:
        demo.error("--data-root applies only to --dataset")
    if args.gui and (args.log is not None or args.dataset is not None):
        demo.error("--gui shows a recording; it does nothing with --log or --dataset")
    if not args.gui:
        for flag, given in (("--window", args.window is not None), ("--speed", args.speed is not None),
                            ("--camera", args.camera is not None), ("--no-hold", not args.hold)):
            if given:
                demo.error(f"{flag} sets the live GUI; it does nothing without --gui")
    if args.frames is not None and not args.animation:
        demo.error("--frames sets the animation's frames; it does nothing with --no-animation")
    values = {
        **vars(args),
        "robot": 1 if args.robot is None else args.robot,
        "mrclam_dataset": 6 if args.mrclam_dataset is None else args.mrclam_dataset,
        "frames": 150 if args.frames is None else args.frames,
    }
    for name in ("command", "func", "demo_parser"):
        values.pop(name, None)
    for name in ("window", "speed", "camera"):  # not given: the demo's defaults
        if values[name] is None:
            del values[name]
    return values


def _run_demo(values: dict) -> int:
    """``fastslam demo``: the demo's modules are imported inside the guard, so an early interrupt is reported as the demo's."""
    from sim.cli import run_guarded

    def run() -> int:
        from solutions.demo import DemoOptions, run_demo

        run_demo(DemoOptions(**values))
        return 0

    return run_guarded("fastslam demo", run, kept_message(values["out"]))


def kept_message(out: str) -> str:
    """What an interrupted demo leaves behind: its output folder as it was, or no folder at all."""
    from pathlib import Path

    return f"{out} was left as it was" if Path(out).is_dir() else f"nothing was written ({out} was not made)"


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run ``fastslam``; return the exit status (see the module docstring).

    SIGTERM is handled like Ctrl-C from the start, so that an interrupt while
    the command is still starting up is reported as such too.
    """
    try:
        signal.signal(signal.SIGTERM, _interrupt)
    except ValueError:  # not the main thread
        pass
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command == "demo":
            return _run_demo(_demo_options(args))
        return int(args.func(args) or 0)
    except KeyboardInterrupt:  # while starting up, before the command's own guard
        words = sys.argv[1:] if argv is None else list(argv)
        command = next((w for w in words if not w.startswith("-")), "")
        prog = f"fastslam {command}" if command in ("demo", "record", "show", "render", "export-html") else "fastslam"
        print(f"{prog}: interrupted; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
