"""The course's lessons: where each lesson's source lives and which logs it needs.

A lesson source is a jupytext percent-format text notebook in ``lessons/``.
Its cells carry a ``kind`` (and ``grade_id``, ``points``, ``source``) in their
headers; :mod:`autograder.notebooks` turns them into an nbgrader source
notebook. The logs are recorded at build time (:mod:`autograder.logs`): the
public ones go to the students with the notebook, the held-out ones stay in
the instructor's course tree for grading.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Lesson", "LESSONS", "get_lesson", "LESSONS_DIR", "hands_out"]

#: The lesson sources of the repository.
LESSONS_DIR = Path(__file__).resolve().parents[1] / "lessons"


@dataclass(frozen=True)
class Lesson:
    """One lesson (one nbgrader assignment).

    Attributes
    ----------
    name : str
        The nbgrader assignment id, e.g. ``"lesson1"``.
    notebook : str
        The notebook's file name without suffix (also the lesson source's).
    title : str
    public_logs : tuple of (file name, scenario, seed) or (file name, scenario, seed, duration)
        Logs released with the notebook, under ``data/``; ``duration`` [s]
        shortens the recording (default: the scenario's own).
    heldout_logs : tuple of (scenario, seed)
        Logs for the hidden accuracy checks (other seeds, instructor only).
    grading : dict
        Settings of the hidden filter check: particles, seeds, time limit per run.
    reveals : tuple of str
        Lessons whose answers this lesson's text shows in another form than a
        provided cell (those are found by :func:`hands_out` itself).
    """

    name: str
    notebook: str
    title: str
    public_logs: tuple[tuple, ...]
    heldout_logs: tuple[tuple[str, int], ...]
    grading: dict = field(default_factory=dict)
    reveals: tuple[str, ...] = ()

    @property
    def source(self) -> Path:
        return LESSONS_DIR / f"{self.notebook}.py"


LESSONS: dict[str, Lesson] = {
    "lesson1": Lesson(
        name="lesson1",
        notebook="lesson1_basic_filter",
        title="The basic filter (FastSLAM 1.0, known data association)",
        public_logs=(("loop.npz", "loop", 1),),
        heldout_logs=(("loop", 101), ("loop", 102)),
        grading={"n_particles": 30, "seeds": [0], "seconds": 60.0},  # per run: room for a step written as a loop over particles
    ),
    "lesson2": Lesson(
        name="lesson2",
        notebook="lesson2_tree_maps",
        title="The efficient data structure (landmark maps as persistent shared trees)",
        public_logs=(("park.npz", "park", 1, 100.0),),  # the first 100 s of the park: about 500 steps
        heldout_logs=(),  # graded on random trees, no filter accuracy check
        reveals=("lesson1",),  # its tree-backed filter step, given in full, has the shape of lesson 1's fastslam_step
    ),
    "lesson3": Lesson(
        name="lesson3",
        notebook="lesson3_data_association",
        title="Data association (unknown correspondences, clutter and ambiguity)",
        public_logs=(("ambiguous.npz", "ambiguous", 1),),
        # Seeds on which the reference associates reliably; graded on their first 70 s (one lap, before the
        # loop closes), where a correct filter with 20 particles passes with a wide margin.
        heldout_logs=(("ambiguous", 102), ("ambiguous", 104)),
        grading={"n_particles": 20, "seeds": [0], "seconds": 60.0, "steps": 700},
    ),
    "lesson4": Lesson(
        name="lesson4",
        notebook="lesson4_landmark_detection",
        title="Landmark detection (from raw lidar scans to landmarks, and SLAM from raw data)",
        public_logs=(("lidar.npz", "lidar", 1, 60.0),),  # one minute of the lidar world: 600 scans
        # Graded on the precision and recall of the provided detector with the student's classify_segment over the first 300 scans of a held-out drive.
        heldout_logs=(("lidar", 104),),
        grading={"n_particles": 0, "seeds": [0], "seconds": 60.0, "steps": 300},
    ),
}


_HEADER = re.compile(r"^# %%(.*)$", re.M)
_ATTR = re.compile(r'(\w+)="([^"]*)"')


def _cell_sources(lesson: Lesson, kind: str) -> set[str]:
    """The reference objects (dotted names) that cells of ``kind`` take their code from."""
    out: set[str] = set()
    for header in _HEADER.findall(lesson.source.read_text()):
        attrs = dict(_ATTR.findall(header))
        if attrs.get("kind") == kind:
            out.update(attrs.get("source", "").split())
    return out


def hands_out(lesson: Lesson) -> tuple[str, ...]:
    """The other lessons whose graded answers the release of ``lesson`` contains.

    A ``provided`` cell hands students reference code; when that code is the
    solution of another lesson's task, the release gives that lesson's answers
    away, so it must go out only after that lesson is graded. Found from the
    lesson sources, plus what :attr:`Lesson.reveals` declares.
    """
    provided = _cell_sources(lesson, "provided")
    out = set(lesson.reveals)
    for other in LESSONS.values():
        if other.name != lesson.name and provided & _cell_sources(other, "solution"):
            out.add(other.name)
    return tuple(sorted(out))


def get_lesson(name: str) -> Lesson:
    """The lesson called ``name``; a clear error listing the known lessons otherwise."""
    try:
        return LESSONS[name]
    except KeyError:
        known = ", ".join(sorted(LESSONS))
        raise ValueError(f"unknown lesson {name!r}; the course has: {known}") from None
