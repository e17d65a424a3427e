"""Properties of the post detector (solutions.detection, the functions of lesson 4) and its metrics (sim.metrics).

Synthetic scans come from the kit's exact ray caster (sim.course.checks.lesson4: circles and segments
seen from the origin, range noise added with a seeded generator); the
end-to-end checks run on a 20 s recording of the ``lidar`` scenario. The
variants are tested against each other: Kasa's fit against Taubin's, one
segment against a padded batch, the detector's loop over one scan's segments
(``detect``) against the vectorised one (``detect_scans``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from sim.course.checks.lesson4 import ANGLES, SIGMA, box_sides, cast_scan, wall_segment
from sim.geometry import range_bearing, wrap_angle
from sim.log import HIT_STRUCTURE, UNKNOWN_ID, Log, load_log, save_log, validate
from sim.metrics import (
    NOT_SCORED,
    detection_metrics,
    format_detection_table,
    log_detection_metrics,
    nees_bounds,
)
from sim.record import record
from sim.scenario import load_scenario
from sim.sensors import LidarConfig
from solutions.detection import (
    REJECTIONS,
    Detections,
    DetectorConfig,
    circle_measurement,
    config_for_lidar,
    classify_segment,
    detect,
    detect_log,
    detect_scans,
    detection_covariances,
    detection_noise,
    explain_segments,
    find_breaks,
    fit_circle,
    fit_circle_kasa,
    fit_circle_taubin,
    fit_corner,
    fit_line,
    gather_segments,
    is_full_turn,
    refine_circle,
    reflector_centre,
    scan_points,
    screen_segments,
    segment_scan,
    segment_scans,
)

B = len(ANGLES)  # the lidar world's 360 beams
CFG = DetectorConfig()


def detect_one(angles, ranges, config=CFG, sigma=SIGMA) -> Detections:
    """The kit's vectorised detector on one scan."""
    return detect_scans(angles, np.asarray(ranges, dtype=float)[None], config, sigma=sigma)[0]


# ------------------------------------------------------------------ the kit's exact ray caster
cast, box = cast_scan, box_sides


def wall(distance, normal_angle, half_length=10.0):
    """A straight wall at ``distance`` from the origin, facing it (one segment)."""
    return [wall_segment(distance, normal_angle, half_length)]


def noisy(r, rng, sigma=SIGMA):
    return np.where(np.isfinite(r), r + sigma * rng.standard_normal(r.shape), np.inf)


def arc(centre, radius, start, stop, n):
    """``n`` points on a circle from angle ``start`` to ``stop`` [rad]."""
    t = np.linspace(start, stop, n)
    return np.asarray(centre) + radius * np.stack([np.cos(t), np.sin(t)], axis=-1)


def facing_arc(centre, radius, half_span, n):
    """An arc of the circle facing the origin (what a sensor there sees)."""
    mid = np.arctan2(-centre[1], -centre[0])
    return arc(centre, radius, mid - half_span, mid + half_span, n)


def beams(segment, n_beams=B):
    return np.arange(segment[0], segment[1]) % n_beams


# ------------------------------------------------------------------ points and segments
def test_scan_points_keeps_beam_rows_and_masks_missing_returns():
    r = np.array([1.0, np.inf, 2.0, np.nan])
    a = np.array([0.0, 0.5, np.pi / 2, 1.0])
    p = scan_points(a, r)
    assert p.shape == (4, 2)
    np.testing.assert_allclose(p[0], [1.0, 0.0])
    np.testing.assert_allclose(p[2], [0.0, 2.0], atol=1e-15)
    assert np.isnan(p[1]).all() and np.isnan(p[3]).all()
    assert scan_points(a, np.stack([r, r])).shape == (2, 4, 2)
    with pytest.raises(ValueError):
        scan_points(a, r[:3])


def test_is_full_turn():
    assert is_full_turn(ANGLES)
    assert not is_full_turn(np.linspace(-np.pi / 2, np.pi / 2, 181))


@pytest.mark.parametrize("r0", [1.0, 8.0])
def test_jump_threshold_grows_with_range(r0):
    thr = CFG.jump_abs + CFG.jump_rel * r0
    below = find_breaks(np.array([r0, r0 + 0.95 * thr, r0 + 0.95 * thr]), CFG, circular=False)
    above = find_breaks(np.array([r0, r0 + 1.05 * thr, r0 + 1.05 * thr]), CFG, circular=False)
    assert not below[0] and above[0]
    assert below[-1] and above[-1]  # the end of a scan that is not a ring


def test_segment_scan_cuts_at_jumps_and_missing_returns():
    r = np.array([2.0, 2.01, 2.02, np.inf, 3.0, 3.01, 5.0, 5.02, 5.01, np.inf])
    seg = segment_scan(r, CFG, circular=False)
    np.testing.assert_array_equal(seg, [[0, 3], [4, 6], [6, 9]])
    assert np.isfinite(r[np.concatenate([np.arange(a, b) for a, b in seg])]).all()


def test_segment_scan_runs_across_the_seam_of_a_ring():
    r = np.full(B, np.inf)
    r[[355, 356, 357, 358, 359, 0, 1, 2]] = 4.0
    r[100:110] = 2.0
    ring = segment_scan(r, CFG, circular=True)
    np.testing.assert_array_equal(ring, [[100, 110], [355, 363]])
    line = segment_scan(r, CFG, circular=False)
    np.testing.assert_array_equal(line, [[0, 3], [100, 110], [355, 360]])
    np.testing.assert_array_equal(segment_scan(np.full(B, 5.0), CFG, circular=True), [[0, B]])
    assert segment_scan(np.full(B, np.inf), CFG, circular=True).shape == (0, 2)


def test_segment_scans_of_a_stack_equal_segments_of_each_scan():
    rng = np.random.default_rng(7)
    rows = []
    for _ in range(12):
        circles = [(rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(0.1, 0.3)) for _ in range(6)]
        r, _ = cast(circles, box(rng.uniform(-5, 5), rng.uniform(-5, 5), 1.0, 0.6, rng.uniform(0, 3)) + wall(9.0, rng.uniform(-3, 3)))
        rows.append(noisy(r, rng))
    rows.append(np.full(B, 5.0))  # a ring without breaks
    rows.append(np.full(B, np.inf))  # nothing at all
    stack = np.stack(rows)
    seg = segment_scans(stack, CFG, circular=True)
    screened = screen_segments(ANGLES, stack, seg, CFG)
    assert {"", "too_few_points", "too_large"} <= set(screened)
    for s in range(stack.shape[0]):
        np.testing.assert_array_equal(seg[seg[:, 0] == s, 1:], segment_scan(stack[s], CFG, circular=True))
        one = screen_segments(ANGLES, stack[s], seg[seg[:, 0] == s, 1:], CFG)
        assert one == tuple(np.array(screened)[seg[:, 0] == s])


def test_gather_segments_pads_masks_and_wraps():
    r = np.arange(1.0, B + 1.0)
    pts = scan_points(ANGLES, r)
    P, mask = gather_segments(pts, np.array([[10, 13], [358, 362]]))
    assert P.shape == (2, 4, 2) and mask.tolist() == [[True, True, True, False], [True] * 4]
    np.testing.assert_array_equal(P[1, :, 0], pts[[358, 359, 0, 1], 0])
    assert np.all(P[0, 3] == 0.0)
    P2, mask2 = gather_segments(np.stack([pts, 2 * pts]), np.array([[1, 10, 13]]))
    np.testing.assert_array_equal(P2[0], 2 * P[0, :3])


# ------------------------------------------------------------------ fits
ARCS = [
    ((3.0, 1.0), 0.25, 0.4, 5),  # a short arc: +-23 degrees, 5 points
    ((-2.0, 4.0), 0.1, 1.2, 8),
    ((5.0, -5.0), 0.3, np.pi / 2, 20),  # the half circle facing the sensor
    ((0.5, 0.2), 2.0, 3.0, 50),
]


@pytest.mark.parametrize("centre, radius, half_span, n", ARCS)
def test_circle_fits_are_exact_on_noise_free_arcs(centre, radius, half_span, n):
    p = facing_arc(centre, radius, half_span, n)
    for algebraic in (fit_circle_taubin, fit_circle_kasa):
        c, R = algebraic(p)
        np.testing.assert_allclose(c, centre, atol=1e-9)
        assert R == pytest.approx(radius, abs=1e-9)
    free = fit_circle(p, sigma=SIGMA)
    np.testing.assert_allclose(free.centre, centre, atol=1e-9)
    assert free.radius == pytest.approx(radius, abs=1e-9) and free.rss < 1e-18
    known = fit_circle(p, sigma=SIGMA, radius_prior=(radius, 0.0))
    np.testing.assert_allclose(known.centre, centre, atol=1e-9)
    assert known.radius == radius and known.radius_std == 0.0 and known.dof == n - 2
    # Gauss-Newton from a poor start converges to the same circle.
    c2, R2, A, rss = refine_circle(p, np.asarray(centre) + [0.05, -0.03], radius * 1.2, sigma=SIGMA, iterations=15)
    np.testing.assert_allclose(c2, centre, atol=1e-9)
    assert R2 == pytest.approx(radius, abs=1e-9) and A.shape == (3, 3)


def test_fits_broadcast_over_a_padded_batch():
    rng = np.random.default_rng(3)
    sets = [facing_arc(c, r, h, n) + 0.01 * rng.standard_normal((n, 2)) for c, r, h, n in ARCS]
    L = max(len(s) for s in sets)
    P = np.zeros((len(sets), L, 2))
    mask = np.zeros((len(sets), L), bool)
    for i, s in enumerate(sets):
        P[i, : len(s)] = s
        mask[i, : len(s)] = True
    batch = fit_circle(P, mask, sigma=SIGMA, radius_prior=(0.2, 0.1))
    _, line_rss = fit_line(P, mask)
    corner_rss, _ = fit_corner(P, mask)
    kasa_c, kasa_R = fit_circle_kasa(P, mask)
    verdicts = classify_segment(P, batch.centre, batch.radius, batch.rss, CFG, SIGMA, mask)
    assert verdicts.shape == (len(sets),) and set(verdicts) == {"", "radius"}  # the 2 m circle is too large
    for i, s in enumerate(sets):
        one = fit_circle(s, sigma=SIGMA, radius_prior=(0.2, 0.1))
        np.testing.assert_allclose(batch.centre[i], one.centre, atol=1e-12)
        np.testing.assert_allclose(batch.cov[i], one.cov, rtol=1e-9)
        assert line_rss[i] == pytest.approx(fit_line(s)[1], rel=1e-9)
        assert corner_rss[i] == pytest.approx(fit_corner(s)[0], rel=1e-9, abs=1e-15)
        c, R = fit_circle_kasa(s)
        np.testing.assert_allclose(kasa_c[i], c, atol=1e-9)
        assert kasa_R[i] == pytest.approx(R, rel=1e-9)
        assert classify_segment(s, one.centre, one.radius, one.rss, CFG, SIGMA) == verdicts[i]


def test_kasa_and_taubin_agree_on_exact_arcs_and_taubin_is_less_biased_on_short_noisy_ones():
    for centre, radius, half_span, n in ARCS:
        p = facing_arc(centre, radius, half_span, n)
        np.testing.assert_allclose(fit_circle_kasa(p)[0], fit_circle_taubin(p)[0], atol=1e-9)
    # A post of 0.2 m at 6 m seen over +-29 degrees by 5 beams with 2 cm of noise, 400 times.
    rng = np.random.default_rng(21)
    arcs = facing_arc((6.0, 0.0), 0.2, 0.5, 5) + SIGMA * rng.standard_normal((400, 5, 2))
    r_kasa, r_taubin = fit_circle_kasa(arcs)[1], fit_circle_taubin(arcs)[1]
    assert np.median(r_kasa) < 0.17  # Kasa prefers small circles on short noisy arcs
    assert abs(np.nanmedian(r_taubin) - 0.2) < 0.5 * abs(np.median(r_kasa) - 0.2)


def test_the_refinement_reaches_the_same_circle_from_either_start():
    """Gauss-Newton with the radius prior: Kasa's biased start ends where Taubin's does, near the truth."""
    rng = np.random.default_rng(22)
    post = (4.0, 1.0, 0.2)
    r, label = cast([post])
    idx = np.flatnonzero(label == 0)
    rr = r[idx] + SIGMA * rng.standard_normal((200, idx.size))
    p = np.stack([rr * np.cos(ANGLES[idx]), rr * np.sin(ANGLES[idx])], axis=-1)
    for iterations, tol in ((15, 1e-6), (CFG.iterations, 1e-3)):  # converged; and the detector's few iterations
        centres = {a: fit_circle(p, sigma=SIGMA, radius_prior=(0.2, 0.1), algebraic=a, iterations=iterations).centre
                   for a in ("kasa", "taubin")}
        gap = np.hypot(*(centres["kasa"] - centres["taubin"]).T)
        assert np.mean(gap < tol) >= 0.95
        assert np.median(np.hypot(*(centres["kasa"] - post[:2]).T)) < 0.05


def test_geometric_refinement_lowers_the_geometric_cost():
    rng = np.random.default_rng(4)
    for _ in range(20):
        p = facing_arc((3.0, 0.0), 0.2, 1.0, 8) + 0.02 * rng.standard_normal((8, 2))
        c0, R0 = fit_circle_kasa(p)
        cost0 = np.sum((np.hypot(*(p - c0).T) - R0) ** 2)
        fit = fit_circle(p, sigma=SIGMA)
        assert fit.rss <= cost0 + 1e-15


def test_covariance_of_the_fit_matches_isotropic_noise():
    """300 fits of noisy 15-point arcs: the centre NEES averages 2 (2 dof) within the 99 % band."""
    rng = np.random.default_rng(5)
    centre, radius = np.array([2.0, 1.0]), 0.3
    p0 = facing_arc(centre, radius, 1.2, 15)
    e = []
    for _ in range(300):
        fit = fit_circle(p0 + SIGMA * rng.standard_normal(p0.shape), sigma=SIGMA, range_noise=False)
        d = fit.centre - centre
        e.append(d @ np.linalg.solve(fit.cov, d))
    lo, hi = nees_bounds(2, 300, 0.99)
    # The fit is mildly nonlinear on a 137 degree arc: allow 10 % below the band.
    assert 0.9 * lo < np.mean(e) < hi
    # And no single fit is off by more than the 99.99 % ellipse of its own covariance.
    assert max(e) < chi2.ppf(0.9999, 2)


@pytest.mark.parametrize("post", [(2.0, 0.5, 0.3), (1.0, 1.0, 0.1), (4.0, -1.0, 0.2)])
def test_covariance_of_the_fit_matches_range_noise(post):
    """Noise along the beams: the sandwich covariance gives an average NEES of about 2.

    Band [1.5, 2.7] for 400 fits: the chi-square 99 % band is about [1.75, 2.27],
    widened for the linearisation of arcs of 5 to 17 beams.
    """
    rng = np.random.default_rng(6)
    r, label = cast([post])
    idx = np.flatnonzero(label == 0)
    e = []
    for _ in range(400):
        rr = r[idx] + SIGMA * rng.standard_normal(idx.size)
        p = np.stack([rr * np.cos(ANGLES[idx]), rr * np.sin(ANGLES[idx])], axis=-1)
        fit = fit_circle(p, sigma=SIGMA, radius_prior=(0.2, 0.1))
        d = fit.centre - np.array(post[:2])
        e.append(d @ np.linalg.solve(fit.cov, d))
    assert 1.5 < np.mean(e) < 2.7


def test_known_radius_and_prior_tighten_the_centre():
    # At the same solution (noise-free points, the prior centred on the true radius)
    # information only adds: each covariance is below the previous one.
    p = facing_arc((3.0, 0.0), 0.2, 0.8, 6)
    free = fit_circle(p, sigma=SIGMA, range_noise=False)
    prior = fit_circle(p, sigma=SIGMA, radius_prior=(0.2, 0.1), range_noise=False)
    known = fit_circle(p, sigma=SIGMA, radius_prior=(0.2, 0.0), range_noise=False)
    assert free.radius_std > prior.radius_std > known.radius_std == 0.0
    assert np.all(np.linalg.eigvalsh(free.cov - prior.cov) > -1e-12)
    assert np.all(np.linalg.eigvalsh(prior.cov - known.cov) > -1e-12)


def test_radius_prior_keeps_three_point_fits_sane():
    """Three noisy beams on a post: a free fit may throw the centre far away, the prior does not."""
    rng = np.random.default_rng(9)
    post = (5.0, 0.1, 0.1)
    r, label = cast([post])
    idx = np.flatnonzero(label == 0)
    assert idx.size == 3
    worst_free, worst_prior = 0.0, 0.0
    for _ in range(200):
        rr = r[idx] + SIGMA * rng.standard_normal(3)
        p = np.stack([rr * np.cos(ANGLES[idx]), rr * np.sin(ANGLES[idx])], axis=-1)
        for fit, name in ((fit_circle(p, sigma=SIGMA), "free"), (fit_circle(p, sigma=SIGMA, radius_prior=(0.2, 0.1)), "prior")):
            err = np.hypot(*(fit.centre - post[:2])) if np.isfinite(fit.radius) else np.inf
            if name == "free":
                worst_free = max(worst_free, err)
            else:
                worst_prior = max(worst_prior, err)
    assert worst_prior < 0.3
    assert worst_free > worst_prior


def test_collinear_points_have_no_free_circle():
    p = np.stack([np.linspace(0.0, 1.0, 6), np.full(6, 2.0)], axis=-1)
    c, R = fit_circle_taubin(p)
    assert np.isnan(R) and np.isnan(c).all()
    assert np.isnan(fit_circle(p, sigma=SIGMA).radius)
    normal, rss = fit_line(p)
    assert rss == pytest.approx(0.0, abs=1e-15)
    assert abs(normal @ [1.0, 0.0]) < 1e-12


def test_corner_fit_is_exact_on_two_straight_pieces():
    p = np.concatenate([np.stack([np.linspace(1.0, 0.0, 6), np.zeros(6)], -1), np.stack([np.zeros(5), np.linspace(0.2, 1.0, 5)], -1)])
    p = p + [3.0, 1.0]
    rss, n_min = fit_corner(p)
    assert rss == pytest.approx(0.0, abs=1e-15) and n_min == 6
    assert fit_line(p)[1] > 0.1


def test_circle_measurement_propagates_with_the_jacobian():
    c = np.array([[-3.0, 1e-9], [2.0, -1.0]])
    P = np.array([[[0.01, 0.002], [0.002, 0.004]], [[0.001, 0.0], [0.0, 0.003]]])
    z, Q = circle_measurement(c, P)
    assert np.all((z[:, 1] >= -np.pi) & (z[:, 1] < np.pi))
    for i in range(2):
        G = np.zeros((2, 2))
        for j in range(2):
            d = np.zeros(2)
            d[j] = 1e-6
            zp = range_bearing(np.zeros(3), c[i] + d)
            zm = range_bearing(np.zeros(3), c[i] - d)
            G[:, j] = [(zp[0] - zm[0]) / 2e-6, wrap_angle(zp[1] - zm[1]) / 2e-6]
        np.testing.assert_allclose(Q[i], G @ P[i] @ G.T, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(z[i], range_bearing(np.zeros(3), c[i]), atol=1e-12)


# ------------------------------------------------------------------ detection on synthetic scans
POSTS = [(3.0, 1.0, 0.2), (-4.0, 1e-3, 0.3), (0.5, -3.5, 0.1), (-2.0, -2.0, 0.3), (6.5, -3.0, 0.2)]


def test_isolated_posts_are_found_exactly_without_noise():
    r, label = cast(POSTS)
    d = detect_one(ANGLES, r, replace(CFG, radius_prior=None))
    assert len(d) == len(POSTS)
    for i, (cx, cy, R) in enumerate(POSTS):
        k = int(np.argmin(np.hypot(*(d.centre - [cx, cy]).T)))
        np.testing.assert_allclose(d.centre[k], [cx, cy], atol=1e-9)
        assert d.radius[k] == pytest.approx(R, abs=1e-9)
        np.testing.assert_allclose(d.z[k], range_bearing(np.zeros(3), [cx, cy]), atol=1e-9)
        assert set(label[beams(d.segment[k])]) == {i}
    # The post behind the robot straddles the seam of the ring (bearing -pi).
    seam = np.flatnonzero(d.segment[:, 1] > B)
    assert seam.size == 1 and abs(abs(d.z[seam[0], 1]) - np.pi) < 1e-3 and -np.pi <= d.z[seam[0], 1] < np.pi


def test_noisy_posts_are_found_with_consistent_covariances():
    rng = np.random.default_rng(10)
    r, _ = cast(POSTS)
    found, nees = 0, []
    for _ in range(100):
        d = detect_one(ANGLES, noisy(r, rng), sigma=SIGMA)
        for cx, cy, _R in POSTS:
            err = np.hypot(*(d.centre - [cx, cy]).T)
            if err.size and err.min() < 0.3:
                k = int(np.argmin(err))
                found += 1
                nu = d.z[k] - range_bearing(np.zeros(3), [cx, cy])
                nu[1] = wrap_angle(nu[1])
                nees.append(nu @ np.linalg.solve(d.Q[k], nu))
        assert len(d) <= len(POSTS)  # nothing but the posts
    assert found >= 0.97 * 100 * len(POSTS)
    assert 1.0 < np.mean(nees) < 4.0


@pytest.mark.parametrize("distance", [0.8, 2.0, 4.0, 7.0])
def test_walls_are_rejected(distance):
    rng = np.random.default_rng(11)
    for normal_angle in np.linspace(-3.0, 3.0, 7):
        r, _ = cast(segments=wall(distance, normal_angle))
        for _ in range(5):
            assert len(detect_one(ANGLES, noisy(r, rng))) == 0


@pytest.mark.parametrize("distance", [1.5, 3.0, 4.0])
@pytest.mark.parametrize("size", [(0.6, 0.6), (1.0, 0.6), (1.2, 1.2)])
def test_box_corners_are_rejected(distance, size):
    """Boxes at least 0.6 m on a side, corner towards the sensor or not, up to 4 m away."""
    rng = np.random.default_rng(12)
    for yaw in np.linspace(0.0, np.pi / 2, 10, endpoint=False):
        r, _ = cast(segments=box(distance, 0.4, size[0], size[1], yaw))
        for _ in range(3):
            r_noisy = noisy(r, rng)
            assert len(detect_one(ANGLES, r_noisy)) == 0
            assert all(reason in REJECTIONS for reason in explain_segments(ANGLES, r_noisy).reason)


def test_far_small_boxes_are_rarely_taken_for_posts():
    """At 5 m a 0.6 m box shows 8 or 9 beams on two short faces: at most 5 % false posts.

    (Boxes as small as a post, 0.4 m, are not told apart far away.)
    """
    rng = np.random.default_rng(17)
    n_false, n_scans = 0, 0
    for yaw in np.linspace(0.0, np.pi / 2, 20, endpoint=False):
        r, _ = cast(segments=box(5.0, 0.4, 0.6, 0.6, yaw))
        for _ in range(5):
            n_false += len(detect_one(ANGLES, noisy(r, rng)))
            n_scans += 1
    assert n_false <= 0.05 * n_scans


@pytest.mark.parametrize("edge", [-0.05, 0.0, 0.03])
def test_partly_occluded_post_is_found_and_not_merged_with_the_occluder(edge):
    """A 0.3 m post at 4 m, a box 2 m in front hiding part of it (edge y [m] at x = 2)."""
    rng = np.random.default_rng(13)
    post = (4.0, 0.05, 0.3)
    r, label = cast([post], box(2.0, edge - 0.5, 0.3, 1.0, 0.0))
    visible = int(np.sum(label == 0))
    hidden = int(np.sum(cast([post])[1] == 0)) - visible
    assert visible >= 4 and hidden >= 2  # the arc really is cut
    n_found = 0
    for _ in range(30):
        d = detect_one(ANGLES, noisy(r, rng))
        for k in range(len(d)):
            assert len(set(label[beams(d.segment[k])])) == 1  # never merged with the box
        err = np.hypot(*(d.centre - post[:2]).T)
        assert np.all(err < 0.2)  # the only detection is the post, with a sane centre
        n_found += int(err.size > 0)
    assert n_found >= 25


def test_grazing_post_is_found_or_cleanly_rejected():
    """An occluder hides more and more of a post: detections stay near it, too few beams are rejected."""
    rng = np.random.default_rng(14)
    post = (4.0, 0.05, 0.3)
    seen = set()
    for edge in np.linspace(0.0, 0.16, 9):
        r, label = cast([post], box(2.0, edge - 0.5, 0.3, 1.0, 0.0))
        visible = np.flatnonzero(label == 0)
        seen.add(visible.size)
        for _ in range(10):
            rr = noisy(r, rng)
            d = detect_one(ANGLES, rr)
            assert np.all(np.hypot(*(d.centre - post[:2]).T) < 0.25)
            if 0 < visible.size < CFG.min_points:
                assert len(d) == 0
                rep = explain_segments(ANGLES, rr)
                on_post = [k for k in range(len(rep.reason)) if set(label[beams(rep.segment[k])]) == {0}]
                assert on_post and all(rep.reason[k] == "too_few_points" for k in on_post)
    assert {1, 2} <= seen and max(seen) >= 5


def test_the_one_scan_detector_rejects_walls_and_corners_and_finds_occluded_posts():
    walls = [wall_segment(d, a) for d, a in ((3.0, 0.2), (6.0, 2.0), (2.0, 4.0))]
    assert len(detect(ANGLES, cast(segments=walls)[0])[0]) == 0
    boxes = box(3.0, 1.0, 0.6, 0.6, 0.5) + box(-2.0, 3.0, 0.4, 0.8, 1.0)
    assert len(detect(ANGLES, cast(segments=boxes)[0])[0]) == 0
    # A post half hidden behind a nearer one: both found, not merged (the radius prior pulls the short arcs a little).
    r, _ = cast([(5.0, 0.0, 0.3), (3.0, 0.25, 0.1)], wall(9.0, 0.0, 30.0))
    z, Q, radius, seg = detect(ANGLES, r)
    xy = np.stack([z[:, 0] * np.cos(z[:, 1]), z[:, 0] * np.sin(z[:, 1])], axis=-1)
    assert len(z) == 2 and seg.shape == (2, 2) and radius.shape == (2,)
    assert np.min(np.hypot(*(xy - [5.0, 0.0]).T)) < 0.05 and np.min(np.hypot(*(xy - [3.0, 0.25]).T)) < 0.05
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    empty = detect(ANGLES, np.full(B, np.inf))
    assert [a.shape for a in empty] == [(0, 2), (0, 2, 2), (0,), (0, 2)]


def test_a_scan_that_is_not_a_full_turn():
    """A 180 degree scan: no ring, the first and last beams are ends; a post cut by the edge is not merged across."""
    angles = np.linspace(-np.pi / 2, np.pi / 2, 181)
    assert not is_full_turn(angles)
    r, label = cast([(3.0, 0.5, 0.2), (-0.1, 3.0, 0.3)], angles=angles)  # the second one straddles the left edge
    d = detect_one(angles, r, replace(CFG, radius_prior=None))
    assert len(d) >= 1
    k = int(np.argmin(np.hypot(*(d.centre - [3.0, 0.5]).T)))
    np.testing.assert_allclose(d.centre[k], [3.0, 0.5], atol=1e-9)
    assert np.all(d.segment[:, 1] <= angles.size)


def test_detections_are_well_formed():
    rng = np.random.default_rng(15)
    r, _ = cast(POSTS, box(-1.0, 3.0, 1.0, 1.0, 0.3) + wall(9.0, 0.5))
    d = detect_one(ANGLES, noisy(r, rng))
    assert len(d) >= 4
    assert np.all((d.z[:, 1] >= -np.pi) & (d.z[:, 1] < np.pi)) and np.all(d.z[:, 0] > 0)
    np.testing.assert_allclose(d.Q, np.swapaxes(d.Q, 1, 2))
    assert np.all(np.linalg.eigvalsh(d.Q) > 0)
    assert np.all((d.quality >= 0) & (d.quality <= 1))
    assert np.all((d.radius >= CFG.min_radius) & (d.radius <= CFG.max_radius))
    np.testing.assert_array_equal(d.n_points, d.segment[:, 1] - d.segment[:, 0])
    rep = explain_segments(ANGLES, noisy(r, rng))
    assert len(rep.reason) == rep.segment.shape[0] and set(rep.reason) <= set(REJECTIONS) | {""}
    empty = detect_one(ANGLES, np.full(B, np.inf))
    assert len(empty) == 0 and empty.z.shape == (0, 2) and empty.Q.shape == (0, 2, 2)


def test_explain_segments_agrees_with_detect():
    rng = np.random.default_rng(16)
    r, _ = cast(POSTS, box(-1.0, 3.0, 1.0, 1.0, 0.3) + wall(9.0, 0.5))
    rr = noisy(r, rng)
    d = detect_one(ANGLES, rr)
    rep = explain_segments(ANGLES, rr)
    np.testing.assert_array_equal(rep.segment[rep.accepted], d.segment)
    np.testing.assert_allclose(rep.centre[rep.accepted], d.centre)


def test_detector_config_is_validated():
    bad_settings = [
        {"min_points": 2},
        {"min_radius": 0.5, "max_radius": 0.4},
        {"jump_abs": 0.0},
        {"radius_prior": (0.2,)},
        {"radius_prior": (-0.1, 0.1)},
        {"iterations": 0},
    ]
    for bad in bad_settings:
        with pytest.raises(ValueError):
            DetectorConfig(**bad)
    with pytest.raises(ValueError):
        detect_scans(ANGLES, np.ones((1, B)), sigma=0.0)
    with pytest.raises(ValueError):
        detect_scans(ANGLES, np.ones(B))
    with pytest.raises(ValueError):
        fit_circle(facing_arc((3.0, 0.0), 0.2, 0.5, 5), sigma=SIGMA, algebraic="pratt")


# ------------------------------------------------------------------ the recorded lidar world
@pytest.fixture(scope="module")
def lidar_log() -> Log:
    return record(load_scenario("lidar"), seed=0, duration=20.0)


@pytest.fixture(scope="module")
def detected(lidar_log) -> Log:
    return detect_log(lidar_log)


def test_detect_log_keeps_the_run_and_replaces_the_observations(lidar_log, detected):
    validate(detected)
    assert detected.n_observations > 5 * lidar_log.scans.step.size  # about 6 posts per scan
    assert np.all(detected.obs_id == UNKNOWN_ID)
    assert np.isin(detected.obs_step(), lidar_log.scans.step).all()
    for name in ("t", "u", "truth", "initial_pose", "landmark_id", "landmark_xy", "alpha"):
        np.testing.assert_array_equal(getattr(detected, name), getattr(lidar_log, name))
    assert detected.scans is lidar_log.scans and detected.world == lidar_log.world
    assert set(detected.obs_extra) >= {"q_rr", "q_rb", "q_bb", "radius", "beam_start", "beam_stop"}
    Q = detection_covariances(detected)
    np.testing.assert_allclose(Q, np.swapaxes(Q, 1, 2))
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    np.testing.assert_allclose(detected.Q, np.median(Q, axis=0))
    assert detected.max_range == CFG.max_range and detected.fov == pytest.approx(2 * np.pi)
    assert detected.meta["detector"]["radius_prior"] == list(CFG.radius_prior)


def test_detect_log_without_posts_or_scans(lidar_log):
    blind = replace(lidar_log, scans=replace(lidar_log.scans, ranges=np.full_like(lidar_log.scans.ranges, np.inf)))
    empty = detect_log(blind)
    assert empty.n_observations == 0 and empty.obs_index[-1] == 0
    assert all(a.shape == (0,) for a in empty.obs_extra.values())
    assert np.all(np.linalg.eigvalsh(empty.Q) > 0)
    with pytest.raises(ValueError, match="scans"):
        detect_log(replace(lidar_log, scans=None))


def test_detect_log_round_trips_through_a_file(detected, tmp_path):
    back = load_log(save_log(detected, tmp_path / "detected.npz"))
    for name in ("obs_index", "obs_z", "obs_id", "Q", "truth", "u"):
        np.testing.assert_array_equal(getattr(back, name), getattr(detected, name))
    assert set(back.obs_extra) == set(detected.obs_extra)
    for name, a in detected.obs_extra.items():
        np.testing.assert_array_equal(back.obs_extra[name], a)
    np.testing.assert_array_equal(back.scans.ranges, detected.scans.ranges)
    assert back.meta["detector"] == detected.meta["detector"]


def assert_same_detections(one, d: Detections) -> None:
    """``detect``'s ``(z, Q, radius, segments)`` and ``detect_scans``' detections of the same scan agree."""
    z, Q, radius, seg = one
    np.testing.assert_array_equal(seg, d.segment)
    np.testing.assert_allclose(z, d.z, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(Q, d.Q, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(radius, d.radius, rtol=1e-9, atol=1e-12)


def test_detect_scans_equals_detect_scan_by_scan(lidar_log):
    """The two variants of the detector: a loop over one scan's segments, and padded batches of many scans' segments."""
    s = lidar_log.scans
    many = detect_scans(s.angles, s.ranges[:40], sigma=s.sigma)
    assert sum(len(d) for d in many) > 100
    for row, d in zip(s.ranges[:40], many):
        assert_same_detections(detect(s.angles, row, sigma=s.sigma), d)
    # The vectorised detector on one scan finds what it finds in the stack.
    one = detect_one(s.angles, s.ranges[7], sigma=s.sigma)
    np.testing.assert_allclose(one.z, many[7].z, rtol=1e-9, atol=1e-12)


def test_detect_log_runs_a_per_scan_detector_like_the_vectorised_one(lidar_log, detected):
    mine = detect_log(lidar_log, detector=detect)
    validate(mine)
    np.testing.assert_array_equal(mine.obs_index, detected.obs_index)
    np.testing.assert_allclose(mine.obs_z, detected.obs_z, rtol=1e-9, atol=1e-12)
    assert set(detected.obs_extra) - set(mine.obs_extra) == {"quality"}
    for name, a in mine.obs_extra.items():
        np.testing.assert_allclose(a, detected.obs_extra[name], rtol=1e-6, atol=1e-15)
    a, b = log_detection_metrics(mine), log_detection_metrics(detected)
    assert (a.precision, a.recall, a.n_true_positive) == (b.precision, b.recall, b.n_true_positive)


def test_the_kasa_start_finds_the_same_posts(lidar_log, detected):
    """The refinement removes the bias of Kasa's start: the detector finds nearly the same posts from it."""
    kasa = log_detection_metrics(detect_log(lidar_log, replace(CFG, algebraic="kasa")))
    taubin = log_detection_metrics(detected)
    assert abs(kasa.precision - taubin.precision) < 0.01 and abs(kasa.recall - taubin.recall) < 0.01
    assert abs(kasa.median_error - taubin.median_error) < 0.002


def test_detection_figures_on_the_lidar_world(detected):
    """Posts within 8 m hit by at least 3 beams: precision >= 0.95, recall >= 0.9, median error < 5 cm."""
    m = log_detection_metrics(detected)
    assert m.method == "hit_id" and m.n_eligible > 1000
    assert m.precision >= 0.95
    assert m.recall >= 0.9
    assert m.median_error < 0.05
    assert np.all(m.bin_recall[:4] >= 0.85) and np.all(m.bin_precision[:4] >= 0.9)
    assert m.median_radius_error < 0.05
    # Matching by the nearest landmark instead of the beams' ids gives nearly the same figures.
    near = detection_metrics(detected, detected.obs_step(), detected.obs_z)
    assert near.method == "nearest" and abs(near.precision - m.precision) < 0.01 and abs(near.recall - m.recall) < 0.01


def test_detection_covariances_are_consistent_on_the_lidar_world(detected):
    """Mean NEES of the detected centres against the truth within [1, 4] (2 dof: 2 if exact).

    The covariance includes the radius prior and a floor for grazing beams;
    segments of three beams are somewhat overconfident (their NEES is measured
    by ``benchmarks/bench_detection.py``).
    """
    m = log_detection_metrics(detected)
    assert 1.0 <= m.mean_nees <= 4.0


# ------------------------------------------------------------------ detection metrics
def _truth_detections(log: Log, min_beams: int = 3, max_range: float = 8.0):
    """Exact detections of every landmark hit by at least ``min_beams`` beams, each with one of its beams as segment."""
    s = log.scans
    step, z, seg = [], [], []
    for i, k in enumerate(s.step):
        ids, counts = np.unique(s.hit_id[i][s.hit_id[i] >= 0], return_counts=True)
        for lid, c in zip(ids, counts):
            xy = log.landmark_xy[np.flatnonzero(log.landmark_id == lid)[0]]
            zk = range_bearing(log.truth[k], xy)
            if c >= min_beams and zk[0] <= max_range:
                b = int(np.flatnonzero(s.hit_id[i] == lid)[0])
                step.append(k)
                z.append(zk)
                seg.append((b, b + 1))
    return np.array(step), np.array(z), np.array(seg)


def test_detection_metrics_of_perfect_detections(lidar_log):
    step, z, seg = _truth_detections(lidar_log)
    Q = np.broadcast_to(np.diag([0.01, 1e-4]), (len(z), 2, 2))
    for m in (detection_metrics(lidar_log, step, z, segment=seg, Q=Q), detection_metrics(lidar_log, step, z)):
        assert m.precision == 1.0 and m.recall == 1.0
        assert m.n_found == m.n_eligible == len(z) and m.n_false_positive == 0
        assert m.median_error < 1e-9 and m.max_error < 1e-9
        assert np.all(m.match >= 0)
    assert m.bins[-1] == np.inf and m.bin_n_eligible.sum() == m.n_eligible


def test_detection_metrics_count_duplicates_misses_and_range(lidar_log):
    step, z, seg = _truth_detections(lidar_log)
    half = np.arange(len(z)) % 2 == 0
    m = detection_metrics(lidar_log, step[half], z[half], segment=seg[half])
    assert m.recall == pytest.approx(half.sum() / len(z)) and m.precision == 1.0
    # A second, slightly worse detection of the same landmark in the same scan is a false positive.
    dup = z[:10] + [0.05, 0.0]
    m = detection_metrics(lidar_log, np.concatenate([step, step[:10]]), np.concatenate([z, dup]), segment=np.concatenate([seg, seg[:10]]))
    assert m.n_true_positive == len(z) and m.n_false_positive == 10 and m.max_error < 1e-9
    # Far off: beyond the gate it is no match; beyond max_range it is not scored.
    far = z[:5] + [0.0, 0.5]
    m = detection_metrics(lidar_log, step[:5], far, segment=seg[:5], gate=0.3)
    assert m.n_true_positive == 0 and m.precision == 0.0
    beyond = np.column_stack([np.full(5, 9.0), z[:5, 1]])
    m = detection_metrics(lidar_log, step[:5], beyond)
    assert m.n_detections == 0 and np.all(m.match == NOT_SCORED) and np.isnan(m.precision)
    m = detection_metrics(lidar_log, np.zeros(0, int), np.zeros((0, 2)))
    assert m.recall == 0.0 and np.isnan(m.precision) and np.isnan(m.median_error)
    with pytest.raises(ValueError):
        detection_metrics(lidar_log, np.array([lidar_log.n_steps + 5]), z[:1])  # a step without a scan
    with pytest.raises(ValueError):
        detection_metrics(replace(lidar_log, scans=None), step, z)


def test_format_detection_table(detected):
    text = format_detection_table(log_detection_metrics(detected), title="lidar, seed 0")
    lines = text.splitlines()
    assert lines[0] == "lidar, seed 0" and "recall" in lines[1] and "precision" in lines[1]
    assert any(line.startswith("all") for line in lines)
    assert any(line.startswith("0-2") for line in lines) and any(line.startswith("8+") for line in lines)
    assert "NEES" in text


# ------------------------------------------------------------------ a SICK-like lidar: thin reflector poles, intensity
SICK = LidarConfig.sick_lms2xx()
SICK_ANGLES = -0.5 * np.pi + np.pi * np.arange(361) / 360  # 0.5 degree over 180 degrees
SICK_CFG = config_for_lidar(SICK, (0.05, 0.3))


def test_config_for_lidar():
    assert SICK_CFG.min_intensity == pytest.approx(0.5 * (SICK.reflector_intensity + SICK.surface_intensity))
    assert SICK_CFG.radius_prior == pytest.approx((0.175, 0.0625)) and SICK_CFG.min_radius < 0.05 < 0.3 < SICK_CFG.max_radius
    assert config_for_lidar(LidarConfig()).min_intensity is None and DetectorConfig().min_intensity is None
    assert config_for_lidar(SICK, max_range=15.0).max_range == 15.0
    with pytest.raises(ValueError):
        config_for_lidar(SICK, (0.3, 0.1))
    with pytest.raises(ValueError):
        DetectorConfig(min_intensity=-1.0)


def test_reflector_centre_is_unbiased_with_an_honest_covariance():
    """Posts of radii drawn from the prior, beams at a random phase: the few that hit are measured consistently."""
    rng = np.random.default_rng(5)
    prior, step, sigma, N = (0.1, 0.04), np.radians(0.5), 0.01, 20000
    R = np.maximum(prior[0] + prior[1] * rng.standard_normal(N), 0.01)
    d = rng.uniform(3.0, 10.0, N)
    off = (rng.uniform(-0.5, 0.5, N)[:, None] + np.arange(-30, 31)) * (d * step)[:, None]  # beams' offsets from the axis
    on = np.abs(off) <= R[:, None]
    for n_beams in (1, 2, 3):
        rows = np.flatnonzero(on.sum(axis=1) == n_beams)[:1000]
        o = off[rows][on[rows]].reshape(-1, n_beams)
        bearing = -np.arcsin(o / d[rows, None])  # the beams' directions; the centre along bearing 0
        hit = d[rows, None] * np.cos(bearing) - np.sqrt(R[rows, None] ** 2 - o**2) + sigma * rng.standard_normal(o.shape)
        pts = np.stack([hit * np.cos(bearing), hit * np.sin(bearing)], axis=-1)
        c, cov, radius = reflector_centre(pts, sigma=sigma, radius_prior=prior, beam_step=step)
        z, Q = circle_measurement(c, cov)
        nu = z - np.column_stack([d[rows], np.zeros(rows.size)])
        assert rows.size == 1000 and np.all(np.linalg.eigvalsh(Q) > 0) and np.all((radius > 0) & (radius < 0.3))
        assert abs(np.mean(nu[:, 0])) < 0.15 * np.sqrt(np.mean(Q[:, 0, 0]))  # unbiased in range
        assert 0.8 < np.mean(nu[:, 0] ** 2 / Q[:, 0, 0]) < 1.2  # with the variance it claims
        assert 0.8 < np.mean(nu[:, 1] ** 2 / Q[:, 1, 1]) < 1.2


def sick_scene(rng, with_intensity=True):
    """Thin reflector poles (one to three beams each), dull square posts and a wall, from the origin."""
    poles = [(4.0, 1.0, 0.05), (7.0, -2.0, 0.05), (9.0, 2.5, 0.075), (5.0, -1.0, 0.15)]
    posts = [box(6.0, 0.5, 0.15, 0.15, 0.3), box(3.0, -2.5, 0.2, 0.2, 0.7)]
    r, hit = cast(poles, [side for b in posts for side in b] + wall(12.0, 0.0), SICK_ANGLES)
    r = np.where(np.isfinite(r), r + 0.01 * rng.standard_normal(r.shape), np.inf)
    mean = np.where(hit >= 0, SICK.reflector_intensity, np.where(np.isfinite(r), SICK.surface_intensity, 0.0))
    intensity = np.maximum(mean + SICK.intensity_sigma * rng.standard_normal(r.shape), 0.0) * np.isfinite(r)
    return np.array([(x, y) for x, y, _ in poles]), r, hit, intensity


def test_intensity_finds_thin_reflector_poles_and_rejects_dull_clutter():
    rng = np.random.default_rng(11)
    for trial in range(10):
        poles, r, hit, intensity = sick_scene(rng)
        counts = np.bincount(hit[hit >= 0], minlength=len(poles))
        d = detect_scans(SICK_ANGLES, r[None], SICK_CFG, sigma=0.01, intensity=intensity[None])[0]
        err = np.hypot(*(d.centre[:, None, :] - poles[None]).T)  # (poles, detections)
        assert len(d) == len(poles), (trial, counts)
        assert np.all(err.min(axis=1) < 0.15)  # every pole once, nothing else
        assert np.all(d.quality >= 0) and np.all(np.linalg.eigvalsh(d.Q) > 0)
        # The shape alone misses the poles of one or two beams; without min_intensity the intensity is ignored.
        shape = detect_scans(SICK_ANGLES, r[None], replace(SICK_CFG, min_intensity=None), sigma=0.01)[0]
        same = detect_scans(SICK_ANGLES, r[None], replace(SICK_CFG, min_intensity=None), sigma=0.01, intensity=intensity[None])[0]
        np.testing.assert_array_equal(shape.z, same.z)
        thin = np.flatnonzero(counts <= 2)
        assert thin.size and not np.any(np.hypot(*(shape.centre[:, None, :] - poles[thin][None]).T) < 0.3)
    with pytest.raises(ValueError, match="intensity"):
        detect_scans(SICK_ANGLES, r[None], SICK_CFG, sigma=0.01, intensity=intensity[None, :100])


@pytest.fixture(scope="module")
def sick_logs() -> tuple[Log, Log]:
    """Short recordings of the sick scenario: one to score, one to measure the detector's error on."""
    scenario = load_scenario("sick")
    return record(scenario, seed=0, duration=12.0), record(scenario, seed=1, duration=12.0)


def test_the_sick_recording_has_intensities(sick_logs, lidar_log):
    s = sick_logs[0].scans
    assert s.intensity is not None and s.intensity.dtype == np.float32 and s.intensity.shape == s.ranges.shape
    assert s.angles.size == 361 and s.max_range == 80.0 and lidar_log.scans.intensity is None
    assert np.all(s.intensity[~np.isfinite(s.ranges)] == 0)
    assert np.median(s.intensity[s.hit_id >= 0]) > 2 * np.median(s.intensity[s.hit_id == HIT_STRUCTURE])


def test_detection_figures_on_the_sick_world(sick_logs):
    m = log_detection_metrics(detect_log(sick_logs[0], SICK_CFG), max_range=10.0, min_beams=1)
    assert m.n_eligible_few > 50 and m.n_eligible > 3 * m.n_eligible_few
    assert m.precision >= 0.95 and m.recall >= 0.8
    assert m.precision_few >= 0.9 and m.recall_few >= 0.8
    shape_only = log_detection_metrics(detect_log(sick_logs[0], replace(SICK_CFG, min_intensity=None)), max_range=10.0, min_beams=1)
    assert shape_only.recall_few == 0.0 and shape_only.precision < m.precision - 0.2
    assert "hit by at most 2 beams" in format_detection_table(m)


def test_detect_log_error_model_and_view_range(sick_logs):
    run, calibration = sick_logs
    Q = detection_noise(detect_log(calibration, SICK_CFG))
    assert Q.shape == (2, 2) and np.allclose(Q, Q.T) and np.all(np.linalg.eigvalsh(Q) > 0)
    default = detect_log(run, SICK_CFG)
    assert Q[0, 0] > 2 * default.Q[0, 0] and Q[1, 1] > 2 * default.Q[1, 1]  # the fits miss the bias and the prior's error
    tuned = detect_log(run, SICK_CFG, Q=Q, view_range=7.0)
    np.testing.assert_allclose(tuned.Q, Q)
    assert tuned.max_range == 7.0 and default.max_range == SICK_CFG.max_range
    np.testing.assert_array_equal(tuned.obs_z, default.obs_z)
    for bad in ({"Q": np.diag([1.0, -1.0])}, {"Q": np.eye(3)}, {"view_range": 0.0}):
        with pytest.raises(ValueError):
            detect_log(run, SICK_CFG, **bad)
    with pytest.raises(ValueError, match="at least 10"):
        detection_noise(replace(default, obs_index=np.zeros_like(default.obs_index), obs_z=np.zeros((0, 2)),
                                obs_id=np.zeros(0, np.int64), obs_extra={k: v[:0] for k, v in default.obs_extra.items()}))


def test_detection_metrics_split_by_beam_count(lidar_log):
    step, z, seg = _truth_detections(lidar_log, min_beams=1)
    s = lidar_log.scans
    lid = np.array([s.hit_id[np.searchsorted(s.step, k), b] for k, b in zip(step, seg[:, 0])])
    n_hits = np.array([np.sum(s.hit_id[np.searchsorted(s.step, k)] == i) for k, i in zip(step, lid)])
    few = n_hits <= 2
    assert few.any() and (~few).any()
    own = np.column_stack([seg[:, 0], seg[:, 0] + n_hits])  # each landmark's beams, where they are neighbours
    whole = np.array([np.all(s.hit_id[np.searchsorted(s.step, k), a:b] == i) for k, (a, b), i in zip(step, own, lid)])
    keep = ~few & whole
    m = detection_metrics(lidar_log, step[keep], z[keep], segment=own[keep], min_beams=1)
    assert m.recall_many == pytest.approx(keep.sum() / (~few).sum()) and m.recall_many > 0.9
    assert m.recall_few == 0.0 and m.n_eligible_few == few.sum()
    assert m.precision_many == 1.0 and np.isnan(m.precision_few) and m.n_detections_few == 0
    m = detection_metrics(lidar_log, step, z, segment=seg, min_beams=1, few_beams=1)
    assert m.recall == 1.0 and m.precision_few == 1.0 and m.n_detections_few == len(z)
    assert np.isnan(detection_metrics(lidar_log, step, z, min_beams=1).precision_few)  # no segments: no split of detections
    with pytest.raises(ValueError, match="few_beams"):
        detection_metrics(lidar_log, step, z, few_beams=0)
