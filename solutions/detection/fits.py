"""Shape fits to the points of a segment: lines, corners, circles, and a circle's centre as a measurement.

Every fit takes one point set ``(n, 2)`` or a padded batch ``(..., L, 2)``
with a ``mask (..., L)`` of the real points (as from
:func:`~solutions.detection.segments.gather_segments`); ``mask=None`` means all
points are real. So the call on one segment that lesson 4 makes and the call
on a batch of segments that the kit's detector makes run the same code.

The circle fit (:func:`fit_circle`) starts from an algebraic fit, Taubin's
(:func:`fit_circle_taubin`) or, the simpler variant that lesson 4 teaches
first, Kasa's (:func:`fit_circle_kasa`), and refines it geometrically by
Gauss-Newton (:func:`refine_circle`).

Noise model. The lidar measures ranges with independent Gaussian noise of
standard deviation ``sigma`` along each beam. The circle is fitted to the
points' geometric distances, all weighted alike; a range error ``e`` moves a
point's distance to the circle by ``e cos(alpha)`` (``alpha`` the angle
between the beam and the circle's normal), which the covariance accounts for
(see :func:`fit_circle`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import wrap_angle
from solutions.detection.config import check_prior

__all__ = [
    "fit_line",
    "fit_corner",
    "fit_circle_kasa",
    "fit_circle_taubin",
    "refine_circle",
    "CircleFit",
    "fit_circle",
    "reflector_centre",
    "circle_measurement",
]


# ------------------------------------------------------------------ point sets
def _weights(points: NDArray[np.float64], mask: ArrayLike | None) -> NDArray[np.float64]:
    if mask is None:
        return np.ones(points.shape[:-1])
    m = np.asarray(mask, dtype=bool)
    if m.shape != points.shape[:-1]:
        raise ValueError(f"mask must have shape {points.shape[:-1]} to match points {points.shape}")
    return m.astype(float)


def _gram(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a^T a`` over the point axis: ``(..., n, k) -> (..., k, k)`` (matmul is much faster than einsum here)."""
    return a.swapaxes(-1, -2) @ a


def _centred(points: NDArray[np.float64], w: NDArray[np.float64]):
    """Point count, centroid and masked centred coordinates of point sets."""
    n = w.sum(axis=-1)
    safe_n = np.maximum(n, 1.0)
    c = (w[..., None, :] @ points)[..., 0, :] / safe_n[..., None]
    d = (points - c[..., None, :]) * w[..., None]
    return n, safe_n, c, d


def _scatter(p: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Scatter matrices ``(..., 2, 2)`` of masked point sets about their centroids."""
    _, _, _, d = _centred(p, w)
    return _gram(d)


def _line_rss(S: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smaller eigenvalue of scatter matrices: the residual sum of squares of the best line."""
    sxx, syy, sxy = S[..., 0, 0], S[..., 1, 1], S[..., 0, 1]
    return np.maximum(0.5 * (sxx + syy) - np.hypot(0.5 * (sxx - syy), sxy), 0.0)


# ------------------------------------------------------------------ lines and corners
def fit_line(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Total least squares line through each point set.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
    mask : (..., n) array_like of bool or None
        Which points to use (all if ``None``).

    Returns
    -------
    normal : (..., 2) ndarray
        Unit normal of the line (which passes through the centroid).
    rss : (...) ndarray, [m^2]
        Sum of squared perpendicular distances of the points from the line
        (the smaller eigenvalue of the scatter matrix).
    """
    p = np.asarray(points, dtype=float)
    S = _scatter(p, _weights(p, mask))
    sxx, syy, sxy = S[..., 0, 0], S[..., 1, 1], S[..., 0, 1]
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy) + 0.5 * np.pi  # the direction of least spread
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1), _line_rss(S)


def fit_corner(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Two lines through each point set, split at the point farthest from its chord.

    For two straight pieces at an angle (a box corner) the point farthest
    from the chord between the first and the last point is the vertex; each
    piece (both include the vertex) gets its own total least squares line.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        In order along the segment (beam order).
    mask : (..., n) array_like of bool or None
        A prefix of each row (as from
        :func:`~solutions.detection.segments.gather_segments`).

    Returns
    -------
    rss : (...) ndarray, [m^2]
        Sum of the two lines' residual sums of squares.
    n_min : (...) ndarray of int
        Points of the smaller piece (a piece of 2 points fits its line exactly,
        so the other piece alone decides; the corner rule needs 2 in both).
    """
    p = np.asarray(points, dtype=float)
    first, second = _corner_pieces(p, mask)
    rss = _line_rss(_scatter(np.broadcast_to(p, (2,) + p.shape), np.stack([first, second]).astype(float)))
    return rss[0] + rss[1], np.minimum(first.sum(axis=-1), second.sum(axis=-1))


def _corner_pieces(p: NDArray[np.float64], mask: ArrayLike | None) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Masks of the two pieces of :func:`fit_corner` (both include the vertex)."""
    m = np.ones(p.shape[:-1], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    n = m.sum(axis=-1)
    a = p[..., 0, :]
    last = np.maximum(n - 1, 0)
    b = p[np.arange(p.shape[0]), last] if p.ndim == 3 else np.take_along_axis(p, last[..., None, None], axis=-2)[..., 0, :]
    chord = b - a
    normal = np.stack([-chord[..., 1], chord[..., 0]], axis=-1)
    dist = np.abs(((p - a[..., None, :]) @ normal[..., None])[..., 0]) * m
    k = np.argmax(dist, axis=-1)
    j = np.arange(p.shape[-2])
    return m & (j <= k[..., None]), m & (j >= k[..., None])


# ------------------------------------------------------------------ circles
def fit_circle_kasa(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kasa's algebraic circle fit: linear least squares on the circle equation.

    A point on the circle with centre ``(a, b)`` and radius ``R`` satisfies
    ``x^2 + y^2 = 2 a x + 2 b y + (R^2 - a^2 - b^2)``: linear in the unknowns
    ``(2a, 2b, k)``. The fit solves that system in the least squares sense, in
    coordinates relative to the points' centroid (better conditioned). Exact
    for points on a circle; on short noisy arcs it prefers small circles
    (:func:`fit_circle_taubin` does not).

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        At least 3 points per set, not all on one line.
    mask : (..., n) array_like of bool or None
        Which points are real (a padded batch); ``None``: all.

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
    """
    p = np.asarray(points, dtype=float)
    w = np.ones(p.shape[:-1]) if mask is None else np.asarray(mask, dtype=float)  # 0 for padding
    c = np.sum(p * w[..., None], axis=-2, keepdims=True) / np.sum(w, axis=-1)[..., None, None]  # the centroid
    d = (p - c) * w[..., None]
    x, y = d[..., 0], d[..., 1]
    A = np.stack([x, y, w], axis=-1)  # (..., n, 3): one row [x, y, 1] per point (zeros for padding)
    rhs = x**2 + y**2
    theta = (np.linalg.pinv(A) @ rhs[..., None])[..., 0]  # (2a, 2b, k) relative to the centroid
    ab = 0.5 * theta[..., :2]
    centre = c[..., 0, :] + ab
    radius = np.sqrt(np.maximum(theta[..., 2] + np.sum(ab**2, axis=-1), 0.0))
    return centre, radius


def fit_circle_taubin(points: ArrayLike, mask: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Taubin's algebraic circle fit to each point set.

    Taubin's fit minimises the algebraic distance ``x^2 + y^2 + B x + C y + D``
    normalised by its mean squared gradient; unlike Kasa's fit
    (:func:`fit_circle_kasa`) it is not biased towards small circles on short
    arcs. This is the form with Newton's method on the characteristic
    polynomial of N. Chernov, *Circular and Linear Regression* (CRC, 2010),
    ch. 5. Exact for noise-free points.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        At least 3 points per set, not all on one line.
    mask : (..., n) array_like of bool or None

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
        Both ``nan`` where the points are (numerically) on a line or too few.
    """
    p = np.asarray(points, dtype=float)
    w = _weights(p, mask)
    n, safe_n, c, d = _centred(p, w)
    z = np.sum(d * d, axis=-1)
    dz = np.concatenate([d, z[..., None]], axis=-1)
    M = _gram(dz) / safe_n[..., None, None]
    Mxx, Myy, Mxy = M[..., 0, 0], M[..., 1, 1], M[..., 0, 1]
    Mxz, Myz, Mzz = M[..., 0, 2], M[..., 1, 2], M[..., 2, 2]
    Mz = Mxx + Myy
    cov_xy = Mxx * Myy - Mxy * Mxy
    var_z = Mzz - Mz * Mz
    A3 = 4.0 * Mz
    A2 = -3.0 * Mz * Mz - Mzz
    A1 = var_z * Mz + 4.0 * cov_xy * Mz - Mxz * Mxz - Myz * Myz
    A0 = Mxz * (Mxz * Myy - Myz * Mxy) + Myz * (Myz * Mxx - Mxz * Mxy) - var_z * cov_xy
    # Newton's method from 0 for the smallest root of A0 + A1 t + A2 t^2 + A3 t^3; the
    # polynomial is monotone and concave between 0 and that root, so it converges monotonically.
    t = np.zeros_like(Mz)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(4):
            t_new = t - (A0 + t * (A1 + t * (A2 + t * A3))) / (A1 + t * (2.0 * A2 + 3.0 * t * A3))
            t = np.where(np.isfinite(t_new), t_new, t)
        det = t * t - t * Mz + cov_xy
        good = (n >= 3) & (np.abs(det) > 1e-12 * Mz**2) & (Mz > 0)
        xc = (Mxz * (Myy - t) - Myz * Mxy) / (2.0 * det)
        yc = (Myz * (Mxx - t) - Mxz * Mxy) / (2.0 * det)
        radius = np.sqrt(xc * xc + yc * yc + Mz)
    centre = c + np.stack([xc, yc], axis=-1)
    good &= np.isfinite(radius)
    return np.where(good[..., None], centre, np.nan), np.where(good, radius, np.nan)


def refine_circle(
    points: ArrayLike,
    centre: ArrayLike,
    radius: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    sigma: float,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 4,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geometric circle fit by Gauss-Newton, started from ``centre``, ``radius``.

    Minimises ``sum_i (|p_i - c| - R)^2 / sigma^2 + (R - R_0)^2 / s_R^2`` over
    ``theta = (c_x, c_y, R)``; the second term only with a prior ``(R_0,
    s_R)``. With residuals ``d_i = |p_i - c| - R`` and Jacobian rows ``J_i =
    [-(p_i - c)^T / |p_i - c|, -1]``, each step solves ``A delta = -g`` with
    ``A = J^T J / sigma^2 + P`` (``P`` the prior's information ``1 / s_R^2`` on
    ``R``) and ``g = J^T d / sigma^2 + P (R - R_0)``, plus a tiny Levenberg
    damping so that a degenerate point set never makes ``A`` singular. With
    ``s_R = 0`` the radius is known (``R_0``): only the centre is fitted.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        One point set, or a padded batch.
    centre : (..., 2) array_like, [m]
    radius : (...) array_like, [m]
        The start (e.g. from :func:`fit_circle_kasa`; ignored for a known radius).
    mask : (..., n) array_like of bool or None
        Which points are real (a padded batch); ``None``: all.
    sigma : float, [m]
        Standard deviation of the points' distance from the circle.
    radius_prior : (float, float) or None, [m]
        ``(R_0, s_R)``.
    iterations : int

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
    A : (..., k, k) ndarray
        The information of ``theta`` at the solution (its inverse is the
        covariance); ``k = 3``, or ``k = 2`` (the centre) for a known radius.
    rss : (...) ndarray, [m^2]
        Sum of the squared geometric residuals at the solution (without the prior).
    """
    p = np.asarray(points, dtype=float)
    w = np.ones(p.shape[:-1]) if mask is None else np.asarray(mask, dtype=float)  # 0 for padding
    c = np.array(centre, dtype=float)
    R0, s_R = (0.0, np.inf) if radius_prior is None else check_prior(radius_prior)
    k = 2 if s_R == 0.0 else 3  # the parameters: (c_x, c_y, R), or (c_x, c_y) for a known radius
    R = np.full(c.shape[:-1], R0) if k == 2 else np.array(radius, dtype=float)
    P = np.zeros((k, k))  # the prior's information on R
    if k == 3 and np.isfinite(s_R):
        P[2, 2] = 1.0 / s_R**2
    J = np.empty(p.shape[:-1] + (k,))  # Jacobian rows (0 for padding); the radius column is -1
    J[..., 2:] = -w[..., None]
    inv_s2 = 1.0 / sigma**2
    damp = None
    for it in range(int(iterations) + 1):
        v = p - c[..., None, :]
        dist = np.maximum(np.hypot(v[..., 0], v[..., 1]), 1e-12)
        J[..., :2] = v * (-w / dist)[..., None]
        d = (dist - R[..., None]) * w
        A = (J.swapaxes(-1, -2) @ J) * inv_s2 + P
        if it == iterations:
            break
        g = (J.swapaxes(-1, -2) @ d[..., None])[..., 0] * inv_s2
        if k == 3:
            g[..., 2] += P[2, 2] * (R - R0)
        if damp is None:
            damp = (1e-9 * np.trace(A, axis1=-2, axis2=-1) + 1e-12)[..., None, None] * np.eye(k)
        delta = np.linalg.solve(A + damp, -g[..., None])[..., 0]
        c = c + delta[..., :2]
        if k == 3:
            R = np.abs(R + delta[..., 2])
    return c, R, A, np.sum(d * d, axis=-1)


@dataclass(frozen=True, eq=False)
class CircleFit:
    """Circles fitted to point sets (see :func:`fit_circle`); leading shape ``(...)``.

    Attributes
    ----------
    centre : (..., 2) ndarray, [m]
    radius : (...) ndarray, [m]
    cov : (..., 2, 2) ndarray, [m^2]
        Covariance of the centre.
    radius_std : (...) ndarray, [m]
        Standard deviation of the radius (0 for a known radius).
    rss : (...) ndarray, [m^2]
        Sum of squared geometric residuals.
    n : (...) ndarray of int
        Number of points of each set.
    dof : (...) ndarray of int
        Degrees of freedom of the residuals, ``n - 3`` (``n - 2`` for a known radius).

    All but ``n`` and ``dof`` are ``nan`` for sets that could not be fitted
    (too few points, or collinear ones without a prior on the radius).
    """

    centre: NDArray[np.float64]
    radius: NDArray[np.float64]
    cov: NDArray[np.float64]
    radius_std: NDArray[np.float64]
    rss: NDArray[np.float64]
    n: NDArray[np.int64]
    dof: NDArray[np.int64]


def fit_circle(
    points: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    sigma: float,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 4,
    algebraic: str = "taubin",
    range_noise: bool = True,
    cos2_floor: float = 0.1,
) -> CircleFit:
    """Fit circles to point sets: an algebraic fit, refined geometrically (:func:`refine_circle`).

    Parameters
    ----------
    points : (..., n, 2) array_like, [m]
        One arc ``(n, 2)`` or a padded batch ``(K, L, 2)``, in the sensor's
        frame (the sensor at the origin, as from
        :func:`~solutions.detection.segments.scan_points`).
    mask : (..., n) array_like of bool or None
        Which points are real (see :func:`~solutions.detection.segments.gather_segments`).
    sigma : float, [m]
        Standard deviation of the points' distance from the true circle (the
        lidar's range noise is an upper bound).
    radius_prior : (float, float) or None, [m]
        Gaussian prior ``(mean, std)`` on the radius; ``std = 0`` fixes the
        radius (see :func:`refine_circle`).
    iterations : int
        Gauss-Newton iterations.
    algebraic : {"taubin", "kasa"}
        The algebraic fit that starts the iterations: :func:`fit_circle_taubin`
        or :func:`fit_circle_kasa`.
    range_noise : bool
        The noise is along the beams from the origin (a lidar's range noise),
        not isotropic: a range error ``e`` moves a point's distance to the
        circle by ``e cos(alpha)``, ``alpha`` the angle between the beam and the
        circle's normal at the point. The fit still weights all points alike,
        but its covariance is the sandwich ``A^-1 B A^-1`` with ``B`` the
        information of the residuals of variance ``sigma^2 cos^2(alpha)``.
        ``False``: isotropic noise of standard deviation ``sigma``, covariance
        ``A^-1`` (larger).
    cos2_floor : float
        Lower bound of ``cos^2(alpha)`` in ``B``. Near the post's edges the
        beams graze the surface (``cos(alpha)`` near 0) and the linear model
        credits them with almost exact residuals; the floor (0.1, about 72
        degrees of incidence) stands for what it misses (the curvature of the
        surface within the noise, the bias of a short arc towards the prior).

    Returns
    -------
    CircleFit
        The covariance is that of ``range_noise``, multiplied by
        ``max(1, rss / (dof sigma^2))`` where the residuals exceed the noise
        (an imperfect model).

    Notes
    -----
    With a prior, the Gauss-Newton iterations start from the algebraic circle
    if its radius is within three prior standard deviations of the prior mean
    and its centre lies behind the points as seen from the origin; otherwise
    (too few points to see the curvature) from the prior mean radius behind
    the points' centroid.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 2 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (..., n, 2), got {p.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    w = _weights(p, mask)
    n = w.sum(axis=-1).astype(np.int64)
    if algebraic == "taubin":
        c0, R0 = fit_circle_taubin(p, mask)
    elif algebraic == "kasa":
        c0, R0 = fit_circle_kasa(p, mask)
    else:
        raise ValueError(f"algebraic must be 'taubin' or 'kasa', got {algebraic!r}")
    usable = np.isfinite(R0)
    if radius_prior is not None:
        mean, std = check_prior(radius_prior)
        _, safe_n, centroid, _ = _centred(p, w)
        dist = np.hypot(centroid[..., 0], centroid[..., 1])
        with np.errstate(invalid="ignore"):
            usable &= np.abs(R0 - mean) <= 3.0 * std + 1e-9
            usable &= np.hypot(c0[..., 0], c0[..., 1]) > dist
        guess = centroid * (1.0 + mean / np.maximum(dist, 1e-9))[..., None]
        c0 = np.where(usable[..., None], c0, guess)
        R0 = np.where(usable, R0, mean)
        usable = np.ones_like(usable)
    fill_c = np.where(usable[..., None], c0, 0.0)
    fill_R = np.where(usable, R0, 1.0)
    c, R, A, rss = refine_circle(p, fill_c, fill_R, mask, sigma=sigma, radius_prior=radius_prior, iterations=iterations)
    k = A.shape[-1]
    dof = n - k
    scale = np.maximum(1.0, rss / (np.maximum(dof, 1) * sigma**2))
    damp = 1e-12 * np.trace(A, axis1=-2, axis2=-1)[..., None, None] + 1e-15
    A_inv = np.linalg.inv(A + damp * np.eye(k))
    if range_noise:
        Bm = _range_noise_information(p, w, c, A, sigma, radius_prior, cos2_floor)
        A_inv = A_inv @ Bm @ A_inv
    cov = A_inv * scale[..., None, None]
    P = 0.5 * (cov[..., :2, :2] + np.swapaxes(cov[..., :2, :2], -1, -2))
    radius_std = np.sqrt(cov[..., 2, 2]) if k == 3 else np.zeros_like(R)
    bad = ~usable | (n < (k if radius_prior is None else 2)) | ~np.isfinite(R) | ~np.isfinite(c).all(axis=-1)
    nan = np.nan
    return CircleFit(
        centre=np.where(bad[..., None], nan, c),
        radius=np.where(bad, nan, R),
        cov=np.where(bad[..., None, None], nan, P),
        radius_std=np.where(bad, nan, radius_std),
        rss=np.where(bad, nan, rss),
        n=n,
        dof=dof,
    )


def _range_noise_information(p, w, c, A, sigma, radius_prior, floor):
    """``B = sum_i max(cos^2(alpha_i), floor) J_i^T J_i / sigma^2 + prior`` at the solution (see :func:`fit_circle`)."""
    v = p - c[..., None, :]
    normal = v / np.maximum(np.hypot(v[..., 0], v[..., 1]), 1e-12)[..., None]
    beam = p / np.maximum(np.hypot(p[..., 0], p[..., 1]), 1e-12)[..., None]
    cos2 = np.maximum(np.sum(normal * beam, axis=-1) ** 2, floor) * w
    J = -normal
    if A.shape[-1] == 3:
        J = np.concatenate([J, -np.ones(J.shape[:-1] + (1,))], axis=-1)
    Bm = ((J * cos2[..., None]).swapaxes(-1, -2) @ J) / sigma**2
    if A.shape[-1] == 3 and radius_prior is not None and radius_prior[1] > 0:
        Bm[..., 2, 2] += 1.0 / float(radius_prior[1]) ** 2
    return Bm


def reflector_centre(
    points: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    sigma: float,
    radius_prior: tuple[float, float],
    beam_step: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The centre of a post seen by too few beams for its curvature, from how many beams hit it and where.

    One or two beams on a post (a reflector that the lidar's intensity
    marks) fix its direction and its near surface, not its radius. A beam at
    lateral offset ``o`` from the post's axis meets the surface ``sqrt(R^2 -
    o^2)`` in front of it; beams are ``g = d * beam_step`` apart at the post's
    distance ``d``, at an unknown phase. So the model averages, over the
    radius prior and the phase (uniform over one gap), the cases in which
    exactly the observed number ``n`` of beams hits the post (so ``(n - 1) g
    <= 2 R < (n + 1) g``; every case with a hit if none has exactly ``n``):
    the centre lies along the beams' mean direction, behind their mean range
    by the mean depth of the hits; its range variance is that of the depth
    plus ``sigma^2 / n``, its bearing variance that of the hits' mean lateral
    offset over ``d^2``.

    Parameters
    ----------
    points : (..., n, 2) array_like, [m], sensor frame
        The beams' end points; a padded batch with ``mask``.
    mask : (..., n) array_like of bool or None
    sigma : float, [m], the range noise
    radius_prior : (float, float), [m]
        Mean ``R_0`` and standard deviation ``s_R`` of the radius (``s_R = 0``: known).
    beam_step : float, [rad]
        Angle between neighbouring beams.

    Returns
    -------
    centre : (..., 2) ndarray, [m]
    cov : (..., 2, 2) ndarray, [m^2], covariance of the centre
    radius : (...) ndarray, [m], the radius's mean under the model
    """
    p = np.asarray(points, dtype=float)
    w = _weights(p, mask)
    R0, s_R = check_prior(radius_prior)
    n = np.maximum(w.sum(axis=-1), 1.0)
    dist = np.hypot(p[..., 0], p[..., 1])
    r = np.sum(dist * w, axis=-1) / n
    direction = np.sum(p / np.maximum(dist, 1e-12)[..., None] * w[..., None], axis=-2)
    b = np.arctan2(direction[..., 1], direction[..., 0])
    # The cases: radii R_j x phases o_i of the beams, at the gap g of each post. n beams on a post span
    # (n - 1) g <= 2 R < (n + 1) g, so the radii are a grid over that interval, weighted by the prior.
    g = np.maximum((r + R0) * beam_step, 1e-6)
    t = (np.arange(24) + 0.5) / 24
    R = (np.maximum(0.5 * (n - 1.0) * g, 1e-4)[..., None] + t * g[..., None])[..., None, None]  # (..., J, 1, 1)
    if s_R > 0:
        log_w = -0.5 * ((R[..., 0, 0] - R0) / s_R) ** 2
        wR = np.exp(log_w - log_w.max(axis=-1, keepdims=True))
    else:  # a known radius: the one case R_0
        R = np.full_like(R, R0)
        wR = np.ones(R.shape[:-2])
    o = ((np.arange(16) + 0.5) / 16 - 0.5)[:, None]  # (I, 1), in gaps
    k = int(np.max(n, initial=1)) + 2
    offset = (o + np.arange(-k, k + 1)) * g[..., None, None, None]  # (..., 1, I, 2k + 1): the beams' offsets from the axis
    inside = np.abs(offset) <= R  # (..., J, I, 2k + 1)
    hits = inside.sum(axis=-1)
    safe = np.maximum(hits, 1)
    depth = np.sum(np.sqrt(np.maximum(R**2 - offset**2, 0.0)) * inside, axis=-1) / safe
    lateral = np.sum(offset * inside, axis=-1) / safe
    weight = wR[..., None] * (hits == n[..., None, None])
    none = weight.sum(axis=(-2, -1)) == 0
    weight = np.where(none[..., None, None], wR[..., None] * (hits > 0), weight)
    weight = weight / np.maximum(weight.sum(axis=(-2, -1), keepdims=True), 1e-300)

    def mean(v):
        return np.sum(weight * v, axis=(-2, -1))

    m_depth = mean(depth)
    d = r + m_depth
    var_r = mean(depth**2) - m_depth**2 + sigma**2 / n
    var_b = (mean(lateral**2) - mean(lateral) ** 2) / d**2 + (0.01 * beam_step) ** 2
    c, s_ = np.cos(b), np.sin(b)
    G = np.stack([np.stack([c, -d * s_], axis=-1), np.stack([s_, d * c], axis=-1)], axis=-2)  # d(x, y) / d(r, b)
    cov = G @ (np.stack([np.maximum(var_r, 0.0), var_b], axis=-1)[..., None] * np.swapaxes(G, -1, -2))
    radius = mean(np.broadcast_to(R[..., 0], weight.shape))
    return np.stack([d * c, d * s_], axis=-1), 0.5 * (cov + np.swapaxes(cov, -1, -2)), radius


def circle_measurement(centre: ArrayLike, cov: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A centre and its covariance as a range-bearing measurement.

    Parameters
    ----------
    centre : (..., 2) array_like, [m], robot frame
    cov : (..., 2, 2) array_like, [m^2]

    Returns
    -------
    z : (..., 2) ndarray
        ``(range [m], bearing [rad])``, bearing wrapped to ``[-pi, pi)``.
    Q : (..., 2, 2) ndarray, [m^2, m rad, rad^2]
        ``G cov G^T`` with ``G = d(r, b)/d(x, y) = [[x/r, y/r], [-y/r^2, x/r^2]]``.
    """
    c = np.asarray(centre, dtype=float)
    P = np.asarray(cov, dtype=float)
    x, y = c[..., 0], c[..., 1]
    r = np.hypot(x, y)
    z = np.stack([r, wrap_angle(np.arctan2(y, x))], axis=-1)
    G = np.stack([np.stack([x / r, y / r], axis=-1), np.stack([-y / r**2, x / r**2], axis=-1)], axis=-2)
    Q = G @ P @ np.swapaxes(G, -1, -2)
    return z, 0.5 * (Q + np.swapaxes(Q, -1, -2))
