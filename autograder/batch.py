"""Autograding a batch of submissions: parallel, resumable, one writer for the grades.

``jobs`` grading processes each keep a warm :class:`autograder.sandbox.Zygote`
and grade one submission at a time (:func:`autograder.engine.grade_submission`).
Only this process writes results, in an order that survives being killed at
any point:

1. the autograded notebook, ``timestamp.txt`` and ``grading.json`` go to a
   staging folder ``reports/autograde/.staging/<student>.<lesson>/``;
2. the scores go into ``gradebook.db``, by nbgrader's rules, in one SQLite
   transaction per student (after the submission's row);
3. the staging folder replaces ``autograded/<student>/<lesson>/`` by renames.

``grading.json`` (written last, moved in last) marks a student as done and
records the digest of the graded file and of the grading inputs
(:func:`grading_inputs`: the hidden checks and the kit code they import, the
release, the held-out data, the limits). A later run skips students whose
submission and inputs are both unchanged, so an interrupted batch resumes
where it stopped; when the inputs changed since a student's last grading, it
regrades and says which inputs changed. Regrading one student touches only
that student's rows and folder. The submitted files are only ever read.
"""

from __future__ import annotations

import ast
import concurrent.futures as cf
import fcntl
import functools
import hashlib
import importlib.util
import json
import multiprocessing
import os
import shutil
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import nbformat

from autograder.confine import die_with_parent
from autograder.sandbox import Limits

__all__ = ["GradeResult", "grade_batch", "grading_inputs", "DONE_FILE", "INPUTS"]

DONE_FILE = "grading.json"
#: Version of ``grading.json``: 2 records the grading inputs (a record of version 1 is graded again).
FORMAT = 2


@dataclass
class GradeResult:
    student: str
    ok: bool
    seconds: float
    score: float | None
    max_score: float | None
    message: str


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ------------------------------------------------------- the grading inputs
#: The grading inputs besides the submission, as ``grading.json`` names them and as the batch reports them.
INPUTS = {"checks": "the hidden checks", "release": "the release", "heldout": "the held-out data", "limits": "the limits"}
#: The kit's packages: the modules of these that the hidden checks import are grading inputs.
_KIT_PACKAGES = ("autograder", "solutions", "sim")


def grading_inputs(root: Path, lesson: Any, limits: Limits, student_timeout: float) -> dict[str, dict[str, Any]]:
    """What grading a submission of ``lesson`` depends on besides the submission, item by item.

    Returns ``{part: {item: digest or value}}`` with the parts of :data:`INPUTS`:

    - ``checks``: the source (SHA-256) of ``autograder.checks.<lesson>`` and of
      every module of the kit's packages (``autograder``, ``solutions``,
      ``sim``) that it imports, directly or through others, found by reading
      the sources (nothing is imported); keyed by module name;
    - ``release``: the released notebook's cells (type, id, source, nbgrader
      metadata), the hidden test code of the instructor notebook, and the
      public data the student's code runs on; keyed by path in the course tree;
    - ``heldout``: every file of ``autograder_data/<lesson>/`` (held-out logs, bounds);
    - ``limits``: the sandbox's limits and the time limit of a whole notebook [s].

    Outputs and other metadata of the notebooks do not count: running the
    instructor notebook in Jupyter changes no input. Files and folders whose
    names start with ``.`` (``.ipynb_checkpoints``) are left out.
    """
    root = Path(root)
    name = lesson.name
    release = {f"release/{name}/{lesson.notebook}.ipynb": _notebook_digest(root / "release" / name / f"{lesson.notebook}.ipynb", _release_cell),
               f"source/{name}/{lesson.notebook}.ipynb": _notebook_digest(root / "source" / name / f"{lesson.notebook}.ipynb", _hidden_test)}
    release |= _files(root, root / "release" / name / "data")
    return {
        "checks": {m: _digest(p) for m, p in sorted(_check_modules(f"autograder.checks.{name}").items())},
        "release": release,
        "heldout": _files(root, root / "autograder_data" / name),
        "limits": {**asdict(limits), "student_seconds": student_timeout},
    }


def _files(root: Path, folder: Path) -> dict[str, str]:
    """``{path relative to root: digest}`` of the files below ``folder`` (none if it does not exist)."""
    if not folder.is_dir():
        return {}
    return {p.relative_to(root).as_posix(): _digest(p) for p in sorted(folder.rglob("*"))
            if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts)}


def _release_cell(cell: dict) -> dict:
    return {"cell_type": cell.get("cell_type"), "id": cell.get("id"), "source": cell.get("source"),
            "nbgrader": (cell.get("metadata") or {}).get("nbgrader")}


def _hidden_test(cell: dict) -> dict | None:
    """A test cell of the instructor notebook (the engine runs its code, hidden tests included, in place of the release's)."""
    nbg = (cell.get("metadata") or {}).get("nbgrader") or {}
    if cell.get("cell_type") == "code" and nbg.get("grade") and not nbg.get("solution"):
        return {"grade_id": nbg.get("grade_id"), "source": cell.get("source")}
    return None


def _notebook_digest(path: Path, keep: Callable[[dict], dict | None]) -> str:
    """The digest of what ``keep`` takes of each cell of the notebook at ``path`` (of its bytes if it is no notebook)."""
    data = path.read_bytes()
    try:
        cells = [keep(c) for c in json.loads(data)["cells"]]
    except (ValueError, KeyError, TypeError, AttributeError):
        return hashlib.sha256(data).hexdigest()
    return hashlib.sha256(json.dumps([c for c in cells if c is not None], sort_keys=True).encode()).hexdigest()


@functools.lru_cache(maxsize=None)
def _package_folder(top: str) -> Path | None:
    spec = importlib.util.find_spec(top)  # a top-level package is found, not imported
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def _module_file(module: str) -> Path | None:
    """The source file of the kit's module ``module`` (a package's ``__init__.py``), or None (not the kit's, not a module)."""
    top, *rest = module.split(".")
    folder = _package_folder(top) if top in _KIT_PACKAGES else None
    if folder is None:
        return None
    base = folder.joinpath(*rest)
    for p in (base / "__init__.py", base.parent / (base.name + ".py")):
        if p.is_file():
            return p
    return None


def _imports(module: str, path: Path) -> set[str]:
    """The modules that ``module`` (at ``path``) may import, anywhere in its code, with their packages.

    ``from a import b`` counts ``a`` and ``a.b`` (``b`` may be a module); relative imports are resolved.
    A module that does not parse imports nothing here (its own digest still counts; grading reports the error).
    """
    try:
        tree = ast.parse(path.read_bytes(), filename=str(path))
    except (SyntaxError, ValueError):
        return set()
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")[: None if path.name == "__init__.py" else -1]
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, *([node.module] if node.module else [])])
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return {".".join(n.split(".")[:i]) for n in names if n for i in range(1, n.count(".") + 2)}


def _check_modules(start: str) -> dict[str, Path]:
    """``start`` and every module of the kit it imports, directly or through others: ``{module: source file}``."""
    found: dict[str, Path] = {}
    todo = [".".join(start.split(".")[:i]) for i in range(1, start.count(".") + 2)]
    while todo:
        module = todo.pop()
        if module in found:
            continue
        path = _module_file(module)
        if path is None:
            continue
        found[module] = path
        todo.extend(_imports(module, path) - found.keys())
    return found


def _changed(before: dict, now: dict) -> dict[str, list[str]]:
    """``{part: [items that differ]}`` between two records of :func:`grading_inputs` (only the parts that changed)."""
    out = {}
    for part in INPUTS:
        a, b = before.get(part), now[part]
        if a == b:
            continue
        if not isinstance(a, dict):
            out[part] = []
        elif part == "limits":
            out[part] = [f"{k} {a.get(k)} -> {b.get(k)}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        else:
            out[part] = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    return out


def _reason(changed: dict[str, list[str]]) -> str:
    """Which inputs changed, in words: ``the hidden checks (autograder.checks.lesson1)``."""
    said = []
    for part, items in changed.items():
        shown = ", ".join(items[:3]) + (f" and {len(items) - 3} more" if len(items) > 3 else "")
        said.append(f"{INPUTS[part]} ({shown})" if shown else INPUTS[part])
    return said[0] if len(said) == 1 else ", ".join(said[:-1]) + " and " + said[-1]


# ------------------------------------------------------ the grading processes
_STATE: dict[str, Any] = {}


def _init(root: str, lesson: str, limits: dict, confine: bool, workdir: str, cpus: Any = None,
          parent: int | None = None) -> None:
    """Set up one grading process: the lesson's notebooks and checks, and a zygote.

    The process and its student processes share one CPU (from ``cpus``, a
    queue): they take turns, and a round trip between them is faster on one
    CPU than across two. The process dies with the batch's
    process (``parent``, its pid), however that ends (``kill -9`` too), and
    its zygote and student processes with it; it holds a shared lock on the
    work folder while it lives (see :func:`_reclaim_stale_workdirs`).
    """
    import importlib

    if parent is not None:
        die_with_parent(parent, status=1)
    _STATE["lock"] = _lock(Path(workdir), fcntl.LOCK_SH)

    from autograder.checks import COURSE_ROOT_ENV
    from autograder.lessons import LESSONS, get_lesson
    from autograder.sandbox import Zygote

    os.environ[COURSE_ROOT_ENV] = root
    if cpus is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {cpus.get(timeout=5)})
        except Exception:
            pass
    les = get_lesson(lesson)
    r = Path(root)
    _STATE.update(
        lesson=les,
        release=nbformat.read(r / "release" / lesson / f"{les.notebook}.ipynb", as_version=4),
        source=nbformat.read(r / "source" / lesson / f"{les.notebook}.ipynb", as_version=4),
        checks=importlib.import_module(f"autograder.checks.{lesson}"),
        limits=Limits(**limits),
        data=r / "release" / lesson / "data",
        workdir=Path(tempfile.mkdtemp(prefix=f"grade-{os.getpid()}-", dir=workdir)),
        others=_other_ids(r, lesson, LESSONS),
        confine=confine,
    )
    _STATE["zygote"] = Zygote(_STATE["workdir"] / "zygote", confine=confine)


def _other_ids(root: Path, lesson: str, lessons: dict) -> dict[str, set[str]]:
    out = {}
    for name, les in lessons.items():
        p = root / "release" / name / f"{les.notebook}.ipynb"
        if name != lesson and p.is_file():
            nb = nbformat.read(p, as_version=4)
            out[f"{name} ({les.notebook})"] = {c.metadata.get("nbgrader", {}).get("grade_id") for c in nb.cells} - {None}
    return out


def _grade(student: str, path: str, deadline: float) -> dict:
    from autograder.engine import grade_submission

    from autograder.sandbox import Zygote

    st = _STATE
    if not st["zygote"].alive():  # it died (killed, out of memory): start a new one
        st["zygote"].close()
        st["zygote"] = Zygote(st["workdir"] / "zygote", confine=st["confine"])
    try:
        outcome = grade_submission(
            Path(path), release=st["release"], source=st["source"], checks=st["checks"], zygote=st["zygote"],
            sandbox=st["workdir"] / "sandbox", data=st["data"], limits=st["limits"], other_lessons=st["others"],
            deadline=deadline,
        )
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # noqa: BLE001: whatever this submission made the grader do costs this submission only
        import traceback

        return {"student": student, "failed": f"grading it failed ({type(e).__name__}: {str(e)[:300]})",
                "traceback": "".join(traceback.format_exception(type(e), e, e.__traceback__))}
    return {
        "student": student,
        "notebook": nbformat.writes(outcome.notebook),
        "tests": outcome.tests,
        "problems": outcome.problems,
        "limits": outcome.limits,
        "seconds": outcome.seconds,
        "confined": outcome.confined,
        "restarts": outcome.restarts,
        "internal_errors": outcome.internal_errors,
    }


# ------------------------------------------------------------------ the batch
def grade_batch(
    root: Path,
    lesson: Any,
    students: list[str],
    *,
    force: bool = False,
    limits: Limits = Limits(),
    jobs: int = 1,
    student_timeout: float,
    confine: bool = True,
    progress: Callable[[str], None] = print,
) -> list[GradeResult]:
    """Grade ``students``' submissions of ``lesson`` (an :class:`autograder.lessons.Lesson`) in the course tree ``root``."""
    root = Path(root).resolve()
    logs = root / "reports" / "autograde" / lesson.name
    logs.mkdir(parents=True, exist_ok=True)
    staging = root / "reports" / "autograde" / ".staging"  # not in autograded/, where nbgrader expects only students
    _recover(root, staging)
    _reclaim_stale_workdirs()
    inputs = grading_inputs(root, lesson, limits, student_timeout)
    results: dict[str, GradeResult] = {}
    todo: list[tuple[str, Path, str]] = []
    why: Counter[str] = Counter()  # why students graded before are graded again: how many
    for s in students:
        path = root / "submitted" / s / lesson.name / f"{lesson.notebook}.ipynb"
        if not path.is_file():
            results[s] = GradeResult(s, False, 0.0, None, None, f"no {lesson.notebook}.ipynb in submitted/{s}/{lesson.name}/")
            continue
        digest = _digest(path)
        done = root / "autograded" / s / lesson.name / DONE_FILE
        if done.is_file() and not force:
            try:
                info = json.loads(done.read_text())
            except ValueError:
                info = {}
            if not isinstance(info, dict):
                info = {}
            if info.get("digest") != digest:
                why["the submitted file changed since its last grading"] += 1
            elif info.get("format") != FORMAT or not isinstance(info.get("inputs"), dict):
                why["graded by an earlier version of the kit, which did not record the grading inputs"] += 1
            elif changed := _changed(info["inputs"], inputs):
                why[f"{_reason(changed)} changed since the last grading"] += 1
            else:
                score = _score(root, lesson.name, s)
                results[s] = GradeResult(s, True, 0.0, *score, "already graded (use --force to regrade)")
                progress(_line(results[s]))
                continue
        todo.append((s, path, digest))
    for reason, n in why.items():
        progress(f"{reason}: regrading {n} submission{'s' if n != 1 else ''}")

    if todo:
        if confine:
            _warn_unconfined(progress)
        workdir, lock = _new_workdir()
        ctx = multiprocessing.get_context("spawn")
        n = max(1, min(int(jobs), len(todo)))
        cpus = ctx.Queue()
        available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
        for i in range(n):
            cpus.put(available[i % len(available)])
        init = (str(root), lesson.name, asdict(limits), confine, workdir, cpus, os.getpid())
        pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init, initargs=init)
        try:
            futures = {pool.submit(_grade, s, str(p), student_timeout): (s, p, d) for s, p, d in todo}
            for fut in cf.as_completed(futures):
                s, p, d = futures[fut]
                try:
                    res = fut.result()
                except Exception as e:  # noqa: BLE001: a grading process failed; the others go on
                    results[s] = GradeResult(s, False, 0.0, None, None, f"not graded: the grading process failed ({type(e).__name__}: {e})")
                    (logs / f"{s}.log").write_text(f"grading process failed: {type(e).__name__}: {e}\n")
                else:
                    if "failed" in res:
                        results[s] = GradeResult(s, False, 0.0, None, None, f"not graded: {res['failed']}")
                        (logs / f"{s}.log").write_text(f"not graded: {res['failed']}\n{res['traceback']}")
                    else:
                        try:
                            results[s] = _commit(root, lesson, s, p, d, inputs, res, staging, logs)
                        except (OSError, ValueError, TypeError, KeyError) as e:  # its result cannot be stored: the others go on
                            results[s] = GradeResult(s, False, 0.0, None, None,
                                                     f"not graded: its result could not be stored ({type(e).__name__}: {e})")
                            (logs / f"{s}.log").write_text(f"the result could not be stored: {type(e).__name__}: {e}\n")
                progress(_line(results[s]))
        except BaseException:
            procs = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:  # their zygotes and student processes die with them (PR_SET_PDEATHSIG)
                proc.kill()
            raise
        else:
            pool.shutdown(wait=True)
        finally:
            shutil.rmtree(workdir, ignore_errors=True)
            os.close(lock)
    shutil.rmtree(staging, ignore_errors=True)
    return [results[s] for s in students]


def _line(r: GradeResult) -> str:
    score = "-" if r.score is None else f"{r.score:g}/{r.max_score:g}"
    return f"{r.student:>20}  {score:>9}  {r.seconds:6.1f} s  {r.message}"


#: The batch's temporary work folders (zygotes, sandboxes) are ``<tempdir>/<WORKDIR_PREFIX>*``.
WORKDIR_PREFIX = "fastslam-grading-"
_LOCK = ".lock"


def _lock(folder: Path, how: int) -> int:
    """Open ``folder``'s lock file and lock it (``fcntl.LOCK_SH``, ``LOCK_EX``, maybe with ``LOCK_NB``); the fd."""
    fd = os.open(folder / _LOCK, os.O_RDWR | os.O_CLOEXEC)
    try:
        fcntl.flock(fd, how)
    except OSError:
        os.close(fd)
        raise
    return fd


def _new_workdir() -> tuple[str, int]:
    """A new work folder for this batch, and the fd of the shared lock this process holds on it until the end.

    The lock file is locked before it gets its name, so that no other run can
    ever take the folder for stale.
    """
    workdir = tempfile.mkdtemp(prefix=WORKDIR_PREFIX)
    fd = os.open(os.path.join(workdir, _LOCK + ".new"), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    fcntl.flock(fd, fcntl.LOCK_SH)
    os.rename(os.path.join(workdir, _LOCK + ".new"), os.path.join(workdir, _LOCK))
    return workdir, fd


def _reclaim_stale_workdirs() -> list[Path]:
    """Remove the work folders of batches that ended without cleaning up (``kill -9``, power loss).

    A batch's process and its grading processes hold a shared lock on their
    folder's lock file while they live; a folder of ours whose lock nobody
    holds is stale. Folders without a lock file (another program's, or of a
    kit before this rule) are left alone.
    """
    base = Path(tempfile.gettempdir())
    removed = []
    try:
        entries = list(base.glob(WORKDIR_PREFIX + "*"))
    except OSError:
        return removed
    for d in entries:
        try:
            if not d.is_dir() or d.is_symlink() or d.stat().st_uid != os.geteuid():
                continue
            fd = _lock(d, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # no lock file, or a live batch holds it
            continue
        try:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
        finally:
            os.close(fd)
    return removed


def _warn_unconfined(progress: Callable[[str], None]) -> None:
    """Say which parts of the confinement this system cannot enforce (they degrade, visibly)."""
    from autograder import confine

    can = confine.probe()
    if not can["namespaces"]:
        progress("warning: this system does not let the grader make user namespaces (an AppArmor policy or a sysctl): "
                 "student code runs without its own PID and network namespace and without a process limit; "
                 "a subreaper still ends the processes it leaves behind")
    if not can["seccomp"]:
        progress(f"warning: the socket filter is not available on this system ({os.uname().machine}): student code "
                 "could reach local UNIX sockets" + ("" if can["namespaces"] else " and the network (but TCP)"))


def _recover(root: Path, staging: Path) -> None:
    """Drop what an interrupted batch left half done (its students are graded again)."""
    if staging.is_dir():
        shutil.rmtree(staging)


def _commit(root: Path, lesson: Any, student: str, path: Path, digest: str, inputs: dict, res: dict, staging: Path,
            logs: Path) -> GradeResult:
    """Store one student's result: staging folder, gradebook transaction, then the folder into place.

    ``digest`` is the graded file's, ``inputs`` the :func:`grading_inputs` it was graded with.
    """
    stage = staging / f"{student}.{lesson.name}"
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    nb_path = stage / f"{lesson.notebook}.ipynb"
    nb_path.write_text(res["notebook"])
    stamp = path.parent / "timestamp.txt"
    if stamp.is_file():
        shutil.copy2(stamp, stage / "timestamp.txt")
    _log(logs / f"{student}.log", res)
    _gradebook(root, lesson, student, nbformat.reads(res["notebook"], as_version=4), stamp if stamp.is_file() else None)
    info = {"format": FORMAT, "digest": digest, "inputs": inputs, "tests": res["tests"], "problems": res["problems"], "limits": res["limits"],
            "seconds": round(res["seconds"], 3), "confined": res["confined"], "graded": time.strftime("%Y-%m-%dT%H:%M:%S")}
    tmp = stage / (DONE_FILE + ".tmp")
    tmp.write_text(json.dumps(info, indent=1))
    os.replace(tmp, stage / DONE_FILE)
    final = root / "autograded" / student / lesson.name
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        old = staging / f"{student}.{lesson.name}.old"
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
        os.replace(stage, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(stage, final)
    score = _score(root, lesson.name, student)
    msg = "graded"
    if res["limits"]:
        msg += f" (hit {', '.join(res['limits'])})"
    if res["internal_errors"]:
        msg += f" - {len(res['internal_errors'])} check(s) failed internally, see the log"
    return GradeResult(student, True, res["seconds"], *score, msg)


def _log(path: Path, res: dict) -> None:
    lines = [f"graded in {res['seconds']:.1f} s; student code confined: {res['confined']}; restarts: {res['restarts']}"]
    lines += [f"problem: {p}" for p in res["problems"]]
    lines += [f"limit: {x}" for x in res["limits"]]
    for gid, t in res["tests"].items():
        lines.append(f"{gid}: {t['points']:g}/{t['max_points']:g}  {t['message']}")
    lines += [f"INTERNAL ERROR of a check (not the student's fault):\n{e}" for e in res["internal_errors"]]
    path.write_text("\n".join(lines) + "\n")


def _gradebook(root: Path, lesson: Any, student: str, nb: Any, stamp: Path | None) -> None:
    """Write one student's scores as ``nbgrader autograde`` does (its rules), in one transaction.

    Test cells score by their outputs (an error: zero; else full points), answer
    cells wait for manual grading unless unchanged, graded cells missing from
    the notebook score zero.
    """
    from nbgrader import utils
    from nbgrader.api import Gradebook

    import warnings

    warnings.filterwarnings("ignore", module="nbgrader")  # nbgrader's own SQLAlchemy session warnings
    try:
        from sqlalchemy.exc import SAWarning

        warnings.filterwarnings("ignore", category=SAWarning)
    except ImportError:
        pass
    url = f"sqlite:///{root / 'gradebook.db'}"
    timestamp = None
    if stamp is not None:
        try:
            timestamp = utils.parse_utc(stamp.read_text().strip())
        except Exception:
            timestamp = None
    with Gradebook(url) as gb:
        gb.update_or_create_student(student)
        gb.update_or_create_submission(lesson.name, student, timestamp=timestamp)
    present = set()
    with Gradebook(url) as gb:
        for cell in nb.cells:
            gid = cell.metadata.get("nbgrader", {}).get("grade_id")
            if not gid:
                continue
            present.add(gid)
            if utils.is_grade(cell):
                grade = gb.find_grade(gid, lesson.notebook, lesson.name, student)
                grade.auto_score, _ = utils.determine_grade(cell)
                grade.needs_manual_grade = grade.manual_score is not None or grade.auto_score is None
            if utils.is_solution(cell) or utils.is_task(cell):
                comment = gb.find_comment(gid, lesson.notebook, lesson.name, student)
                unchanged = cell.metadata.nbgrader.get("checksum") == utils.compute_checksum(cell)
                comment.auto_comment = "No response." if unchanged and not utils.is_task(cell) else None
        sub = gb.find_submission_notebook(lesson.notebook, lesson.name, student)
        for grade in sub.grades:
            if grade.cell.name not in present and grade.manual_score is None:
                grade.auto_score = 0.0
                grade.needs_manual_grade = False
        gb.db.commit()


def _score(root: Path, lesson: str, student: str) -> tuple[float | None, float | None]:
    from nbgrader.api import Gradebook, MissingEntry

    with Gradebook(f"sqlite:///{root / 'gradebook.db'}") as gb:
        try:
            sub = gb.find_submission(lesson, student)
        except MissingEntry:
            return None, None
        return float(sub.score), float(sub.max_score)
