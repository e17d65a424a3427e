"""The figures of lesson 4 (landmark detection in lidar scans), as functions the notebook and the tests call alike.

Each function draws on the axes it is given and returns the artists it added;
its docstring says what the figure must show, and ``tests/test_figures.py``
checks that on the drawn artists (with :mod:`sim.course.figure_checks`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import EllipseCollection
from numpy.typing import ArrayLike

from sim.course.association_plots import crop_limits, landmark_radii
from sim.geometry import point_from_range_bearing
from sim.log import LidarScans, Log
from sim.plotting import PALETTE, legend_outside, plot_scan, plot_world

__all__ = ["plot_scan_views", "plot_segments", "plot_circle_fits", "plot_detections", "plot_detection_quality"]


def plot_scan_views(axes: Sequence[Axes], log: Log, scans: LidarScans, k: int) -> list[Artist]:
    """One scan in the world (left) and as the detector sees it, range against beam angle (right).

    Shows: left, the scan's end points placed with the true pose over the
    world, coloured by what each beam hit, the robot as a triangle; right,
    the same beams as range against angle, the posts' beams (short dips) in
    the landmark colour apart from the walls' and boxes' grey. Legends below.

    Parameters
    ----------
    axes : two Axes
    log : Log
    scans : LidarScans, with ``hit_id``
    k : int, the scan (row of ``scans``)
    """
    left, right = axes
    pose = log.truth[scans.step[k]]
    artists = plot_world(left, log)
    artists += plot_scan(left, pose, scans.angles, scans.ranges[k], scans.hit_id[k], s=6)
    artists += left.plot(*pose[:2], "k^", ms=8)
    artists.append(legend_outside(left, "below", ncol=2, markerscale=2))
    left.set_title(f"scan {k}, coloured by what each beam hit")
    post = scans.hit_id[k] >= 0
    deg = np.degrees(scans.angles)
    artists += right.plot(deg[~post], scans.ranges[k][~post], ".", color="0.6", ms=3, label="walls, boxes")
    artists += right.plot(deg[post], scans.ranges[k][post], ".", color=PALETTE.scan_landmark, ms=5, label="posts")
    right.set_xlabel("beam angle [deg]")
    right.set_ylabel("range [m]")
    artists.append(legend_outside(right, "below", ncol=2, markerscale=2))
    return artists


def plot_segments(ax: Axes, points: ArrayLike, segments: Sequence[tuple[int, int]], *,
                  half_width: float = 11.0) -> list[Artist]:
    """A scan's segments in the robot frame, each in its own colour; beams of segments under 3 points as grey crosses.

    Shows: neighbouring segments in different colours (a post is one short
    segment, a wall a long one), the robot at the origin, equal axes of
    ``half_width`` metres around it.

    Parameters
    ----------
    ax : Axes
    points : (B, 2) array_like, [m], the scan's end points in the robot frame
    segments : sequence of (start, stop), beam indices (``stop`` may pass ``B``: the scan wraps)
    half_width : float, [m]
    """
    pts = np.asarray(points, dtype=float)
    tab = colormaps["tab10"]
    artists: list[Artist] = []
    for j, (s0, s1) in enumerate(segments):
        p = pts[np.arange(s0, s1) % len(pts)]
        if len(p) < 3:
            artists += ax.plot(*p.T, "x", color="0.6", ms=3)
        else:
            artists += ax.plot(*p.T, ".-", ms=3, lw=0.8, color=tab(j % 10))
    artists += ax.plot(0, 0, "k^", ms=8)
    ax.set_aspect("equal")
    ax.set_xlim(-half_width, half_width)
    ax.set_ylim(-half_width, half_width)
    ax.set_xlabel("x, ahead of the robot [m]")
    ax.set_ylabel("y, to its left [m]")
    ax.set_title(f"{len(segments)} segments, robot frame (x ahead)")
    return artists


def plot_circle_fits(axes: Sequence[Axes], fits: ArrayLike, true_centre: ArrayLike, true_radius: float,
                     n_beams: int) -> list[Artist]:
    """Repeated circle fits of one post: centres (left) and radii (right) of the Kasa and the geometric fit.

    Shows: the Kasa centres pulled towards the robot and its radii too
    small, the geometric fit's centres around the true centre (a cross) and
    its radii around the true radius (a vertical line); the two fits in two
    colours, legends below.

    Parameters
    ----------
    axes : two Axes
    fits : (F, 6) array_like, per fit: Kasa centre x, y [m], radius [m], geometric centre x, y, radius
    true_centre : (2,) array_like, [m]
    true_radius : float, [m]
    n_beams : int, the beams on the post (for the title)
    """
    f = np.asarray(fits, dtype=float)
    left, right = axes
    artists = left.plot(f[:, 0], f[:, 1], ".", ms=3, label="Kasa")
    artists += left.plot(f[:, 3], f[:, 4], ".", ms=3, label="geometric, with prior")
    artists += left.plot(*true_centre, "k+", ms=14, label="true centre")
    left.set_aspect("equal")
    left.set_xlabel("x [m]")
    left.set_ylabel("y [m]")
    artists.append(legend_outside(left, "below", ncol=2, markerscale=2))
    left.set_title(f"centres ({n_beams} beams)")
    hi = max(0.5, 2.0 * true_radius)
    for col, label in ((2, "Kasa"), (5, "geometric")):
        artists.append(right.hist(f[:, col], bins=30, range=(0, hi), alpha=0.6, label=label)[2])
    artists.append(right.axvline(true_radius, color="k", label="true radius"))
    right.set_xlabel("radius [m]")
    right.set_ylabel("fits")
    artists.append(legend_outside(right, "below", ncol=3))
    return artists


def plot_detections(ax: Axes, log: Log, pose: ArrayLike, angles: ArrayLike, ranges: ArrayLike, hit_id: ArrayLike,
                    z: ArrayLike, radii: ArrayLike, *, half_size: tuple[float, float] = (9.0, 7.0)) -> list[Artist]:
    """A scan's detections over the world: a cross at each detected centre, a circle of the fitted radius.

    Shows: the crosses and circles on the true posts (the scan coloured by
    what it hit underneath), a close-up of ``half_size`` metres around the
    robot grown so that no post circle and no detection circle is cut
    (:func:`~sim.course.association_plots.crop_limits`); the legend beside it.

    Parameters
    ----------
    ax : Axes
    log : Log
    pose : (3,) array_like, [m, m, rad], the true pose of the scan
    angles, ranges, hit_id : (B,) array_like, the scan
    z : (K, 2) array_like, [m, rad], the detections (range, bearing)
    radii : (K,) array_like, [m], their fitted radii
    half_size : (float, float), [m]
    """
    p = np.asarray(pose, dtype=float)
    artists = plot_world(ax, log)
    artists += plot_scan(ax, p, angles, ranges, hit_id, s=4)
    xy = point_from_range_bearing(p, np.asarray(z, dtype=float)).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    artists.append(ax.add_collection(EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=xy,
                                                       offset_transform=ax.transData, facecolors="none",
                                                       edgecolors="k", linewidths=1.2, zorder=4)))
    artists += ax.plot(*xy.T, "k+", ms=8, label=f"{len(xy)} detections")
    artists += ax.plot(*p[:2], "k^", ms=8)
    centres = np.concatenate([log.landmark_xy, xy])
    radius = np.concatenate([landmark_radii(log), r])
    half = np.asarray(half_size, dtype=float)
    xlim, ylim = crop_limits(p[:2] - half, p[:2] + half, centres, radius)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    artists.append(legend_outside(ax, markerscale=1.5))
    return artists


def plot_detection_quality(axes: Sequence[Axes], bins: ArrayLike, precision: ArrayLike, recall: ArrayLike,
                           errors: ArrayLike, median_error: float) -> list[Artist]:
    """Precision and recall against range (left) and the centre errors of the correct detections (right).

    Shows: two curves between 0 and 1 in their own colours and markers, one
    point per range bin at the bin's centre (the last, open bin 1 m past its
    start); the histogram of the errors in centimetres, its median in the title.

    Parameters
    ----------
    axes : two Axes
    bins : (R + 1,) array_like, [m], the range bins' edges (the last may be ``inf``)
    precision, recall : (R,) array_like, per bin
    errors : (C,) array_like, [m]
    median_error : float, [m]
    """
    b = np.asarray(bins, dtype=float)
    centres = 0.5 * (b[:-1] + np.minimum(b[1:], b[:-1] + 2.0))
    left, right = axes
    artists = left.plot(centres, precision, "o-", label="precision")
    artists += left.plot(centres, recall, "s--", label="recall")
    left.set_ylim(0, 1.05)
    left.set_xlabel("range [m]")
    left.set_ylabel("fraction")
    artists.append(legend_outside(left, "below", ncol=2))
    left.set_title("precision and recall against range")
    artists.append(right.hist(100 * np.asarray(errors, dtype=float), bins=40, range=(0, 15))[2])
    right.set_xlabel("centre error [cm]")
    right.set_ylabel("detections")
    right.set_title(f"median {100 * median_error:.1f} cm")
    return artists
