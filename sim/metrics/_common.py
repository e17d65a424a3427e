"""Small helpers shared by the metrics modules."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _frozen(a: ArrayLike, dtype: type = float) -> NDArray:
    """A read-only copy of ``a`` (results are immutable like their dataclasses)."""
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


def _pose_array(name: str, a: ArrayLike, allow_2: bool = True) -> NDArray[np.float64]:
    """``a`` as a ``(T, 3)`` (or ``(T, 2)`` if ``allow_2``) float array, or ValueError."""
    arr = np.asarray(a, dtype=float)
    dims = (2, 3) if allow_2 else (3,)
    if arr.ndim != 2 or arr.shape[1] not in dims:
        want = "(T, 2) or (T, 3)" if allow_2 else "(T, 3)"
        raise ValueError(f"{name} must have shape {want} [m, m(, rad)], got {arr.shape}")
    return arr


def _rmse(e: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if e.size else float("nan")
