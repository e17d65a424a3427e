"""Lesson 3's mistake catalogue (data association): realistic mistakes in the three student tasks.

The tasks are the likelihood with its gate (``association_log_likelihoods``),
the decision new-or-known with mutual exclusion (``associate``) and the
existence log-odds (``update_existence``); the filter step and its loop are
provided. ``filter_accuracy`` (the student's ``associate`` in the filter on
the held-out logs) needs the built course tree: the harness skips it, and
``tests/test_lesson3.py`` grades combinations of these mistakes through
nbgrader, where it takes part.
"""

from __future__ import annotations

from autograder.checks import lesson3 as hidden
from mistakes import Alternative, LessonHarness, Mistake
from solutions.association import AssociationConfig, ExistenceConfig

HARNESS = LessonHarness(
    "lesson3",
    hidden.GRADERS,
    hidden.TASKS,
    context=lambda: {"da": AssociationConfig(), "existence": ExistenceConfig()},
    skip=frozenset({"filter_accuracy"}),
)

LL = "association_log_likelihoods"
AS = "associate"
EX = "update_existence"

LIKELIHOOD = frozenset({"likelihood_values", "likelihood_mahalanobis", "likelihood_gate", "likelihood_wrap"})
ASSOCIATE = frozenset({"associate_threshold", "associate_exclusion", "associate_joint"})
EXISTENCE = frozenset({"existence_hit_miss", "existence_in_view", "existence_clutter_removed"})

MISTAKES = {
    # ------------------------------------------------------------------ the likelihood and its gate
    "euclidean_distance": Mistake(
        "Euclidean distance in (range, bearing) instead of the Mahalanobis distance",
        ((LL, "d2 = mahalanobis2(nu, S_inv[:, None])", "d2 = np.sum(nu * nu, axis=-1)"),),
        frozenset({"likelihood_values", "likelihood_mahalanobis"}), says=r"standard deviations of S"),
    "covariance_not_inverted": Mistake(
        "d2 with S instead of its inverse",
        ((LL, "d2 = mahalanobis2(nu, S_inv[:, None])", "d2 = mahalanobis2(nu, S[:, None])"),),
        frozenset({"likelihood_values", "likelihood_mahalanobis"}), says=r"standard deviations of S|d2 is wrong"),
    "no_measurement_noise": Mistake(
        "innovation covariance without Q (S = H Sigma H^T)",
        ((LL, "S = H @ Sigma @ np.swapaxes(H, -1, -2) + Q", "S = H @ Sigma @ np.swapaxes(H, -1, -2)"),),
        frozenset({"likelihood_values", "likelihood_mahalanobis"}), says=r"d2 is wrong"),
    "transposed_jacobian_order": Mistake(
        "H^T Sigma H instead of H Sigma H^T",
        ((LL, "S = H @ Sigma @ np.swapaxes(H, -1, -2) + Q", "S = np.swapaxes(H, -1, -2) @ Sigma @ H + Q"),),
        frozenset({"likelihood_values"}), says=r"d2 is wrong"),
    "no_gate": Mistake(
        "no gate: every mapped landmark is a candidate",
        ((LL, "log_lik = np.where(d2 <= gate, log_lik, -np.inf)", "log_lik = np.where(np.isfinite(d2), log_lik, -np.inf)"),),
        frozenset({"likelihood_gate"}), says=r"outside the gate"),
    "gate_on_distance": Mistake(
        "the gate compared with the Mahalanobis distance, not its square",
        ((LL, "log_lik = np.where(d2 <= gate, log_lik, -np.inf)", "log_lik = np.where(np.sqrt(d2) <= gate, log_lik, -np.inf)"),),
        frozenset({"likelihood_gate"}), says=r"beyond the gate"),
    "unwrapped_bearing": Mistake(
        "bearing innovation not wrapped",
        ((LL, "nu = innovation(z[None, :, None, :], measurement_model(", "nu = np.subtract(z[None, :, None, :], measurement_model("),),
        frozenset({"likelihood_wrap"}), says=r"must be wrapped"),
    "no_log_2pi": Mistake(
        "the log-density without - log 2 pi",
        ((LL, " - np.log(2.0 * np.pi)", ""),),
        frozenset({"likelihood_values"}), says=r"integrate to 1"),
    "no_log_det": Mistake(
        "the log-density without - 1/2 log det S",
        ((LL, " - 0.5 * np.log(det_S[:, None])", ""),),
        frozenset({"likelihood_values", "likelihood_mahalanobis"}), says=r"integrate to 1"),
    "full_log_det": Mistake(
        "- log det S instead of - 1/2 log det S",
        ((LL, "- 0.5 * np.log(det_S[:, None])", "- np.log(det_S[:, None])"),),
        frozenset({"likelihood_values", "likelihood_mahalanobis"}), says=r"integrate to 1"),
    "no_half_on_d2": Mistake(
        "-d2 instead of -d2/2 in the exponent",
        ((LL, "log_lik = -0.5 * d2 -", "log_lik = -d2 -"),),
        frozenset({"likelihood_values", "likelihood_mahalanobis"}), says=r"integrate to 1"),
    "likelihood_not_log": Mistake(
        "the likelihood returned instead of its log",
        ((LL, "log_lik = -0.5 * d2 - 0.5 * np.log(det_S[:, None]) - np.log(2.0 * np.pi)",
          "log_lik = np.exp(-0.5 * d2) / (2.0 * np.pi * np.sqrt(det_S[:, None]))"),),
        frozenset({"likelihood_values"}), says=r"integrate to 1"),
    "empty_slots_not_masked": Mistake(
        "unmapped slots keep a finite d2 (the exists mask forgotten)",
        ((LL, "d2 = np.where(exists[:, None, :], d2, np.inf)", "d2 = d2"),),
        frozenset({"likelihood_gate"}), says=r"exists False"),
    "empty_slots_in_place": Mistake(
        "unmapped slots' means overwritten in the caller's array",
        ((LL, "mu = np.where(exists[..., None], mu, pose[:, None, :2] + 1.0)",
          "mu[~exists] = (pose[:, None, :2] + 1.0).repeat(mu.shape[1], axis=1)[~exists]"),),
        frozenset({"likelihood_gate"}), says=r"changed its input arrays"),
    # ------------------------------------------------------------------ the decision
    "threshold_inverted": Mistake(
        "a known landmark when its likelihood is below p0 (the comparison reversed)",
        ((AS, "best_ll > new_log_likelihood", "best_ll < new_log_likelihood"),),
        frozenset({"associate_threshold", "associate_joint"}), says=r"above the threshold log p0"),
    "least_likely_landmark": Mistake(
        "argmin instead of argmax (the log-likelihood taken for a cost)",
        ((AS, "best = np.argmax(log_lik, axis=2)", "best = np.argmin(log_lik, axis=2)"),),
        frozenset({"associate_threshold", "associate_joint"}), says=r"most likely landmark"),
    "threshold_against_likelihood": Mistake(
        "the likelihood (not its log) compared with log p0",
        ((AS, "best_ll > new_log_likelihood", "np.exp(best_ll) > new_log_likelihood"),),
        frozenset({"associate_threshold", "associate_joint"}), says=r"new landmark"),
    "no_mutual_exclusion": Mistake(
        "no mutual exclusion: every observation takes its best landmark",
        ((AS, "if not mutual_exclusion or K < 2 or C == 0:", "if True:"),),
        frozenset({"associate_exclusion", "associate_joint"}), says=r"same landmark"),
    "mutual_exclusion_always": Mistake(
        "the mutual_exclusion flag ignored (always exclusive)",
        ((AS, "if not mutual_exclusion or K < 2 or C == 0:", "if K < 2 or C == 0:"),),
        frozenset({"associate_threshold"}), says=r"mutual_exclusion=False"),
    "greedy_exclusion": Mistake(
        "mutually exclusive, but one observation after the other (greedy), not the joint optimum",
        ((AS, "if not mutual_exclusion or K < 2 or C == 0:\n        return choice",
          "if not mutual_exclusion or K < 2 or C == 0:\n        return choice\n"
          "    for m in range(M):\n        taken = set()\n        for k in np.argsort(-best_ll[m]):\n"
          "            if choice[m, k] >= 0 and choice[m, k] in taken:\n                choice[m, k] = NEW\n"
          "            taken.add(int(choice[m, k]))\n    return choice"),),
        frozenset({"associate_joint"}), says=r"decide the scan jointly"),
    "conflicts_only_next_to_each_other": Mistake(
        "conflicts looked for between neighbouring observations only (no sort)",
        ((AS, "sorted_taken = np.sort(taken, axis=1)", "sorted_taken = taken"),),
        frozenset({"associate_exclusion", "associate_joint"}), says=r"not next to each other"),
    "assignment_maximises_costs": Mistake(
        "the log-likelihoods, not their negatives, as costs of the assignment",
        ((AS, "cost[:, :C][finite] = -log_lik[m][finite]", "cost[:, :C][finite] = log_lik[m][finite]"),
         (AS, "cost[np.arange(K), C + np.arange(K)] = -new_log_likelihood",
          "cost[np.arange(K), C + np.arange(K)] = new_log_likelihood")),
        frozenset({"associate_joint"}), says=r"one of them should get it"),
    "new_cost_sign": Mistake(
        "the new-landmark cost + log p0 instead of - log p0",
        ((AS, "cost[np.arange(K), C + np.arange(K)] = -new_log_likelihood",
          "cost[np.arange(K), C + np.arange(K)] = new_log_likelihood"),),
        frozenset({"associate_joint"}), says=r"one of them should get it"),
    "one_new_column": Mistake(
        "a single 'new landmark' column shared by all observations",
        ((AS, "cost = np.full((K, C + K), big)", "cost = np.full((K, C + 1), big)"),
         (AS, "cost[np.arange(K), C + np.arange(K)] = -new_log_likelihood", "cost[:, C] = -new_log_likelihood")),
        frozenset({"associate_joint"}), says=r"outside its gate"),
    "new_columns_kept": Mistake(
        "the solver's 'new landmark' columns returned as landmark indices",
        ((AS, "out[rows] = np.where(cols < C, cols, NEW)", "out[rows] = cols"),),
        frozenset({"associate_exclusion", "associate_joint"}), says=r"landmark index 0..N-1 or NEW"),
    # ------------------------------------------------------------------ existence
    "existence_never_decremented": Mistake(
        "misses never counted",
        ((EX, "np.where(in_view, log_odds + miss, log_odds)", "log_odds"),),
        EXISTENCE, says=r"`miss` added"),
    "missed_out_of_view": Mistake(
        "every unobserved landmark counted as missed, in view or not",
        ((EX, "in_view = exists & (z_hat[..., 0] <= view_range) & (np.abs(z_hat[..., 1]) <= 0.5 * fov)", "in_view = exists"),),
        frozenset({"existence_in_view"}), says=r"could not be seen"),
    "full_fov_each_side": Mistake(
        "the field of view on each side of the heading (|bearing| <= fov, not fov / 2)",
        ((EX, "np.abs(z_hat[..., 1]) <= 0.5 * fov", "np.abs(z_hat[..., 1]) <= fov"),),
        frozenset({"existence_in_view"}), says=r"could not be seen"),
    "world_frame_bearing": Mistake(
        "range and bearing from the world origin and axes, not from the particle's pose",
        ((EX, "z_hat = range_bearing(pose[:, None, :], mu)", "z_hat = range_bearing(np.zeros(3), mu)"),),
        frozenset({"existence_in_view"}), says=r"own pose and heading"),
    "hit_and_miss": Mistake(
        "an observed landmark in view gets the hit and the miss",
        ((EX, "log_odds = np.where(observed, log_odds + hit, np.where(in_view, log_odds + miss, log_odds))",
          "log_odds = np.where(observed, log_odds + hit, log_odds)\n    log_odds = np.where(in_view, log_odds + miss, log_odds)"),),
        frozenset({"existence_hit_miss"}), says=r"grow by `hit`"),
    "no_cap": Mistake(
        "log-odds not capped at max_odds",
        ((EX, "log_odds = np.minimum(log_odds, max_odds)", "log_odds = log_odds"),),
        frozenset({"existence_hit_miss"}), says=r"max_odds"),
    "cap_with_maximum": Mistake(
        "np.maximum instead of np.minimum for the cap",
        ((EX, "log_odds = np.minimum(log_odds, max_odds)", "log_odds = np.maximum(log_odds, max_odds)"),),
        EXISTENCE, says=r"grow by `hit`"),
    "removed_odds_kept": Mistake(
        "a removed landmark keeps its (negative) log-odds",
        ((EX, "return np.where(keep, log_odds, 0.0), keep", "return log_odds, keep"),),
        frozenset({"existence_hit_miss"}), says=r"reset to 0"),
    "unmapped_slots_revived": Mistake(
        "keep = log_odds >= remove_below without exists: empty slots become landmarks",
        ((EX, "keep = exists & (log_odds >= remove_below)", "keep = log_odds >= remove_below"),),
        EXISTENCE, says=r"unmapped slot must stay unmapped"),
    "strict_removal": Mistake(
        "< for <=: a landmark exactly at remove_below is removed",
        ((EX, "keep = exists & (log_odds >= remove_below)", "keep = exists & (log_odds > remove_below)"),),
        frozenset({"existence_hit_miss"}), says=r"fall exactly to remove_below"),
    "odds_in_place": Mistake(
        "the log-odds updated in the caller's array",
        ((EX, "log_odds = np.where(observed, log_odds + hit, np.where(in_view, log_odds + miss, log_odds))",
          "log_odds += np.where(observed, hit, np.where(in_view, miss, 0.0))"),),
        frozenset({"existence_hit_miss"}), says=r"changed its input arrays"),
}

#: Correct solutions written another way: plain loops over particles (and observations), other orders.
ALTERNATIVES = {
    "likelihood_per_particle": Alternative(
        "association_log_likelihoods with a loop over particles (each particle's scan and map at once)",
        ((LL, "    nu = innovation(z[None, :, None, :], measurement_model(pose[:, None, None, :], mu[:, None, :, :]))\n"
              "    d2 = mahalanobis2(nu, S_inv[:, None])  # squared Mahalanobis distance\n",
          "    d2 = np.zeros((len(pose), len(z), mu.shape[1]))\n"
          "    for m in range(len(pose)):\n"
          "        nu = innovation(z[:, None, :], measurement_model(pose[m], mu[m])[None])  # (K, N, 2)\n"
          "        d2[m] = mahalanobis2(nu, S_inv[m][None])\n"),),
    ),
    "existence_per_particle": Alternative(
        "update_existence with a loop over particles (each particle's map at once), on new arrays",
        ((EX, "    z_hat = range_bearing(pose[:, None, :], mu)  # (M, N, 2)\n"
              "    in_view = exists & (z_hat[..., 0] <= view_range) & (np.abs(z_hat[..., 1]) <= 0.5 * fov)\n"
              "    log_odds = np.where(observed, log_odds + hit, np.where(in_view, log_odds + miss, log_odds))\n"
              "    log_odds = np.minimum(log_odds, max_odds)\n"
              "    keep = exists & (log_odds >= remove_below)\n"
              "    return np.where(keep, log_odds, 0.0), keep",
          "    new_odds, keep = np.zeros(log_odds.shape), np.zeros(exists.shape, dtype=bool)\n"
          "    for m in range(len(pose)):\n"
          "        r, b = range_bearing(pose[m], mu[m]).T\n"
          "        seen_possible = exists[m] & (r <= view_range) & (np.abs(b) <= fov / 2)\n"
          "        odds = log_odds[m] + np.where(observed[m], hit, np.where(seen_possible, miss, 0.0))\n"
          "        odds = np.minimum(odds, max_odds)\n"
          "        keep[m] = exists[m] & (odds >= remove_below)\n"
          "        new_odds[m] = np.where(keep[m], odds, 0.0)\n"
          "    return new_odds, keep"),),
    ),
    "infinite_costs": Alternative(
        "impossible pairings as infinite costs (the solver never picks them: the new-landmark columns keep it feasible)",
        ((AS, "cost[:, :C][finite] = -log_lik[m][finite]", "cost[:, :C] = -log_lik[m]"),),
    ),
    "likelihood_loop_over_pairs": Alternative(
        "association_log_likelihoods with loops over particles, observations and landmarks",
        ((LL, "    nu = innovation(z[None, :, None, :], measurement_model(pose[:, None, None, :], mu[:, None, :, :]))\n"
              "    d2 = mahalanobis2(nu, S_inv[:, None])  # squared Mahalanobis distance\n",
          "    M, N, K = len(pose), mu.shape[1], len(z)\n"
          "    d2 = np.zeros((M, K, N))\n"
          "    for m in range(M):\n"
          "        for k in range(K):\n"
          "            nu = innovation(z[k], measurement_model(pose[m], mu[m]))  # (N, 2)\n"
          "            for n in range(N):\n"
          "                d2[m, k, n] = nu[n] @ S_inv[m, n] @ nu[n]\n"),),
    ),
    "associate_loop_every_particle": Alternative(
        "associate solving the assignment for every particle, with maximize=True and open new-landmark columns",
        ((AS, "    for m in np.flatnonzero(conflict):", "    for m in range(M):"),
         (AS, "        cost = np.full((K, C + K), big)\n"
              "        finite = np.isfinite(log_lik[m])\n"
              "        cost[:, :C][finite] = -log_lik[m][finite]\n"
              "        cost[np.arange(K), C + np.arange(K)] = -new_log_likelihood\n"
              "        rows, cols = linear_sum_assignment(cost)\n",
          "        gain = np.full((K, C + K), float(new_log_likelihood))\n"
          "        gain[:, :C] = np.where(np.isfinite(log_lik[m]), log_lik[m], -big)\n"
          "        rows, cols = linear_sum_assignment(gain, maximize=True)\n")),
    ),
    "associate_plain_loops": Alternative(
        "associate with loops over particles and observations for the independent choice",
        ((AS, "    best = np.argmax(log_lik, axis=2) if C else np.zeros((M, K), dtype=np.intp)\n"
              "    best_ll = np.take_along_axis(log_lik, best[..., None], axis=2)[..., 0] if C else np.full((M, K), -np.inf)\n"
              "    choice = np.where(best_ll > new_log_likelihood, best, NEW)\n",
          "    choice = np.full((M, K), NEW)\n"
          "    for m in range(M):\n"
          "        for k in range(K):\n"
          "            if C and np.max(log_lik[m, k]) > new_log_likelihood:\n"
          "                choice[m, k] = int(np.argmax(log_lik[m, k]))\n"),),
    ),
    "existence_loop_over_landmarks": Alternative(
        "update_existence with loops over particles and landmarks, on copies",
        ((EX, "    z_hat = range_bearing(pose[:, None, :], mu)  # (M, N, 2)\n"
              "    in_view = exists & (z_hat[..., 0] <= view_range) & (np.abs(z_hat[..., 1]) <= 0.5 * fov)\n"
              "    log_odds = np.where(observed, log_odds + hit, np.where(in_view, log_odds + miss, log_odds))\n"
              "    log_odds = np.minimum(log_odds, max_odds)\n"
              "    keep = exists & (log_odds >= remove_below)\n"
              "    return np.where(keep, log_odds, 0.0), keep",
          "    odds, keep = np.array(log_odds, dtype=float), np.array(exists, dtype=bool)\n"
          "    M, N = keep.shape\n"
          "    for m in range(M):\n"
          "        for n in range(N):\n"
          "            if not exists[m, n]:\n"
          "                continue\n"
          "            r, b = range_bearing(pose[m], mu[m, n])\n"
          "            if observed[m, n]:\n"
          "                odds[m, n] += hit\n"
          "            elif r <= view_range and abs(b) <= fov / 2:\n"
          "                odds[m, n] += miss\n"
          "            odds[m, n] = min(odds[m, n], max_odds)\n"
          "            if odds[m, n] < remove_below:\n"
          "                keep[m, n], odds[m, n] = False, 0.0\n"
          "    return odds, keep"),),
    ),
}
