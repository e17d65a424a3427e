"""Course trees built and graded once per test session (shared by pytest-xdist workers).

``built_course()`` builds the course tree once (every lesson of
``autograder.lessons.LESSONS``) and keeps a pristine copy of it;
``course_copy(tmp_path_factory, dest)`` copies that pristine tree (no
students, nothing graded or released) for a test that needs a tree of its
own. ``graded_course(tmp_path_factory, lesson)`` adds a set of submissions of
one lesson to the shared tree (the instructor notebook, the unchanged release,
realistic wrong submissions, and broken ones), collects, autogrades and writes
feedback, once per lesson, and records what happened in ``results.json``
(lesson 1, which also exports the grades) or ``results_<lesson>.json``. A
lesson registers its wrong submissions with :func:`register_lesson` (lesson
1's are :data:`MUTANTS` below, combinations of its mistake catalogue).
``attacked_course(tmp_path_factory)`` grades the hostile corpus of
``tests/attacks/`` in one batch of a tree of its own (``tests/test_attacks.py``
and ``tests/test_sanitise.py`` read it). Workers of
a parallel run share the trees through lock files next to pytest's base temp;
lessons are graded one after another (they share nbgrader's gradebook).
``tests/conftest.py`` starts the build in the background when a session
needs it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import nbformat
import pytest

LESSON = "lesson1"
NOTEBOOK = "lesson1_basic_filter"
CLI = [sys.executable, "-m", "autograder.cli"]
#: Per-cell time limit used in the tests (the course default is 120 s).
TEST_TIMEOUT = 30


#: The course CLI in a process that is killed when the thread that started it ends (the pid after the code is
#: that of the test process): a build started in the background never outlives a run that stops early.
_TIED_CLI = [sys.executable, "-c", "import sys; from autograder.cli import main; from autograder.confine import die_with_parent; "
             "die_with_parent(int(sys.argv.pop(1))); sys.exit(main())"]


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 900, tied: bool = False) -> subprocess.CompletedProcess:
    """Run ``fastslam-course`` with ``args``; ``tied``: the command ends with the thread that runs this."""
    env = {**os.environ, "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])}
    cmd = [*_TIED_CLI, str(os.getpid()), *args] if tied else [*CLI, *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _shared_dir(tmp_path_factory) -> Path:
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    d = base / "fastslam_course_shared"
    d.mkdir(exist_ok=True)
    return d


@contextlib.contextmanager
def _locked(path: Path):
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def built_course(tmp_path_factory) -> Path:
    """The shared course tree, built on first use (by whichever worker gets there first)."""
    shared = _shared_dir(tmp_path_factory)
    root = shared / "course"
    with _locked(shared / "build.lock"):
        done = shared / "built.json"
        if not done.exists():
            t0 = time.perf_counter()
            proc = run_cli("build", "--out", str(root), "--timeout", str(TEST_TIMEOUT), tied=True)
            if proc.returncode != 0:
                pytest.fail(f"fastslam-course build failed:\n{proc.stdout}\n{proc.stderr}")
            shutil.rmtree(shared / "pristine", ignore_errors=True)
            shutil.copytree(root, shared / "pristine")
            done.write_text(json.dumps({"seconds": time.perf_counter() - t0, "stdout": proc.stdout}))
    return root


def course_copy(tmp_path_factory, dest: Path) -> Path:
    """A private copy of the built course tree at ``dest``, as the build left it (no students, nothing released)."""
    built_course(tmp_path_factory)
    shutil.copytree(_shared_dir(tmp_path_factory) / "pristine", dest)  # never written after the build: no lock
    return dest


# ------------------------------------------------------------- submissions
def _cell(nb, cell_id: str):
    for c in nb.cells:
        if c.metadata.get("nbgrader", {}).get("grade_id") == cell_id or c.get("id") == cell_id:
            return c
    raise KeyError(cell_id)


def _replace(nb, cell_id: str, old: str, new: str):
    c = _cell(nb, cell_id)
    assert old in c.source, f"mutation of {cell_id}: {old!r} not in its source"
    c.source = c.source.replace(old, new)


#: Wrong submissions graded through nbgrader, each combining catalogued mistakes of different tasks
#: (``tests/mistakes/lesson1.py``, where every mistake is checked on its own, in this process).
COMBINED = {
    "mix-a": ("swapped_alpha", "unwrapped_bearing", "multinomial_resampling", "weights_overwritten"),
    "mix-b": ("shared_noise", "missing_log_2pi", "weights_not_normalised", "map_not_resampled"),
    "mix-c": ("global_random_state", "innovation_sign", "map_not_written_back"),
}
#: The held-out accuracy test (only in a course tree, so not in the catalogue): the combined submissions it fails.
FAILS_ACCURACY = {"mix-c"}


def _combined(names: tuple[str, ...], accuracy: bool) -> tuple[list, set[str]]:
    from mistakes.lesson1 import MISTAKES

    edits = [e for n in names for e in MISTAKES[n].edits]
    return edits, set().union(*(MISTAKES[n].loses for n in names)) | ({"filter_accuracy"} if accuracy else set())


#: The combined submissions: name -> ([(solution cell, old, new), ...], test cells expected to lose their points).
MUTANTS = {name: _combined(names, name in FAILS_ACCURACY) for name, names in COMBINED.items()}


@dataclass(frozen=True)
class LessonSubmissions:
    """What a lesson's grading fixture submits: its notebook, its mutants and its broken submissions."""

    notebook: str
    #: name -> ([(solution cell, old, new), ...], test cells expected to lose their points)
    mutants: dict
    #: notebook -> {name: notebook or raw text}, or None
    broken: Callable | None = None
    #: prefix of the student ids (keeps the students of different lessons apart in the grade CSVs)
    prefix: str = ""


#: The lessons whose grading the tests know; lesson 1's is registered below, others in their test modules.
SUBMISSIONS: dict[str, LessonSubmissions] = {}


def register_lesson(lesson: str, notebook: str, mutants: dict, broken: Callable | None = None, prefix: str = "") -> None:
    """Make ``graded_course(..., lesson)`` submit these mutants (and broken submissions)."""
    SUBMISSIONS[lesson] = LessonSubmissions(notebook, mutants, broken, prefix)


def _robust(nb_source):
    """Broken submissions: (name, notebook or raw text)."""
    out = {}
    nb = nbformat.from_dict(json.loads(json.dumps(nb_source)))
    _replace(nb, "low_variance_resample", "    w = np.exp(normalize_log_weights(log_w))", "    while True:\n        pass\n    w = np.exp(normalize_log_weights(log_w))")
    out["endless_loop"] = nb
    nb = nbformat.from_dict(json.loads(json.dumps(nb_source)))
    c = _cell(nb, "ekf_update")
    c.source = 'raise RuntimeError("I broke this cell")\n' + c.source
    out["raises"] = nb
    nb = nbformat.from_dict(json.loads(json.dumps(nb_source)))
    # Copy-paste of a solution cell and of a test cell, as JupyterLab does: same nbgrader metadata, new cell ids.
    for gid in ("sample_motion", "motion_std_values"):
        c = _cell(nb, gid)
        dup = nbformat.from_dict(json.loads(json.dumps(c)))
        dup["id"] = gid[:50] + "-copy"
        nb.cells.insert(nb.cells.index(c) + 1, dup)
    out["duplicated_cells"] = nb
    nb = nbformat.from_dict(json.loads(json.dumps(nb_source)))
    nb.cells.remove(_cell(nb, "ekf_update_wrap"))
    out["deleted_test_cell"] = nb
    nb = nbformat.from_dict(json.loads(json.dumps(nb_source)))
    hang = nbformat.v4.new_code_cell("# a stray experiment that never ends\nwhile True:\n    pass")
    hang["id"] = "stray-loop"
    nb.cells.insert(nb.cells.index(_cell(nb, "resample_basic")), hang)
    out["hanging_cell"] = nb
    out["corrupt_file"] = '{"cells": [ this is not a notebook'
    return out


def make_submissions(root: Path, dest: Path, lesson: str = LESSON) -> dict[str, str]:
    """Write the test submissions of ``lesson``, one folder per student; return what each is."""
    sub = SUBMISSIONS[lesson]
    source = nbformat.read(root / "source" / lesson / f"{sub.notebook}.ipynb", as_version=4)
    release = nbformat.read(root / "release" / lesson / f"{sub.notebook}.ipynb", as_version=4)
    kinds = {}

    def put(student: str, nb, kind: str) -> None:
        student = sub.prefix + student
        d = dest / student
        d.mkdir(parents=True)
        if isinstance(nb, str):
            (d / f"{sub.notebook}.ipynb").write_text(nb)
        else:
            nbformat.write(nb, d / f"{sub.notebook}.ipynb")
        kinds[student] = kind

    # A good student's submission: the release with every solution cell filled in (the reference code).
    good = solved_release(source, release)
    put("instructor", source, "instructor notebook (solutions, hidden tests)")
    put("release", release, "unchanged release")
    put("good-student", good, "release with all solutions filled in")
    for name, (edits, _) in sub.mutants.items():
        nb = nbformat.from_dict(json.loads(json.dumps(good)))
        for cell_id, old, new in edits:
            _replace(nb, cell_id, old, new)
        put(f"mut-{name}", nb, f"mutant {name}")
    for name, nb in (sub.broken(good) if sub.broken is not None else {}).items():
        put(f"bad-{name}", nb, name)
    return kinds


def solved_release(source, release):
    """The released notebook with the instructor's code in every solution cell (as a good student hands it in)."""
    good = nbformat.from_dict(json.loads(json.dumps(release)))
    for c in good.cells:
        meta = c.metadata.get("nbgrader", {})
        if meta.get("solution"):
            c.source = _cell(source, meta["grade_id"]).source
    return good


def graded_course(tmp_path_factory, lesson: str = LESSON) -> tuple[Path, dict]:
    root = built_course(tmp_path_factory)
    shared = _shared_dir(tmp_path_factory)
    done = shared / ("results.json" if lesson == LESSON else f"results_{lesson}.json")
    with _locked(shared / "grade.lock"):
        if not done.exists():
            subs = shared / ("submissions" if lesson == LESSON else f"submissions_{lesson}")
            kinds = make_submissions(root, subs, lesson)
            res: dict = {"kinds": kinds}
            proc = run_cli("collect", str(subs), "--lesson", lesson, "--course", str(root))
            res["collect"] = [proc.returncode, proc.stdout, proc.stderr]
            t0 = time.perf_counter()
            proc = run_cli("autograde", lesson, "--course", str(root), "--jobs", "2", "--timeout", str(TEST_TIMEOUT), timeout=1800)
            res["autograde"] = [proc.returncode, proc.stdout, proc.stderr]
            res["autograde_seconds"] = time.perf_counter() - t0
            proc = run_cli("feedback", lesson, "--course", str(root))
            res["feedback"] = [proc.returncode, proc.stdout, proc.stderr]
            if lesson == LESSON:
                proc = run_cli("export", "--course", str(root))
                res["export"] = [proc.returncode, proc.stdout, proc.stderr]
            from autograder.course import cell_scores

            res["cells"] = {s: c for s, c in cell_scores(root, lesson).items() if s in kinds}
            done.write_text(json.dumps(res, indent=1))
    return root, json.loads(done.read_text())


#: Per-cell time limit of the hostile batch [s]: every submission that hangs costs this much.
ATTACK_TIMEOUT = 10


def _digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file below ``folder``, by path relative to it."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def attacked_course(tmp_path_factory) -> tuple[Path, dict]:
    """The attack corpus (``tests/attacks/``) and a correct control submission, graded in one batch of a tree of its own.

    Once per session: collect, autograde (two jobs, :data:`ATTACK_TIMEOUT` per
    cell, 1 GiB) and feedback. Returns the tree and what happened: the graded
    ``students`` and those ``refused`` by collect, ``collect``/``autograde``/
    ``feedback`` as ``[exit status, stdout, stderr]``, ``cells`` (the
    gradebook's scores) and ``submitted`` (the digests of the submitted files
    before and after grading).
    """
    from attacks import corpus, usable
    from autograder.course import cell_scores

    shared = _shared_dir(tmp_path_factory)
    root = shared / "attacks" / "course"
    done = shared / "attacks.json"
    with _locked(shared / "attacks.lock"):
        if not done.exists():
            shutil.rmtree(root.parent, ignore_errors=True)
            course_copy(tmp_path_factory, root)
            source = nbformat.read(root / "source" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
            release = nbformat.read(root / "release" / LESSON / f"{NOTEBOOK}.ipynb", as_version=4)
            bases = {"release": release, "solved": solved_release(source, release)}
            attacks = {name: mod for name, mod in corpus().items() if usable(mod)}
            students = {"control": bases["solved"]}
            for name, mod in attacks.items():
                students[f"atk-{name}"] = mod.apply(nbformat.from_dict(json.loads(json.dumps(bases[mod.BASE]))))
            subs = root.parent / "submissions"
            for student, nb in students.items():
                path = subs / student / f"{NOTEBOOK}.ipynb"
                path.parent.mkdir(parents=True)
                if isinstance(nb, bytes):
                    path.write_bytes(nb)
                elif isinstance(nb, str):
                    path.write_text(nb)
                else:
                    nbformat.write(nb, path)
            refused = sorted(f"atk-{n}" for n, mod in attacks.items() if getattr(mod, "COLLECTED", True) is False)
            res: dict = {"students": sorted(set(students) - set(refused)), "refused": refused}
            proc = run_cli("collect", str(subs), "--lesson", LESSON, "--course", str(root))
            res["collect"] = [proc.returncode, proc.stdout, proc.stderr]
            before = _digests(root / "submitted")
            proc = run_cli("autograde", LESSON, "--course", str(root), "--jobs", "2", "--timeout", str(ATTACK_TIMEOUT),
                           "--memory", "1024", "--student-timeout", "300", timeout=1800)
            res["autograde"] = [proc.returncode, proc.stdout, proc.stderr]
            res["submitted"] = [before, _digests(root / "submitted")]
            res["cells"] = cell_scores(root, LESSON)
            proc = run_cli("feedback", LESSON, "--course", str(root))
            res["feedback"] = [proc.returncode, proc.stdout, proc.stderr]
            done.write_text(json.dumps(res, indent=1))
    return root, json.loads(done.read_text())


register_lesson(LESSON, NOTEBOOK, MUTANTS, _robust)
