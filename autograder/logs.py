"""Recording the logs a lesson needs, from one switchable source.

``pybullet`` records the scenario with the kit's PyBullet world
(:func:`sim.record.record`); ``synthetic`` makes a kinematic stand-in with
exact model noise (:func:`sim.synthetic.simulate`), for machines without
PyBullet. ``auto`` (the default) takes PyBullet when it is importable.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from typing import Literal

from sim.log import Log

__all__ = ["LogSource", "LOG_SOURCES", "record_log", "resolve_source"]

LogSource = Literal["auto", "pybullet", "synthetic"]
LOG_SOURCES = ("auto", "pybullet", "synthetic")


def resolve_source(source: str) -> str:
    """``pybullet`` or ``synthetic`` for a requested source."""
    if source not in LOG_SOURCES:
        raise ValueError(f"unknown log source {source!r}; choose one of {', '.join(LOG_SOURCES)}")
    if source != "auto":
        return source
    try:
        sys.stdout.flush()
        with _silence_fd(1):  # PyBullet prints its build banner from C on import
            import pybullet  # noqa: F401

            from sim.record import record  # noqa: F401
    except ImportError:
        return "synthetic"
    return "pybullet"


@contextlib.contextmanager
def _silence_fd(fd: int):
    """Redirect a C-level file descriptor to /dev/null (PyBullet prints its banner from C)."""
    try:
        saved = os.dup(fd)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def record_log(scenario: str, seed: int, source: str = "auto", *, duration: float | None = None) -> Log:
    """Record (or synthesise) one run of ``scenario`` with noise seed ``seed``.

    ``duration`` [s] shortens the PyBullet run (default: the scenario's own).
    """
    source = resolve_source(source)
    if source == "pybullet":
        from sim.record import record
        from sim.scenario import load_scenario

        sys.stdout.flush()
        with _silence_fd(1), contextlib.redirect_stdout(io.StringIO()):
            return record(load_scenario(scenario), int(seed), duration=duration)
    from sim.synthetic import SyntheticWorld, simulate

    # A stand-in of similar size: the synthetic world knows one layout.
    log = simulate(SyntheticWorld(n_landmarks=30, n_steps=900, radius=10.0, speed=0.2), int(seed))
    return log
