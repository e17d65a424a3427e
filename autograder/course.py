"""The instructor's pipeline: build, release, collect, autograde, feedback, export.

Every step works on a *course tree* (default ``./course_build``), an nbgrader
course directory that is build output and never committed::

    course_build/
      course.json              manifest: lessons, log source, versions
      nbgrader_config.py       time limits, feedback without hidden tests, ...
      gradebook.db             nbgrader's database (created by the build)
      source/<lesson>/         instructor notebooks (with solutions) + data/
      release/<lesson>/        student notebooks (stubs, public checks) + data/
      autograder_data/<lesson>/held-out logs and accuracy bounds (never released)
      submitted/<student>/<lesson>/   collected submissions
      autograded/, feedback/   nbgrader's outputs
      reports/                 grades CSVs and per-student autograde logs

nbgrader runs in a subprocess with the course tree as working directory, one
process per student for autograding, so a broken submission cannot stop the
batch. Nothing the instructor already has is replaced without ``force``.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import importlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import nbformat

from autograder.batch import GradeResult
from autograder.checks import COURSE_ROOT_ENV, MANIFEST
from autograder.lessons import LESSONS, Lesson, get_lesson, hands_out
from autograder.logs import record_log, resolve_source
from autograder.notebooks import build_notebook
from autograder.sandbox import Limits
from sim.log import save_log

__all__ = [
    "CourseError",
    "build",
    "release_bundle",
    "collect",
    "autograde",
    "feedback",
    "export",
    "DEFAULT_TIMEOUT",
]

#: Per-cell time limit [s] of autograding. The slowest cell of a correct
#: submission takes a few seconds; calls into student code inside the checks
#: have their own, shorter limits (see :func:`sim.checks.call`).
DEFAULT_TIMEOUT = 120
#: Time limit [s] of one student's whole autograding process.
DEFAULT_STUDENT_TIMEOUT = 900

REPO = Path(__file__).resolve().parents[1]


class CourseError(RuntimeError):
    """A course step cannot run; the message says why and what to do."""


# ------------------------------------------------------------------ helpers
def _nbgrader(root: Path, *args: str, timeout: float | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "nbgrader", *args]
    full_env = {**os.environ, COURSE_ROOT_ENV: str(root.resolve()), **(env or {})}
    # nbgrader runs tools (alembic) of its environment by name: put that environment first on PATH.
    full_env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), full_env.get("PATH", "")])
    full_env.pop("JPY_PARENT_PID", None)
    return subprocess.run(cmd, cwd=root, env=full_env, capture_output=True, text=True, timeout=timeout)


def _check_run(proc: subprocess.CompletedProcess, what: str) -> None:
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
        raise CourseError(f"{what} failed (exit {proc.returncode}):\n{tail}")


def _course(root: Path) -> dict:
    manifest = root / MANIFEST
    if not manifest.is_file():
        raise CourseError(f"{root} is not a built course tree (no {MANIFEST}); run `fastslam-course build --out {root}` first")
    return json.loads(manifest.read_text())


def _lessons(names: list[str] | None, built: dict | None = None) -> list[Lesson]:
    try:
        lessons = [get_lesson(n) for n in (names or list(LESSONS))]
    except ValueError as e:
        raise CourseError(str(e)) from None
    if built is not None:
        missing = [l.name for l in lessons if l.name not in built["lessons"]]
        if missing:
            raise CourseError(f"lesson(s) {', '.join(missing)} are not in this course tree; build them first")
    return lessons


CONFIG = '''\
# nbgrader configuration of the FastSLAM course tree (written by `fastslam-course build`).
from nbgrader.preprocessors import ClearHiddenTests, GetGrades
from nbconvert.preprocessors import CSSHTMLHeaderPreprocessor

c = get_config()  # noqa: F821
c.CourseDirectory.course_id = "fastslam"
c.CourseDirectory.assignment_id = ""
# Per-cell time limit: a correct submission's slowest cell needs a few seconds.
c.Execute.timeout = {timeout}
c.Execute.interrupt_on_timeout = True
# A deleted test cell is not restored: its test scores zero.
c.OverwriteCells.add_missing_cells = False
# Feedback shows results and messages, never the hidden test code.
c.GenerateFeedback.preprocessors = [GetGrades, ClearHiddenTests, CSSHTMLHeaderPreprocessor]
# LMS downloads: the kit's collector understands "<student>_..._<notebook>.ipynb" and "<student>/<notebook>.ipynb".
c.ZipCollectApp.collector_plugin = "autograder.collect.SubmissionCollector"
c.SubmissionCollector.notebooks = {notebooks!r}
'''


def _write_config(root: Path, timeout: int) -> None:
    notebooks = sorted(l.notebook for l in LESSONS.values())
    (root / "nbgrader_config.py").write_text(CONFIG.format(timeout=int(timeout), notebooks=notebooks))


# -------------------------------------------------------------------- build
def build(
    out: Path,
    lessons: list[str] | None = None,
    *,
    force: bool = False,
    log_source: str = "auto",
    timeout: int = DEFAULT_TIMEOUT,
    progress=print,
) -> Path:
    """Build the course tree: instructor notebooks, logs, held-out data, and the release.

    With ``force``, an existing tree's source, release and grading data are
    rebuilt; submissions, grades and feedback are kept.
    """
    out = Path(out)
    lessons_ = _lessons(lessons)
    if (out / MANIFEST).exists() and not force:
        raise CourseError(f"{out} already holds a built course; pass --force to rebuild it (submissions and grades are kept)")
    if out.exists() and not (out / MANIFEST).exists() and any(out.iterdir()):
        raise CourseError(f"{out} exists and is not a course tree; choose another --out or empty it")
    try:
        source = resolve_source(log_source)
    except ValueError as e:
        raise CourseError(str(e)) from None
    out.mkdir(parents=True, exist_ok=True)
    _write_config(out, timeout)
    for lesson in lessons_:
        _checks(lesson)  # fail early if a lesson's hidden checks do not import

    manifest = {"kit": "fastslam-kit", "built": _dt.datetime.now().isoformat(timespec="seconds"), "log_source": source,
                "timeout": int(timeout), "lessons": {}}
    for lesson in lessons_:
        t0 = time.perf_counter()
        src_dir = out / "source" / lesson.name
        if src_dir.exists():
            shutil.rmtree(src_dir)
        (src_dir / "data").mkdir(parents=True)
        nb = build_notebook(lesson.source, lesson.name)
        nbformat.write(nb, src_dir / f"{lesson.notebook}.ipynb")
        for fname, scenario, seed, *duration in lesson.public_logs:
            log = record_log(scenario, seed, source, duration=duration[0] if duration else None)
            save_log(log, src_dir / "data" / fname, overwrite=True)
        _build_heldout(out, lesson, source, progress)
        proc = _nbgrader(out, "generate_assignment", lesson.name, "--force")
        _check_run(proc, f"nbgrader generate_assignment {lesson.name}")
        manifest["lessons"][lesson.name] = {"notebook": lesson.notebook, "title": lesson.title}
        progress(f"built {lesson.name} ({lesson.notebook}) in {time.perf_counter() - t0:.1f} s, logs from {source}")
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2))
    return out


def _checks(lesson: Lesson):
    """The hidden checks module of a lesson, ``autograder.checks.<lesson name>``."""
    return importlib.import_module(f"autograder.checks.{lesson.name}")


def _build_heldout(out: Path, lesson: Lesson, source: str, progress) -> None:
    calibrate = getattr(_checks(lesson), "calibrate", None)
    if lesson.heldout_logs and calibrate is None:
        raise CourseError(f"{lesson.name} has held-out logs but autograder.checks.{lesson.name} has no calibrate()")
    folder = out / "autograder_data" / lesson.name
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    items = []
    g = lesson.grading
    for i, (scenario, seed) in enumerate(lesson.heldout_logs):
        log = record_log(scenario, seed, source)
        name = f"heldout_{i}_{scenario}.npz"
        save_log(log, folder / name)
        bounds = calibrate(log, n_particles=g["n_particles"])
        items.append({"file": name, "scenario": scenario, "seed": seed, **g, **bounds})
    (folder / "heldout.json").write_text(json.dumps({"lesson": lesson.name, "logs": items}, indent=2))


# --------------------------------------------------------- student release
STUDENT_PYPROJECT = '''\
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "fastslam-student-kit"
version = "{version}"
description = "FastSLAM course: the lesson notebooks and the kit they use (world, logs, plots, metrics, self-checks)."
requires-python = ">=3.10"
dependencies = [
    "numpy>=1.26,<3",
    "scipy>=1.11,<2",
    "matplotlib>=3.8,<4",
    "pillow>=10",
    "tqdm>=4.66,<5",
    "jupyterlab>=4,<5",
    "ipykernel>=6.29",
]

[project.optional-dependencies]
world = ["pybullet>=3.2.5,<3.3"]

[tool.setuptools.packages.find]
include = ["sim*"]

[tool.setuptools.package-data]
sim = ["scenarios/*.toml"]
'''

STUDENT_README = '''\
# FastSLAM course: student kit

Install once (Python 3.10 or newer; a virtual environment is recommended):

    python -m venv .venv
    source .venv/bin/activate        # Windows: .venv\\Scripts\\activate
    pip install .                    # add [world] for the PyBullet world: pip install ".[world]"

Then start JupyterLab in this folder and open a lesson:

    jupyter lab {first}

Work through the notebook from top to bottom. Implement the functions where it says
`raise NotImplementedError()`, run the self-check cells, and hand in the notebook file
(`{first}`) as your course page says. Keep the notebook in its folder: it reads its
recordings from `data/` next to it.
'''


def release_bundle(
    root: Path, out: Path, lessons: list[str] | None = None, *, force: bool = False, with_handouts: bool = False
) -> Path:
    """Make the student bundle: released notebooks and data, the ``sim`` package, a pyproject; and its zip.

    The bundle holds no solution and no hidden check: only nbgrader's release
    (stubs and public self-checks) and the student-side kit. A lesson that
    hands out the answers of another lesson (:func:`autograder.lessons.hands_out`)
    is refused in one bundle with that lesson unless ``with_handouts``.
    """
    root, out = Path(root), Path(out)
    built = _course(root)
    lessons_ = _lessons(lessons or list(built["lessons"]), built)
    names = {l.name for l in lessons_}
    clashes = [f"{l.name} hands out the answers of {o}" for l in lessons_ for o in hands_out(l) if o in names]
    if clashes and not with_handouts:
        raise CourseError(
            "; ".join(clashes) + ". One bundle with both would give those answers away: release lesson by lesson "
            "(--lesson NAME), each after the deadline of the lessons it hands out, or pass --with-handouts "
            "if those lessons are graded already"
        )
    zip_path = out.with_suffix(".zip")
    if (out.exists() or zip_path.exists()) and not force:
        raise CourseError(f"{out} (or {zip_path}) exists; pass --force to replace the student bundle")
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    import sim

    shutil.copytree(Path(sim.__file__).parent, out / "sim", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for lesson in lessons_:
        rel = root / "release" / lesson.name
        if not rel.is_dir():
            raise CourseError(f"{rel} is missing; rebuild the course")
        shutil.copytree(rel, out / lesson.name, ignore=shutil.ignore_patterns(".ipynb_checkpoints", "__pycache__"))
    first = f"{lessons_[0].name}/{lessons_[0].notebook}.ipynb"
    (out / "pyproject.toml").write_text(STUDENT_PYPROJECT.format(version=sim.__version__))
    (out / "README.md").write_text(STUDENT_README.format(first=first))
    if zip_path.exists():
        zip_path.unlink()
    with zipfile.ZipFile(zip_path, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(out.rglob("*")):
            if p.is_file():
                zf.write(p, Path(out.name) / p.relative_to(out))
    return out


# ------------------------------------------------------------------ collect
@dataclass
class Collected:
    students: list[str]
    skipped: list[str]


def collect(root: Path, src: Path, lesson: str, *, force: bool = False) -> Collected:
    """Bring submissions into ``submitted/<student>/<lesson>/``.

    ``src`` is either a folder with one sub-folder per student (holding the
    notebook), or an LMS download: a zip file, or a folder of files named
    ``<student>_..._<notebook>.ipynb`` (and/or zips), collected with
    ``nbgrader zip_collect``.
    """
    root, src = Path(root), Path(src)
    built = _course(root)
    (lesson_,) = _lessons([lesson], built)
    if not src.exists():
        raise CourseError(f"no submissions at {src}: give a folder of student folders, or an LMS zip")
    before = set(_students(root, lesson_.name))
    if src.is_dir() and any(p.is_dir() for p in src.iterdir()) and not any(p.suffix == ".zip" for p in src.iterdir()):
        return _collect_folders(root, src, lesson_, force)
    archive = root / "downloaded" / lesson_.name / "archive"
    if archive.exists():
        shutil.rmtree(archive)
    archive.mkdir(parents=True)
    files = [src] if src.is_file() else sorted(p for p in src.iterdir() if p.is_file())
    if not files:
        raise CourseError(f"{src} holds no submissions")
    for f in files:
        shutil.copy2(f, archive / f.name)
    args = ["zip_collect", lesson_.name, "--force"] if force else ["zip_collect", lesson_.name]
    if force:
        args.append("--ExtractorPlugin.force=True")
    proc = _nbgrader(root, *args)
    if proc.returncode != 0 and "Directory not empty" in (proc.stderr + proc.stdout):
        raise CourseError("earlier downloads were already extracted; pass --force to collect again (existing submissions are replaced)")
    _check_run(proc, "nbgrader zip_collect")
    after = set(_students(root, lesson_.name))
    skipped = re.findall(r"Skipped submission with no match information provided: (.*)", proc.stderr + proc.stdout)
    return Collected(students=sorted(after - before) if not force else sorted(after), skipped=[Path(s).name for s in skipped])


def _collect_folders(root: Path, src: Path, lesson: Lesson, force: bool) -> Collected:
    students, skipped = [], []
    for d in sorted(p for p in src.iterdir() if p.is_dir()):
        nbs = sorted(d.rglob("*.ipynb"))
        nbs = [p for p in nbs if ".ipynb_checkpoints" not in p.parts]
        named = [p for p in nbs if p.stem == lesson.notebook]
        pick = named[0] if named else (nbs[0] if len(nbs) == 1 else None)
        if pick is None:
            skipped.append(f"{d.name} (no {lesson.notebook}.ipynb)")
            continue
        dest = root / "submitted" / d.name / lesson.name
        if dest.exists() and not force:
            skipped.append(f"{d.name} (already collected; --force replaces it)")
            continue
        if dest.exists():
            shutil.rmtree(dest)
        dest.mkdir(parents=True)
        shutil.copy2(pick, dest / f"{lesson.notebook}.ipynb")
        stamp = _dt.datetime.fromtimestamp(pick.stat().st_mtime, _dt.timezone.utc)
        (dest / "timestamp.txt").write_text(stamp.strftime("%Y-%m-%d %H:%M:%S.%f %Z"))
        students.append(d.name)
    return Collected(students=students, skipped=skipped)


def _students(root: Path, lesson: str) -> list[str]:
    sub = root / "submitted"
    if not sub.is_dir():
        return []
    return sorted(p.name for p in sub.iterdir() if (p / lesson).is_dir())


# ---------------------------------------------------------------- autograde
def autograde(
    root: Path,
    lesson: str,
    students: list[str] | None = None,
    *,
    force: bool = False,
    timeout: int | None = None,
    student_timeout: float = DEFAULT_STUDENT_TIMEOUT,
    jobs: int = 1,
    limits: Limits | None = None,
    confine: bool = True,
    progress=print,
) -> list[GradeResult]:
    """Autograde the collected submissions of ``lesson``, each in its own sandboxed process.

    The student's code runs confined (:mod:`autograder.sandbox`); the hidden
    checks and the verdicts run in the grader (:mod:`autograder.engine`).
    ``jobs`` submissions are graded at once; students graded before (with the
    same submitted file) are skipped unless ``force``, so an interrupted run
    resumes (:mod:`autograder.batch`). ``timeout`` is the time limit of one
    cell [s] (default: the course's), ``student_timeout`` that of a whole
    notebook. Without Landlock (not Linux, or an old kernel) grading refuses
    to run unless ``confine=False``.
    """
    from autograder.batch import grade_batch
    from autograder.sandbox import confinement_available

    root = Path(root)
    built = _course(root)
    (lesson_,) = _lessons([lesson], built)
    available = _students(root, lesson_.name)
    if not available:
        raise CourseError(f"no submissions of {lesson_.name} in {root / 'submitted'}; run `fastslam-course collect` first")
    todo = students or available
    unknown = [s for s in todo if s not in available]
    if unknown:
        raise CourseError(f"no submission of {lesson_.name} from: {', '.join(unknown)}")
    if int(jobs) < 1:
        raise CourseError(f"--jobs must be at least 1, got {jobs}")
    if confine and not confinement_available():
        raise CourseError(
            "this system cannot confine student code (Linux 5.13+ with Landlock is needed): without it a submission "
            "could read files of yours, such as the solutions. Grade on such a machine, or pass --no-sandbox to grade "
            "here anyway (each submission still runs in its own process with its limits; checks stay out of its reach)"
        )
    if limits is None:
        limits = Limits(cell_seconds=float(timeout or built.get("timeout", DEFAULT_TIMEOUT)))
    elif timeout is not None:
        limits = dataclasses.replace(limits, cell_seconds=float(timeout))
    return grade_batch(root, lesson_, todo, force=force, limits=limits, jobs=jobs, student_timeout=student_timeout,
                       confine=confine, progress=progress)


def cell_scores(root: Path, lesson: str) -> dict[str, dict[str, dict]]:
    """``{student: {grade_id: {score, max_score, auto_score, needs_manual_grade}}}`` from the gradebook."""
    from nbgrader.api import Gradebook

    out: dict[str, dict[str, dict]] = {}
    with Gradebook(f"sqlite:///{Path(root) / 'gradebook.db'}") as gb:
        assignment = gb.find_assignment(lesson)
        for sub in assignment.submissions:
            cells = out.setdefault(sub.student.id, {})
            for nb in sub.notebooks:
                for g in nb.grades:
                    cells[g.cell.name] = {
                        "score": float(g.score),
                        "max_score": float(g.max_score),
                        "auto_score": None if g.auto_score is None else float(g.auto_score),
                        "needs_manual_grade": bool(g.needs_manual_grade),
                    }
    return out


# --------------------------------------------------------- feedback, export
def feedback(root: Path, lesson: str, *, force: bool = False) -> list[Path]:
    """Generate the feedback pages ``feedback/<student>/<lesson>/<notebook>.html`` (no hidden test code)."""
    root = Path(root)
    built = _course(root)
    (lesson_,) = _lessons([lesson], built)
    graded = sorted(p.parent.name for p in (root / "autograded").glob(f"*/{lesson_.name}")) if (root / "autograded").is_dir() else []
    if not graded:
        raise CourseError(f"nothing autograded for {lesson_.name} yet; run `fastslam-course autograde {lesson_.name}` first")
    existing = [s for s in graded if (root / "feedback" / s / lesson_.name).exists()]
    if existing and not force:
        raise CourseError(f"feedback exists for {len(existing)} student(s) ({', '.join(existing[:5])}...); pass --force to regenerate it")
    proc = _nbgrader(root, "generate_feedback", lesson_.name, "--force")
    _check_run(proc, "nbgrader generate_feedback")
    return sorted((root / "feedback").glob(f"*/{lesson_.name}/*.html"))


def export(root: Path, out: Path, lessons: list[str] | None = None, *, force: bool = False) -> tuple[Path, Path]:
    """Write the grades: nbgrader's CSV (one row per student and lesson) and a per-task CSV.

    Returns the two paths: ``out`` and ``out`` with ``_by_task`` appended.
    """
    root, out = Path(root), Path(out).resolve()
    built = _course(root)
    lessons_ = _lessons(lessons or list(built["lessons"]), built)
    by_task = out.with_name(out.stem + "_by_task" + out.suffix)
    for p in (out, by_task):
        if p.exists() and not force:
            raise CourseError(f"{p} exists; pass --force to overwrite it")
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = _nbgrader(root, "export", f"--to={out}")
    _check_run(proc, "nbgrader export")
    rows = []
    for lesson in lessons_:
        tasks = getattr(_checks(lesson), "TASKS", {})
        for student, cells in sorted(cell_scores(root, lesson.name).items()):
            row = {"student_id": student, "lesson": lesson.name}
            for task, ids in tasks.items():
                row[f"task:{task}"] = sum(cells[i]["score"] for i in ids if i in cells)
                row[f"max:{task}"] = sum(cells[i]["max_score"] for i in ids if i in cells)
            manual = {k: v for k, v in cells.items() if not any(k in ids for ids in tasks.values())}
            row["manual"] = sum(v["score"] for v in manual.values())
            row["max:manual"] = sum(v["max_score"] for v in manual.values())
            row["needs_manual_grade"] = sum(v["needs_manual_grade"] for v in cells.values())
            row["total"] = sum(v["score"] for v in cells.values())
            row["max_total"] = sum(v["max_score"] for v in cells.values())
            rows.append(row)
    fields = list(dict.fromkeys(k for r in rows for k in r)) or ["student_id", "lesson"]
    with open(by_task, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return out, by_task
