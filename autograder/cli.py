"""``fastslam-course``: the instructor's commands, one per step (see autograder/README.md).

    fastslam-course build     [--out course_build] [--lesson lesson1] [--log-source auto] [--timeout 120] [--force]
    fastslam-course release   [--course course_build] [--out fastslam-student-kit] [--lesson L] [--force] [--with-handouts]
    fastslam-course collect   SUBMISSIONS --lesson lesson1 [--course course_build] [--force]
    fastslam-course autograde lesson1 [--student ID ...] [--timeout S] [--jobs 1] [--memory MiB] [--force] [--no-sandbox]
    fastslam-course feedback  lesson1 [--force]
    fastslam-course export    [--out grades.csv] [--force]

Exit status (the same convention as ``fastslam``):

- 0: success;
- 1: bad input, a refused overwrite, or a failed step; the last line on
  stderr is ``fastslam-course COMMAND: <what is wrong>`` (lines before it
  may give details, such as the output of a failed nbgrader run);
- 2: a wrong command line (argparse's usage error);
- 3: ``autograde`` finished but could not grade every submission (they are
  listed on stderr);
- 130: interrupted (Ctrl-C, or SIGTERM, which is handled the same way).

Entries that ``collect`` skips are listed on stderr, one line each
(``fastslam-course collect: skipped WHERE: WHY``), also when it succeeds.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path

# The kit's modules are imported inside main(), so that Ctrl-C while they load is an interrupt like any other.

__all__ = ["main", "EXIT_OK", "EXIT_ERROR", "EXIT_USAGE", "EXIT_UNGRADED", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_UNGRADED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _number(kind, hi: float, unit: str = ""):
    """An argparse type: a finite ``kind`` (int or float) in ``(0, hi]``; anything else is a usage error."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            what = "a whole number" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if not 0 < value <= hi:
            raise argparse.ArgumentTypeError(f"must be more than 0 and at most {int(hi) if float(hi).is_integer() else hi}{unit}, got {text}")
        return value

    parse.__name__ = kind.__name__
    return parse


def _parser() -> argparse.ArgumentParser:
    from autograder.course import DEFAULT_STUDENT_TIMEOUT, DEFAULT_TIMEOUT, MAX_JOBS, MAX_TIMEOUT
    from autograder.lessons import LESSONS
    from autograder.logs import LOG_SOURCES
    from autograder.sandbox import Limits

    p = argparse.ArgumentParser(prog="fastslam-course", description="Build, release, collect, autograde and export the FastSLAM course.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def course_arg(sp):
        sp.add_argument("--course", type=Path, default=Path("course_build"), help="the course tree (default: ./course_build)")

    b = sub.add_parser("build", help="build the nbgrader course tree: instructor notebooks, logs, held-out data, release")
    b.add_argument("--out", type=Path, default=Path("course_build"), help="course tree to create (default: ./course_build)")
    b.add_argument("--lesson", action="append", choices=sorted(LESSONS), help="lesson(s) to build (default: all)")
    b.add_argument("--log-source", choices=LOG_SOURCES, default="auto", help="record logs with PyBullet or the synthetic world (default: auto)")
    b.add_argument("--timeout", type=_number(int, MAX_TIMEOUT, " s"), default=DEFAULT_TIMEOUT,
                   help=f"per-cell time limit of autograding [s], saved in the course (default {DEFAULT_TIMEOUT})")
    b.add_argument("--force", action="store_true", help="rebuild an existing course tree (submissions and grades are kept)")

    r = sub.add_parser("release", help="make the student bundle (notebooks, sim package, data) and its zip")
    course_arg(r)
    r.add_argument("--out", type=Path, default=Path("fastslam-student-kit"), help="bundle folder (default: ./fastslam-student-kit; also writes .zip)")
    r.add_argument("--lesson", action="append", help="lesson(s) to include (default: all built)")
    r.add_argument("--force", action="store_true", help="replace an existing bundle")
    r.add_argument("--with-handouts", action="store_true",
                   help="allow a lesson in one bundle with a lesson whose answers it hands out (once that one is graded)")

    c = sub.add_parser("collect", help="collect submissions: a folder of student folders, or an LMS zip / download folder")
    c.add_argument("submissions", type=Path)
    c.add_argument("--lesson", required=True, help="the lesson the submissions belong to, e.g. lesson1")
    course_arg(c)
    c.add_argument("--force", action="store_true", help="replace submissions collected before")

    a = sub.add_parser("autograde", help="autograde the collected submissions, each in its own sandboxed process")
    a.add_argument("lesson")
    course_arg(a)
    a.add_argument("--student", action="append", help="only these students (default: all collected)")
    a.add_argument("--timeout", type=_number(float, MAX_TIMEOUT, " s"), default=None,
                   help="time limit of one cell [s] (default: the one the course was built with, build --timeout)")
    a.add_argument("--student-timeout", type=_number(float, 7 * MAX_TIMEOUT, " s"), default=DEFAULT_STUDENT_TIMEOUT,
                   help=f"time limit of one whole notebook [s] (default {DEFAULT_STUDENT_TIMEOUT})")
    a.add_argument("--memory", type=_number(int, 2**20, " MiB"), default=Limits.memory_mib, help=f"memory of one submission [MiB] (default {Limits.memory_mib})")
    a.add_argument("--cpu-seconds", type=_number(int, 7 * MAX_TIMEOUT, " s"), default=Limits.cpu_seconds,
                   help=f"CPU time of one submission's process [s] (default {Limits.cpu_seconds})")
    a.add_argument("--jobs", type=_number(int, MAX_JOBS), default=1, help="submissions graded in parallel (default 1; at most one per core pays off)")
    a.add_argument("--force", action="store_true",
                   help="regrade students graded before (without it, only those whose file or grading inputs changed)")
    a.add_argument("--no-sandbox", action="store_true",
                   help="grade on a system without Landlock: student code then runs unconfined (it could read your files)")

    f = sub.add_parser("feedback", help="write one feedback page per student (without hidden test code)")
    f.add_argument("lesson")
    course_arg(f)
    f.add_argument("--force", action="store_true", help="regenerate existing feedback")

    e = sub.add_parser("export", help="write the grades CSV of the released lessons (and a per-task CSV next to it)")
    course_arg(e)
    e.add_argument("--out", type=Path, default=None, help="CSV file (default: <course>/reports/grades.csv)")
    e.add_argument("--lesson", action="append", help="lesson(s) (default: those released or with submissions)")
    e.add_argument("--force", action="store_true", help="overwrite existing CSV files")
    return p


def _terminate(signum, frame):
    """SIGTERM: stop as Ctrl-C does (the batch kills its grading processes, what finished is kept)."""
    raise KeyboardInterrupt


def _say(command: str, message: str, detail: str = "") -> None:
    for line in detail.splitlines():
        print(f"  {line}", file=sys.stderr)
    print(f"fastslam-course{' ' + command if command else ''}: {message}", file=sys.stderr)


_RESUME = {
    "build": "a new course tree was removed again; a rebuilt one is left half-built: run the same command with --force",
    "release": "the previous bundle is kept as it was",
    "collect": "students moved into submitted/ before the interrupt are collected; run the same command again (with --force to replace them)",
    "autograde": "what finished is kept; run the same command again to resume (students graded already are skipped)",
    "feedback": "run the same command again with --force",
    "export": "the previous CSV files are kept as they were",
}


def main(argv: list[str] | None = None) -> int:
    """Run one ``fastslam-course`` command; returns the exit status (see the module docstring)."""
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    words = list(sys.argv[1:] if argv is None else argv)
    command = next((w for w in words if not w.startswith("-")), "")
    previous = signal.signal(signal.SIGTERM, _terminate) if _main_thread() else None
    try:
        args = _parser().parse_args(argv)
        command = args.command
        from autograder.course import CourseError

        try:
            return _run(args)
        except CourseError as e:
            lines = str(e).splitlines() or ["failed"]
            detail = "\n".join([*lines[1:], e.detail] if e.detail else lines[1:])
            _say(command, lines[0], detail)
            return EXIT_ERROR
    except KeyboardInterrupt:
        print(file=sys.stderr)
        _say(command, f"interrupted; {_RESUME.get(command, 'nothing was done')}")
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _run(args) -> int:
    from autograder import course
    from autograder.sandbox import Limits

    if args.command == "build":
        out = course.build(args.out, args.lesson, force=args.force, log_source=args.log_source, timeout=args.timeout)
        print(f"course tree: {out}  (instructor notebooks in source/, student notebooks in release/)")
    elif args.command == "release":
        out = course.release_bundle(args.course, args.out, args.lesson, force=args.force, with_handouts=args.with_handouts)
        print(f"student bundle: {out}/ and {course.bundle_zip(out)}")
        from autograder.lessons import get_lesson, hands_out

        for name in dict.fromkeys(args.lesson or []):
            if given := hands_out(get_lesson(name)):
                print(f"note: {name} hands out the answers of {', '.join(given)}: give it out only after their deadline")
    elif args.command == "collect":
        from autograder.collect import shown

        res = course.collect(args.course, args.submissions, args.lesson, force=args.force)
        replaced = f" ({len(res.replaced)} replaced: {', '.join(res.replaced)})" if res.replaced else ""
        print(f"collected {len(res.students)} submission(s) into {args.course / 'submitted'}: {', '.join(res.students)}{replaced}")
        for where, why in res.skipped:
            _say("collect", f"skipped {shown(where)}: {why}")
    elif args.command == "autograde":
        limits = Limits(memory_mib=args.memory, cpu_seconds=args.cpu_seconds)
        results = course.autograde(args.course, args.lesson, args.student, force=args.force, timeout=args.timeout,
                                   student_timeout=args.student_timeout, jobs=args.jobs, limits=limits,
                                   confine=not args.no_sandbox)
        failed = [r for r in results if not r.ok]
        print(f"graded {len(results) - len(failed)} of {len(results)} submission(s)")
        if failed:
            for r in failed:
                print(f"  {r.student}: {r.message}", file=sys.stderr)
            _say("autograde", f"could not grade {len(failed)} of {len(results)} submission(s): " + ", ".join(r.student for r in failed))
            return EXIT_UNGRADED
    elif args.command == "feedback":
        pages = course.feedback(args.course, args.lesson, force=args.force)
        print(f"{len(pages)} feedback page(s) in {args.course / 'feedback'}")
    elif args.command == "export":
        out = args.out or (args.course / "reports" / "grades.csv")
        res = course.export(args.course, out, args.lesson, force=args.force)
        print(f"grades: {res.grades} ({', '.join(res.lessons)})\nper task: {res.by_task}")
        if res.left_out:
            print(f"left out {', '.join(res.left_out)}: never released (`fastslam-course release`) and no submissions "
                  "(--lesson NAME exports one anyway)")
        for lesson, students in res.blank.items():
            line = f"{lesson}: blank scores, not 0, for {len(students)} student(s) without a graded submission: {_some(students)}"
            if waiting := res.ungraded.get(lesson):
                line += f"; collected but not graded: {_some(waiting)} (`fastslam-course autograde {lesson}`, or see its log)"
            print(line)
    return EXIT_OK


def _some(names: list[str], n: int = 5) -> str:
    """The first ``n`` of ``names``, and how many more."""
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


if __name__ == "__main__":
    sys.exit(main())
