"""Trajectories as TUM text files, for evaluation tools such as evo.

The TUM RGB-D benchmark's trajectory format is one pose per line,
``t x y z qx qy qz qw``: a time stamp [s], a position [m] and the orientation
as a unit quaternion (Hamilton convention, scalar last). A planar pose
``(x, y, theta)`` is written with ``z = 0`` and the rotation by ``theta``
about the z axis, ``(qx, qy, qz, qw) = (0, 0, sin(theta / 2), cos(theta / 2))``.
Lines starting with ``#`` are comments.

Poses whose position is unknown (``nan``, e.g. between GPS fixes) are left
out; a position whose heading is unknown (GPS) is written with the identity
orientation, and the file's header says so: compare such a file by position
only (``evo_ape tum truth.tum estimate.tum`` aligns and scores positions).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import wrap_angle

__all__ = ["write_tum", "read_tum", "yaw_quaternion", "quaternion_yaw", "TumError"]


class TumError(ValueError):
    """A TUM trajectory file is malformed; the message names the file and line."""


def yaw_quaternion(theta: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions ``(qx, qy, qz, qw)`` of rotations by ``theta`` [rad] about z, ``(..., 4)``.

    ``qw >= 0`` for headings in ``[-pi, pi)`` (the heading is wrapped first).
    """
    half = 0.5 * wrap_angle(theta)
    zero = np.zeros_like(half)
    return np.stack([zero, zero, np.sin(half), np.cos(half)], axis=-1)


def quaternion_yaw(q: ArrayLike) -> NDArray[np.float64]:
    """Heading [rad] of unit quaternions ``(qx, qy, qz, qw)``, ``(..., 4)`` -> ``(...)``, in ``[-pi, pi)``.

    The rotation's yaw (about z, of the z-y-x Euler angles), so also for a
    quaternion that tilts a little out of the plane.
    """
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return wrap_angle(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def write_tum(path: str | Path, t: ArrayLike, poses: ArrayLike, *, comment: str | None = None) -> int:
    """Write planar poses as a TUM trajectory file.

    Parameters
    ----------
    path : str or Path
    t : (T,) array_like, [s]
    poses : (T, 3) array_like, [m, m, rad]
        Rows with an unknown position are skipped; an unknown heading is
        written as the identity orientation.
    comment : str or None
        A header line (after ``#``).

    Returns
    -------
    int
        The number of poses written.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    p = np.asarray(poses, dtype=float)
    if p.shape != (t.size, 3):
        raise ValueError(f"poses must have shape ({t.size}, 3) to match t, got {p.shape}")
    keep = np.isfinite(p[:, :2]).all(axis=1) & np.isfinite(t)
    no_heading = keep & ~np.isfinite(p[:, 2])
    q = yaw_quaternion(np.where(no_heading, 0.0, p[:, 2]))
    header = ["# TUM trajectory: t x y z qx qy qz qw (s, m, unit quaternion; planar: z = 0, rotation about z)"]
    if comment:
        header.append(f"# {comment}")
    if no_heading.any():
        header.append(f"# {int(no_heading.sum())} poses have no known heading: their orientation is the identity; compare positions only")
    rows = np.column_stack([t, p[:, :2], np.zeros(t.size), q])[keep]
    body = [f"{r[0]:.6f} {r[1]:.6f} {r[2]:.6f} {r[3]:.1f} {r[4]:.1f} {r[5]:.1f} {r[6]:.9f} {r[7]:.9f}" for r in rows]
    Path(path).write_text("\n".join(header + body) + "\n")
    return int(keep.sum())


def read_tum(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read a TUM trajectory file as times and planar poses.

    Returns
    -------
    t : (T,) ndarray, [s]
    poses : (T, 3) ndarray, [m, m, rad]
        ``z`` is dropped; the heading is the quaternion's yaw.

    Raises
    ------
    TumError
        Naming the file and line: not 8 numbers, or a quaternion that is not
        of unit length (within 1e-6).
    """
    path = Path(path)
    rows = []
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            fields = text.split()
            if len(fields) != 8:
                raise TumError(f"{path}, line {number}: a TUM pose has 8 numbers (t x y z qx qy qz qw), found {len(fields)}")
            try:
                values = [float(v) for v in fields]
            except ValueError:
                raise TumError(f"{path}, line {number}: not a number in {text!r}") from None
            if not np.isfinite(values).all():
                raise TumError(f"{path}, line {number}: not a finite number in {text!r}")
            if abs(np.linalg.norm(values[4:]) - 1.0) > 1e-6:
                raise TumError(f"{path}, line {number}: the quaternion {values[4:]} is not of unit length")
            rows.append(values)
    a = np.array(rows, dtype=float).reshape(-1, 8)
    return a[:, 0], np.column_stack([a[:, 1:3], quaternion_yaw(a[:, 4:])])
