"""``fastslam``: the course kit's command line (reference side).

Subcommands:
  demo     run the reference FastSLAM (records the default world if no log is given)
  record   record a scenario of the PyBullet world to a log file
  show     plot a log: world, truth vs dead reckoning, observations, a lidar scan
  render   render a picture of a scenario's 3D world
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fastslam",
        description="FastSLAM course kit: the PyBullet world, its logs and the reference filters.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run 'fastslam COMMAND --help' for the options of each command.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    d = sub.add_parser(
        "demo",
        help="run the reference FastSLAM and write metrics, a plot and an animation",
        description="Run the reference FastSLAM on a recorded PyBullet world (default: record the 'loop' scenario), "
        "a log file or a public data set; print its accuracy next to dead reckoning and write estimate.png, "
        "animation.gif, metrics.json (and the recorded log.npz) to the output folder.",
    )
    src = d.add_mutually_exclusive_group()
    src.add_argument("--scenario", default="loop", help="shipped scenario name or .toml path to record (default: loop)")
    src.add_argument("--log", help="run on this log file instead of recording")
    src.add_argument("--dataset", choices=["freiburg", "mrclam", "victoria_park"], help="run on a public data set")
    d.add_argument("--data-root", help="folder holding the data sets (default: $FASTSLAM_DATA or ../shared/data)")
    d.add_argument("--robot", type=int, default=1, help="MR.CLAM robot number 1-5 (default: 1)")
    d.add_argument("--mrclam-dataset", type=int, default=6, help="MR.CLAM data set number (default: 6)")
    d.add_argument("-M", "--particles", type=_positive_int, default=100, help="number of particles (default: 100)")
    d.add_argument("--variant", choices=["1.0", "2.0"], default="1.0", help="FastSLAM 1.0 or 2.0 (default: 1.0)")
    d.add_argument("--map", dest="map_backend", choices=["dense", "tree"], default="dense", help="map storage: dense arrays or the shared tree of lesson 2 (default: dense)")
    d.add_argument("--association", choices=["known", "ml"], default="known", help="known landmark ids, or per-particle maximum-likelihood data association (default: known)")
    d.add_argument("--seed", type=int, default=0, help="seed of the recording and of the filter (default: 0)")
    d.add_argument("--out", default="fastslam-demo", help="output folder (default: ./fastslam-demo)")
    d.add_argument("--force", action="store_true", help="write into an existing folder the demo did not make")
    d.add_argument("--gui", action="store_true", help="show the PyBullet GUI while recording (needs a display)")
    d.add_argument("--no-animation", dest="animation", action="store_false", help="skip the animation")
    d.add_argument("--frames", type=_positive_int, default=150, help="frames of the animation (default: 150)")
    d.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    try:
        from sim.cli import add_subcommands
    except ImportError:  # the world's CLI is optional for the demo
        pass
    else:
        add_subcommands(sub)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "demo":
        from solutions.demo import DemoOptions, main_demo

        fields = DemoOptions.__dataclass_fields__
        return main_demo(DemoOptions(**{k: v for k, v in vars(args).items() if k in fields}))
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
