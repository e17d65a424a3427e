"""Reusing your own code from an earlier lesson's notebook.

Lesson 2 plugs its tree maps into *your* FastSLAM filter of lesson 1. Rather
than copying cells, it loads the functions from your lesson 1 notebook::

    from sim.course.lesson_code import load_functions
    l1 = load_functions("../lesson1/lesson1_basic_filter.ipynb", ["sample_motion", "update_landmarks"])
    l1.sample_motion(pose, u, alpha, rng)

Only the notebook's ``import`` statements and its function (and class)
definitions are run; nothing else (no data loading, no plots, no checks).
The functions see each other: ``update_landmarks`` calls the ``ekf_update``
of the same notebook.
"""

from __future__ import annotations

import ast
import json
import types
from collections.abc import Iterable
from pathlib import Path

__all__ = ["load_functions"]


def _code(source: str | list[str]) -> str:
    text = "".join(source) if isinstance(source, list) else source
    # IPython magics and shell escapes are not Python.
    return "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in text.splitlines())


def load_functions(notebook: str | Path, names: Iterable[str]) -> types.SimpleNamespace:
    """The functions ``names`` defined in ``notebook`` (an ``.ipynb`` file), with everything they need.

    Parameters
    ----------
    notebook : str or Path
        The notebook file, e.g. ``"../lesson1/lesson1_basic_filter.ipynb"``.
    names : iterable of str
        The functions to return.

    Returns
    -------
    types.SimpleNamespace
        One attribute per name.

    Raises
    ------
    FileNotFoundError
        If the notebook does not exist.
    LookupError
        If a name is not defined in it (or only in a cell that is not valid Python).
    """
    path = Path(notebook)
    if not path.is_file():
        raise FileNotFoundError(f"no notebook at {path.resolve()}: set the path to your earlier lesson's notebook")
    cells = json.loads(path.read_text(encoding="utf-8")).get("cells", [])
    ns: dict = {"__name__": f"notebook_{path.stem}"}
    broken = []
    for i, cell in enumerate(cells):
        if cell.get("cell_type") != "code":
            continue
        try:
            tree = ast.parse(_code(cell.get("source", "")))
        except SyntaxError:
            broken.append(i + 1)
            continue
        keep = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.ClassDef))]
        if keep:
            exec(compile(ast.Module(body=keep, type_ignores=[]), f"<{path.name}, cell {i + 1}>", "exec"), ns)
    names = list(names)
    missing = [n for n in names if not callable(ns.get(n))]
    if missing:
        extra = f" (cells {broken} are not valid Python)" if broken else ""
        raise LookupError(f"{path.name} does not define {', '.join(missing)}{extra}")
    return types.SimpleNamespace(**{n: ns[n] for n in names})
