"""Helpers of the lesson tests: run a built notebook and read what it did."""

from __future__ import annotations

import ast
import inspect
import textwrap
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient


def function_body(fn) -> str:
    """A function's source without its signature and docstring."""
    src = textwrap.dedent(inspect.getsource(fn))
    node = ast.parse(src).body[0]
    start = node.body[1] if isinstance(node.body[0], ast.Expr) else node.body[0]
    return "\n".join(src.splitlines()[start.lineno - 1 :])


def execute_notebook(path: Path, timeout: int = 120) -> tuple[nbformat.NotebookNode, float]:
    """Run a notebook top to bottom in its folder (errors kept as outputs); return it and the seconds taken."""
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=True,
                            resources={"metadata": {"path": str(path.parent)}})
    t0 = time.perf_counter()
    client.execute()
    return nb, time.perf_counter() - t0


def notebook_problems(nb) -> list[str]:
    """Every error and every stderr output of an executed notebook, as ``"cell id: what"``."""
    out = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            if o.output_type == "error":
                out.append(f"{cell.get('id')}: {o.ename}: {o.evalue}")
            elif o.output_type == "stream" and o.name == "stderr":
                out.append(f"{cell.get('id')}: stderr: {o.text[:200]}")
    return out
