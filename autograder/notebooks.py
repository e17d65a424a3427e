"""Turning a lesson source (jupytext percent format) into an nbgrader source notebook.

Cells of the lesson source say what they are in their header, e.g.::

    # %% kind="solution" grade_id="sample_motion" source="solutions.models.sample_motion"
    # %% kind="tests" grade_id="sample_motion_independent" points=1
    # %% kind="selfcheck"
    # %% [markdown] kind="answer" grade_id="q1_factorisation" points=1

- ``solution``: the cell becomes the source of the named reference function
  (found with :mod:`inspect`), signature and docstring as they are, the body
  wrapped in ``### BEGIN SOLUTION`` / ``### END SOLUTION``; nbgrader's release
  replaces the body by ``raise NotImplementedError()``. The solution therefore
  exists once, in ``solutions/``, and is tested there as plain Python.
- ``tests``: an autograded, locked test cell. Its visible text stays; the
  build appends the call of the hidden check inside ``### BEGIN HIDDEN TESTS``
  / ``### END HIDDEN TESTS`` (removed from the release and from feedback).
- ``selfcheck``: a locked (read-only) cell running a public self-check.
- ``answer``: a markdown answer graded by hand; its text is the model answer
  (the release shows "YOUR ANSWER HERE").
- ``provided``: a locked code cell holding the complete source of reference
  functions or classes (``source`` lists dotted names, separated by spaces)
  after the cell's own text, e.g. an earlier lesson's pieces that a later
  lesson builds on. Released as it is: the student sees and uses the code.

Every other cell is copied as it is. Cell ids are deterministic.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import textwrap
from pathlib import Path

import jupytext
import nbformat
from nbformat import NotebookNode

__all__ = ["build_notebook", "solution_source", "provided_source", "hidden_call", "student_lines", "BuildError"]

_KINDS = ("solution", "tests", "selfcheck", "answer", "provided")
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class BuildError(ValueError):
    """A lesson source is malformed; the message names the cell."""


def _resolve(dotted: str):
    module, _, name = dotted.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise BuildError(f"solution source {dotted!r} not found: {e}") from None
    if not inspect.isfunction(obj):
        raise BuildError(f"solution source {dotted!r} is not a function")
    return obj


def solution_source(dotted: str) -> str:
    """The source of function ``dotted`` with its body inside nbgrader's solution delimiters."""
    fn = _resolve(dotted)
    src = textwrap.dedent(inspect.getsource(fn))
    tree = ast.parse(src)
    node = tree.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise BuildError(f"{dotted} is not a plain function definition")
    body = node.body
    first = body[0]
    has_doc = isinstance(first, ast.Expr) and isinstance(getattr(first, "value", None), ast.Constant) and isinstance(first.value.value, str)
    if has_doc and len(body) == 1:
        raise BuildError(f"{dotted} has no body besides its docstring")
    start = body[1] if has_doc else body[0]
    lines = src.splitlines()
    head_end = (first.end_lineno if has_doc else node.body[0].lineno - 1)
    head = lines[:head_end]
    rest = lines[start.lineno - 1 :]
    indent = re.match(r"\s*", rest[0]).group(0)
    return "\n".join(head + [f"{indent}### BEGIN SOLUTION", *rest, f"{indent}### END SOLUTION"])


def provided_source(dotted_names: str) -> str:
    """The complete sources of the space-separated reference functions or classes, one after another."""
    parts = []
    for dotted in dotted_names.split():
        module, _, name = dotted.rpartition(".")
        try:
            obj = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as e:
            raise BuildError(f"provided source {dotted!r} not found: {e}") from None
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            raise BuildError(f"provided source {dotted!r} is not a function or class")
        parts.append(textwrap.dedent(inspect.getsource(obj)).rstrip())
    if not parts:
        raise BuildError("a provided cell needs source=\"module.name ...\"")
    return "\n\n\n".join(parts)


def student_lines(nb: NotebookNode) -> dict[str, int]:
    """The lines a student writes, per solution cell of a built notebook (grade id -> count).

    The lines between ``### BEGIN SOLUTION`` and ``### END SOLUTION`` that
    hold code: blank lines and comments do not count, the signature and
    docstring (given in the student's version) are outside the markers.
    """
    out = {}
    for c in nb.cells:
        meta = c.metadata.get("nbgrader", {})
        if c.cell_type != "code" or not meta.get("solution"):
            continue
        inside, n = False, 0
        for line in c.source.splitlines():
            text = line.strip()
            if text == "### BEGIN SOLUTION":
                inside = True
            elif text == "### END SOLUTION":
                inside = False
            elif inside and text and not text.startswith("#"):
                n += 1
        out[meta["grade_id"]] = n
    return out


def hidden_call(lesson: str, grade_id: str) -> str:
    """The hidden-test block of a test cell: one call into ``autograder.checks.<lesson>``."""
    return (
        "### BEGIN HIDDEN TESTS\n"
        f'from autograder.checks.{lesson} import grade as _grade; _grade("{grade_id}", globals())\n'
        "### END HIDDEN TESTS"
    )


def _nbgrader(grade_id: str, *, grade: bool, solution: bool, locked: bool, points: float | None = None) -> dict:
    meta = {"grade": grade, "grade_id": grade_id, "locked": locked, "schema_version": 3, "solution": solution, "task": False}
    if points is not None:
        meta["points"] = points
    return meta


def build_notebook(source: Path, lesson: str) -> NotebookNode:
    """The nbgrader source notebook (with solutions and hidden tests) of a lesson source."""
    nb = jupytext.read(source)
    seen: set[str] = set()
    n_self = 0
    cells = []
    for i, cell in enumerate(nb.cells):
        meta = dict(cell.metadata)
        kind = meta.pop("kind", None)
        grade_id = meta.pop("grade_id", None)
        points = meta.pop("points", None)
        dotted = meta.pop("source", None)
        meta.pop("lines_to_next_cell", None)
        where = f"{source.name}, cell {i + 1}"
        if kind is not None and kind not in _KINDS:
            raise BuildError(f"{where}: unknown kind {kind!r} (one of {', '.join(_KINDS)})")
        if kind == "selfcheck":
            n_self += 1
            grade_id = f"selfcheck_{n_self:02d}"
        if kind is not None:
            if not grade_id or not _ID.match(grade_id):
                raise BuildError(f"{where}: kind {kind!r} needs a grade_id of letters, digits, '-' and '_'")
            if grade_id in seen:
                raise BuildError(f"{where}: duplicate grade_id {grade_id!r}")
            seen.add(grade_id)
        if kind in ("tests", "answer") and not (isinstance(points, (int, float)) and points > 0):
            raise BuildError(f"{where}: a {kind} cell needs points > 0")
        if kind in ("solution", "tests", "selfcheck", "provided") and cell.cell_type != "code":
            raise BuildError(f"{where}: a {kind} cell must be a code cell")
        if kind == "answer" and cell.cell_type != "markdown":
            raise BuildError(f"{where}: an answer cell must be a markdown cell")
        text = cell.source
        if kind == "solution":
            if not dotted:
                raise BuildError(f"{where}: a solution cell needs source=\"module.function\"")
            text = solution_source(dotted)
            meta["nbgrader"] = _nbgrader(grade_id, grade=False, solution=True, locked=False)
        elif kind == "tests":
            text = text.rstrip() + "\n" + hidden_call(lesson, grade_id)
            meta["nbgrader"] = _nbgrader(grade_id, grade=True, solution=False, locked=True, points=float(points))
        elif kind == "selfcheck":
            meta["nbgrader"] = _nbgrader(grade_id, grade=False, solution=False, locked=True)
        elif kind == "answer":
            meta["nbgrader"] = _nbgrader(grade_id, grade=True, solution=True, locked=False, points=float(points))
        elif kind == "provided":
            if not dotted:
                raise BuildError(f"{where}: a provided cell needs source=\"module.name ...\"")
            text = text.rstrip() + "\n\n" + provided_source(dotted)
            meta["nbgrader"] = _nbgrader(grade_id, grade=False, solution=False, locked=True)
        if kind in ("tests", "selfcheck", "provided"):
            meta["deletable"] = False
            meta["editable"] = False
        if cell.cell_type == "code":
            new = nbformat.v4.new_code_cell(text, metadata=meta)
        elif cell.cell_type == "markdown":
            new = nbformat.v4.new_markdown_cell(text, metadata=meta)
        else:
            new = nbformat.v4.new_raw_cell(text, metadata=meta)
        new.id = grade_id if grade_id else f"cell-{i:03d}"
        cells.append(new)
    _check_hidden_tests(source, lesson, [c.id for c in cells if c.metadata.get("nbgrader", {}).get("grade") and c.cell_type == "code"])
    out = nbformat.v4.new_notebook(cells=cells)
    out.metadata = {
        "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
    }
    nbformat.validate(out)
    return out


def _check_hidden_tests(source: Path, lesson: str, test_ids: list[str]) -> None:
    """Refuse a lesson whose test cells and hidden tests (``autograder.checks.<lesson>.GRADERS``) differ."""
    if not test_ids:
        return
    try:
        graders = importlib.import_module(f"autograder.checks.{lesson}").GRADERS
    except ModuleNotFoundError:
        raise BuildError(f"{source.name}: test cells, but no hidden tests autograder/checks/{lesson}.py") from None
    missing = [t for t in test_ids if t not in graders]
    unused = [g for g in graders if g not in test_ids]
    if missing or unused:
        raise BuildError(
            f"{source.name}: the test cells and the hidden tests of autograder/checks/{lesson}.py differ: "
            + "; ".join(
                part for part in (
                    f"no hidden test for {', '.join(missing)}" if missing else "",
                    f"no test cell for {', '.join(unused)}" if unused else "",
                ) if part
            )
        )
