"""The post detector's settings: one frozen :class:`DetectorConfig`, its defaults in one place."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.sensors import LidarConfig

__all__ = ["DetectorConfig", "check_prior", "config_for_lidar"]


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of the post detector; the defaults suit the ``lidar`` scenario.

    That world has posts of radius 0.1, 0.2 and 0.3 m at least 0.6 m from any
    wall or box and 2 m from each other, seen by a 360-beam lidar (1 degree
    between beams) with 2 cm range noise. Chi-square thresholds are in units
    of the range noise variance ``sigma^2``. ``benchmarks/bench_detection.py``
    measures the defaults on the recorded world (``benchmarks/RESULTS.md``).

    Attributes
    ----------
    jump_abs : float, [m]
        Constant part of the range jump that separates neighbouring beams.
    jump_rel : float, [-]
        Part of the jump threshold proportional to the range: neighbouring
        beams with ranges ``r1, r2`` belong to different segments if
        ``|r1 - r2| > jump_abs + jump_rel * min(r1, r2)``. It grows with range
        because the gap between beams does (1 degree is 1.7 cm per metre), so a
        curved surface makes larger steps far away; it must stay below the
        step between a post and the structure behind it.
    min_points : int
        Fewest beams in a segment (at least 3: a circle has 3 parameters).
    max_diameter : float, [m]
        Largest distance between a segment's end points; longer segments
        (walls, box faces) are rejected before any fit.
    min_radius, max_radius : float, [m]
        Accepted radii of the fitted circle (the lidar world's largest post
        is 0.3 m; 0.4 leaves room for the noise of short arcs).
    max_range : float, [m]
        Largest range of a detected centre.
    radius_prior : (float, float) or None, [m]
        Mean and standard deviation of a Gaussian prior on the radius (see
        :mod:`solutions.detection`); a standard deviation of 0 fixes the radius
        (known-radius fit of the centre only); ``None`` fits the radius freely.
    algebraic : {"taubin", "kasa"}
        The algebraic fit that starts the geometric refinement: Taubin's
        (:func:`~solutions.detection.fits.fit_circle_taubin`) or Kasa's simpler
        one of lesson 4 (:func:`~solutions.detection.fits.fit_circle_kasa`),
        which is biased towards small circles on short arcs.
    straight_chi2 : float
        A segment is straight (a wall or box face) unless the circle fits it
        at least this much better than a line: ``(S_line - S_circle) /
        sigma^2 >= straight_chi2``, with ``S`` the residual sums of squares.
        With the radius prior a straight piece fits a circle *worse* than a
        line, so 0 ("no worse than a line") already rejects it. The default
        -1 also accepts circles up to one noise variance worse than the line:
        on three or four beams a small post's curvature is within the noise,
        so it finds more small, far posts for a few more false ones. Larger
        values reject more walls and more small, far posts.
    corner_chi2 : float
        A segment of two straight pieces at an angle (a box corner, a wall's
        end) is rejected if two lines meeting at its vertex fit better than
        the circle by more than this: ``(S_circle - S_corner) / sigma^2 >
        corner_chi2``. Tested where both pieces have at least 2 points.
    max_fit_rms : float
        Largest root mean square geometric residual of the circle fit, in
        units of ``sigma``.
    reject_hidden : bool
        Reject a segment that is next to nearer beams at both ends: something
        stands in front of it on both sides, as for a piece of wall seen
        between two posts. A post stands in front of its background, so at
        least one of its edges is free (even when it is partly occluded).
    iterations : int
        Gauss-Newton iterations of the geometric refinement.
    cos2_floor : float
        See :func:`~solutions.detection.fits.fit_circle` (the covariance of
        short, grazing arcs).
    min_intensity : float or None
        For a lidar that reports the strength of its returns and posts that
        reflect strongly (retro-reflective foil): beams at least this bright
        are reflector returns, and only runs of them are posts (see
        :func:`~solutions.detection.detector.detect_scans`). ``None``, or
        scans without intensity: the shape alone decides.
    """

    jump_abs: float = 0.25
    jump_rel: float = 0.03
    min_points: int = 3
    max_diameter: float = 0.8
    min_radius: float = 0.04
    max_radius: float = 0.4
    max_range: float = 10.0
    radius_prior: tuple[float, float] | None = (0.2, 0.1)
    algebraic: str = "taubin"
    straight_chi2: float = -1.0
    corner_chi2: float = 8.0
    max_fit_rms: float = 2.0
    reject_hidden: bool = True
    iterations: int = 4
    cos2_floor: float = 0.1
    min_intensity: float | None = None

    def __post_init__(self) -> None:
        for name in ("jump_abs", "max_diameter", "max_radius", "max_range", "max_fit_rms"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"DetectorConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("jump_rel", "min_radius", "cos2_floor"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"DetectorConfig.{name} must be non-negative, got {getattr(self, name)}")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ValueError(f"DetectorConfig.min_points must be an integer >= 3, got {self.min_points}")
        if not self.min_radius < self.max_radius:
            raise ValueError("DetectorConfig.min_radius must be smaller than max_radius")
        if self.radius_prior is not None:
            check_prior(self.radius_prior)
        if self.algebraic not in ("taubin", "kasa"):
            raise ValueError(f"DetectorConfig.algebraic must be 'taubin' or 'kasa', got {self.algebraic!r}")
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(f"DetectorConfig.iterations must be a positive integer, got {self.iterations}")
        if self.min_intensity is not None and not float(self.min_intensity) >= 0:
            raise ValueError(f"DetectorConfig.min_intensity must be non-negative or None, got {self.min_intensity}")


def check_prior(prior: tuple[float, float]) -> tuple[float, float]:
    """``(mean, std)`` of a radius prior as floats; a clear error for anything else (mean > 0, std >= 0)."""
    try:
        mean, std = (float(v) for v in prior)
    except (TypeError, ValueError):
        raise ValueError(f"radius_prior must be a pair (mean, std) [m] or None, got {prior!r}") from None
    if not (mean > 0 and std >= 0 and np.isfinite(mean) and np.isfinite(std)):
        raise ValueError(f"radius_prior needs a positive mean and a non-negative std, got {prior!r}")
    return mean, std


def config_for_lidar(lidar: LidarConfig, radius_range: tuple[float, float] = (0.1, 0.3), **overrides: object) -> DetectorConfig:
    """Detector settings for a lidar and a range of post radii (e.g. a :meth:`~sim.sensors.LidarConfig.sick_lms2xx`).

    Parameters
    ----------
    lidar : sim.sensors.LidarConfig
        Its beam spacing sets ``jump_rel`` (three beam gaps' worth of range
        step per metre, at least the default 0.03); with an intensity channel,
        ``min_intensity`` is half-way between its reflector and surface
        intensities.
    radius_range : (float, float), [m]
        Smallest and largest post radius: the radius prior is centred on the
        interval with a quarter of its width as standard deviation, and the
        accepted radii reach from half the smallest to 0.1 m beyond the largest.
    **overrides
        Other fields (as for :func:`dataclasses.replace`).

    Returns
    -------
    DetectorConfig
    """
    lo, hi = (float(v) for v in radius_range)
    if not 0 < lo <= hi:
        raise ValueError(f"radius_range must be (smallest, largest) with 0 < smallest <= largest, got {radius_range!r}")
    step = lidar.fov / max(lidar.beams - (0 if lidar.fov >= 2.0 * np.pi - 1e-12 else 1), 1)
    base = dict(
        jump_rel=max(DetectorConfig.jump_rel, 3.0 * float(np.tan(step))),
        min_radius=0.5 * lo,
        max_radius=hi + 0.1,
        max_diameter=max(DetectorConfig.max_diameter, 2.0 * hi + 0.2),
        radius_prior=(0.5 * (lo + hi), max(0.25 * (hi - lo), 0.02)),
        min_intensity=0.5 * (lidar.reflector_intensity + lidar.surface_intensity) if lidar.intensity else None,
    )
    return DetectorConfig(**{**base, **overrides})
