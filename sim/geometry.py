"""Planar geometry shared by the world, the filters, the metrics and the plots.

Every function broadcasts over leading axes: a pose is ``(..., 3)`` holding
``(x, y, theta)`` in ``[m, m, rad]``, a point is ``(..., 2)``, a range-bearing
measurement is ``(..., 2)`` holding ``(range, bearing)`` in ``[m, rad]``.

The odometry motion model of Probabilistic Robotics (Thrun, Burgard, Fox,
ch. 5.4) describes the motion between two poses as a rotation ``rot1``
towards the new position, a translation ``trans`` and a final rotation
``rot2``; :func:`relative_motion` and :func:`apply_motion` convert between
poses and these increments.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "wrap_angle",
    "circular_mean",
    "relative_motion",
    "apply_motion",
    "dead_reckoning",
    "range_bearing",
    "point_from_range_bearing",
    "to_world",
    "to_local",
    "MIN_TRANSLATION",
]

#: Below this translation [m] the direction of motion is undefined; the
#: increment is then a pure rotation (``rot1 = 0``), see :func:`relative_motion`.
MIN_TRANSLATION = 1e-4


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to ``[-pi, pi)``.

    This is the one angle-wrapping helper of the kit: apply it to every
    bearing innovation and every heading difference.

    Parameters
    ----------
    angle : array_like, [rad]

    Returns
    -------
    ndarray, same shape, [rad], in ``[-pi, pi)``.
    """
    a = np.asarray(angle, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def circular_mean(
    angle: ArrayLike, weights: ArrayLike | None = None, axis: int = -1
) -> NDArray[np.float64]:
    """Weighted mean of angles on the circle, ``atan2(sum w sin, sum w cos)``.

    Parameters
    ----------
    angle : array_like, [rad]
    weights : array_like or None
        Non-negative weights broadcastable to ``angle`` (need not sum to 1).
    axis : int
        Axis to average over.

    Returns
    -------
    ndarray, [rad], in ``[-pi, pi)``.
    """
    a = np.asarray(angle, dtype=float)
    w = np.ones_like(a) if weights is None else np.broadcast_to(np.asarray(weights, float), a.shape)
    s = np.sum(w * np.sin(a), axis=axis)
    c = np.sum(w * np.cos(a), axis=axis)
    return wrap_angle(np.arctan2(s, c))


def relative_motion(pose_a: ArrayLike, pose_b: ArrayLike) -> NDArray[np.float64]:
    """Odometry increments ``(rot1, trans, rot2)`` that move ``pose_a`` to ``pose_b``.

    Parameters
    ----------
    pose_a, pose_b : (..., 3) array_like, [m, m, rad]

    Returns
    -------
    u : (..., 3) ndarray, [rad, m, rad]
        ``rot1`` and ``rot2`` wrapped to ``[-pi, pi)``. When the translation is
        below :data:`MIN_TRANSLATION` the motion is treated as a pure rotation
        (``rot1 = 0``) so that sensor jitter does not look like a large turn.
    """
    a = np.asarray(pose_a, dtype=float)
    b = np.asarray(pose_b, dtype=float)
    d = b[..., :2] - a[..., :2]
    trans = np.hypot(d[..., 0], d[..., 1])
    moving = trans >= MIN_TRANSLATION
    rot1 = np.where(moving, wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - a[..., 2]), 0.0)
    rot2 = wrap_angle(b[..., 2] - a[..., 2] - rot1)
    return np.stack([rot1, trans, rot2], axis=-1)


def apply_motion(pose: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """Move ``pose`` by the odometry increments ``u = (rot1, trans, rot2)``.

    Parameters
    ----------
    pose : (..., 3) array_like, [m, m, rad]
    u : (..., 3) array_like, [rad, m, rad], broadcastable against ``pose``

    Returns
    -------
    (..., 3) ndarray, heading wrapped to ``[-pi, pi)``.
    """
    p = np.asarray(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    heading = p[..., 2] + u[..., 0]
    x = p[..., 0] + u[..., 1] * np.cos(heading)
    y = p[..., 1] + u[..., 1] * np.sin(heading)
    theta = wrap_angle(heading + u[..., 2])
    return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)


def dead_reckoning(initial_pose: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """Integrate odometry increments from ``initial_pose`` (vectorised).

    Parameters
    ----------
    initial_pose : (3,) array_like, [m, m, rad]
    u : (T, 3) array_like
        Increments; row ``k`` moves pose ``k-1`` to pose ``k`` (row 0 moves the
        initial pose to pose 0 and is usually zero).

    Returns
    -------
    (T, 3) ndarray, the dead-reckoning poses.
    """
    p0 = np.asarray(initial_pose, dtype=float)
    u = np.asarray(u, dtype=float).reshape(-1, 3)
    turn = np.cumsum(u[:, 0] + u[:, 2])
    theta_before = p0[2] + np.concatenate([[0.0], turn[:-1]])
    heading = theta_before + u[:, 0]
    x = p0[0] + np.cumsum(u[:, 1] * np.cos(heading))
    y = p0[1] + np.cumsum(u[:, 1] * np.sin(heading))
    return np.stack([x, y, wrap_angle(p0[2] + turn)], axis=-1)


def range_bearing(pose: ArrayLike, point: ArrayLike) -> NDArray[np.float64]:
    """Range and bearing of ``point`` seen from ``pose`` (the model ``h``).

    Parameters
    ----------
    pose : (..., 3) array_like, [m, m, rad]
    point : (..., 2) array_like, [m, m], broadcastable against ``pose[..., :2]``

    Returns
    -------
    z : (..., 2) ndarray, ``(range [m], bearing [rad])``, bearing wrapped.
    """
    p = np.asarray(pose, dtype=float)
    q = np.asarray(point, dtype=float)
    dx = q[..., 0] - p[..., 0]
    dy = q[..., 1] - p[..., 1]
    r = np.hypot(dx, dy)
    b = wrap_angle(np.arctan2(dy, dx) - p[..., 2])
    return np.stack(np.broadcast_arrays(r, b), axis=-1)


def point_from_range_bearing(pose: ArrayLike, z: ArrayLike) -> NDArray[np.float64]:
    """The point at range and bearing ``z`` from ``pose`` (the inverse model ``g``).

    Parameters
    ----------
    pose : (..., 3) array_like, [m, m, rad]
    z : (..., 2) array_like, ``(range [m], bearing [rad])``

    Returns
    -------
    (..., 2) ndarray, [m, m] in the world frame.
    """
    p = np.asarray(pose, dtype=float)
    z = np.asarray(z, dtype=float)
    a = p[..., 2] + z[..., 1]
    x = p[..., 0] + z[..., 0] * np.cos(a)
    y = p[..., 1] + z[..., 0] * np.sin(a)
    return np.stack(np.broadcast_arrays(x, y), axis=-1)


def to_world(pose: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Transform points from the frame of ``pose`` to the world frame.

    Parameters
    ----------
    pose : (3,) or (..., 3) array_like
    points : (..., 2) array_like, in the robot frame [m]
    """
    p = np.asarray(pose, dtype=float)
    q = np.asarray(points, dtype=float)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = p[..., 0] + c * q[..., 0] - s * q[..., 1]
    y = p[..., 1] + s * q[..., 0] + c * q[..., 1]
    return np.stack(np.broadcast_arrays(x, y), axis=-1)


def to_local(pose: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Transform world points into the frame of ``pose`` (inverse of :func:`to_world`)."""
    p = np.asarray(pose, dtype=float)
    q = np.asarray(points, dtype=float)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    dx = q[..., 0] - p[..., 0]
    dy = q[..., 1] - p[..., 1]
    return np.stack(np.broadcast_arrays(c * dx + s * dy, -s * dx + c * dy), axis=-1)
