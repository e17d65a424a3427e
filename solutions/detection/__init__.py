"""Finding cylindrical landmarks (posts, trees) in 2D lidar scans (lesson 4, reference).

The detector is a chain of small pure functions - four of them
(:func:`find_breaks`, :func:`fit_circle_kasa`, :func:`classify_segment`,
:func:`circle_measurement`) a student writes in lesson 4, the others are
provided there - and which the kit's vectorised
detector calls on padded batches of segments (a ``mask`` marks the real
points; ``None`` for one segment):

1. :mod:`~solutions.detection.segments`: beams to points (:func:`scan_points`),
   cut at range jumps (a threshold that grows with range) and at missing
   returns (:func:`find_breaks`, :func:`segment_scan`). A full 360 degree
   scan is a ring: a segment may run across the seam between the last and
   the first beam. :func:`gather_segments` makes a padded batch.
2. :mod:`~solutions.detection.fits`: a line (:func:`fit_line`, is the segment
   straight?), a corner (:func:`fit_corner`, two lines meeting at the point
   farthest from the chord: a box corner?), a circle (:func:`fit_circle`: an
   algebraic fit, Taubin's :func:`fit_circle_taubin` or lesson 4's simpler
   Kasa :func:`fit_circle_kasa`, refined by Gauss-Newton on the geometric
   distances, :func:`refine_circle`, with an optional prior on, or a known
   value of, the radius), :func:`reflector_centre` (the centre of a post hit
   by too few beams for a circle, from how many hit it) and
   :func:`circle_measurement`: the centre as a range-bearing measurement with
   its ``2 x 2`` covariance.
3. :mod:`~solutions.detection.rules`: the rejection rules of
   :class:`DetectorConfig`, in the order of :data:`REJECTIONS`; those decided
   from the scan alone (:func:`screen_segments`) and those that need the
   circle (:func:`classify_segment`).
4. :mod:`~solutions.detection.detector`: :func:`detect` (one scan, a loop over
   its segments), :func:`detect_scans` (a stack of scans in one vectorised
   pass) and :func:`explain_segments` (which rule rejected each segment).
5. :mod:`~solutions.detection.logs`: :func:`detect_log` turns a
   :class:`~sim.log.Log` with scans into a log whose observations are the
   detections, ready for FastSLAM with unknown data association (with a
   measurement noise measured by :func:`detection_noise`, if given, and a
   view range of its own).

Real sensors. :class:`DetectorConfig`'s defaults suit the simulator's
idealised lidar (1 degree, 2 cm) and posts of 0.1 to 0.3 m.
:func:`config_for_lidar` derives settings for another lidar and range of
radii; for a lidar with an intensity channel (a SICK LMS) and posts wrapped in
reflective foil its ``min_intensity`` makes the reflector returns decide which
segments are posts, so that thin or far posts hit by a single beam are found
and dull clutter of the same shape is not.

Why a radius prior. A post far away is hit by three or four beams; with 2 cm
of noise their curvature, and hence the radius, is barely determined, and a
free three-parameter fit then throws the centre far along the beam. A weak
Gaussian prior on the radius (by default 0.2 +- 0.1 m; the lidar world's posts
are 0.1, 0.2 and 0.3 m) keeps those fits sane and enters their covariance;
with many points the data outweigh it. It also makes a straight segment fit a
circle worse than a line, which is the straightness test.

No function here draws anything; see :func:`sim.plotting.plot_scan`. Every
public name is importable from ``solutions.detection``.
"""

from __future__ import annotations

from solutions.detection.config import DetectorConfig, config_for_lidar
from solutions.detection.detector import Detections, SegmentReport, detect, detect_scans, explain_segments, fit_segment
from solutions.detection.fits import (
    CircleFit,
    circle_measurement,
    fit_circle,
    fit_circle_kasa,
    fit_circle_taubin,
    fit_corner,
    fit_line,
    reflector_centre,
    refine_circle,
)
from solutions.detection.logs import detect_log, detection_covariances, detection_noise
from solutions.detection.rules import REJECTIONS, classify_segment, screen_segments
from solutions.detection.segments import find_breaks, gather_segments, is_full_turn, scan_points, segment_scan, segment_scans

__all__ = [
    "DetectorConfig",
    "config_for_lidar",
    "CircleFit",
    "Detections",
    "SegmentReport",
    "REJECTIONS",
    "scan_points",
    "is_full_turn",
    "find_breaks",
    "segment_scan",
    "segment_scans",
    "gather_segments",
    "fit_line",
    "fit_corner",
    "fit_circle_kasa",
    "fit_circle_taubin",
    "refine_circle",
    "fit_circle",
    "reflector_centre",
    "circle_measurement",
    "screen_segments",
    "classify_segment",
    "fit_segment",
    "detect",
    "detect_scans",
    "explain_segments",
    "detect_log",
    "detection_covariances",
    "detection_noise",
]
