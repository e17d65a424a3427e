"""The instructor's pipeline: build, release, collect, autograde, feedback, export.

Every step works on a *course tree* (default ``./course_build``), an nbgrader
course directory that is build output and never committed::

    course_build/
      .fastslam-course         marker: this folder was made by `fastslam-course build` (written first)
      course.json              manifest: lessons, log source, per-cell time limit (written last)
      nbgrader_config.py       per-cell time limit, feedback without hidden tests, sanitising, the LMS collector
      gradebook.db             nbgrader's database (created by the build)
      released.json            the lessons handed out with `fastslam-course release`, and when
      source/<lesson>/         instructor notebooks (with solutions) + data/
      release/<lesson>/        student notebooks (stubs, public checks) + data/
      autograder_data/<lesson>/held-out logs and accuracy bounds (never released)
      submitted/<student>/<lesson>/   collected submissions
      autograded/<student>/<lesson>/  graded notebooks and grading.json
      feedback/<student>/<lesson>/    feedback pages
      reports/                 grades CSVs; reports/autograde/<lesson>/<student>.log
      downloaded/<lesson>/     collect's staging folder while it runs

nbgrader runs in a subprocess with the course tree as working directory for
``generate_assignment`` (build) and ``generate_feedback``; the grade CSVs are
written from its gradebook, with nbgrader's columns (:func:`export`).
Autograding does not run nbgrader: :mod:`autograder.batch` grades ``jobs``
submissions at once, each student's code in its own sandboxed process
(:mod:`autograder.engine`, :mod:`autograder.sandbox`), and writes the scores
into ``gradebook.db`` by nbgrader's rules; whatever goes wrong with one
submission costs that submission only. Nothing the instructor already has is
replaced without ``force``, and ``force`` replaces only what the kit made (the
course tree's and the student bundle's marker files, the grade CSVs' headers).
Outputs are checked (writable, not in the way of the course tree) before any
long work.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as _dt
import importlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from autograder.checks import COURSE_ROOT_ENV, MANIFEST
from autograder.lessons import LESSONS, Lesson, get_lesson, hands_out
from autograder.sandbox import Limits

if TYPE_CHECKING:
    from autograder.batch import GradeResult

# nbformat, nbgrader, the notebook builder and the log recorder are imported where they are used: importing
# nbformat takes seconds (its JSON-schema formats), and a command that only refuses bad input needs none of them.

__all__ = [
    "CourseError",
    "build",
    "release_bundle",
    "collect",
    "autograde",
    "feedback",
    "export",
    "Exported",
    "csv_cell",
    "bundle_zip",
    "DEFAULT_TIMEOUT",
    "TREE_MARKER",
    "BUNDLE_MARKER",
]

#: Per-cell time limit [s] of autograding: the sandbox's (:attr:`autograder.sandbox.Limits.cell_seconds`).
#: Calls into student code inside the checks have their own, shorter limits (see :func:`sim.course.checks.call`).
DEFAULT_TIMEOUT = int(Limits.cell_seconds)
#: Time limit [s] of grading one student's whole notebook.
DEFAULT_STUDENT_TIMEOUT = 900

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ helpers
#: Marker file of a course tree, written by ``fastslam-course build`` before anything else: a folder
#: holding it was made by the kit (``build --force`` may rebuild it); with it and without a complete
#: ``course.json`` the tree is half-built.
TREE_MARKER = ".fastslam-course"
#: Marker file of a student bundle, written by ``fastslam-course release`` (``release --force`` replaces
#: only a folder and a zip holding it).
BUNDLE_MARKER = "fastslam-bundle.json"
_KIT = "fastslam-kit"
_SQLITE = b"SQLite format 3\x00"
#: Largest per-cell time limit [s] accepted (one day).
MAX_TIMEOUT = 86400


class CourseError(RuntimeError):
    """A course step cannot run; the message (one line) says why and what to do.

    ``detail`` holds more lines (the output of a failed nbgrader run), shown before the message.
    """

    def __init__(self, message: str, detail: str = "") -> None:
        super().__init__(message)
        self.detail = detail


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
        raise CourseError(f"{what} failed (exit {proc.returncode}); its last output is above", detail=tail)


def _os_error(e: OSError, doing: str) -> CourseError:
    """A :class:`CourseError` for an operating-system error while ``doing`` something."""
    where = f" {e.filename}" if e.filename else ""
    return CourseError(f"{doing} failed:{where}: {e.strerror or e}")


def _manifest(root: Path) -> dict | None:
    """The parsed ``course.json`` of ``root`` if it is a fastslam-course manifest, else None."""
    try:
        data = json.loads((root / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("kit") == _KIT else None


def _made_by_kit(folder: Path) -> bool:
    """Whether ``folder`` is a course tree made by ``fastslam-course build`` (its marker, or its manifest)."""
    return (folder / TREE_MARKER).is_file() or _manifest(folder) is not None


def _enclosing_tree(path: Path) -> Path | None:
    """The course tree that ``path`` lies inside (not ``path`` itself), if any."""
    p = Path(os.path.abspath(path))
    for parent in p.parents:
        if parent.is_dir() and _made_by_kit(parent):
            return parent
    return None


def _within(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or inside it (symbolic links resolved)."""
    a, b = Path(path).resolve(), Path(folder).resolve()
    return a == b or b in a.parents


def _writable(path: Path, what: str) -> None:
    """Refuse early when ``path`` (a file or folder to create or replace) cannot be written.

    The nearest existing folder on the way to ``path`` must be a folder where
    a file can be created (tried with an unnamed temporary file, which leaves
    nothing behind).
    """
    p = Path(os.path.abspath(path))
    anc = p if p.is_dir() else p.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise CourseError(f"{what} {path} cannot be made: {anc} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=anc):
            pass
    except OSError as e:
        raise CourseError(f"{what} {path} cannot be written: {anc} is not writable ({e.strerror})") from None


def _course(root: Path) -> dict:
    """The manifest of the course tree ``root``, after checking that the tree is whole.

    Refuses a missing folder, a file, a folder that is no course tree, a
    half-built tree, a damaged ``course.json`` and a ``gradebook.db`` that is
    not an SQLite database, each with what to do.
    """
    root = Path(root)
    rebuild = f"`fastslam-course build --out {root} --force` rebuilds it (submissions and grades are kept)"
    if not root.exists():
        raise CourseError(f"{root} is not a built course tree (it does not exist); build one with `fastslam-course build --out {root}` "
                          "(or pass --course DIR)")
    if not root.is_dir():
        raise CourseError(f"{root} is a file, not a course tree; pass --course DIR with the folder `fastslam-course build` made")
    manifest = root / MANIFEST
    if not manifest.is_file():
        if (root / TREE_MARKER).is_file():
            raise CourseError(f"{root} is a half-built course tree (a build did not finish); {rebuild}")
        raise CourseError(f"{root} is not a built course tree (no {MANIFEST}); run `fastslam-course build --out {root}` first")
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise CourseError(f"{manifest} is damaged (not JSON: {e}); {rebuild}") from None
    except OSError as e:
        raise CourseError(f"{manifest} cannot be read ({e.strerror})") from None
    if not isinstance(data, dict) or data.get("kit") != _KIT:
        raise CourseError(f"{manifest} is not the manifest of a fastslam-course tree; {rebuild}")
    lessons = data.get("lessons")
    if not isinstance(lessons, dict) or not all(isinstance(k, str) for k in lessons):
        raise CourseError(f"{manifest} is damaged (no lessons); {rebuild}")
    t = data.get("timeout", DEFAULT_TIMEOUT)
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or not 0 < t <= MAX_TIMEOUT:
        raise CourseError(f"{manifest} is damaged (timeout {t!r} is not a number of seconds in (0, {MAX_TIMEOUT}]); {rebuild}")
    gradebook = root / "gradebook.db"
    try:
        with open(gradebook, "rb") as f:
            head = f.read(len(_SQLITE))
    except FileNotFoundError:
        raise CourseError(f"{gradebook} is missing; {rebuild}") from None
    except IsADirectoryError:
        raise CourseError(f"{gradebook} is a folder, not nbgrader's database; {rebuild}") from None
    except OSError as e:
        raise CourseError(f"{gradebook} cannot be read ({e.strerror})") from None
    if head != _SQLITE:
        raise CourseError(f"{gradebook} is not an SQLite database (nbgrader's gradebook is damaged); restore it from a backup, "
                          f"or move it away and run `fastslam-course build --out {root} --force` (its grades are then lost)")
    return data


def _lessons(names: list[str] | None, built: dict | None = None) -> list[Lesson]:
    try:
        lessons = [get_lesson(n) for n in dict.fromkeys(names or list(LESSONS))]
    except ValueError as e:
        raise CourseError(str(e)) from None
    if built is not None:
        missing = [l.name for l in lessons if l.name not in built["lessons"]]
        if missing:
            raise CourseError(f"lesson(s) {', '.join(missing)} are not in this course tree (it has {', '.join(built['lessons']) or 'none'}); "
                              "build them first")
    return lessons


def _check_positive(value, what: str, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not 0 < value <= hi:
        raise CourseError(f"{what} must be a number of seconds in (0, {hi:g}], got {value!r}")
    return value


#: nbgrader's exporter of the feedback pages (an import path: nbconvert is loaded only by nbgrader).
FEEDBACK_EXPORTER = "autograder.feedback.FeedbackExporter"

CONFIG = '''\
# nbgrader configuration of the FastSLAM course tree (written by `fastslam-course build`).
from nbgrader.preprocessors import ClearHiddenTests, GetGrades
from autograder.sanitise import SanitiseFeedback

c = get_config()  # noqa: F821
c.CourseDirectory.course_id = "fastslam"
c.CourseDirectory.assignment_id = ""
# Per-cell time limit [s] (`fastslam-course build --timeout`).
c.Execute.timeout = {timeout}
c.Execute.interrupt_on_timeout = True
# A deleted test cell is not restored: its test scores zero.
c.OverwriteCells.add_missing_cells = False
# Feedback shows results and messages, never the hidden test code, and no active content of the student's
# (the autograded notebook is sanitised already; SanitiseFeedback repeats it for notebooks graded before).
# The page is the kit's (autograder/feedback.py): a summary per task, the tests by name, the student's figures,
# equations typeset offline; formgrader's "generate feedback" makes the same page.
c.GenerateFeedback.preprocessors = [GetGrades, ClearHiddenTests, SanitiseFeedback]
c.GenerateFeedback.exporter_class = "{exporter}"
# Feedback folders hold the page only: the grading record (grading.json) stays with the instructor.
c.CourseDirectory.ignore = [".ipynb_checkpoints", "*.pyc", "__pycache__", "feedback", "grading.json"]
# LMS downloads: the kit's collector understands "<student>_..._<notebook>.ipynb" and "<student>/<notebook>.ipynb".
c.ZipCollectApp.collector_plugin = "autograder.collect.SubmissionCollector"
c.SubmissionCollector.notebooks = {notebooks!r}
'''


def _write_config(root: Path, timeout: int) -> None:
    notebooks = sorted(l.notebook for l in LESSONS.values())
    (root / "nbgrader_config.py").write_text(CONFIG.format(timeout=int(timeout), notebooks=notebooks, exporter=FEEDBACK_EXPORTER))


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
    rebuilt; submissions, grades and feedback are kept. ``force`` acts only on
    a tree the kit made (:data:`TREE_MARKER`, or its manifest): any other
    non-empty folder is refused.

    A build that fails (or is interrupted) removes a tree it started from
    nothing; a forced rebuild that fails leaves the tree half-built (marker,
    no manifest): every other command then refuses it, and ``build --force``
    rebuilds it.
    """
    out = Path(out)
    lessons_ = _lessons(lessons)
    _check_positive(timeout, "--timeout", MAX_TIMEOUT)
    if out.exists() and not out.is_dir():
        raise CourseError(f"{out} is a file; --out names the folder of the course tree")
    outer = _enclosing_tree(out)
    if outer is not None:
        raise CourseError(f"{out} is inside the course tree {outer}; choose an --out outside it")
    existing = out.is_dir() and any(out.iterdir())
    previous: dict = {}
    if existing:
        if not _made_by_kit(out):
            raise CourseError(f"{out} exists and is not a course tree made by `fastslam-course build` (no {TREE_MARKER}); "
                              "choose another --out or empty it")
        if not force:
            if (out / MANIFEST).exists():
                raise CourseError(f"{out} already holds a built course; pass --force to rebuild it (submissions and grades are kept)")
            raise CourseError(f"{out} is a half-built course tree (a build did not finish); pass --force to rebuild it")
        previous = (_manifest(out) or {}).get("lessons", {})
    _writable(out, "--out")
    from autograder.logs import resolve_source

    try:
        source = resolve_source(log_source)
    except ValueError as e:
        raise CourseError(str(e)) from None
    for lesson in lessons_:
        try:
            _checks(lesson)  # fail early if a lesson's hidden checks do not import
        except ImportError as e:
            raise CourseError(f"the hidden checks of {lesson.name} do not import: {e}") from None

    top = Path(os.path.abspath(out))  # the highest folder this build creates (removed again if it fails)
    while not top.parent.exists():
        top = top.parent
    made = not top.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / TREE_MARKER).write_text("A course tree made by `fastslam-course build` (see course.json).\n")
        if (out / MANIFEST).exists():
            (out / MANIFEST).unlink()  # half-built until the new manifest is written
        manifest = {"kit": _KIT, "built": _dt.datetime.now().isoformat(timespec="seconds"), "log_source": source,
                    "timeout": int(timeout), "lessons": {}}
        _write_config(out, timeout)
        for lesson in lessons_:
            _build_lesson(out, lesson, source, progress)
            manifest["lessons"][lesson.name] = {"notebook": lesson.notebook, "title": lesson.title}
        for name, info in previous.items():  # lessons built before and not rebuilt now stay in the tree
            if name not in manifest["lessons"] and name in LESSONS and (out / "release" / name).is_dir():
                manifest["lessons"][name] = info
        tmp = out / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(manifest, indent=2))
        os.replace(tmp, out / MANIFEST)
    except BaseException as e:
        if not existing:  # started from nothing: leave nothing
            if made:
                shutil.rmtree(top, ignore_errors=True)
            else:
                for p in out.iterdir():  # the folder was empty before
                    if p.is_dir() and not p.is_symlink():
                        shutil.rmtree(p, ignore_errors=True)
                    else:
                        p.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise _os_error(e, "building the course tree") from None
        raise
    return out


def _build_lesson(out: Path, lesson: Lesson, source: str, progress) -> None:
    import nbformat

    from autograder.logs import record_log
    from autograder.notebooks import BuildError, build_notebook
    from sim.log import save_log

    t0 = time.perf_counter()
    src_dir = out / "source" / lesson.name
    if src_dir.exists():
        shutil.rmtree(src_dir)
    (src_dir / "data").mkdir(parents=True)
    try:
        nb = build_notebook(lesson.source, lesson.name)
    except BuildError as e:
        raise CourseError(f"the lesson source of {lesson.name} cannot be built: {e}") from None
    nbformat.write(nb, src_dir / f"{lesson.notebook}.ipynb")
    try:
        for fname, scenario, seed, *duration in lesson.public_logs:
            log = record_log(scenario, seed, source, duration=duration[0] if duration else None)
            save_log(log, src_dir / "data" / fname, overwrite=True)
    except ValueError as e:
        raise CourseError(f"recording the public logs of {lesson.name} failed: {e}") from None
    _build_heldout(out, lesson, source, progress)
    proc = _nbgrader(out, "generate_assignment", lesson.name, "--force")
    _check_run(proc, f"nbgrader generate_assignment {lesson.name}")
    progress(f"built {lesson.name} ({lesson.notebook}) in {time.perf_counter() - t0:.1f} s, logs from {source}")


def _checks(lesson: Lesson):
    """The hidden checks module of a lesson, ``autograder.checks.<lesson name>``."""
    return importlib.import_module(f"autograder.checks.{lesson.name}")


def _build_heldout(out: Path, lesson: Lesson, source: str, progress) -> None:
    from autograder.logs import record_log
    from sim.log import save_log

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
        name = f"heldout_{i}_{scenario}.npz"
        try:
            log = record_log(scenario, seed, source)
            save_log(log, folder / name)
            bounds = calibrate(log, n_particles=g["n_particles"])
        except ValueError as e:
            raise CourseError(f"the held-out log {name} of {lesson.name} ({source} logs) is unusable: {e}") from None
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


def bundle_zip(out: Path) -> Path:
    """The zip next to the bundle folder ``out``: ``<out>.zip``."""
    out = Path(out)
    return out.parent / (out.name + ".zip")


def _is_bundle(folder: Path) -> bool:
    try:
        data = json.loads((folder / BUNDLE_MARKER).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(data, dict) and data.get("kit") == "fastslam-student-kit"


def _is_bundle_zip(path: Path, name: str) -> bool:
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        return False
    return f"{name}/{BUNDLE_MARKER}" in names and all(n.startswith(f"{name}/") for n in names)


def release_bundle(
    root: Path, out: Path, lessons: list[str] | None = None, *, force: bool = False, with_handouts: bool = False
) -> Path:
    """Make the student bundle: released notebooks and data, the ``sim`` package, a pyproject; and its zip.

    The bundle holds no solution and no hidden check: only nbgrader's release
    (stubs and public self-checks) and the student-side kit. A lesson that
    hands out the answers of another lesson (:func:`autograder.lessons.hands_out`)
    is refused in one bundle with that lesson unless ``with_handouts``.

    The bundle folder ``out`` and its zip (:func:`bundle_zip`) are made in a
    temporary folder next to ``out`` and moved into place at the end.
    ``force`` replaces only a bundle this command made (its
    :data:`BUNDLE_MARKER`); ``out`` may not be in or around the course tree.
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
    for lesson in lessons_:
        rel = root / "release" / lesson.name / f"{lesson.notebook}.ipynb"
        if not rel.is_file():
            raise CourseError(f"{rel} is missing; rebuild the course (`fastslam-course build --out {root} --force`)")
    if out.suffix.lower() == ".zip":
        raise CourseError(f"--out names the bundle's folder (its zip is written next to it): give {out.with_suffix('')}, not {out}")
    zip_path = bundle_zip(out)
    if _within(out, root) or _within(root, out):
        raise CourseError(f"--out {out} is in or around the course tree {root}; choose a folder outside it")
    outer = _enclosing_tree(out)
    if outer is not None:
        raise CourseError(f"--out {out} is inside the course tree {outer}; choose a folder outside it")
    if out.exists() and not out.is_dir():
        raise CourseError(f"{out} is a file; --out names the bundle's folder")
    if zip_path.exists() and (zip_path.is_dir() or zip_path.is_symlink()):
        raise CourseError(f"{zip_path} is in the way of the bundle's zip (a folder or a link); move it away")
    if out.exists() or zip_path.exists():
        if not force:
            raise CourseError(f"{out} (or {zip_path}) exists; pass --force to replace the student bundle")
        if out.exists() and not _is_bundle(out):
            raise CourseError(f"{out} exists and is not a student bundle made by `fastslam-course release` (no {BUNDLE_MARKER}); "
                              "--force replaces only those: move it away or choose another --out")
        if zip_path.exists() and not _is_bundle_zip(zip_path, out.name):
            raise CourseError(f"{zip_path} exists and is not the zip of a student bundle; --force replaces only those: "
                              "move it away or choose another --out")
    _writable(out, "--out")
    _writable(root / RELEASED, "the course tree's record of releases")
    _released(root)  # refuse a damaged record before the bundle is made
    import sim

    top = Path(os.path.abspath(out)).parent
    while not top.parent.exists():
        top = top.parent
    made = not top.exists()
    stage = None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        new = stage / out.name
        new.mkdir()
        shutil.copytree(Path(sim.__file__).parent, new / "sim", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        for lesson in lessons_:
            shutil.copytree(root / "release" / lesson.name, new / lesson.name,
                            ignore=shutil.ignore_patterns(".ipynb_checkpoints", "__pycache__"))
        first = f"{lessons_[0].name}/{lessons_[0].notebook}.ipynb"
        (new / "pyproject.toml").write_text(STUDENT_PYPROJECT.format(version=sim.__version__))
        (new / "README.md").write_text(STUDENT_README.format(first=first))
        (new / BUNDLE_MARKER).write_text(json.dumps({"kit": "fastslam-student-kit", "version": sim.__version__,
                                                     "lessons": [l.name for l in lessons_]}, indent=1) + "\n")
        new_zip = stage / "bundle.zip"
        with zipfile.ZipFile(new_zip, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(new.rglob("*")):
                if p.is_file():
                    zf.write(p, Path(out.name) / p.relative_to(new))
        if out.exists():
            os.replace(out, stage / "previous")
        os.replace(new, out)
        os.replace(new_zip, zip_path)
        _record_release(root, [l.name for l in lessons_])
    except OSError as e:
        raise _os_error(e, "writing the student bundle") from None
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        if made and not out.exists():
            shutil.rmtree(top, ignore_errors=True)
    return out


#: File of the course tree that records the lessons handed out with ``fastslam-course release``.
RELEASED = "released.json"


def _released(root: Path) -> dict[str, dict]:
    """The lessons released from the course tree ``root``: ``{lesson: {"first": time, "last": time}}`` (ISO 8601)."""
    path = Path(root) / RELEASED
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise CourseError(f"{path} (the record of released lessons) cannot be read ({e}); move it away and release "
                          "the lessons handed out again (`fastslam-course release --lesson L`)") from None
    lessons = data.get("lessons") if isinstance(data, dict) else None
    if not isinstance(lessons, dict):
        raise CourseError(f"{path} is not a record of released lessons; move it away and release the lessons handed out again")
    return lessons


def _record_release(root: Path, names: list[str]) -> None:
    """Add ``names`` to the course tree's record of released lessons (:data:`RELEASED`), atomically."""
    now = _dt.datetime.now().isoformat(timespec="seconds")
    lessons = _released(root)
    for name in names:
        before = lessons.get(name)
        lessons[name] = {"first": before.get("first", now) if isinstance(before, dict) else now, "last": now}
    tmp = Path(root) / f".{RELEASED}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps({"kit": _KIT, "lessons": lessons}, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, Path(root) / RELEASED)


# ------------------------------------------------------------------ collect
@dataclass
class Collected:
    """What :func:`collect` did.

    Attributes
    ----------
    students : list of str
        Students whose submission was collected now (new ones and replaced ones).
    replaced : list of str
        Those of ``students`` collected before, whose submission was replaced (``force``).
    skipped : list of (str, str)
        Every entry of the source that was not collected: where it is, and why.
    """

    students: list[str]
    replaced: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)


def _collector(root: Path):
    """The course's file-name rule, ``path -> {"student_id", "file_id"[, "timestamp"]}`` or None; and how it fails, or None.

    It is :func:`autograder.collect.match_name` with the lesson notebooks,
    and with ``SubmissionCollector.named_regexp`` when ``nbgrader_config.py``
    sets one (the file is then loaded as nbgrader loads it).
    """
    from autograder.collect import match_name

    notebooks = sorted(l.notebook for l in LESSONS.values())
    regexp = ""
    config = root / "nbgrader_config.py"
    try:
        text = config.read_text(encoding="utf-8") if config.is_file() else ""
    except (UnicodeDecodeError, OSError) as e:
        raise CourseError(f"{config} cannot be read ({e})") from None
    if "named_regexp" in text:
        from traitlets.config.loader import PyFileConfigLoader

        try:
            cfg = PyFileConfigLoader("nbgrader_config.py", path=str(root)).load_config()
        except Exception as e:  # noqa: BLE001: the instructor's own Python file; any error stops collect with its message
            raise CourseError(f"{config} does not load ({type(e).__name__}: {e})") from None
        regexp = str(cfg.SubmissionCollector.get("named_regexp", "") or "")
        try:
            re.compile(regexp)
        except re.error as e:
            raise CourseError(f"SubmissionCollector.named_regexp in {config} is not a regular expression ({e})") from None
    rule = f"does not match SubmissionCollector.named_regexp of {config.name}" if regexp else None
    return (lambda path: match_name(path, notebooks, regexp)), rule


def _parse_stamp(text) -> _dt.datetime | None:
    if isinstance(text, _dt.datetime):
        return text
    if not text:
        return None
    from nbgrader.utils import parse_utc

    try:
        return parse_utc(text)
    except ValueError:
        return None


def collect(root: Path, src: Path, lesson: str, *, force: bool = False) -> Collected:
    """Bring submissions into ``submitted/<student>/<lesson>/``.

    ``src`` is a folder with one sub-folder per student (holding the
    notebook), an LMS download (a zip, or a folder of files named
    ``<student>_..._<notebook>.ipynb`` and/or zips), or a mix. Entries are
    read with the checks of :func:`autograder.collect.scan_source` (sizes,
    compression ratios, paths, links) and named by the course's file-name
    rule (:class:`autograder.collect.SubmissionCollector`, with the
    ``named_regexp`` of ``nbgrader_config.py`` if one is set); every student
    id goes through :func:`autograder.collect.student_id`.

    Nothing is written before every entry is checked: two entries of one
    student (``Alice_...`` and ``alice_...``) are an error naming both, and a
    student collected before is skipped unless ``force``. The files go to a
    staging folder first and are moved into place student by student.
    """
    from autograder.collect import ZIP_ERRORS, ArchiveError, InvalidStudentId, scan_source, shown, student_id

    root, src = Path(root), Path(src)
    built = _course(root)
    (lesson_,) = _lessons([lesson], built)
    nb = lesson_.notebook
    if not src.exists():
        raise CourseError(f"no submissions at {src}: give a folder of student folders, or an LMS zip")
    if _within(src, root):
        raise CourseError(f"{src} is inside the course tree {root}; collect from a download outside it")
    if src.is_dir() and _within(root, src):
        raise CourseError(f"the course tree {root} is inside {src}; collect from a folder that holds only submissions")
    if src.is_dir() and not any(src.iterdir()):
        raise CourseError(f"{src} is an empty folder: no submissions in it")
    if not src.is_dir() and not src.is_file():
        raise CourseError(f"{src} is neither a folder nor a file")
    if src.is_file() and src.suffix.lower() not in (".zip", ".ipynb") and not zipfile.is_zipfile(src):
        raise CourseError(f"{src} is neither a zip nor a notebook; give a folder of student folders, or an LMS zip")
    _writable(root / "submitted", "the course tree's folder")
    collector, unmatched = _collector(root)
    try:
        cands, skipped = scan_source(src, nb)
    except ArchiveError as e:
        raise CourseError(str(e)) from None
    except OSError as e:
        raise _os_error(e, f"reading {src}") from None

    base = root.resolve() / "downloaded" / lesson_.name / "extracted"
    found: dict[str, list] = {}
    for c in cands:
        stamp = None
        if c.student is not None:
            raw = c.student
        else:
            info = collector(str(base / c.path))
            if not info:
                skipped.append((c.origin, unmatched or f"not named as a submission (<student>_..._{nb}.ipynb or <student>/{nb}.ipynb)"))
                continue
            if Path(str(info.get("file_id", ""))).stem != nb:
                skipped.append((c.origin, f"a notebook of another lesson ({shown(str(info.get('file_id')))}), not {nb}.ipynb"))
                continue
            raw, stamp = str(info["student_id"]), _parse_stamp(info.get("timestamp"))
        try:
            sid = student_id(raw)
        except InvalidStudentId as e:
            skipped.append((c.origin, f"the student id '{shown(raw)}' {e}"))
            continue
        found.setdefault(sid, []).append((c, stamp))

    chosen, clashes = {}, []
    for sid, items in found.items():
        if len(items) > 1 and all(s is not None for _, s in items):  # the newest counts, as in nbgrader's zip_collect
            items = sorted(items, key=lambda x: x[1])
            for c, _ in items[:-1]:
                skipped.append((c.origin, f"an older submission of {sid} than {items[-1][0].origin}"))
            items = items[-1:]
        if len(items) > 1:
            clashes.append(" and ".join(c.origin for c, _ in items) + f" are all student {sid!r}")
        else:
            chosen[sid] = items[0]
    detail = "\n".join(f"skipped {w}: {why}" for w, why in skipped)
    if clashes:
        raise CourseError("entries of one student (ids ignore case): " + "; ".join(clashes) + ". Keep one of each and collect again",
                          detail=detail)

    existing, _ = _students(root, lesson_.name)
    todo = {}
    for sid, (c, stamp) in sorted(chosen.items()):
        if sid in existing and not force:
            skipped.append((c.origin, f"{sid} was collected before (--force replaces it)"))
        else:
            todo[sid] = (c, stamp)
    if not todo:
        if chosen:
            raise CourseError(f"every submission in {src} ({len(chosen)}) was collected before; pass --force to replace them")
        more = f" ({len(skipped)} {'entry' if len(skipped) == 1 else 'entries'} skipped, listed above)" if skipped else ""
        raise CourseError(f"found no submission of {lesson_.name} in {src}{more}", detail=detail)
    need = sum(c.size for c, _ in todo.values())
    free = shutil.disk_usage(root).free
    if need + 2**26 > free:
        raise CourseError(f"collecting needs {need / 2**20:.0f} MiB, but only {free / 2**20:.0f} MiB are free in {root}")

    downloaded = root / "downloaded"
    made = [d for d in (downloaded, downloaded / lesson_.name) if not d.exists()]
    stage = downloaded / lesson_.name / ".collecting"
    written: dict[str, Path] = {}
    try:
        if stage.exists():
            shutil.rmtree(stage)
        stage.mkdir(parents=True)
        for sid, (c, stamp) in todo.items():
            try:
                data = c.read()
            except ZIP_ERRORS as e:
                skipped.append((c.origin, f"damaged, cannot be read ({shown(str(e)) or type(e).__name__})"))
                continue
            d = stage / sid
            d.mkdir()
            (d / f"{nb}.ipynb").write_bytes(data)
            if stamp is None and c.mtime is not None:
                stamp = _dt.datetime.fromtimestamp(c.mtime, _dt.timezone.utc)
            if stamp is not None:
                (d / "timestamp.txt").write_text(stamp.strftime("%Y-%m-%d %H:%M:%S.%f %Z").strip())
            written[sid] = d
        if not written:
            raise CourseError(f"found no readable submission of {lesson_.name} in {src} (listed above)",
                              detail="\n".join(f"skipped {w}: {why}" for w, why in skipped))
        for sid, d in written.items():
            dest = root / "submitted" / sid / lesson_.name
            dest.parent.mkdir(parents=True, exist_ok=True)
            if dest.exists():
                os.replace(dest, stage / f"{sid}.previous")
            os.replace(d, dest)
    except OSError as e:
        raise _os_error(e, "collecting") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        for d in reversed(made):
            with contextlib.suppress(OSError):
                d.rmdir()
    return Collected(students=sorted(written), replaced=sorted(set(written) & set(existing)), skipped=skipped)


def _students(root: Path, lesson: str) -> tuple[list[str], list[str]]:
    """The students with a submission of ``lesson``: valid ids, and folders whose names are not valid ids."""
    from autograder.collect import InvalidStudentId, student_id

    sub = root / "submitted"
    if not sub.is_dir():
        return [], []
    valid, odd = [], []
    for p in sorted(sub.iterdir()):
        if not (p / lesson).is_dir():
            continue
        try:
            ok = student_id(p.name) == p.name
        except InvalidStudentId:
            ok = False
        (valid if ok else odd).append(p.name)
    return valid, odd


# ---------------------------------------------------------------- autograde
#: Most grading processes at once.
MAX_JOBS = 256


def autograde(
    root: Path,
    lesson: str,
    students: list[str] | None = None,
    *,
    force: bool = False,
    timeout: float | None = None,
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
    cell [s] (default: the one the course was built with, ``build
    --timeout``), ``student_timeout`` that of a whole notebook; ``limits``
    gives the other limits (its ``cell_seconds`` is replaced by the cell time
    limit). Without Landlock (not Linux, or an old kernel) grading refuses to
    run unless ``confine=False``.

    ``students`` are normalised with :func:`autograder.collect.student_id`.
    A folder of ``submitted/`` whose name is not a valid id is not graded: it
    is returned as a failed result (``ok`` false), with the reason.
    """
    from autograder.batch import GradeResult, grade_batch
    from autograder.collect import InvalidStudentId, shown, student_id
    from autograder.sandbox import confinement_available

    root = Path(root)
    built = _course(root)
    (lesson_,) = _lessons([lesson], built)
    for p in (root / "release" / lesson_.name / f"{lesson_.notebook}.ipynb", root / "source" / lesson_.name / f"{lesson_.notebook}.ipynb"):
        if not p.is_file():
            raise CourseError(f"{p} is missing; rebuild the course (`fastslam-course build --out {root} --force`)")
    if lesson_.heldout_logs and not (root / "autograder_data" / lesson_.name / "heldout.json").is_file():
        raise CourseError(f"the held-out data of {lesson_.name} are missing; rebuild the course (`fastslam-course build --out {root} --force`)")
    available, odd = _students(root, lesson_.name)
    if not available and not odd:
        raise CourseError(f"no submissions of {lesson_.name} in {root / 'submitted'}; run `fastslam-course collect` first")
    if students:
        todo = []
        for s in students:
            try:
                todo.append(student_id(s))
            except InvalidStudentId as e:
                raise CourseError(f"--student '{shown(s)}' is not a student id: it {e}") from None
        todo = list(dict.fromkeys(todo))
        unknown = [s for s in todo if s not in available]
        if unknown:
            raise CourseError(f"no submission of {lesson_.name} from: {', '.join(unknown)}")
        odd = []
    else:
        todo = available
    if isinstance(jobs, bool) or not isinstance(jobs, int) or not 1 <= jobs <= MAX_JOBS:
        raise CourseError(f"--jobs must be a whole number from 1 to {MAX_JOBS}, got {jobs!r}")
    _check_positive(student_timeout, "--student-timeout", 7 * MAX_TIMEOUT)
    cell = float(_check_positive(timeout, "--timeout", MAX_TIMEOUT) if timeout is not None else built.get("timeout", DEFAULT_TIMEOUT))
    if confine and not confinement_available():
        raise CourseError(
            "this system cannot confine student code (Linux 5.13+ with Landlock is needed): without it a submission "
            "could read files of yours, such as the solutions. Grade on such a machine, or pass --no-sandbox to grade "
            "here anyway (each submission still runs in its own process with its limits; checks stay out of its reach)"
        )
    _writable(root / "reports", "the course tree's folder")
    limits = dataclasses.replace(limits or Limits(), cell_seconds=cell)
    results = grade_batch(root, lesson_, todo, force=force, limits=limits, jobs=jobs, student_timeout=student_timeout,
                          confine=confine, progress=progress) if todo else []
    for name in odd:
        try:
            why = f"is not its normalised form {student_id(name)!r}"
        except InvalidStudentId as e:
            why = str(e)
        results.append(GradeResult(name, False, 0.0, None, None,
                                   f"not graded: the folder name '{shown(name)}' is not a valid student id (it {why}); "
                                   "collect it again under a valid id"))
    return results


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
    """Generate the feedback pages ``feedback/<student>/<lesson>/<notebook>.html`` (no hidden test code).

    ``nbgrader generate_feedback`` reads the autograded notebooks, which the
    engine has sanitised (:mod:`autograder.sanitise`); the course's
    ``nbgrader_config.py`` sanitises them once more on the way, and the kit's
    exporter writes the page (:mod:`autograder.feedback`; named on the command
    line too, so a tree built by an older kit gets the same page). Every page
    written is then audited with an HTML parser
    (:func:`autograder.sanitise.page_problems`): a page that holds a script, an
    event handler, a frame, a form, an unsafe URL or SVG other than the kit's
    equations and images is deleted, and the step fails naming it.
    """
    from autograder.sanitise import page_problems

    root = Path(root)
    built = _course(root)
    (lesson_,) = _lessons([lesson], built)
    graded = sorted(p.parent.name for p in (root / "autograded").glob(f"*/{lesson_.name}")) if (root / "autograded").is_dir() else []
    if not graded:
        raise CourseError(f"nothing autograded for {lesson_.name} yet; run `fastslam-course autograde {lesson_.name}` first")
    existing = [s for s in graded if (root / "feedback" / s / lesson_.name).exists()]
    if existing and not force:
        raise CourseError(f"feedback exists for {len(existing)} student(s) ({', '.join(existing[:5])}...); pass --force to regenerate it")
    proc = _nbgrader(root, "generate_feedback", lesson_.name, "--force", f"--GenerateFeedback.exporter_class={FEEDBACK_EXPORTER}")
    _check_run(proc, "nbgrader generate_feedback")
    pages = sorted((root / "feedback").glob(f"*/{lesson_.name}/*.html"))
    unsafe = []
    for page in pages:
        problems = page_problems(page.read_text(encoding="utf-8"), inert_svg=True)  # the whole page: it has no script of its own
        if problems:
            page.unlink()
            unsafe.append(f"{page.relative_to(root)}: {', '.join(problems[:5])}")
    if unsafe:
        raise CourseError(
            "feedback page(s) with active content were deleted (was the submission graded before the kit sanitised "
            f"notebooks? regrade it with `fastslam-course autograde {lesson_.name} --student ID --force`, and rebuild "
            "an old course tree's nbgrader_config.py with `fastslam-course build --force`):\n" + "\n".join(unsafe))
    return pages


#: First characters that make a spreadsheet read a cell as a formula.
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
#: How the grade CSVs written by :func:`export` begin (nbgrader's, and the per-task one).
_EXPORT_HEADERS = ("assignment,duedate,timestamp,student_id", "student_id,lesson")


def csv_cell(value):
    """``value`` safe for a spreadsheet: a text starting with ``= + - @`` (tab, CR) gets a leading ``'``.

    Numbers (also negative ones, as text) are left as they are.
    """
    if isinstance(value, str) and value.startswith(_FORMULA_START):
        try:
            float(value)
        except ValueError:
            return "'" + value
    return value


def _is_export(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8", newline="") as f:
            head = f.readline(4096)
    except (OSError, UnicodeDecodeError):
        return False
    return head.startswith(_EXPORT_HEADERS)


#: Columns of the grades CSV, nbgrader's (``nbgrader export``): one row per student and lesson.
GRADE_COLUMNS = ("assignment", "duedate", "timestamp", "student_id", "last_name", "first_name", "email",
                 "raw_score", "late_submission_penalty", "score", "max_score")


@dataclass
class Exported:
    """What :func:`export` wrote.

    Attributes
    ----------
    grades, by_task : Path
        The grades CSV (:data:`GRADE_COLUMNS`) and the per-task CSV.
    lessons : list of str
        The lessons exported.
    left_out : list of str
        Lessons of the course tree left out: never released and without any submission.
    blank : dict of str to list of str
        Per exported lesson, the students without a graded submission of it: their score cells are blank.
    ungraded : dict of str to list of str
        Per exported lesson, those of ``blank`` whose submission is collected but not (yet) graded.
    """

    grades: Path
    by_task: Path
    lessons: list[str]
    left_out: list[str] = field(default_factory=list)
    blank: dict[str, list[str]] = field(default_factory=dict)
    ungraded: dict[str, list[str]] = field(default_factory=dict)


def _graded_lessons(root: Path) -> set[str]:
    """The lessons with at least one submission in the gradebook."""
    from nbgrader.api import Gradebook

    with Gradebook(f"sqlite:///{root / 'gradebook.db'}") as gb:
        return {a.name for a in gb.assignments if a.num_submissions}


def _export_lessons(root: Path, built: dict, names: list[str] | None) -> tuple[list[Lesson], list[str]]:
    """The lessons to export and those left out: ``names`` if given, else those released or with a submission."""
    if names:
        return _lessons(names, built), []
    every = _lessons(list(built["lessons"]), built)
    out = set(_released(root)) | _graded_lessons(root) | {l.name for l in every if any(_students(root, l.name))}
    chosen = [l for l in every if l.name in out]
    if not chosen:
        raise CourseError("no lesson of this course was released (`fastslam-course release`) or has submissions yet: "
                          "nothing to export (--lesson NAME exports a lesson anyway, with blank scores)")
    return chosen, [l.name for l in every if l.name not in out]


def _grade_rows(root: Path, lessons: list[Lesson]) -> tuple[list[dict], dict[str, list[str]], dict[str, list[str]]]:
    """The rows of the grades CSV, and per lesson the students without a graded submission (and those collected).

    Every student of the gradebook or with a collected submission of an
    exported lesson gets a row per lesson; the score cells of a lesson the
    student has no graded submission of are blank. Scores follow ``nbgrader
    export``: ``score`` is the raw score less the late penalty, at least 0.
    """
    from nbgrader.api import Gradebook, MissingEntry

    collected = {l.name: set(_students(root, l.name)[0]) for l in lessons}
    rows, blank, ungraded = [], {}, {}
    with Gradebook(f"sqlite:///{root / 'gradebook.db'}") as gb:
        people = {s.id: s for s in gb.students}
        ids = sorted(set(people).union(*collected.values()))
        for lesson in lessons:
            try:
                assignment = gb.find_assignment(lesson.name)
            except MissingEntry:
                raise CourseError(f"{lesson.name} is not in {root / 'gradebook.db'}; rebuild the course "
                                  f"(`fastslam-course build --out {root} --force`)") from None
            subs = {sub.student.id: sub for sub in assignment.submissions}
            for sid in ids:
                person = people.get(sid)
                row = {"assignment": lesson.name, "duedate": assignment.duedate, "student_id": sid,
                       "last_name": getattr(person, "last_name", None), "first_name": getattr(person, "first_name", None),
                       "email": getattr(person, "email", None), "max_score": assignment.max_score}
                sub = subs.get(sid)
                if sub is None:
                    blank.setdefault(lesson.name, []).append(sid)
                    if sid in collected[lesson.name]:
                        ungraded.setdefault(lesson.name, []).append(sid)
                else:
                    penalty = sub.late_submission_penalty
                    row.update(timestamp=sub.timestamp, raw_score=sub.score, late_submission_penalty=penalty,
                               score=max(0.0, sub.score - penalty))
                rows.append({k: "" if row.get(k) is None else str(row[k]) for k in GRADE_COLUMNS})
    return rows, blank, ungraded


def export(root: Path, out: Path, lessons: list[str] | None = None, *, force: bool = False) -> Exported:
    """Write the grades: one row per student and lesson (nbgrader's columns), and a per-task CSV.

    The lessons exported are ``lessons`` if given, else every lesson of the
    course tree that was released (``fastslam-course release``) or has a
    submission: a lesson never handed out has no column of zeros. A student
    without a graded submission of an exported lesson gets blank score cells,
    not 0: the kit cannot tell a missed deadline from a late, excused or not
    yet collected submission, and an LMS keeps a blank as "not graded" (its
    own missing-submission rule may then give the 0).

    The per-task CSV (``out`` with ``_by_task`` appended) has a row per graded
    submission. Every text cell is escaped for spreadsheets (:func:`csv_cell`).
    Both files are written under temporary names next to ``out`` and renamed
    at the end. ``force`` replaces only grade CSVs that this command wrote
    (they are recognised by their header); inside the course tree ``out``
    must be in ``reports/``.
    """
    root, out = Path(root), Path(out)
    built = _course(root)
    if lessons:
        _lessons(lessons, built)  # an unknown or unbuilt lesson is refused before anything else
    if out.name in ("", ".", ".."):
        raise CourseError(f"--out {out} names no file; give a CSV file such as grades.csv")
    by_task = out.with_name(out.stem + "_by_task" + out.suffix)
    if _within(out, root) and not _within(out.parent, root / "reports"):
        raise CourseError(f"--out {out} is inside the course tree {root}, outside its reports/ folder; write the grades there or outside the tree")
    outer = _enclosing_tree(out)
    if outer is not None and not _within(out.parent, outer / "reports"):
        raise CourseError(f"--out {out} is inside the course tree {outer}, outside its reports/ folder; write the grades there or outside the tree")
    for p in (out, by_task):
        if p.is_dir():
            raise CourseError(f"{p} is a folder; --out names the CSV file")
        if p.exists() or p.is_symlink():
            if not force:
                raise CourseError(f"{p} exists; pass --force to overwrite it")
            if p.is_symlink() or not _is_export(p):
                raise CourseError(f"{p} exists and is not a grades CSV written by `fastslam-course export`; --force replaces only those: "
                                  "move it away or choose another --out")
    _writable(out, "--out")
    lessons_, left_out = _export_lessons(root, built, lessons)
    grade_rows, blank, ungraded = _grade_rows(root, lessons_)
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
    made = [d for d in [out.parent, *out.parent.parents] if not d.exists()]
    tmp_a = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp_b = by_task.with_name(f".{by_task.name}.{os.getpid()}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp_a, "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, fieldnames=GRADE_COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows([{k: csv_cell(v) for k, v in r.items()} for r in grade_rows])
        with open(tmp_b, "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows([{k: csv_cell(v) for k, v in r.items()} for r in rows])
        os.replace(tmp_a, out)
        os.replace(tmp_b, by_task)
    except OSError as e:
        raise _os_error(e, "writing the grades") from None
    finally:
        for t in (tmp_a, tmp_b):
            t.unlink(missing_ok=True)
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()
    return Exported(out, by_task, [l.name for l in lessons_], left_out, blank, ungraded)
