"""Lesson 4 (landmark detection): realistic mistakes in the four student functions, and correct loop versions.

The student writes ``find_breaks`` (segmentation), ``fit_circle_kasa`` (the
algebraic fit), ``classify_segment`` (post or not) and ``circle_measurement``
(the measurement and its covariance); ``detect`` is provided and chains them.
The held-out test ``detect_heldout`` needs the built course tree: it is graded
through nbgrader in ``tests/test_lesson4.py``.
"""

from __future__ import annotations

from _notebooks import function_body
from autograder.checks import lesson4 as hidden
from mistakes import Alternative, LessonHarness, Mistake
from solutions import detection
from solutions.detection import DetectorConfig

HARNESS = LessonHarness("lesson4", hidden.GRADERS, hidden.TASKS,
                        context=lambda: {"config": DetectorConfig()},
                        skip=frozenset({"detect_heldout"}))


_BREAK = "brk = ~(np.abs(nxt - r) <= config.jump_abs + config.jump_rel * np.fmin(r, nxt))"
_NEXT = "nxt = np.concatenate([r[..., 1:], r[..., :1]], axis=-1)"
_RULES = '''        ("straight", ~np.isfinite(rss) | (rss_line - rss < config.straight_chi2 * s2)),
        ("corner", (n_min >= 2) & (rss - rss_corner > config.corner_chi2 * s2)),
        ("poor_fit", rss > config.max_fit_rms**2 * s2 * n),
        ("radius", (radius < config.min_radius) | (radius > config.max_radius)),
        ("in_front", distance <= mean_range),
        ("too_far", distance > config.max_range),'''
_G = "G = np.stack([np.stack([x / r, y / r], axis=-1), np.stack([-y / r**2, x / r**2], axis=-1)], axis=-2)"

MISTAKES = {
    # ------------------------------------------------------------ Task 1: find_breaks
    "fixed_jump_threshold": Mistake(
        "a fixed jump threshold (jump_abs only): far surfaces break into pieces",
        (("find_breaks", _BREAK, "brk = ~(np.abs(nxt - r) <= config.jump_abs)"),),
        {"segments_breaks"}, says=r"threshold grows with range"),
    "threshold_of_the_larger_range": Mistake(
        "the threshold of the larger range (np.fmax instead of np.fmin)",
        (("find_breaks", "np.fmin(r, nxt)", "np.fmax(r, nxt)"),),
        {"segments_breaks"}, says=r"smaller of the two ranges"),
    "threshold_of_this_beam_only": Mistake(
        "the threshold of beam i's range only, whichever of the two is nearer",
        (("find_breaks", "np.fmin(r, nxt)", "r"),),
        {"segments_breaks"}, says=r"smaller of the two ranges"),
    "previous_beam_instead_of_next": Mistake(
        "each beam compared with the previous one (np.roll the wrong way): the breaks are one beam late",
        (("find_breaks", _NEXT, "nxt = np.concatenate([r[..., -1:], r[..., :-1]], axis=-1)"),),
        {"segments_breaks", "segments_ring"}, says=r"between beam i and beam i \+ 1"),
    "no_wrap_at_the_seam": Mistake(
        "the last beam compared with itself instead of with beam 0: no break at the seam of a ring",
        (("find_breaks", _NEXT, "nxt = np.concatenate([r[..., 1:], r[..., -1:]], axis=-1)"),),
        {"segments_ring"}, says=r"last element is the break between the last and the first beam"),
    "open_scan_not_closed": Mistake(
        "a scan that is not a full turn treated as a ring (the last element not set)",
        (("find_breaks", "    if not circular:\n        brk[..., -1] = True\n", ""),),
        {"segments_ring"}, says=r"not a full turn always ends with a break"),
    "nan_compares_false": Mistake(
        "`>` instead of `not <=`: a comparison with nan is False, so missing returns never break",
        (("find_breaks", _BREAK, "brk = np.abs(nxt - r) > config.jump_abs + config.jump_rel * np.fmin(r, nxt)"),),
        {"segments_ring"}, says=r"without a return \((inf|nan)\) breaks the scan"),
    "ranges_changed_in_place": Mistake(
        "the missing returns set to nan in the caller's array (in place)",
        (("find_breaks", "r = np.where(np.isfinite(r), r, np.nan)", "r[~np.isfinite(r)] = np.nan"),),
        {"segments_ring"}, says=r"changed the ranges it was given"),
    # ------------------------------------------------------------ Task 2: fit_circle_kasa
    "fit_returns_the_centroid": Mistake(
        "the centroid returned as the centre (the solved offset not added)",
        (("fit_circle_kasa", "centre = c[..., 0, :] + ab", "centre = c[..., 0, :]"),),
        {"kasa_exact", "kasa_noisy"}, says=r"returned the points' centroid"),
    "centroid_not_added_back": Mistake(
        "the centre relative to the centroid (not added back)",
        (("fit_circle_kasa", "centre = c[..., 0, :] + ab", "centre = ab"),),
        {"kasa_exact", "kasa_noisy"}, says=r"should give exactly that circle"),
    "half_forgotten": Mistake(
        "the unknowns are (2a, 2b, k): the factor 1/2 forgotten",
        (("fit_circle_kasa", "ab = 0.5 * theta[..., :2]", "ab = theta[..., :2]"),),
        {"kasa_exact", "kasa_noisy"}, says=r"should give exactly that circle"),
    "radius_is_sqrt_k": Mistake(
        "R = sqrt(k), forgetting k = R^2 - a^2 - b^2",
        (("fit_circle_kasa", "theta[..., 2] + np.sum(ab**2, axis=-1)", "theta[..., 2]"),),
        {"kasa_exact"}, says=r"should give exactly that circle"),
    "radius_and_centre_swapped": Mistake(
        "radius and centre returned in the wrong order",
        (("fit_circle_kasa", "return centre, radius", "return radius, centre"),),
        {"kasa_exact", "kasa_noisy"}, says=r"fit_circle_kasa's centre"),
    "one_arc_only": Mistake(
        "the centroid over axis 0: right for one arc, wrong for a stack of arcs",
        (("fit_circle_kasa",
          "c = np.sum(p * w[..., None], axis=-2, keepdims=True) / np.sum(w, axis=-1)[..., None, None]",
          "c = p.mean(axis=0, keepdims=True)"),),
        {"kasa_exact"}, says=r"a stack of arcs"),
    # ------------------------------------------------------------ Task 3: classify_segment
    "walls_not_rejected": Mistake(
        "no straightness test: only segments without a circle are 'straight'",
        (("classify_segment", "~np.isfinite(rss) | (rss_line - rss < config.straight_chi2 * s2)", "~np.isfinite(rss)"),),
        {"reject_walls"}, says=r"should be 'straight'"),
    "straightness_inverted": Mistake(
        "the straightness test the wrong way round (S_circle - S_line)",
        (("classify_segment", "rss_line - rss < config.straight_chi2 * s2", "rss - rss_line < config.straight_chi2 * s2"),),
        {"reject_walls", "reject_corners", "accept_posts"}, says=r"rejected a post .*'straight'"),
    "corner_test_inverted": Mistake(
        "the corner test the wrong way round (S_corner - S_circle)",
        (("classify_segment", "rss - rss_corner > config.corner_chi2 * s2", "rss_corner - rss > config.corner_chi2 * s2"),),
        {"reject_corners", "accept_posts"}, says=r"rejected a post .*'corner'"),
    "in_front_inverted": Mistake(
        "the centre required in front of the points (distance >= mean range rejected)",
        (("classify_segment", '("in_front", distance <= mean_range)', '("in_front", distance >= mean_range)'),),
        {"accept_posts"}, says=r"rejected a post .*'in_front'"),
    "fit_rms_without_n": Mistake(
        "the fit's residual bound without the number of points (rss > max_fit_rms^2 sigma^2)",
        (("classify_segment", "rss > config.max_fit_rms**2 * s2 * n", "rss > config.max_fit_rms**2 * s2"),),
        {"accept_posts"}, says=r"rejected a post .*'poor_fit'"),
    "sigma_not_squared": Mistake(
        "thresholds in units of sigma instead of sigma^2",
        (("classify_segment", "s2 = sigma**2", "s2 = sigma"),),
        {"reject_walls", "reject_corners"}, says=r"should be 'straight'"),
    "rules_out_of_order": Mistake(
        "the rules in another order (radius and range before straight and corner)",
        (("classify_segment", _RULES, '''        ("radius", (radius < config.min_radius) | (radius > config.max_radius)),
        ("in_front", distance <= mean_range),
        ("too_far", distance > config.max_range),
        ("straight", ~np.isfinite(rss) | (rss_line - rss < config.straight_chi2 * s2)),
        ("corner", (n_min >= 2) & (rss - rss_corner > config.corner_chi2 * s2)),
        ("poor_fit", rss > config.max_fit_rms**2 * s2 * n),'''),),
        {"reject_walls", "reject_corners"}, says=r"should be '(straight|corner)'"),
    "verdict_not_a_str": Mistake(
        "np.select's 0-d array returned for one segment instead of a str",
        (("classify_segment", "return str(verdict) if verdict.ndim == 0 else verdict", "return verdict"),),
        {"reject_walls", "reject_corners", "accept_posts"}, says=r"should return a str"),
    # ------------------------------------------------------------ Task 4: circle_measurement
    "bearing_arguments_swapped": Mistake(
        "atan2(x, y) instead of atan2(y, x)",
        (("circle_measurement", "wrap_angle(np.arctan2(y, x))", "wrap_angle(np.arctan2(x, y))"),),
        {"measurement_values"}, says=r"bearing of a centre"),
    "range_squared": Mistake(
        "the squared distance as the range",
        (("circle_measurement", "z = np.stack([r, wrap_angle", "z = np.stack([r**2, wrap_angle"),),
        {"measurement_values"}, says=r"range of a centre"),
    "covariance_not_propagated": Mistake(
        "the centre's covariance returned as Q (not propagated to range and bearing)",
        (("circle_measurement", "Q = G @ P @ np.swapaxes(G, -1, -2)", "Q = P"),),
        {"measurement_cov"}, says=r"bearing variance s\^2 / r\^2"),
    "transposed_propagation": Mistake(
        "G^T cov G instead of G cov G^T",
        (("circle_measurement", "Q = G @ P @ np.swapaxes(G, -1, -2)", "Q = np.swapaxes(G, -1, -2) @ P @ G"),),
        {"measurement_cov"}, says=r"G cov G\^T"),
    "bearing_row_over_r": Mistake(
        "the bearing row of G divided by r instead of r^2",
        (("circle_measurement", "np.stack([-y / r**2, x / r**2], axis=-1)", "np.stack([-y / r, x / r], axis=-1)"),),
        {"measurement_cov"}, says=r"bearing variance s\^2 / r\^2"),
    "bearing_row_sign": Mistake(
        "a sign lost in the bearing row of G (y / r^2 instead of -y / r^2)",
        (("circle_measurement", "np.stack([-y / r**2, x / r**2], axis=-1)", "np.stack([y / r**2, x / r**2], axis=-1)"),),
        {"measurement_cov"}, says=r"signs and the order of G's entries"),
}


def _rewrite(name: str, body: str) -> tuple[str, str, str]:
    """An edit that replaces the whole body of the student function ``name`` (indented by 4)."""
    return (name, function_body(getattr(detection, name)), body.strip("\n"))


#: Correct solutions written with plain loops (over beams, arcs or centres) or a chain of ifs.
ALTERNATIVES = {
    "find_breaks_loop_over_beams": Alternative("find_breaks with a loop over the beams", (_rewrite("find_breaks", """
    r = np.asarray(ranges, dtype=float)
    B = r.shape[-1]
    brk = np.zeros(r.shape, dtype=bool)
    for i in range(B):
        a, b = r[..., i], r[..., (i + 1) % B]
        both = np.isfinite(a) & np.isfinite(b)
        with np.errstate(invalid="ignore"):
            brk[..., i] = ~both | (np.abs(b - a) > config.jump_abs + config.jump_rel * np.minimum(a, b))
    if not circular:
        brk[..., -1] = True
    return brk
"""),)),
    "kasa_loop_over_arcs": Alternative("fit_circle_kasa with a loop over the arcs of a stack and np.linalg.lstsq",
                                       (_rewrite("fit_circle_kasa", """
    p = np.asarray(points, dtype=float)
    centre = np.zeros(p.shape[:-2] + (2,))
    radius = np.zeros(p.shape[:-2])
    for idx in np.ndindex(p.shape[:-2]):
        q = p[idx] if mask is None else p[idx][np.asarray(mask, dtype=bool)[idx]]
        m = q.mean(axis=0)
        x, y = (q - m).T
        A = np.column_stack([x, y, np.ones(len(q))])
        (a2, b2, k), *_ = np.linalg.lstsq(A, x**2 + y**2, rcond=None)
        centre[idx] = m + 0.5 * np.array([a2, b2])
        radius[idx] = np.sqrt(k + 0.25 * (a2**2 + b2**2))
    return centre, radius
"""),)),
    "classify_with_ifs": Alternative("classify_segment for one segment as a chain of ifs, one per rule",
                                     (_rewrite("classify_segment", """
    p = np.asarray(points, dtype=float)
    s2 = sigma**2
    if not np.isfinite(rss) or fit_line(p)[1] - rss < config.straight_chi2 * s2:
        return "straight"
    rss_corner, n_min = fit_corner(p)
    if n_min >= 2 and rss - rss_corner > config.corner_chi2 * s2:
        return "corner"
    if rss > config.max_fit_rms**2 * s2 * len(p):
        return "poor_fit"
    if radius < config.min_radius or radius > config.max_radius:
        return "radius"
    distance = np.hypot(*np.asarray(centre, dtype=float))
    if distance <= np.mean(np.hypot(p[:, 0], p[:, 1])):
        return "in_front"
    if distance > config.max_range:
        return "too_far"
    return ""
"""),)),
    "measurement_loop_over_centres": Alternative("circle_measurement with a loop over the centres",
                                                 (_rewrite("circle_measurement", """
    c = np.asarray(centre, dtype=float)
    P = np.asarray(cov, dtype=float)
    z, Q = np.zeros(c.shape), np.zeros(P.shape)
    for idx in np.ndindex(c.shape[:-1]):
        x, y = c[idx]
        r = np.hypot(x, y)
        z[idx] = [r, wrap_angle(np.arctan2(y, x))]
        G = np.array([[x / r, y / r], [-y / r**2, x / r**2]])
        Q[idx] = G @ P[idx] @ G.T
    return z, Q
"""),)),
}
