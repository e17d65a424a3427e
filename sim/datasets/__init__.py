"""Loaders that bring public landmark-SLAM data sets into the kit's :class:`~sim.log.Log`.

A filter never needs to know where a log came from: every loader converts
its source's motion into odometry increments ``u = (rot1, trans, rot2)``
between consecutive sensing steps, gives a motion noise model ``alpha`` and
a measurement noise ``Q`` chosen for the data (each module documents how),
wraps bearings, and records a citation and the counts of dropped records in
``Log.meta``.

- :func:`load_freiburg`: the Freiburg "Robot Mapping" course data (simulated,
  known association, landmark truth, no robot truth).
- :func:`load_mrclam`: one robot of a UTIAS MR.CLAM data set (real camera
  sightings of barcoded landmarks, Vicon truth for robots and landmarks).
- :func:`load_victoria_park`: the Victoria Park tree detections (real laser,
  unknown association, intermittent GPS truth).
- :func:`load_carmen`: any CARMEN log (laser scans and odometry), and
  :func:`load_intel_lab`: the Intel Research Lab log corrected by GMapping
  (real laser scans, no landmarks, the corrected poses as truth).
- :func:`load_dataset`: any of them by name, from the data root found by
  :func:`find_data_root`.

Your own data: :mod:`sim.datasets.adapter` is the API these loaders are built
from (odometry, lidar scans, landmark sightings, truth, noise), and
``docs/bring-your-own-data.md`` a worked example.

The data sets are not part of the kit; see :data:`DATA_SOURCES` for where
they come from. Cite their authors (``log.meta["citation"]``) wherever you
use them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sim.datasets._common import DatasetError, MissingDataError
from sim.datasets.carmen import load_carmen, load_intel_lab, read_carmen
from sim.datasets.freiburg import load_freiburg
from sim.datasets.mrclam import MrclamCalibration, calibrate_mrclam, load_mrclam
from sim.datasets.victoria import load_victoria_park
from sim.log import Log

__all__ = [
    "DatasetError",
    "MissingDataError",
    "DATASETS",
    "DATA_SOURCES",
    "ENV_VAR",
    "find_data_root",
    "dataset_folder",
    "load_dataset",
    "load_freiburg",
    "load_mrclam",
    "calibrate_mrclam",
    "MrclamCalibration",
    "load_victoria_park",
    "load_carmen",
    "read_carmen",
    "load_intel_lab",
]

#: Environment variable naming the folder that holds the data sets.
ENV_VAR = "FASTSLAM_DATA"

#: The names :func:`load_dataset` accepts.
DATASETS = ("freiburg", "mrclam", "victoria_park", "intel_lab")

#: Where each data set comes from, and the folder it is expected in under the data root.
DATA_SOURCES = {
    "freiburg": (
        "freiburg_robot_mapping",
        "Robot Mapping course, Univ. of Freiburg: http://ais.informatik.uni-freiburg.de/teaching/ws13/mapping/",
    ),
    "mrclam": (
        "mrclam/MRCLAM_DatasetN",
        "UTIAS MR.CLAM (Leung et al., IJRR 2011): http://asrl.utias.utoronto.ca/datasets/mrclam/",
    ),
    "victoria_park": (
        "victoria_park",
        "Victoria Park (Guivant, Nebot, ACFR, Univ. of Sydney): http://www-personal.acfr.usyd.edu.au/nebot/victoria_park.htm",
    ),
    "intel_lab": (
        "intel_lab",
        "Intel Research Lab (D. Haehnel, through Radish), corrected by GMapping (Grisetti et al. 2007): "
        "intel-corrected.log.gz, e.g. from the GitHub repository acschaefer/ple, data/carmen/",
    ),
}


def _sources_text() -> str:
    return "; ".join(f"{folder}/ from {where}" for folder, where in DATA_SOURCES.values())


def find_data_root(path: str | Path | None = None) -> Path:
    """The folder that holds the data sets.

    Looked for, in order: ``path`` if given; else the folder named by the
    environment variable ``FASTSLAM_DATA``; else ``../shared/data`` relative
    to the current directory, then relative to the repository root (the
    folder that contains the ``sim`` package).

    Parameters
    ----------
    path : str, Path or None

    Returns
    -------
    Path
        An existing directory.

    Raises
    ------
    FileNotFoundError
        Naming every place looked in and where the data sets come from. An
        explicit ``path`` or ``FASTSLAM_DATA`` that does not exist is an error
        (no silent fallback).
    """
    if path is not None:
        p = Path(path).expanduser()
        if not p.is_dir():
            raise FileNotFoundError(f"no data-set folder at {p} (given explicitly). The data sets come from: {_sources_text()}")
        return p
    env = os.environ.get(ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise FileNotFoundError(f"{ENV_VAR}={env!r} is not a folder. The data sets come from: {_sources_text()}")
        return p
    repo_root = Path(__file__).resolve().parent.parent.parent
    candidates = [Path.cwd() / ".." / "shared" / "data", repo_root / ".." / "shared" / "data"]
    for p in candidates:
        if p.is_dir():
            return p.resolve()
    looked = ", ".join(str(p.resolve()) for p in candidates)
    raise FileNotFoundError(
        f"no data sets found: {ENV_VAR} is not set and none of {looked} exists. "
        f"Pass the folder explicitly or set {ENV_VAR}. The data sets come from: {_sources_text()}"
    )


def dataset_folder(name: str, root: str | Path | None = None, *, dataset: int = 6) -> Path:
    """The folder of data set ``name`` under the data root (not checked for existence).

    Parameters
    ----------
    name : {"freiburg", "mrclam", "victoria_park", "intel_lab"}
    root : str, Path or None
        Data root; ``None`` uses :func:`find_data_root`.
    dataset : int
        MR.CLAM data-set number (``mrclam/MRCLAM_Dataset<dataset>``).
    """
    if name not in DATASETS:
        raise ValueError(f"unknown data set {name!r}; choose one of {', '.join(DATASETS)}")
    base = find_data_root(root)
    if name == "mrclam":
        return base / "mrclam" / f"MRCLAM_Dataset{int(dataset)}"
    return base / DATA_SOURCES[name][0]


def load_dataset(name: str, root: str | Path | None = None, **kwargs: Any) -> Log:
    """Load a data set by name.

    Parameters
    ----------
    name : {"freiburg", "mrclam", "victoria_park", "intel_lab"}
    root : str, Path or None
        Data root; ``None`` uses :func:`find_data_root`.
    **kwargs
        Passed to the loader. For ``"mrclam"``: ``dataset`` (default 6) and
        ``robot`` (default 1), plus the options of :func:`load_mrclam`.

    Returns
    -------
    Log

    Raises
    ------
    ValueError
        Unknown name.
    FileNotFoundError
        No data root, or the data set's folder is missing
        (:class:`MissingDataError`, also a :class:`DatasetError`).
    DatasetError
        Malformed files.
    """
    if name == "mrclam":
        dataset = kwargs.pop("dataset", 6)
        robot = kwargs.pop("robot", 1)
        return load_mrclam(dataset_folder(name, root, dataset=dataset), robot, **kwargs)
    folder = dataset_folder(name, root)
    if name == "freiburg":
        return load_freiburg(folder, **kwargs)
    if name == "intel_lab":
        return load_intel_lab(folder, **kwargs)
    return load_victoria_park(folder, **kwargs)
