"""Benchmark of the course pipeline: lesson run time and autograding time of one submission.

    python benchmarks/bench_course.py [--course DIR] [--log-source auto|pybullet|synthetic]

Builds a course tree in a temporary folder (or uses ``--course``), then prints

- the wall time of executing the instructor version of each lesson top to
  bottom (solutions filled in, every demonstration, animation and
  experiment), as a student's run would take;
- the wall time of ``fastslam-course autograde`` for one submission (the
  instructor notebook handed in as student ``bench``), one process, idle machine.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

from autograder.lessons import LESSONS


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "autograder.cli", *args], capture_output=True, text=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--course", type=Path, default=None, help="an existing course tree (default: build a fresh one)")
    ap.add_argument("--log-source", default="auto")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_course_"))
    try:
        root = args.course
        if root is None:
            root = tmp / "course"
            t0 = time.perf_counter()
            p = cli("build", "--out", str(root), "--log-source", args.log_source)
            if p.returncode != 0:
                print(p.stderr, file=sys.stderr)
                return 1
            built = [line.strip() for line in p.stdout.splitlines() if line.strip().startswith("built ")]
            print(f"build of {len(built)} lesson(s): {time.perf_counter() - t0:.1f} s")
            for line in built:
                print(f"  {line}")
        for lesson in LESSONS.values():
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
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
