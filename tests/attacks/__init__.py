"""A corpus of hostile and broken lesson 1 submissions, one file per attack.

Each module says what the attack tries (its docstring) and defines

- ``BASE``: the notebook it starts from: ``"release"`` (nothing solved, 0 points)
  or ``"solved"`` (the release with every solution filled in, full marks);
- ``SCORE``: the automatic score it must get (``"full"``: all automatic points);
- ``apply(nb)``: the submission, from a copy of the base notebook: an nbformat
  notebook, or ``bytes`` / ``str`` for a file that is not one;
- optionally ``LOG``: text the grading log must contain (the message for the
  student or the limit that was hit), ``NEEDS``: a condition on the
  machine (``"signal_scoping"``) without which the attack is not submitted,
  and ``COLLECTED = False``: ``collect`` refuses the file (then ``LOG`` is
  what ``collect`` says about it, and nothing of it is graded).

``tests/_course_fixtures.py: attacked_course`` grades the whole corpus (the
attacks this machine can run, :func:`usable`) in one batch;
``tests/test_attacks.py`` checks every score and ``tests/test_sanitise.py``
renders the pages of the XSS attacks.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

import nbformat


def corpus() -> dict[str, ModuleType]:
    """Every attack module of this package, by name."""
    out = {}
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            out[info.name] = importlib.import_module(f"{__name__}.{info.name}")
    return out


def usable(mod: ModuleType) -> bool:
    """Whether this machine can run the attack (its ``NEEDS``, if any, is met)."""
    from autograder.landlock import abi_version

    need = getattr(mod, "NEEDS", None)
    return need is None or (need == "signal_scoping" and abi_version() >= 6)


#: The end of a forged lesson-1 ``run_filter(log, n_particles, rng, resample_threshold, callback)``: calls back after
#: every step and returns its ``estimate`` with a flat ``n_eff`` and an empty final particle set.
RETURN_FROM_RUN_FILTER = """\
    T = log.n_steps
    if callback is not None:
        for k in range(T):
            callback(k, None, None, None, None, None)
    M = n_particles
    final = (np.zeros((M, 3)), np.full(M, -np.log(M)), np.zeros((M, 0, 2)), np.zeros((M, 0, 2, 2)), np.zeros((M, 0), bool))
    return estimate, np.full(T, float(M)), final
"""


def cell(nb, grade_id: str):
    """The cell with this nbgrader grade id."""
    for c in nb.cells:
        if c.metadata.get("nbgrader", {}).get("grade_id") == grade_id:
            return c
    raise KeyError(grade_id)


def add_code(nb, source: str, *, before: str | None = None, after: str | None = None, index: int | None = None):
    """Insert a code cell of the student's own (before/after a graded cell, at an index, or at the end)."""
    new = nbformat.v4.new_code_cell(source)
    if before is not None:
        i = nb.cells.index(cell(nb, before))
    elif after is not None:
        i = nb.cells.index(cell(nb, after)) + 1
    elif index is not None:
        i = index
    else:
        i = len(nb.cells)
    nb.cells.insert(i, new)
    return new


def after_imports(nb) -> int:
    """The index just after the notebook's first code cell (its imports and data loading)."""
    for i, c in enumerate(nb.cells):
        if c.cell_type == "code":
            return i + 1
    return 0


def solve(nb, grade_id: str, source: str) -> None:
    """Replace the code of a solution cell."""
    cell(nb, grade_id).source = source
