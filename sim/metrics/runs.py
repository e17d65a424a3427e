"""Statistics of a metric over repeated runs of a sampling method, with a stated failure criterion."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.metrics._common import _frozen


# ---------------------------------------------------------------- repeated runs
@dataclass(frozen=True, eq=False)
class RunSummary:
    """Statistics of one metric over repeated runs (see :func:`summarize_runs`).

    Attributes
    ----------
    n : int
        Number of runs.
    n_finite : int
        Runs with a finite value; the statistics below are over these.
    mean, std, median, min, max : float
        ``std`` is the sample standard deviation (``ddof=1``; ``nan`` for
        fewer than two finite values). All ``nan`` if no value is finite.
    n_failed : int
        Runs that failed the criterion (0 if there is none).
    failure_rate : float
        ``n_failed / n``; ``nan`` if no criterion was given.
    failure : str or None
        Description of the failure criterion.
    values : (n,) ndarray
        The values summarised (read-only).
    """

    n: int
    n_finite: int
    mean: float
    std: float
    median: float
    min: float
    max: float
    n_failed: int
    failure_rate: float
    failure: str | None
    values: NDArray[np.float64]


def summarize_runs(
    values: ArrayLike,
    *,
    failure: float | Callable[[float], bool] | None = None,
    failure_description: str | None = None,
) -> RunSummary:
    """Summarise a metric over repeated runs of a sampling method.

    Parameters
    ----------
    values : (n,) array_like
        One value per run (e.g. the ATE RMSE [m] of each seed), ``n >= 1``.
        ``nan`` / ``inf`` (a diverged run) are left out of the statistics and
        count as failures when a criterion is given.
    failure : float, callable or None
        The failure criterion: a threshold (a run fails if its value is
        *greater* than it), or a function of one value returning ``True`` for
        a failure. ``None``: no criterion (``failure_rate`` is ``nan``).
    failure_description : str or None
        Human-readable statement of the criterion, e.g. ``"ATE > 0.5 m"``.
        Defaults to ``"value > <threshold>"`` for a threshold and the
        function's name for a named function; required for a lambda.

    Returns
    -------
    RunSummary
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values must be a non-empty 1-D array (one value per run), got shape {v.shape}")
    finite = np.isfinite(v)
    f = v[finite]
    n_failed, rate, desc = 0, float("nan"), None
    if failure is not None:
        if callable(failure):
            name = getattr(failure, "__name__", "")
            if failure_description is None and (not name or name == "<lambda>"):
                raise ValueError("a failure function needs a failure_description (e.g. 'ATE > 0.5 m')")
            desc = failure_description or name
            failed = ~finite
            failed[finite] = [bool(failure(float(x))) for x in f]
        elif isinstance(failure, (int, float, np.integer, np.floating)) and not isinstance(failure, bool):
            thr = float(failure)
            if np.isnan(thr):
                raise ValueError("failure threshold is nan")
            desc = failure_description or f"value > {thr:g}"
            failed = ~finite | (v > thr)
        else:
            raise ValueError(f"failure must be a threshold, a function or None, got {type(failure).__name__}")
        desc = desc + " (non-finite values fail)" if not finite.all() else desc
        n_failed = int(failed.sum())
        rate = n_failed / v.size
    elif failure_description is not None:
        raise ValueError("failure_description given without a failure criterion")
    has = f.size > 0
    return RunSummary(
        n=int(v.size),
        n_finite=int(f.size),
        mean=float(f.mean()) if has else float("nan"),
        std=float(f.std(ddof=1)) if f.size > 1 else float("nan"),
        median=float(np.median(f)) if has else float("nan"),
        min=float(f.min()) if has else float("nan"),
        max=float(f.max()) if has else float("nan"),
        n_failed=n_failed,
        failure_rate=rate,
        failure=desc,
        values=_frozen(v),
    )


def format_table(
    rows: Mapping[str, RunSummary] | Sequence[tuple[str, RunSummary]],
    *,
    unit: str = "",
    precision: int = 3,
    title: str | None = None,
    name_header: str = "method",
) -> str:
    """Render run summaries as a small plain-text table.

    Parameters
    ----------
    rows : dict of name -> RunSummary, or a list of ``(name, RunSummary)`` pairs
    unit : str
        Unit of the values, shown in the header (e.g. ``"m"``).
    precision : int
        Significant digits of the statistics.
    title : str or None
        A line printed above the table.
    name_header : str
        Header of the first column.

    Returns
    -------
    str
        The table; failure criteria are stated below it.
    """
    items = list(rows.items()) if isinstance(rows, Mapping) else list(rows)
    for item in items:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], RunSummary)):
            raise ValueError("rows must be a dict of name -> RunSummary or a list of (name, RunSummary) pairs")
    u = f" [{unit}]" if unit else ""

    def num(x: float) -> str:
        return "-" if np.isnan(x) else f"{x:.{precision}g}"

    header = [name_header, "n", f"mean{u}", "std", "median", "min", "max", "failed"]
    body = []
    for name, s in items:
        failed = "-" if s.failure is None else f"{s.n_failed}/{s.n} ({100 * s.failure_rate:.0f}%)"
        n = str(s.n) if s.n_finite == s.n else f"{s.n_finite}/{s.n}"
        body.append([str(name), n, num(s.mean), num(s.std), num(s.median), num(s.min), num(s.max), failed])
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        return "  ".join([first] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]).rstrip()

    out = [] if title is None else [title]
    out += [line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in body]
    criteria = {s.failure for _, s in items if s.failure is not None}
    if len(criteria) == 1:
        out.append(f"failed: {criteria.pop()}")
    elif criteria:
        out += [f"failed ({name}): {s.failure}" for name, s in items if s.failure is not None]
    if any(s.n_finite != s.n for _, s in items):
        out.append("n = finite/total where some runs gave no finite value")
    return "\n".join(out)
