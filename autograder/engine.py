"""Grading one submission: read it, run it sandboxed, run the hidden checks here.

:func:`grade_submission` is the whole path of one notebook:

1. **Read** the file as untrusted input (:func:`read_submission`): size, UTF-8,
   JSON, notebook structure, lesson. A file that is no notebook of this lesson
   is graded as an empty submission, with a message saying what is wrong.
2. **Assemble** the notebook to run (:func:`assemble`): the student's cells in
   the student's order; every locked cell (instructions, provided code,
   self-checks, graded tests) is the release's version, whatever the file
   says; solution cells keep the student's code; duplicated graded cells
   count once (the last copy); nbgrader metadata always comes from the
   release, so a file cannot change points or turn cells into tests.
3. **Run** the code cells in a sandboxed worker (:mod:`autograder.sandbox`),
   one at a time. At every test cell the worker forks a check process from
   its current state, and the lesson's hidden check
   (``autograder.checks.<lesson>.grade``) runs *here*, calling the student's
   functions in that process. A cell that ends the worker (``exit()``, a
   crash, a limit) costs that cell; the worker is restarted and the cells
   before it are run again.

The result holds the autograded notebook (outputs included, as nbgrader
writes it) and every test's verdict and message.
"""

from __future__ import annotations

import copy
import json
import shutil
import signal
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import nbformat

from autograder.sandbox import Limits, RemoteNamespace, Session, WorkerDied, Zygote
from autograder.sanitise import sanitise_outcome
from sim.course.checks import CheckFailed, NotImplementedYet

__all__ = ["Unusable", "Outcome", "read_submission", "assemble", "grade_submission", "MAX_NOTEBOOK_BYTES"]

#: Largest notebook file read [bytes]; a lesson notebook with outputs is well below 10 MiB.
MAX_NOTEBOOK_BYTES = 32 * 2**20
#: How often the student's process may be restarted after it ended during a cell.
MAX_RESTARTS = 3
#: Grade ids of the locked public self-check cells (see autograder.notebooks).
SELFCHECK = "selfcheck_"


class Unusable(ValueError):
    """The file cannot be graded as this lesson's notebook; the message says why, for the student."""


@dataclass
class Outcome:
    """What grading one submission gave."""

    notebook: Any  # nbformat.NotebookNode: the autograded notebook
    tests: dict[str, dict] = field(default_factory=dict)  # grade id -> {passed, points, max_points, message}
    problems: list[str] = field(default_factory=list)  # about the file itself, for the feedback
    limits: list[str] = field(default_factory=list)  # limits the submission ran into
    seconds: float = 0.0
    confined: dict = field(default_factory=dict)
    restarts: int = 0
    internal_errors: list[str] = field(default_factory=list)  # check failures of ours, for the instructor



# ------------------------------------------------------------------ reading
def read_submission(path: Path, release: Any, other_lessons: dict[str, set[str]] | None = None) -> tuple[list[dict], list[str]]:
    """The cells of the submitted notebook, checked; and notes on what was wrong with the file.

    Raises :class:`Unusable` when nothing of it can be graded.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as e:
        raise Unusable(f"the submission cannot be read ({e.strerror})") from None
    if size > MAX_NOTEBOOK_BYTES:
        raise Unusable(f"the notebook file is {size / 2**20:.0f} MiB, more than the limit of {MAX_NOTEBOOK_BYTES // 2**20} MiB "
                       "(clear its outputs, Kernel > Restart & Clear Output, and submit it again)")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise Unusable(f"the file is not a notebook: it is not UTF-8 text (byte {e.start})") from None
    try:
        nb = json.loads(text)
    except json.JSONDecodeError as e:
        raise Unusable(f"the file is not a valid notebook: invalid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    except RecursionError:
        raise Unusable("the file is not a valid notebook: its JSON is nested too deeply") from None
    if not isinstance(nb, dict):
        raise Unusable("the file is not a Jupyter notebook (its JSON is not an object)")
    notes: list[str] = []
    if nb.get("nbformat") == 3 or "worksheets" in nb:
        try:
            nb = json.loads(json.dumps(nbformat.convert(nbformat.from_dict(nb), 4)))
            notes.append("the notebook was in the old format 3 and was converted")
        except Exception:
            raise Unusable("the file is an old (format 3) notebook that cannot be converted") from None
    cells = nb.get("cells")
    if not isinstance(cells, list):
        raise Unusable("the file is not a Jupyter notebook (it has no list of cells)")
    kernel = (nb.get("metadata") or {}).get("kernelspec") if isinstance(nb.get("metadata"), dict) else None
    name = kernel.get("name") if isinstance(kernel, dict) else None
    if name not in (None, "python3"):
        notes.append(f"the notebook's kernel was {str(name)[:40]!r}; it was graded with Python 3")
    out, bad = [], 0
    for c in cells:
        if not isinstance(c, dict) or c.get("cell_type") not in ("code", "markdown", "raw"):
            bad += 1
            continue
        src = c.get("source", "")
        if isinstance(src, list):
            src = "".join(s for s in src if isinstance(s, str))
        if not isinstance(src, str):
            bad += 1
            continue
        meta = c.get("metadata") if isinstance(c.get("metadata"), dict) else {}
        nbg = meta.get("nbgrader") if isinstance(meta.get("nbgrader"), dict) else {}
        gid = nbg.get("grade_id") if isinstance(nbg.get("grade_id"), str) else None
        out.append({"cell_type": c["cell_type"], "source": src, "grade_id": gid})
    if bad:
        notes.append(f"{bad} malformed cell(s) of the file were skipped")
    known = {c.metadata.get("nbgrader", {}).get("grade_id") for c in release.cells} - {None}
    ids = {c["grade_id"] for c in out} - {None}
    if ids and not ids & known:
        for other, other_ids in (other_lessons or {}).items():
            if len(ids & other_ids) >= max(1, len(ids) // 2):
                raise Unusable(f"this is the notebook of {other}, not of this lesson: submit the right notebook")
        raise Unusable("none of the notebook's graded cells belongs to this lesson: submit the notebook of the release")
    if not ids:
        notes.append("the notebook has none of the release's graded cells (was it made from the release notebook?): "
                     "its code was run, but every test cell is missing")
    return out, notes


# --------------------------------------------------------------- assembling
def _nbg(cell: Any) -> dict:
    return cell.metadata.get("nbgrader", {}) if hasattr(cell, "metadata") else {}


def assemble(cells: list[dict], release: Any, source: Any) -> tuple[Any, list[dict], list[str], list[str]]:
    """The notebook to run and return: ``(notebook, plan, notes, missing test ids)``.

    ``plan`` has one entry per output cell: ``{"run": "code" | "test" | None, "grade_id", "source"}``.
    """
    rel = {_nbg(c).get("grade_id"): c for c in release.cells if _nbg(c).get("grade_id")}
    src = {_nbg(c).get("grade_id"): c for c in source.cells if _nbg(c).get("grade_id")}
    last = {}
    for i, c in enumerate(cells):
        if c["grade_id"] in rel:
            last[c["grade_id"]] = i
    notes, dup = [], set()
    nb = nbformat.v4.new_notebook(metadata=copy.deepcopy(release.metadata))
    plan = []
    for i, c in enumerate(cells):
        gid = c["grade_id"]
        if gid in rel and last[gid] != i:
            dup.add(gid)
            if _nbg(rel[gid]).get("locked"):
                continue  # an extra copy of a locked cell: the one kept is the original
            gid = None  # an earlier copy of the student's own cell: plain code, it runs but is not graded
        if gid is None or gid not in rel:
            if c["grade_id"] is not None and c["grade_id"] not in rel:
                notes.append(f"a cell claimed to be graded cell {c['grade_id'][:40]!r}, which this lesson does not have: "
                             "it was treated as your own cell")
            cell = (nbformat.v4.new_code_cell if c["cell_type"] == "code" else nbformat.v4.new_markdown_cell)(c["source"])
            nb.cells.append(cell)
            plan.append({"run": "code" if c["cell_type"] == "code" else None, "grade_id": None, "source": c["source"]})
            continue
        r = rel[gid]
        meta = copy.deepcopy(dict(r.metadata))
        info = _nbg(r)
        if info.get("locked"):
            original = src[gid].source if (info.get("grade") and r.cell_type == "code" and gid in src) else r.source
            if c["source"].strip() != r.source.strip() and not info.get("grade"):
                notes.append(f"the locked cell {gid} was changed; the original was used")
            text, ctype = original, r.cell_type
        else:
            text, ctype = c["source"], r.cell_type
            if c["cell_type"] != r.cell_type:
                notes.append(f"the cell {gid} was changed from {r.cell_type} to {c['cell_type']}; it was graded as {r.cell_type}")
        cell = (nbformat.v4.new_code_cell if ctype == "code" else nbformat.v4.new_markdown_cell)(text, metadata=meta)
        cell["id"] = r.get("id", gid)
        nb.cells.append(cell)
        is_test = bool(info.get("grade")) and not info.get("solution") and ctype == "code"
        if gid.startswith(SELFCHECK) and info.get("locked"):
            # A public self-check only prints; every hidden test runs it again.
            cell.outputs = [_stream("[grading] self-checks are not run while grading: the graded tests include them\n")]
            plan.append({"run": None, "grade_id": gid, "source": text})
            continue
        provided = bool(info.get("locked")) and not info.get("grade") and not info.get("solution") and ctype == "code"
        plan.append({"run": "test" if is_test else ("code" if ctype == "code" else None), "grade_id": gid, "source": text,
                     "provided": provided})
    for gid in sorted(dup):
        notes.append(f"the graded cell {gid} appeared more than once; the last copy was graded")
    missing_tests = []
    for gid, r in rel.items():
        if gid in last:
            continue
        info = _nbg(r)
        if info.get("grade") and not info.get("solution") and r.cell_type == "code":
            missing_tests.append(gid)
        elif info.get("solution") and r.cell_type == "code":
            notes.append(f"the cell of {gid} is missing from the notebook")
        elif info.get("grade"):
            notes.append(f"the answer cell {gid} is missing from the notebook: it scores zero")
    if missing_tests:
        notes.append(f"{len(missing_tests)} test cell(s) were deleted and score zero: {', '.join(missing_tests)} "
                     "(copy them back from the release notebook)")
    for i, (cell, step) in enumerate(zip(nb.cells, plan)):
        if step["grade_id"] is None:
            cell["id"] = f"cell-{i:03d}"  # deterministic: the same submission always gives the same notebook
    return nb, plan, notes, missing_tests


def _provided_functions(release: Any) -> set[str]:
    """Names of the functions defined in the release's locked cells (provided code)."""
    import ast

    names: set[str] = set()
    for c in release.cells:
        info = _nbg(c)
        if c.cell_type != "code" or not info.get("locked") or info.get("grade") or info.get("solution"):
            continue
        if str(info.get("grade_id", "")).startswith(SELFCHECK):
            continue
        try:
            tree = ast.parse(c.source)
        except SyntaxError:
            continue
        names |= {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    return names


def _points(release: Any) -> dict[str, float]:
    out = {}
    for c in release.cells:
        info = _nbg(c)
        if info.get("grade") and not info.get("solution") and c.cell_type == "code":
            out[info["grade_id"]] = float(info.get("points", 0))
    return out


# ------------------------------------------------------------------ running
def _stream(text: str, name: str = "stdout") -> Any:
    return nbformat.v4.new_output("stream", name=name, text=text)


def _error_output(ename: str, evalue: str, tb: list[str] | None = None) -> Any:
    return nbformat.v4.new_output("error", ename=ename, evalue=evalue, traceback=tb or [f"{ename}: {evalue}"])


def grade_submission(
    path: Path,
    *,
    release: Any,
    source: Any,
    checks: Any,
    zygote: Zygote,
    sandbox: Path,
    data: Path | None,
    limits: Limits,
    other_lessons: dict[str, set[str]] | None = None,
    deadline: float | None = None,
) -> Outcome:
    """Grade the notebook at ``path`` (never modified) against the lesson's ``release``/``source`` notebooks.

    ``checks`` is the lesson's hidden checks module (its ``grade(test_id, ns)``);
    ``sandbox`` a fresh folder for the student's process, into which the
    release's files (``data``, the lesson's public logs) are copied.
    ``deadline`` limits the whole notebook [s]: what is left then is not run.
    """
    t0 = time.perf_counter()
    points = _points(release)
    try:
        cells, notes = read_submission(path, release, other_lessons)
    except Unusable as e:
        nb = copy.deepcopy(release)
        note = nbformat.v4.new_markdown_cell(f"**This submission could not be graded: {e}.**")
        note["id"] = "not-graded"
        nb.cells.insert(0, note)
        outcome = Outcome(notebook=nb, problems=[str(e)])
        for c in nb.cells:
            gid = _nbg(c).get("grade_id")
            if gid in points:
                c.outputs = [_error_output("NotGraded", str(e))]
                outcome.tests[gid] = {"passed": False, "points": 0.0, "max_points": points[gid], "message": f"not graded: {e}"}
        outcome.seconds = time.perf_counter() - t0
        return outcome
    nb, plan, more, missing = assemble(cells, release, source)
    outcome = Outcome(notebook=nb, problems=notes + more)
    for gid in missing:
        outcome.tests[gid] = {"passed": False, "points": 0.0, "max_points": points[gid], "message": "the test cell was deleted"}

    sandbox = Path(sandbox)
    if sandbox.exists():
        shutil.rmtree(sandbox)
    sandbox.mkdir(parents=True)
    if data is not None and Path(data).is_dir():
        shutil.copytree(data, sandbox / "data")

    runner = _Runner(zygote, sandbox, limits, outcome)
    # Functions of the release's locked, provided cells are the reference code already: the
    # checks need not replace them (which would cost a round trip per call).
    runner.verdicts.update({name: True for name in _provided_functions(release)})
    runner.provided_cells = {i for i, step in enumerate(plan) if step.get("provided")}
    try:
        for i, step in enumerate(plan):
            cell = nb.cells[i]
            if deadline is not None and time.perf_counter() - t0 > deadline and runner.broken is None:
                runner.broken = f"grading this notebook took longer than {deadline:g} s; the rest was not run"
                if runner.session is not None:
                    runner.session.close()
                    runner.session.dead = WorkerDied(runner.broken)
            if step["run"] == "code":
                cell.outputs = runner.run_cell(i, step["source"])
            elif step["run"] == "test":
                gid = step["grade_id"]
                passed, message = runner.run_check(checks, gid)
                outcome.tests[gid] = {"passed": passed, "points": points[gid] if passed else 0.0,
                                      "max_points": points[gid], "message": message}
                cell.outputs = [_stream(f"{message}\n")] if passed else [_error_output("CheckFailed", message)]
            if cell.cell_type == "code":
                cell.execution_count = i + 1
    finally:
        runner.close()
        shutil.rmtree(sandbox, ignore_errors=True)
    if outcome.problems or outcome.limits:
        lines = [f"- {p}" for p in outcome.problems] + [f"- your code ran into {x}" for x in outcome.limits]
        note = nbformat.v4.new_markdown_cell("**Notes from grading this notebook:**\n\n" + "\n".join(lines))
        note["id"] = "grading-notes"
        nb.cells.insert(0, note)
    outcome = sanitise_outcome(outcome, release)  # formgrader and the feedback page render this notebook as HTML
    outcome.seconds = time.perf_counter() - t0
    return outcome


class _Runner:
    """The student's process for one submission, restarted (and the notebook run again) when it ends."""

    def __init__(self, zygote: Zygote, sandbox: Path, limits: Limits, outcome: Outcome):
        self.zygote, self.sandbox, self.limits, self.outcome = zygote, sandbox, limits, outcome
        self.session: Session | None = None
        self.done: list[tuple[int, str]] = []  # cells run so far without ending the process
        self.broken: str | None = None
        self.verdicts: dict[str, bool] = {}  # student function -> passed every check of it so far
        self.provided_cells: set[int] = set()  # indices of the release's locked cells with provided code

    def _session(self) -> Session:
        if self.session is not None and self.session.dead is None:
            return self.session
        if self.broken:
            raise WorkerDied(self.broken)
        if self.session is not None:
            self.session.close()
            self.outcome.restarts += 1
            if self.outcome.restarts > MAX_RESTARTS:
                self.broken = f"the process running your code ended {MAX_RESTARTS + 1} times; the rest of the notebook was not run"
                raise WorkerDied(self.broken)
        self.session = self.zygote.spawn(self.sandbox, self.limits)
        self.outcome.confined = dict(self.session.enforced)
        for i, src in self.done:  # bring the new process to where the old one was
            try:
                self.session.exec_cell(i, src)
            except WorkerDied as e:
                self.broken = f"running the notebook again after a restart failed at cell {i + 1}: {e.reason}"
                raise WorkerDied(self.broken) from None
        return self.session

    def _limit(self, e: WorkerDied) -> None:
        if e.limit and e.limit not in ("time",):
            text = self.limits.describe(e.limit)
            if text not in self.outcome.limits:
                self.outcome.limits.append(text)

    def run_cell(self, i: int, src: str) -> list[Any]:
        try:
            res = self._session().exec_cell(i, src)
        except WorkerDied as e:
            self._limit(e)
            return [_error_output("CellStopped", e.reason)]
        self.done.append((i, src))
        outputs = []
        text = res["stdout"]
        if res["dropped"]:
            text += f"\n[output cut: {res['dropped']} more characters were printed]\n"
        for note in res["notes"]:
            text += f"[grading] {note}\n"
        if text:
            outputs.append(_stream(text))
        err = res.get("error")
        if err:
            outputs.append(_error_output(str(err.get("type", "Error"))[:100], str(err.get("message", ""))[:2000],
                                         [str(t) for t in err.get("traceback", [])][:12]))
            if err.get("memory"):
                self._limit(WorkerDied("", "memory"))
        return outputs

    def run_check(self, checks: Any, gid: str) -> tuple[bool, str]:
        try:
            s = self._session()
            s.start_check()
        except WorkerDied as e:
            self._limit(e)
            return False, f"not checked: {e.reason}"
        ns = RemoteNamespace(s, self.verdicts, self.provided_cells)
        passed = False
        try:
            checks.grade(gid, ns)
            passed = True
            return True, "passed"
        except NotImplementedYet as e:
            return False, str(e)
        except CheckFailed as e:
            return False, str(e)
        except WorkerDied as e:
            self._limit(e)
            return False, f"not checked: {e.reason}"
        except KeyboardInterrupt:  # the instructor's Ctrl-C: grading stops
            raise
        except BaseException as e:  # noqa: BLE001: the check ran on what the student's code returned: any failure, SystemExit
            # included, is this submission's, and never stops the batch
            self.outcome.internal_errors.append(f"{gid}: {''.join(traceback.format_exception(type(e), e, e.__traceback__))}")
            return False, f"the check could not use what your code returned ({type(e).__name__}: {str(e)[:300]})"
        finally:
            for name in ns.tested:
                self.verdicts[name] = self.verdicts.get(name, True) and passed
            if s.child_status and s.child_status.get("signal") == signal.SIGXCPU:
                self._limit(WorkerDied("", "cpu"))
            s.end_check()

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
