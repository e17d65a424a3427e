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
    return _synthetic(scenario, int(seed), duration)


def _synthetic(scenario: str, seed: int, duration: float | None) -> Log:
    """A synthetic stand-in for ``scenario``: the synthetic world's layout with the scenario's noise and sensor.

    The synthetic world knows one layout (a circle among two rings of
    landmarks), but the odometry noise ``alpha``, the range-bearing noise and
    the sensor's range and field of view are the scenario's. With the
    synthetic world's own, much smaller, default noise dead reckoning stays
    within about a metre, and the held-out checks could not tell a filter
    from dead reckoning (their calibration refuses such a log).
    """
    from sim.scenario import ScenarioError, load_scenario
    from sim.synthetic import SyntheticWorld, simulate

    try:
        sc = load_scenario(scenario)
    except ScenarioError as e:
        raise ValueError(str(e)) from None
    sensor = sc.landmark_sensor
    n_steps = 900 if duration is None else max(2, min(900, int(round(float(duration) * sc.sensing_rate))))
    world = SyntheticWorld(
        n_landmarks=30, n_steps=n_steps, radius=10.0, speed=0.2,
        alpha=tuple(float(a) for a in sc.alpha), sigma_range=float(sensor.sigma_range),
        sigma_bearing=float(sensor.sigma_bearing), max_range=float(sensor.max_range), fov=float(sensor.fov),
    )
    return simulate(world, seed)
