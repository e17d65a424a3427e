"""Loader of the Freiburg "Robot Mapping" course data set (EKF-SLAM and FastSLAM exercises).

C. Stachniss and colleagues, Robot Mapping course, Autonomous Intelligent
Systems, University of Freiburg (http://ais.informatik.uni-freiburg.de/teaching/ws13/mapping/).

``world.dat`` lists the landmarks (``id x y``); ``sensor_data.dat`` is a
sequence of ``ODOMETRY r1 t r2`` lines, each followed by the
``SENSOR id range bearing`` lines observed after that motion. The data are
simulated with known data association; there is no robot ground truth.

How the log is made
-------------------
Steps
    One step per ``ODOMETRY`` line (331 steps); ``u[k]`` is that line's motion,
    so ``u[0]`` moves the start pose to pose 0 and is not zero. The file has
    no time stamps: ``t[k] = k`` (one nominal second per step).
Start pose
    ``(0, 0, 0)``, the course's convention; the landmark truth of
    ``world.dat`` is in that frame.
Backward motion
    The log requires ``trans >= 0``. ``(r1, t, r2)`` with ``t < 0`` moves the
    robot exactly like ``(r1 + pi, -t, r2 - pi)`` (rotate half a turn more,
    drive forwards by ``|t|``, undo the half turn): same final position,
    same final heading. Both rotations are wrapped. (The noise model then
    sees a rotation near ``pi``, as the textbook's own
    ``sample_motion_model_odometry`` does for backward motion.) The file has
    no backward motion; the count is ``meta["backward_motions"]``.
Observations
    Landmark ids kept as in the file; bearings wrapped to ``[-pi, pi)`` (the
    file has bearings up to 3.21 rad). Range noise near a landmark the robot
    drives over makes one range negative (line 1541, -0.035 m); the log
    requires ranges ``>= 0``, so ``(r, b)`` with ``r < 0`` is stored as the
    same point ``(-r, b + pi)``, counted in ``meta["negative_ranges"]``.
Noise
    The file's simulated noise is not documented and there is no robot
    truth, so both were estimated with the landmark truth. ``Q``: at the 284
    steps with three or more sightings the robot pose was fitted to the
    sightings by weighted least squares; the residuals, corrected for the
    fitted degrees of freedom (leverages), give standard deviations of
    0.098 m in range and 0.049 rad in bearing, hence
    ``Q = diag(0.1^2, 0.05^2)``. ``alpha``: composing the odometry from one
    fitted pose over ``n`` steps and comparing with the fitted pose ``n``
    steps later, the heading error grows from 0.042 rad (``n = 1``, the fit
    error alone) to only 0.047 rad (``n = 80``), and the position error from
    0.08 m to 0.19 m: the odometry noise is of order 1 cm and a few mrad per
    0.1 m step, too small to fit all four parameters. ``alpha`` therefore
    reproduces the motion noise of the course's FastSLAM exercise (standard
    deviations 0.005 rad, 0.01 m, 0.005 rad for ``rot1``, ``trans``, ``rot2``)
    at this data set's step length of 0.1 m: ``a2 = (0.005 / 0.1)^2``,
    ``a3 = (0.01 / 0.1)^2``, with a small ``a1 = 0.001`` (3 % of a turn; the
    turns are at most 0.2 rad) and ``a4 = 0``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sim.datasets._common import DatasetError, data_line, read_table, require_file, require_folder
from sim.datasets.adapter import landmark_observations
from sim.geometry import wrap_angle
from sim.log import Log, make_log

__all__ = ["load_freiburg", "CITATION", "ALPHA", "Q_STD"]

CITATION = (
    "Data set of the 'Robot Mapping' course (C. Stachniss et al.), Autonomous Intelligent Systems, "
    "University of Freiburg, http://ais.informatik.uni-freiburg.de/teaching/ws13/mapping/"
)

_WHAT = "Freiburg"

#: Motion noise ``(a1, a2, a3, a4)`` (see the module docstring for how it was chosen).
ALPHA = (0.001, 0.0025, 0.01, 0.0)
#: Standard deviations of range [m] and bearing [rad]; ``Q = diag(Q_STD)^2``.
Q_STD = (0.1, 0.05)


def load_freiburg(folder: str | Path) -> Log:
    """Load the Freiburg course data set (``world.dat``, ``sensor_data.dat``) as a :class:`~sim.log.Log`.

    Parameters
    ----------
    folder : str or Path
        The folder holding both files.

    Returns
    -------
    Log
        ``source = "freiburg"``; truth all ``nan``; landmark truth from ``world.dat``.

    Raises
    ------
    DatasetError
        Missing file, malformed line (file and line named), a ``SENSOR`` line
        before the first ``ODOMETRY`` line, no ``ODOMETRY`` line at all.
    """
    folder = require_folder(folder, _WHAT)
    f_world = require_file(folder, "world.dat", _WHAT)
    f_sensor = require_file(folder, "sensor_data.dat", _WHAT)

    world = read_table(f_world, 3, what=_WHAT, min_rows=1)
    bad = np.flatnonzero((world[:, 0] != np.round(world[:, 0])) | (world[:, 0] < 0) | (world[:, 0] >= 2**62))
    if bad.size:
        raise DatasetError(f"{_WHAT}: {f_world}, line {data_line(f_world, bad[0])}: landmark id {float(world[bad[0], 0])!r} is not an integer >= 0")
    landmark_id = world[:, 0].astype(np.int64)
    _, first = np.unique(landmark_id, return_index=True)
    if len(first) != len(landmark_id):
        row = int(np.setdiff1d(np.arange(len(landmark_id)), first)[0])
        raise DatasetError(f"{_WHAT}: {f_world}, line {data_line(f_world, row)}: landmark id {int(landmark_id[row])} is listed twice")

    u: list[tuple[float, float, float]] = []
    obs_step: list[int] = []
    obs_z: list[tuple[float, float]] = []
    obs_id: list[int] = []
    backward = 0
    negative_ranges = 0
    with open(f_sensor, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            fields = line.split("#", 1)[0].split()
            if not fields:
                continue
            tag = fields[0]
            where = f"{_WHAT}: {f_sensor}, line {number}"
            if tag not in ("ODOMETRY", "SENSOR"):
                raise DatasetError(f"{where}: expected 'ODOMETRY' or 'SENSOR', found {tag!r}: {line.strip()!r}")
            if len(fields) != 4:
                raise DatasetError(f"{where}: a {tag} line needs 3 numbers, found {len(fields) - 1}: {line.strip()!r}")
            try:
                a, b, c = (float(x) for x in fields[1:])
            except ValueError:
                raise DatasetError(f"{where}: not a number in {line.strip()!r}") from None
            if not np.isfinite([a, b, c]).all():
                raise DatasetError(f"{where}: not a finite number in {line.strip()!r}")
            if tag == "ODOMETRY":
                if b < 0:  # exactly the same motion, driven forwards after a half turn
                    a, b, c = a + np.pi, -b, c - np.pi
                    backward += 1
                u.append((float(wrap_angle(a)), b, float(wrap_angle(c))))
            else:
                if not u:
                    raise DatasetError(f"{where}: SENSOR line before the first ODOMETRY line")
                if not (0 <= a < 2**62 and float(a).is_integer()):
                    raise DatasetError(f"{where}: landmark id {fields[1]!r} is not an integer >= 0")
                if b < 0:  # the same point, seen the other way round
                    b, c = -b, c + np.pi
                    negative_ranges += 1
                obs_step.append(len(u) - 1)
                obs_id.append(int(a))
                obs_z.append((b, c))
    if not u:
        raise DatasetError(f"{_WHAT}: {f_sensor} has no ODOMETRY line")

    T = len(u)
    known = np.isin(np.asarray(obs_id, dtype=np.int64), landmark_id)
    meta: dict[str, Any] = {
        "dataset": "freiburg",
        "citation": CITATION,
        "time": "no time stamps in the file; t = step number",
        "backward_motions": backward,
        "negative_ranges": negative_ranges,
        "dropped": {},
        "observations_of_unlisted_landmarks": int((~known).sum()),
        "noise": "alpha and Q estimated from least-squares pose fits to the sightings; see sim.datasets.freiburg",
    }
    return make_log(
        source="freiburg",
        t=np.arange(T, dtype=float),
        u=np.asarray(u, dtype=float),
        initial_pose=np.zeros(3),
        obs_step=obs_step,
        obs_z=landmark_observations(*np.asarray(obs_z, dtype=float).reshape(-1, 2).T),
        obs_id=obs_id,
        alpha=np.array(ALPHA),
        Q=np.diag(np.square(Q_STD)),
        truth=None,
        landmark_id=landmark_id,
        landmark_xy=world[:, 1:3],
        world={"name": "Freiburg Robot Mapping course world"},
        meta=meta,
    )
