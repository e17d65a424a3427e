"""``fastslam-course``: the instructor's commands, one per step (see autograder/README.md).

    fastslam-course build     [--out course_build] [--lesson lesson1] [--log-source auto] [--force]
    fastslam-course release   [--course course_build] [--out fastslam-student-kit] [--lesson L] [--force] [--with-handouts]
    fastslam-course collect   SUBMISSIONS --lesson lesson1 [--course course_build] [--force]
    fastslam-course autograde lesson1 [--student ID ...] [--timeout 120] [--jobs 1] [--memory MiB] [--force] [--no-sandbox]
    fastslam-course feedback  lesson1 [--force]
    fastslam-course export    [--out grades.csv] [--force]

Exit status: 0 on success, 1 on bad input or a failed step (with a message
on stderr), 2 when autograding finished but some submissions could not be
graded at all (they are listed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from autograder.course import DEFAULT_STUDENT_TIMEOUT, DEFAULT_TIMEOUT, CourseError
from autograder.lessons import LESSONS
from autograder.logs import LOG_SOURCES
from autograder.sandbox import Limits

__all__ = ["main"]


def _positive(kind):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return value

    parse.__name__ = kind.__name__
    return parse


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fastslam-course", description="Build, release, collect, autograde and export the FastSLAM course.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def course_arg(sp):
        sp.add_argument("--course", type=Path, default=Path("course_build"), help="the course tree (default: ./course_build)")

    b = sub.add_parser("build", help="build the nbgrader course tree: instructor notebooks, logs, held-out data, release")
    b.add_argument("--out", type=Path, default=Path("course_build"), help="course tree to create (default: ./course_build)")
    b.add_argument("--lesson", action="append", choices=sorted(LESSONS), help="lesson(s) to build (default: all)")
    b.add_argument("--log-source", choices=LOG_SOURCES, default="auto", help="record logs with PyBullet or the synthetic world (default: auto)")
    b.add_argument("--timeout", type=int, default=DEFAULT_TIMEOUT, help=f"per-cell time limit of autograding [s] (default {DEFAULT_TIMEOUT})")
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
    a.add_argument("--timeout", type=_positive(float), default=None, help="time limit of one cell [s] (default: the course's, 120)")
    a.add_argument("--student-timeout", type=_positive(float), default=DEFAULT_STUDENT_TIMEOUT,
                   help=f"time limit of one whole notebook [s] (default {DEFAULT_STUDENT_TIMEOUT})")
    a.add_argument("--memory", type=_positive(int), default=Limits.memory_mib, help=f"memory of one submission [MiB] (default {Limits.memory_mib})")
    a.add_argument("--cpu-seconds", type=_positive(int), default=Limits.cpu_seconds,
                   help=f"CPU time of one submission's process [s] (default {Limits.cpu_seconds})")
    a.add_argument("--jobs", type=_positive(int), default=1, help="submissions graded in parallel (default 1; at most one per core pays off)")
    a.add_argument("--force", action="store_true", help="regrade students graded before (even if their file did not change)")
    a.add_argument("--no-sandbox", action="store_true",
                   help="grade on a system without Landlock: student code then runs unconfined (it could read your files)")

    f = sub.add_parser("feedback", help="write one feedback page per student (without hidden test code)")
    f.add_argument("lesson")
    course_arg(f)
    f.add_argument("--force", action="store_true", help="regenerate existing feedback")

    e = sub.add_parser("export", help="write the grades CSV (and a per-task CSV next to it)")
    course_arg(e)
    e.add_argument("--out", type=Path, default=None, help="CSV file (default: <course>/reports/grades.csv)")
    e.add_argument("--lesson", action="append", help="lesson(s) (default: all built)")
    e.add_argument("--force", action="store_true", help="overwrite existing CSV files")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from autograder import course

    try:
        if args.command == "build":
            out = course.build(args.out, args.lesson, force=args.force, log_source=args.log_source, timeout=args.timeout)
            print(f"course tree: {out}  (instructor notebooks in source/, student notebooks in release/)")
        elif args.command == "release":
            out = course.release_bundle(args.course, args.out, args.lesson, force=args.force, with_handouts=args.with_handouts)
            print(f"student bundle: {out}/ and {out.with_suffix('.zip')}")
            from autograder.lessons import get_lesson, hands_out

            for name in args.lesson or []:
                if given := hands_out(get_lesson(name)):
                    print(f"note: {name} hands out the answers of {', '.join(given)}: give it out only after their deadline")
        elif args.command == "collect":
            res = course.collect(args.course, args.submissions, args.lesson, force=args.force)
            print(f"collected {len(res.students)} submission(s) into {args.course / 'submitted'}: {', '.join(res.students) or '-'}")
            for s in res.skipped:
                print(f"  skipped: {s}")
        elif args.command == "autograde":
            limits = Limits(memory_mib=args.memory, cpu_seconds=args.cpu_seconds)
            results = course.autograde(args.course, args.lesson, args.student, force=args.force, timeout=args.timeout,
                                       student_timeout=args.student_timeout, jobs=args.jobs, limits=limits,
                                       confine=not args.no_sandbox)
            failed = [r for r in results if not r.ok]
            print(f"graded {len(results) - len(failed)} of {len(results)} submission(s)")
            if failed:
                print("could not grade: " + ", ".join(r.student for r in failed), file=sys.stderr)
                return 2
        elif args.command == "feedback":
            pages = course.feedback(args.course, args.lesson, force=args.force)
            print(f"{len(pages)} feedback page(s) in {args.course / 'feedback'}")
        elif args.command == "export":
            out = args.out or (args.course / "reports" / "grades.csv")
            a, b = course.export(args.course, out, args.lesson, force=args.force)
            print(f"grades: {a}\nper task: {b}")
    except CourseError as e:
        print(f"fastslam-course {args.command}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        again = " ".join(a for a in (argv if argv is not None else sys.argv[1:]) if a != "--force")
        print(f"\nfastslam-course {args.command}: interrupted. What finished is kept; run `fastslam-course {again}` "
              "to resume (students graded already are skipped).", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
