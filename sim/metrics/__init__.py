"""Scoring an estimate against the truth: trajectory, map, consistency, repeated runs.

All functions are pure and take plain arrays (a pose is ``(x, y, theta)`` in
``[m, m, rad]``); none of them draws anything (see :mod:`sim.plotting`).

- :func:`ate`: absolute trajectory error, optionally after the best rigid
  alignment of the estimate onto the truth (:func:`rigid_alignment`).
- :func:`rpe`: relative pose error over a fixed step offset.
- :func:`map_error`: landmark map error, matched by id or by optimal assignment.
- :func:`nees`, :func:`nees_bounds`, :func:`particle_mean_cov`: filter
  consistency (normalised estimation error squared) and the chi-square test;
  :func:`nees_summary`: a run's NEES against the per-step chi-square interval;
  :func:`distinct_ancestors`: path degeneracy of a particle filter.
- :func:`association_metrics`: data association against the true ids.
- :func:`detection_metrics`, :func:`log_detection_metrics`: a landmark detector against the lidar's hit ids.
- :func:`summarize_runs`, :func:`format_table`: statistics of a metric over
  repeated runs of a sampling method, with a stated failure criterion.

Every heading difference goes through :func:`sim.geometry.wrap_angle` and every
heading average through :func:`sim.geometry.circular_mean`. Ground truth may
hold ``nan`` (unknown poses, or position-only truth with ``nan`` headings);
the metrics use the steps where the truth they need is finite and report how
many that were. A ``nan`` in an *estimate* is a bug in the filter and raises
:class:`ValueError`.

The package is split by concern (:mod:`~sim.metrics.trajectory`, :mod:`~sim.metrics.map`,
:mod:`~sim.metrics.consistency`, :mod:`~sim.metrics.runs`, :mod:`~sim.metrics.association`,
:mod:`~sim.metrics.detection`); every public name is importable from ``sim.metrics``.
"""

from __future__ import annotations

from sim.metrics.alignment import rigid_alignment, apply_transform
from sim.metrics.association import AssociationMetrics, association_metrics
from sim.metrics.consistency import NeesSummary, distinct_ancestors, nees, nees_bounds, nees_summary, particle_mean_cov
from sim.metrics.detection import DetectionMetrics, DETECTION_RANGE_BINS, NOT_SCORED, detection_metrics, hit_id_from_geometry, log_detection_metrics, format_detection_table
from sim.metrics.map import MapError, map_error
from sim.metrics.runs import RunSummary, summarize_runs, format_table
from sim.metrics.trajectory import TrajectoryError, RelativePoseError, ate, rpe

__all__ = [
    "TrajectoryError",
    "RelativePoseError",
    "MapError",
    "RunSummary",
    "ate",
    "rpe",
    "rigid_alignment",
    "apply_transform",
    "map_error",
    "nees",
    "nees_bounds",
    "nees_summary",
    "NeesSummary",
    "distinct_ancestors",
    "particle_mean_cov",
    "summarize_runs",
    "format_table",
    "AssociationMetrics",
    "association_metrics",
    "hit_id_from_geometry",
    "DetectionMetrics",
    "DETECTION_RANGE_BINS",
    "NOT_SCORED",
    "detection_metrics",
    "log_detection_metrics",
    "format_detection_table",
]
