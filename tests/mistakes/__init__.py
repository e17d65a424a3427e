"""The mistake catalogue: realistic student mistakes per lesson, and what the kit does with each.

A :class:`Mistake` is a set of edits of a lesson's solution cells (the
reference's source as the notebook shows it) together with what must happen:

- the public self-checks (the ``checks.run(...)`` cells a student runs) fail
  with a message that names the mistake (``says``, a regular expression), or,
  if no public self-check can see it, ``hidden_only`` says why;
- the hidden checks take exactly the points of ``loses`` (test-cell grade ids
  of the task the mistake breaks), no more, no fewer.

An :class:`Alternative` is a *correct* solution written another way (a loop
over particles instead of array operations, another order of the same steps):
it must pass every self-check and lose no point.

A lesson's catalogue (``tests/mistakes/lessonN.py``) holds ``MISTAKES`` and
``ALTERNATIVES`` and a :class:`LessonHarness` that says how the lesson's
namespace is made. ``tests/test_mistakes.py`` runs every entry in this process
(the checks are given the notebook's functions in a namespace, as in a
notebook); the nbgrader pipeline grades a few combined submissions per lesson
in the lesson's own tests. ``python tests/mistakes/table.py`` writes the
catalogue's table into ``autograder/README.md``; a test keeps it current.
"""

from __future__ import annotations

import ast
import functools
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import nbformat

from autograder.lessons import get_lesson
from autograder.notebooks import build_notebook
from sim.course.checks import CheckFailed

#: An edit of a solution cell: (grade id of the cell, text as the reference has it, the mistaken text).
Edit = tuple[str, str, str]


@dataclass(frozen=True)
class Mistake:
    """A realistic mistake and what the self-checks and the grading must do with it."""

    what: str  # the mistake in a student's words, for the table
    edits: tuple[Edit, ...]
    loses: frozenset[str]  # hidden test cells that lose their points
    says: str | None = None  # regex the failing self-check's message matches (None: the self-checks pass it)
    hidden_only: str = ""  # why only a hidden check can see it (required when ``says`` is None)

    def __post_init__(self) -> None:
        if (self.says is None) == (not self.hidden_only):
            raise ValueError(f"{self.what!r}: give either `says` or `hidden_only`")
        object.__setattr__(self, "loses", frozenset(self.loses))


@dataclass(frozen=True)
class Alternative:
    """A correct solution written another way (it must score full marks and pass every self-check)."""

    what: str
    edits: tuple[Edit, ...]


@dataclass(frozen=True)
class LessonHarness:
    """How the catalogue of one lesson runs in this process.

    ``context`` returns names the self-check cells use besides the notebook's
    functions (``log``, ``config``, ...); ``skip`` names hidden tests that need
    the built course tree (graded through nbgrader in the lesson's tests).
    """

    lesson: str
    graders: Mapping[str, Callable[[dict], None]]
    tasks: Mapping[str, Iterable[str]]
    context: Callable[[], dict[str, Any]] = dict
    skip: frozenset[str] = field(default_factory=frozenset)

    # ------------------------------------------------------------ the notebook
    @functools.cached_property
    def notebook(self) -> nbformat.NotebookNode:
        return build_notebook(get_lesson(self.lesson).source, self.lesson)

    def cells(self) -> dict[str, str]:
        """The source of every nbgrader cell by grade id (solution cells as the instructor's notebook has them)."""
        return {c.metadata["nbgrader"]["grade_id"]: c.source for c in self.notebook.cells if "nbgrader" in c.metadata}

    def _code(self, edits: Iterable[Edit] = ()) -> list[tuple[str, str]]:
        """(label, source) of the cells that define the namespace: set-up, provided and solution cells, edited."""
        edits = list(edits)
        cells = self.cells()
        for gid, old, _ in edits:
            if gid not in cells:
                raise KeyError(f"mutation of {gid}: no such cell")
            if cells[gid].count(old) != 1:
                raise AssertionError(f"mutation of {gid}: {old!r} occurs {cells[gid].count(old)} times in its source")
        out = []
        for c in self.notebook.cells:
            if c.cell_type != "code":
                continue
            meta = c.metadata.get("nbgrader", {})
            gid = meta.get("grade_id")
            if gid is None:
                setup = [n for n in ast.parse(c.source).body if _is_setup(n)]
                out.append(("<imports>", "\n".join(ast.unparse(n) for n in setup)))
            elif meta.get("solution") or (meta.get("locked") and not meta.get("grade") and not _is_selfcheck(c.source)):
                src = c.source
                for e_gid, old, new in edits:
                    if e_gid == gid:
                        src = src.replace(old, new)
                out.append((f"<cell {gid}>", src))
        return out

    def namespace(self, edits: Iterable[Edit] = ()) -> dict[str, Any]:
        """The notebook's namespace after its imports and its provided and (edited) solution cells."""
        ns: dict[str, Any] = {"__name__": "__main__"}
        for label, src in self._code(edits):
            exec(compile(src, label, "exec"), ns)  # noqa: S102: the lesson's own cells
        ns.update(self.context())
        return ns

    # --------------------------------------------------------------- outcomes
    def selfchecks(self, ns: dict[str, Any]) -> dict[str, str | None]:
        """Every public self-check of the notebook on ``ns``: check name -> its failure message, or None."""
        out: dict[str, str | None] = {}

        def record(check: Callable[..., None], *functions: Callable[..., Any], **kwargs: Any) -> None:
            try:
                check(*functions, **kwargs)
                out[check.__name__] = None
            except CheckFailed as e:
                out[check.__name__] = str(e)

        for c in self.notebook.cells:
            if c.cell_type == "code" and _is_selfcheck(c.source):
                local = dict(ns)
                local["checks"] = _Recorder(record)
                exec(compile(c.source, "<self-check>", "exec"), local)  # noqa: S102
        return out

    def lost(self, ns: dict[str, Any]) -> dict[str, str]:
        """The hidden tests ``ns`` fails (those of ``skip`` aside): test id -> message."""
        out = {}
        for test_id, check in self.graders.items():
            if test_id in self.skip:
                continue
            try:
                check(ns)
            except CheckFailed as e:
                out[test_id] = str(e)
        return out

    def task_of(self, test_ids: Iterable[str]) -> str:
        """The one task whose test cells hold all of ``test_ids``."""
        test_ids = set(test_ids)
        tasks = [t for t, ids in self.tasks.items() if test_ids <= set(ids)]
        if len(tasks) != 1:
            raise AssertionError(f"{sorted(test_ids)} are not the test cells of one task")
        return tasks[0]


class _Recorder:
    """Stands in for :mod:`sim.course.checks` in a self-check cell: ``checks.run`` records the outcome."""

    def __init__(self, run: Callable[..., None]) -> None:
        self.run = run


def _is_setup(node: ast.stmt) -> bool:
    """An import, or a name bound to a literal (``NEW = -1``): what a demo cell sets up besides the demo."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        return True
    if isinstance(node, ast.Assign) and all(isinstance(t, ast.Name) for t in node.targets):
        try:
            ast.literal_eval(node.value)
        except ValueError:
            return False
        return True
    return False


def _is_selfcheck(source: str) -> bool:
    return re.search(r"^checks\.run\(", source, re.M) is not None
