"""The table of bad inputs and faults that ``tests/test_bad_input.py`` runs against both commands.

Each case is one command line a careful or a hostile user might type, with
what it needs set up first. For every case the test asserts:

- the exit status is the documented one (README, "Exit status"): 1 for bad
  input, a refused overwrite or a failed step, 2 for a wrong command line
  (argparse), 3 for an autograde that finished but could not grade every
  submission, 130 for an interrupt;
- stderr ends in one line that names the problem (``message``, a regular
  expression searched in that line), and nothing printed is a traceback;
- every file that existed in the case's folder before the command is
  byte-identical after it, and (unless ``creates`` says otherwise) no new
  file is left behind.

Cases live in :mod:`bad_input.fastslam` (the ``fastslam`` command) and
:mod:`bad_input.course` (``fastslam-course``); each module exports ``CASES``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Case", "Context"]


@dataclass
class Context:
    """What a case's ``setup`` may use: its own empty folder and lazily made shared inputs.

    ``course()`` copies a built lesson-1 course tree into the case's folder
    (as ``course/``) and returns its path; ``log()`` is the path of a small
    recorded log shared by every case (read-only: copy it before changing
    it); ``data`` is the public data sets' folder (the case is skipped when
    it is absent and the case says ``needs="data"``).
    """

    tmp: Path
    data: Path
    _course: Callable[[], Path]
    _log: Callable[[], Path]

    def course(self) -> Path:
        import shutil

        dest = self.tmp / "course"
        if not dest.exists():
            shutil.copytree(self._course(), dest, symlinks=True)
        return dest

    def log(self) -> Path:
        return self._log()


@dataclass(frozen=True)
class Case:
    """One bad input or fault.

    ``argv`` starts with ``fastslam`` or ``fastslam-course``; in every word,
    ``{tmp}`` is replaced by the case's folder and ``{data}`` by the data
    sets' folder. ``setup(ctx)`` makes what the case needs inside ``ctx.tmp``
    (and may return extra words to append to ``argv``). ``signal`` is
    ``(seconds, signum)``: the signal sent to the command after that long
    (an interrupt, a kill). ``creates`` lists glob patterns (relative to the
    case folder) of files a failing command may legitimately leave (a log of
    what it did, say); anything else new is a half-result.
    """

    name: str
    argv: tuple[str, ...]
    code: int
    message: str
    setup: Callable[[Context], list[str] | None] | None = None
    signal: tuple[float, int] | None = None
    creates: tuple[str, ...] = ()
    needs: str | None = None  # "data" (the public data sets), "pybullet"
    timeout: float = 180.0
    env: dict[str, str] = field(default_factory=dict)
    stdin: str | None = None
