"""Writing measured figures into ``benchmarks/RESULTS.md``.

Every benchmark ends with::

    from results import record
    record("tree", "Map backends: time per step and memory", table, argv=sys.argv)

which replaces the section ``tree`` of RESULTS.md (or appends it), stamped
with the command that measured it, the date, the commit and the machine. The
sections of other benchmarks are kept as they are, so RESULTS.md always holds
the latest run of each benchmark, and ``git log -p benchmarks/RESULTS.md`` is
their history. Docstrings and comments of the kit point here instead of
quoting figures that go stale.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import os
import platform
import re
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["RESULTS", "record", "machine"]

#: The results file, next to this module.
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"

_HEADER = """# Measured results

Written by the benchmarks in this folder (`benchmarks/results.py`): each section is the latest run
of one benchmark, with the command that gives it. Re-run a command to refresh its section; the
history of every figure is `git log -p benchmarks/RESULTS.md`.
"""

_KEY = re.compile(r"[a-z0-9][a-z0-9_.-]*")


def machine() -> str:
    """One line naming the machine: CPU, cores, Python, NumPy."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{cpu}, {cores} cores, Python {platform.python_version()}, NumPy {np.__version__}"


def _commit() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=RESULTS.parent, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def _command(argv: Sequence[str]) -> str:
    script = Path(argv[0])
    with contextlib.suppress(ValueError):
        script = script.resolve().relative_to(RESULTS.parents[1])
    return shlex.join(["python", str(script), *argv[1:]])


def record(key: str, title: str, body: str, argv: Sequence[str] | None = None, path: Path | None = None) -> Path:
    """Replace (or add) the section ``key`` of RESULTS.md with ``body`` (Markdown).

    Parameters
    ----------
    key : str
        The section's id: lower-case letters, digits, ``_ . -`` (e.g. ``"tree"``, ``"association.ambiguous"``).
    title : str
        The section's heading.
    body : str
        Markdown: the table or lines the benchmark printed.
    argv : sequence of str, optional
        The command line that measured it (default ``sys.argv``).
    path : Path, optional
        Another results file (tests).

    Returns
    -------
    Path of the file written.
    """
    if not _KEY.fullmatch(key):
        raise ValueError(f"section key {key!r}: use lower-case letters, digits and _ . -")
    path = Path(path) if path is not None else RESULTS
    argv = list(sys.argv if argv is None else argv)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    section = (
        f"<!-- begin {key} -->\n## {title}\n\n"
        f"`{_command(argv)}`  \n{stamp}, commit {_commit()}, {machine()}\n\n"
        f"{body.strip()}\n<!-- end {key} -->\n"
    )
    lock = path.with_suffix(".lock")
    with open(lock, "w") as lf:
        fcntl.flock(lf, fcntl.LOCK_EX)
        text = path.read_text() if path.exists() else _HEADER
        pattern = re.compile(rf"<!-- begin {re.escape(key)} -->\n.*?<!-- end {re.escape(key)} -->\n", re.S)
        if pattern.search(text):
            text = pattern.sub(lambda _m: section, text, count=1)
        else:
            text = text.rstrip() + "\n\n" + section
        tmp = path.with_suffix(".md.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    with contextlib.suppress(OSError):
        lock.unlink()
    return path
