"""Small linear-algebra helpers for stacks of 2x2 matrices (landmark EKFs).

NumPy's :func:`numpy.linalg.inv` works on stacks too, but for the many tiny
2x2 systems of a particle filter the closed form is several times faster.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["inv2"]


def inv2(A: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse and determinant of a stack of 2x2 matrices, in closed form.

    Parameters
    ----------
    A : (..., 2, 2) ndarray

    Returns
    -------
    A_inv : (..., 2, 2) ndarray
    det : (...) ndarray
    """
    A = np.asarray(A, dtype=float)
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a * d - b * c
    inv = np.empty_like(A)
    inv[..., 0, 0] = d / det
    inv[..., 0, 1] = -b / det
    inv[..., 1, 0] = -c / det
    inv[..., 1, 1] = a / det
    return inv, det
