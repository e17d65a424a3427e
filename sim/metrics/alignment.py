"""Rigid alignment of an estimate onto the truth (the frame of a SLAM estimate is arbitrary)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import wrap_angle


def _rotation(phi: float) -> NDArray[np.float64]:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _check_transform(transform: tuple[ArrayLike, ArrayLike]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    try:
        R, t = transform
    except (TypeError, ValueError):
        raise ValueError("transform must be a pair (R (2, 2), t (2,)), e.g. TrajectoryError.transform") from None
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    if R.shape != (2, 2) or t.shape != (2,):
        raise ValueError(f"transform must be (R (2, 2), t (2,)), got shapes {R.shape} and {t.shape}")
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        raise ValueError("transform holds nan or inf values")
    if not np.allclose(R @ R.T, np.eye(2), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError("transform R must be a rotation matrix (orthonormal, det +1)")
    return R, t


def apply_transform(transform: tuple[ArrayLike, ArrayLike], points: ArrayLike) -> NDArray[np.float64]:
    """Apply a planar rigid transform ``p -> R p + t`` to points or poses.

    Parameters
    ----------
    transform : (R (2, 2), t (2,))
        A rotation and translation [m], e.g. :attr:`TrajectoryError.transform`.
    points : (..., 2) or (..., 3) array_like
        Points [m] or poses [m, m, rad]; a pose's heading is rotated too
        (and wrapped).

    Returns
    -------
    ndarray, same shape as ``points``.
    """
    R, t = _check_transform(transform)
    p = np.asarray(points, dtype=float)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise ValueError(f"points must have shape (..., 2) or (..., 3), got {p.shape}")
    out = p.copy()
    out[..., :2] = p[..., :2] @ R.T + t
    if p.shape[-1] == 3:
        out[..., 2] = wrap_angle(p[..., 2] + np.arctan2(R[1, 0], R[0, 0]))
    return out


def rigid_alignment(source_xy: ArrayLike, target_xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The rotation and translation that best map ``source_xy`` onto ``target_xy``.

    Closed-form least squares without scale (Kabsch / Umeyama in 2D): it
    minimises ``sum_k |R s_k + t - g_k|^2``. In the plane the optimal angle is
    ``atan2(sum s'_k x g'_k, sum s'_k . g'_k)`` of the centred point sets.

    Parameters
    ----------
    source_xy, target_xy : (n, 2) array_like, [m]
        Corresponding points; all finite, ``n >= 1`` (with one point only the
        translation is determined and ``R`` is the identity).

    Returns
    -------
    R : (2, 2) ndarray
        Rotation matrix (det +1).
    t : (2,) ndarray, [m]
    """
    s = np.asarray(source_xy, dtype=float)
    g = np.asarray(target_xy, dtype=float)
    if s.ndim != 2 or s.shape[1] != 2 or s.shape != g.shape:
        raise ValueError(f"source_xy and target_xy must both have shape (n, 2), got {s.shape} and {g.shape}")
    if s.shape[0] == 0:
        raise ValueError("rigid_alignment needs at least one pair of points")
    if not (np.isfinite(s).all() and np.isfinite(g).all()):
        raise ValueError("rigid_alignment needs finite points")
    s_bar, g_bar = s.mean(axis=0), g.mean(axis=0)
    sc, gc = s - s_bar, g - g_bar
    cross = float(np.sum(sc[:, 0] * gc[:, 1] - sc[:, 1] * gc[:, 0]))
    dot = float(np.sum(sc[:, 0] * gc[:, 0] + sc[:, 1] * gc[:, 1]))
    R = _rotation(np.arctan2(cross, dot))
    return R, g_bar - R @ s_bar
