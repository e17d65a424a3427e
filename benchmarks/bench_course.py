"""Benchmark of the course pipeline: build, lesson run time and autograding time of one submission.

    python benchmarks/bench_course.py [--lesson lesson1 ...] [--course DIR] [--log-source auto|pybullet|synthetic]

Builds a course tree of the lessons (default: all) in a temporary folder (or
uses ``--course``), then prints, per lesson,

- the build time of the lesson (recordings, calibration, nbgrader), from the
  build's own report;
- the wall time of executing the instructor version of each lesson top to
  bottom (solutions filled in, every demonstration, animation and
  experiment), as a student's run would take;
- the wall time of ``fastslam-course autograde`` for one submission (the
  instructor notebook handed in as student ``bench``), one process.

The table goes into ``benchmarks/RESULTS.md`` (section ``course``, see
``benchmarks/results.py``).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from results import record

from autograder.lessons import LESSONS


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "autograder.cli", *args], capture_output=True, text=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lesson", action="append", choices=sorted(LESSONS), help="lesson(s) to measure (default: all)")
    ap.add_argument("--course", type=Path, default=None, help="an existing course tree (default: build a fresh one)")
    ap.add_argument("--log-source", default="auto")
    args = ap.parse_args()
    lessons = [LESSONS[name] for name in (args.lesson or LESSONS)]
    tmp = Path(tempfile.mkdtemp(prefix="bench_course_"))
    rows, head = [], ""
    try:
        root = args.course
        build_s: dict[str, float] = {}
        if root is None:
            root = tmp / "course"
            t0 = time.perf_counter()
            cmd = ["build", "--out", str(root), "--log-source", args.log_source]
            for lesson in lessons:
                cmd += ["--lesson", lesson.name]
            p = cli(*cmd)
            if p.returncode != 0:
                print(p.stderr, file=sys.stderr)
                return 1
            total = time.perf_counter() - t0
            built = [line.strip() for line in p.stdout.splitlines() if line.strip().startswith("built ")]
            print(f"build of {len(built)} lesson(s): {total:.1f} s")
            sources = set()
            for line in built:
                print(f"  {line}")
                m = re.match(r"built (\S+) .* in ([0-9.]+) s, logs from (\S+)", line)
                if m:
                    build_s[m.group(1)] = float(m.group(2))
                    sources.add(m.group(3))
            head = f"Build of {len(built)} lesson(s), logs from {', '.join(sorted(sources))}: {total:.1f} s.\n\n"
        for lesson in lessons:
            src = root / "source" / lesson.name / f"{lesson.notebook}.ipynb"
            nb = nbformat.read(src, as_version=4)
            t0 = time.perf_counter()
            NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(src.parent)}}).execute()
            lesson_s = time.perf_counter() - t0
            print(f"{lesson.name}: instructor notebook top to bottom: {lesson_s:.1f} s (target < 60 s)")

            subs = tmp / "subs" / lesson.name / "bench"
            subs.mkdir(parents=True)
            shutil.copy(src, subs / src.name)
            p = cli("collect", str(subs.parent), "--lesson", lesson.name, "--course", str(root), "--force")
            if p.returncode != 0:
                print(p.stderr, file=sys.stderr)
                return 1
            t0 = time.perf_counter()
            p = cli("autograde", lesson.name, "--course", str(root), "--student", "bench", "--force")
            grade_s = time.perf_counter() - t0
            line = next((l.strip() for l in p.stdout.splitlines() if l.strip().startswith("bench")), p.stdout.strip())
            print(f"{lesson.name}: autograding one submission: {grade_s:.1f} s (target < 60 s)   [{line}]")
            score = line.split()[1] if line.startswith("bench") and len(line.split()) > 1 else "-"
            build = f"{build_s[lesson.name]:.1f}" if lesson.name in build_s else "-"
            rows.append(f"| {lesson.name} | {build} | {lesson_s:.1f} | {grade_s:.1f} | {score} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    record(
        "course",
        "Course pipeline: build, instructor notebook top to bottom, autograding one submission",
        head
        + "Targets: a lesson runs top to bottom in about a minute; one submission grades in under a minute.\n\n"
        "| lesson | build [s] | notebook top to bottom [s] | autograding one submission [s] | score |\n"
        "|---|---|---|---|---|\n" + "\n".join(rows),
        argv=sys.argv,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
