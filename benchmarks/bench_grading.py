"""Benchmark of batch autograding: many correct submissions, graded in parallel and sandboxed.

    python benchmarks/bench_grading.py [--lesson lesson1] [--submissions 200] [--jobs 2] [--course DIR]
    python benchmarks/bench_grading.py --lesson all --submissions 6     # cost per submission of every lesson

Builds a course tree in a temporary folder (or uses ``--course``), hands in
the instructor notebook (every task solved) as ``--submissions`` students,
collects them and runs ``fastslam-course autograde LESSON --jobs N``. Prints
the wall time of the batch, the cost per submission (wall time x jobs /
submissions, i.e. CPU-seconds of the machine per notebook) and checks that
every submission got full automatic marks. The target of issue 8: 200
lesson 1 submissions in under 10 minutes with ``--jobs 2`` on 2 cores.

The table goes into ``benchmarks/RESULTS.md`` (section ``grading.LESSON``,
``grading.all`` for ``--lesson all``; see ``benchmarks/results.py``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from autograder.lessons import LESSONS
from bench_course import cli
from results import record


def bench(root: Path, lesson: str, n: int, jobs: int, tmp: Path) -> dict:
    les = LESSONS[lesson]
    subs = tmp / f"subs_{lesson}"
    src = root / "source" / lesson / f"{les.notebook}.ipynb"
    students = [f"bench{i:04d}" for i in range(n)]
    for student in students:
        d = subs / student
        d.mkdir(parents=True)
        shutil.copy(src, d / f"{les.notebook}.ipynb")
    p = cli("collect", str(subs), "--lesson", lesson, "--course", str(root), "--force")
    if p.returncode != 0:
        raise SystemExit(f"collect failed: {p.stderr}")
    only = [a for s in students for a in ("--student", s)]  # a reused course may hold other students
    t0 = time.perf_counter()
    p = cli("autograde", lesson, "--course", str(root), "--jobs", str(jobs), "--force", *only)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"autograde failed (exit {p.returncode}):\n{p.stderr[-2000:]}")
    lines = [line.split() for line in p.stdout.splitlines() if line.split() and line.split()[0] in students]
    scores = [line[1] for line in lines]
    full = sum(1 for s in scores if s.split("/")[0] == _auto_max(root, lesson))
    per = [float(line[2]) for line in lines]
    return {"lesson": lesson, "n": n, "jobs": jobs, "wall": wall, "cost": wall * jobs / n, "full": full,
            "mean_one": sum(per) / len(per) if per else float("nan"), "scores": sorted(set(scores))}


def _auto_max(root: Path, lesson: str) -> str:
    import importlib

    import nbformat

    les = LESSONS[lesson]
    nb = nbformat.read(root / "release" / lesson / f"{les.notebook}.ipynb", as_version=4)
    pts = sum(float(c.metadata.get("nbgrader", {}).get("points", 0)) for c in nb.cells
              if c.metadata.get("nbgrader", {}).get("grade") and c.cell_type == "code" and not c.metadata["nbgrader"].get("solution"))
    importlib.invalidate_caches()
    return f"{pts:g}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lesson", default="lesson1", help="a lesson, or 'all' (default lesson1)")
    ap.add_argument("--submissions", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--course", type=Path, default=None, help="an existing course tree (default: build a fresh one)")
    ap.add_argument("--log-source", default="auto")
    args = ap.parse_args()
    lessons = list(LESSONS) if args.lesson == "all" else [args.lesson]
    tmp = Path(tempfile.mkdtemp(prefix="bench_grading_"))
    head, rows = "", []
    try:
        root = args.course
        if root is None:
            root = tmp / "course"
            t0 = time.perf_counter()
            build = ["build", "--out", str(root), "--log-source", args.log_source]
            for name in lessons:
                build += ["--lesson", name]
            p = cli(*build)
            if p.returncode != 0:
                print(p.stderr, file=sys.stderr)
                return 1
            print(f"build: {time.perf_counter() - t0:.1f} s")
            head = f"Build of {', '.join(lessons)}: {time.perf_counter() - t0:.1f} s.\n\n"
        print(f"{'lesson':8} {'subs':>5} {'jobs':>4} {'batch wall':>11} {'cost/sub':>9} {'one (wall)':>11} {'full marks':>11}")
        ok = True
        for name in lessons:
            r = bench(root, name, args.submissions, args.jobs, tmp)
            ok &= r["full"] == r["n"]
            print(f"{name:8} {r['n']:5d} {r['jobs']:4d} {r['wall']:9.1f} s {r['cost']:7.2f} s {r['mean_one']:9.2f} s "
                  f"{r['full']:5d}/{r['n']:<5d} scores {', '.join(r['scores'])}")
            rows.append(f"| {name} | {r['n']} | {r['jobs']} | {r['wall']:.1f} | {r['cost']:.2f} | {r['mean_one']:.2f} | "
                        f"{r['full']}/{r['n']} | {', '.join(r['scores'])} |")
        record(
            f"grading.{args.lesson}",
            f"Batch autograding ({args.lesson}): correct submissions, sandboxed, in parallel",
            head + "Cost per submission = batch wall time x jobs / submissions (CPU-seconds of the machine per notebook); "
            "one (wall) = mean time of one submission.\n\n"
            "| lesson | submissions | jobs | batch wall [s] | cost per submission [s] | one (wall) [s] | full marks | scores |\n"
            "|---|---|---|---|---|---|---|---|\n" + "\n".join(rows),
            argv=sys.argv,
        )
        return 0 if ok else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
