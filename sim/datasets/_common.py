"""File checks shared by the data-set loaders: missing files and malformed lines, named.

Nothing here is specific to one data set. The loaders use it to read
whitespace-separated text tables with clear errors (file and line number);
what they do with the numbers is the public adapter API,
:mod:`sim.datasets.adapter`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sim.log import LogError

__all__ = [
    "DatasetError",
    "MissingDataError",
    "require_folder",
    "require_file",
    "read_table",
    "check_time",
    "data_line_numbers",
    "data_line",
]


class DatasetError(LogError):
    """A data-set file is missing or malformed; the message names the file and line."""


class MissingDataError(DatasetError, FileNotFoundError):
    """A data-set folder or file does not exist (both a :class:`DatasetError` and a :class:`FileNotFoundError`)."""


def require_folder(folder: str | Path, what: str) -> Path:
    """``folder`` as a :class:`~pathlib.Path`, or a :class:`MissingDataError` if it is not a directory."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingDataError(f"{what}: no data-set folder at {folder}")
    return folder


def require_file(folder: Path, name: str, what: str) -> Path:
    """``folder / name``, or a :class:`MissingDataError` saying which file of which data set is missing."""
    path = Path(folder) / name
    if path.is_dir():
        raise DatasetError(f"{what}: {path} is a folder, not a data file")
    if path.exists() and not path.is_file():
        raise DatasetError(f"{what}: {path} is not a regular file")
    if not path.is_file():
        raise MissingDataError(f"{what}: missing file {path}")
    return path


def data_line_numbers(path: Path, comments: str = "#") -> list[int]:
    """1-based line numbers of the data rows of a text table (not blank, not a comment)."""
    numbers = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            text = line.split(comments, 1)[0].strip()
            if text:
                numbers.append(number)
    return numbers


def _first_bad_line(path: Path, ncols: int, comments: str) -> str:
    """Describe the first malformed line of ``path`` (used once a fast parse has failed)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            fields = line.split(comments, 1)[0].split()
            if not fields:
                continue
            if len(fields) != ncols:
                return f"line {number}: expected {ncols} columns, found {len(fields)}: {line.strip()!r}"
            for field_ in fields:
                try:
                    value = float(field_)
                except ValueError:
                    return f"line {number}: {field_!r} is not a number: {line.strip()!r}"
                if not np.isfinite(value):
                    return f"line {number}: {field_!r} is not a finite number: {line.strip()!r}"
    return "could not parse the file (no single malformed line found)"


def read_table(path: Path, ncols: int, *, what: str, min_rows: int = 0, comments: str = "#") -> NDArray[np.float64]:
    """Read a whitespace-separated numeric table with exactly ``ncols`` columns.

    Lines starting with ``comments`` and blank lines are skipped. Parsing uses
    :func:`numpy.loadtxt` (fast); on any failure the file is scanned line by
    line to report the first malformed line.

    Parameters
    ----------
    path : Path
    ncols : int
        Required number of columns on every data line.
    what : str
        Name of the data set, used in error messages.
    min_rows : int
        Minimum number of data rows.

    Returns
    -------
    (n, ncols) ndarray of float

    Raises
    ------
    DatasetError
        Naming the file and line: wrong column count, non-numeric or non-finite
        value, too few rows.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            table = np.loadtxt(path, comments=comments, ndmin=2, dtype=float)
    except (ValueError, IndexError):
        raise DatasetError(f"{what}: {path}, {_first_bad_line(path, ncols, comments)}") from None
    if table.size and table.shape[1] != ncols:
        raise DatasetError(f"{what}: {path}, {_first_bad_line(path, ncols, comments)}")
    if not np.isfinite(table).all():
        raise DatasetError(f"{what}: {path}, {_first_bad_line(path, ncols, comments)}")
    table = table.reshape(-1, ncols)
    if table.shape[0] < min_rows:
        if table.shape[0] == 0:
            raise DatasetError(f"{what}: {path} has no data lines (an empty file?); it needs at least {min_rows}")
        raise DatasetError(f"{what}: {path} has {table.shape[0]} data lines, needs at least {min_rows}")
    return table


def data_line(path: Path, row: int, comments: str = "#") -> int:
    """The 1-based line number of data row ``row`` (0-based) of a text table."""
    return data_line_numbers(path, comments)[int(row)]


def check_time(t: NDArray[np.float64], path: Path, *, what: str, comments: str = "#") -> None:
    """Raise a :class:`DatasetError` naming the line where the times in ``t`` decrease.

    Equal consecutive times are accepted (they occur in the real data); a
    later record then replaces the earlier one.
    """
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        i = int(bad[0]) + 1
        line = data_line_numbers(path, comments)[i]
        raise DatasetError(
            f"{what}: {path}, line {line}: time {float(t[i])!r} is earlier than the previous record's {float(t[i - 1])!r} (times must not decrease)"
        )
