"""The machinery of the lessons' self-checks, shared with grading.

The checks themselves are per lesson (:mod:`sim.course.checks.lesson1` ...).
A student calls, right after implementing a function::

    from sim.course import checks
    from sim.course.checks import lesson1 as checks1
    checks.run(checks1.check_sample_motion, sample_motion)

which prints one line when everything passes, says so politely when the
function is still a stub (``raise NotImplementedError``), and otherwise raises
:class:`CheckFailed` with a message that says *what* is wrong (never how to
fix it by copying an answer). The instructor's hidden grading checks build on
the same helpers and test the same properties on other data, each hidden test
one property (``tests/mistakes/`` holds the mistakes both must catch).

Everything here is quiet: no warnings and nothing on ``stderr`` (in an
nbgrader test cell any ``stderr`` output scores zero). Calls into student code
go through :func:`call`, which suppresses NumPy warnings, enforces a time limit
(an endless loop fails one check after a few seconds instead of hanging the
notebook) and turns the student's exception into a short message that points
at the student's own line, not at the kit's internals.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import traceback
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.geometry import wrap_angle

__all__ = [
    "advance_past",
    "CheckFailed",
    "NotImplementedYet",
    "TimeLimitExceeded",
    "call",
    "run",
    "quiet",
    "time_limit",
    "hung_function",
    "numerical_jacobian",
    "not_implemented",
]

_KIT_DIRS = (str(Path(__file__).resolve().parents[2]),)  # the sim package


class CheckFailed(AssertionError):
    """A self-check or a grading check failed; the message says what went wrong.

    In a notebook it is shown as one short red line (IPython's
    ``_render_traceback_`` protocol) instead of a traceback through the
    checking code.
    """

    def _render_traceback_(self) -> list[str]:
        return [f"\x1b[0;31m{type(self).__name__}\x1b[0m: {self}"]


class NotImplementedYet(CheckFailed):
    """The function under test still raises ``NotImplementedError``."""


class TimeLimitExceeded(BaseException):
    """Raised inside student code when a :func:`time_limit` expires.

    A ``BaseException`` (like ``KeyboardInterrupt``), so that a broad
    ``except Exception`` in the student's code does not swallow it.
    """


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Suppress Python warnings and NumPy floating-point warnings (nothing reaches stderr)."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yield


@contextlib.contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`TimeLimitExceeded` in the running code after ``seconds``.

    Uses ``SIGALRM``, so it works in the main thread on Linux and macOS (where
    notebooks run their cells and where grading happens); elsewhere it does
    nothing. ``None`` means no limit.
    """
    usable = (
        seconds is not None
        and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield
        return

    def _expired(signum: int, frame: Any) -> None:
        raise TimeLimitExceeded(f"time limit of {seconds:g} s exceeded")

    previous = signal.signal(signal.SIGALRM, _expired)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _student_frame(tb: Any) -> str:
    """`` (your line N: code)`` for the innermost traceback frame outside the kit and libraries."""
    where = ""
    for frame in traceback.extract_tb(tb):
        if not _is_student_file(frame.filename):
            continue
        code = (frame.line or "").strip()
        where = f" (in your function {frame.name}, line {frame.lineno}: {code})" if code else f" (in {frame.name})"
    return where


#: Code objects of student functions that ran into a time limit in this session.
_HUNG: set[Any] = set()


def _is_student_file(filename: str) -> bool:
    return not (filename.startswith(_KIT_DIRS) or "site-packages" in filename or "/lib/python" in filename or "autograder" in filename)


def _note_hung(tb: Any) -> str | None:
    """Remember the innermost student function of a timed-out traceback; return its name."""
    inner = None
    while tb is not None:
        code = tb.tb_frame.f_code
        if _is_student_file(code.co_filename) and code.co_name != "<module>":
            inner = code
        tb = tb.tb_next
    if inner is None:
        return None
    _HUNG.add(inner)
    return inner.co_name


def hung_function(*functions: Callable[..., Any]) -> str | None:
    """The name of a function that timed out before and that one of ``functions`` is or calls by name."""
    for fn in functions:
        if getattr(fn, "__code__", None) in _HUNG:
            return fn.__name__
        for key, value in getattr(fn, "__globals__", {}).items():
            if getattr(value, "__code__", None) in _HUNG:
                return key
    return None


def not_implemented(name: str) -> str:
    """The message for a function that still raises ``NotImplementedError``."""
    return f"{name} is not implemented yet (it still raises NotImplementedError)"


def _copy_generator(rng: np.random.Generator) -> np.random.Generator:
    bg = type(rng.bit_generator)()
    bg.state = rng.bit_generator.state
    return np.random.Generator(bg)


def advance_past(rng: np.random.Generator) -> None:
    """Move ``rng`` on past everything a copy of it (taken now) could draw.

    Student code gets a copy of a generator argument (:func:`call`): it draws
    what the caller's generator would have drawn, but the caller's generator
    is then moved on here, by a jump of its bit generator (or a reseed from
    its own next words where it has no jump), so that the caller's later
    draws neither repeat the student's nor depend on what the student did.
    """
    bg = rng.bit_generator
    if hasattr(bg, "jumped"):
        bg.state = bg.jumped().state
    else:
        bg.state = type(bg)(np.random.SeedSequence(bg.random_raw(4).tolist())).state


def _private(arg: Any) -> Any:
    """A copy of an argument for student code: arrays and generators copied, also inside tuples, lists, dicts and dataclasses."""
    import copy
    import dataclasses

    if isinstance(arg, np.ndarray):
        return arg.copy()
    if isinstance(arg, np.random.Generator):
        return _copy_generator(arg)
    if type(arg) in (tuple, list):
        return type(arg)(_private(v) for v in arg)
    if type(arg) is dict:
        return {k: _private(v) for k, v in arg.items()}
    if dataclasses.is_dataclass(arg) and not isinstance(arg, type):
        return copy.deepcopy(arg)
    return arg


def _top_level(args: tuple, kwargs: dict) -> Iterator[tuple[str, Any]]:
    yield from ((str(i), v) for i, v in enumerate(args))
    yield from ((f"k:{k}", v) for k, v in kwargs.items())


def call(fn: Callable[..., Any], *args: Any, name: str | None = None, seconds: float | None = 10.0,
         pure: bool | str = False, **kwargs: Any) -> Any:
    """Call student code quietly and under a time limit; failures become :class:`CheckFailed`.

    The function gets private copies of its arguments' arrays and random
    generators: nothing it does to them reaches the caller, so a check's
    expected values always come from its inputs as it made them. Each
    generator argument is moved on afterwards (:func:`advance_past`).

    Parameters
    ----------
    fn : callable
        The student's function.
    *args, **kwargs
        Its arguments.
    name : str or None
        The name used in messages (default ``fn.__name__``).
    seconds : float or None
        Time limit.
    pure : bool or str
        Fail when the function changed one of its array arguments in place
        (the message: this string, or a default one).
    """
    name = name or getattr(fn, "__name__", "the function")
    changed: list[str] = []
    if hasattr(type(fn), "__remote_call__"):
        # The student's function runs in another process (autograding): the proxy
        # applies the time limit there, raises the same messages and says which arrays it changed.
        value = fn.__remote_call__(args, kwargs, name=name, seconds=seconds, changed=changed)
    else:
        value = _call_here(fn, name, seconds, args, kwargs, changed)
    if pure and changed:
        raise CheckFailed(pure if isinstance(pure, str) else f"{name} changed its input arrays; return new arrays instead")
    return value


def _call_here(fn: Callable[..., Any], name: str, seconds: float | None, args: tuple, kwargs: dict, changed: list[str]) -> Any:
    """:func:`call` in this process: the function runs on private copies of its arguments."""
    hung = hung_function(fn)
    if hung is not None:
        # Fail fast: running it again would only wait for the same time limit.
        raise CheckFailed(f"{name} was not run: {hung} did not finish earlier (an endless loop?); fix it and run its cell again")
    mine_args, mine_kwargs = _private(args), _private(kwargs)
    try:
        with quiet(), time_limit(seconds):
            return fn(*mine_args, **mine_kwargs)
    except NotImplementedError:
        raise NotImplementedYet(not_implemented(name)) from None
    except TimeLimitExceeded as e:
        inner = _note_hung(e.__traceback__)
        where = f" (it was still running {inner})" if inner and inner != name else ""
        raise CheckFailed(f"{name} did not finish within {seconds:g} s{where}: is there an endless loop?") from None
    except CheckFailed:
        raise
    except Exception as e:  # the student's error, reported as a message
        raise CheckFailed(f"{name} raised {type(e).__name__}: {e}{_student_frame(e.__traceback__)}") from None
    finally:
        for (key, theirs), (_, ours) in zip(_top_level(mine_args, mine_kwargs), _top_level(args, kwargs)):
            if isinstance(ours, np.random.Generator):
                advance_past(ours)
            elif isinstance(ours, np.ndarray) and not (theirs.shape == ours.shape and theirs.dtype == ours.dtype
                                                       and np.array_equal(theirs, ours, equal_nan=ours.dtype.kind in "fc")):
                changed.append(key)


def run(check: Callable[..., None], *functions: Callable[..., Any], **kwargs: Any) -> None:
    """Run a public self-check in a notebook; print one line on success or for a stub.

    Raises :class:`CheckFailed` when the function is implemented but wrong.
    Returns nothing, so that a notebook cell that ends with it echoes nothing.
    """
    label = ", ".join(getattr(f, "__name__", "?") for f in functions)
    try:
        check(*functions, **kwargs)
    except NotImplementedYet as e:
        print(f"[not yet] {e}.")
        return
    print(f"[ok] {label}: all self-checks passed.")


# --------------------------------------------------------------- assertions
def _fail(msg: str) -> None:
    raise CheckFailed(msg)


def _array(x: Any, name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    if isinstance(x, tuple):
        _fail(f"{name} should be one array of shape {shape}, got a tuple of {len(x)} items")
    a = np.asarray(x)
    if a.shape != shape:
        _fail(f"{name} should have shape {shape}, got {a.shape}")
    if a.dtype.kind not in "fiub":
        _fail(f"{name} should hold numbers, got dtype {a.dtype}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        _fail(f"{name} holds nan or inf values")
    return a


def _close(a: Any, b: Any, what: str, atol: float = 1e-6, rtol: float = 1e-6) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or not np.allclose(a, b, atol=atol, rtol=rtol):
        _fail(what)


def _tuple(out: Any, n: int, name: str) -> tuple:
    if not isinstance(out, tuple) or len(out) != n:
        got = f"a tuple of {len(out)}" if isinstance(out, tuple) else type(out).__name__
        _fail(f"{name} should return a tuple of {n} values, got {got}")
    return out


def _symmetric_pd(S: NDArray[np.float64], name: str) -> None:
    if not np.allclose(S, np.swapaxes(S, -1, -2), atol=1e-12, rtol=1e-9):
        _fail(f"{name} is not symmetric: a covariance must equal its transpose (check the transposes; symmetrise the result)")
    if not np.all(np.linalg.eigvalsh(0.5 * (S + np.swapaxes(S, -1, -2))) > 0):
        _fail(f"{name} is not positive definite: a covariance needs positive eigenvalues")


def numerical_jacobian(f: Callable[[NDArray], NDArray], x: NDArray, eps: float = 1e-6) -> NDArray[np.float64]:
    """Central-difference Jacobian of ``f`` at ``x`` (the bearing difference wrapped)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        diff = np.asarray(f(x + d), dtype=float) - np.asarray(f(x - d), dtype=float)
        diff[..., 1] = wrap_angle(diff[..., 1])
        cols.append(diff / (2 * eps))
    return np.stack(cols, axis=-1)
