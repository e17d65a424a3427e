"""Lesson 1 (the basic filter, FastSLAM 1.0): realistic mistakes and correct alternatives.

The student writes ``motion_std``, ``sample_motion``, ``ekf_update``,
``low_variance_resample`` and ``fastslam_step``; the rest is provided. Every
student function has a correct alternative written with a plain Python loop
(over particles, landmarks or pointers): the checks accept it at full marks.
The held-out accuracy test ``filter_accuracy`` needs the built course tree:
``tests/_course_fixtures.py`` grades combined submissions of these mistakes
through nbgrader, this harness skips it.
"""

from __future__ import annotations

import functools

from autograder.checks import lesson1 as hidden
from mistakes import Alternative, LessonHarness, Mistake


@functools.lru_cache(maxsize=1)
def _log():
    """The notebook's recorded run (``data/loop.npz``), synthesised: the self-check of the whole filter needs one."""
    from autograder.lessons import get_lesson
    from autograder.logs import record_log

    _, scenario, seed, *_ = get_lesson("lesson1").public_logs[0]
    return record_log(scenario, seed, "synthetic")


HARNESS = LessonHarness("lesson1", hidden.GRADERS, hidden.TASKS, context=lambda: {"log": _log()},
                        skip=frozenset({"filter_accuracy"}))

_STD = "motion_std"
_SAMPLE = "sample_motion"
_EKF = "ekf_update"
_LVR = "low_variance_resample"
_STEP = "fastslam_step"
_RESAMPLE_LINE = "pose, mu, Sigma, exists = pose[idx], mu[idx], Sigma[idx], exists[idx]"

MISTAKES = {
    # ------------------------------------------------------------ motion_std
    "swapped_alpha": Mistake(
        "alpha3 and alpha4 swapped in the translation's noise",
        ((_STD, "np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2))", "np.sqrt(a4 * t**2 + a3 * (r1**2 + r2**2))"),),
        {"motion_std_values"}, says=r"which alpha goes with which increment"),
    "variances_not_std": Mistake(
        "variances returned instead of standard deviations (no square root)",
        ((_STD, "np.sqrt(a1 * r1**2 + a2 * t**2),\n            np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2)),\n"
                "            np.sqrt(a1 * r2**2 + a2 * t**2),",
          "a1 * r1**2 + a2 * t**2,\n            a3 * t**2 + a4 * (r1**2 + r2**2),\n            a1 * r2**2 + a2 * t**2,"),),
        {"motion_std_values"}, says=r"look like variances"),
    "rot2_noise_from_rot1": Mistake(
        "the second rotation's noise computed from the first rotation (copy-paste)",
        ((_STD, "np.sqrt(a1 * r2**2 + a2 * t**2),", "np.sqrt(a1 * r1**2 + a2 * t**2),"),),
        {"motion_std_values"}, says=r"which alpha goes with which increment"),
    # --------------------------------------------------------- sample_motion
    "shared_noise": Mistake(
        "one noise draw shared by all particles",
        ((_SAMPLE, "rng.standard_normal(pose.shape)", "rng.standard_normal(3)"),),
        {"sample_motion_distribution"}, says=r"moved \(almost\) identically"),
    "noise_scaled_by_variance": Mistake(
        "the noise scaled by the variance motion_std**2 instead of the standard deviation",
        ((_SAMPLE, "motion_std(u, alpha) * rng", "motion_std(u, alpha) ** 2 * rng"),),
        {"sample_motion_distribution"}, says=r"standard deviations motion_std\(u, alpha\)"),
    "noise_added_to_the_pose": Mistake(
        "the noise added to the moved pose instead of to the odometry increments",
        ((_SAMPLE, "noisy = u + motion_std(u, alpha) * rng.standard_normal(pose.shape)\n    return apply_motion(pose, noisy)",
          "noise = motion_std(u, alpha) * rng.standard_normal(pose.shape)\n    return apply_motion(pose, u) + noise"),),
        {"sample_motion_distribution"}, says=r"add that noise to u|headings should be wrapped"),
    "global_random_state": Mistake(
        "noise drawn from np.random instead of the generator argument",
        ((_SAMPLE, "rng.standard_normal(pose.shape)", "np.random.standard_normal(pose.shape)"),),
        {"sample_motion_independent"}, says=r"draw all randomness from the `rng` argument"),
    "pose_changed_in_place": Mistake(
        "the input poses overwritten in place",
        ((_SAMPLE, "    return apply_motion(pose, noisy)", "    pose[:] = apply_motion(pose, noisy)\n    return pose"),),
        {"sample_motion_independent"}, says=r"changed its input arrays"),
    "same_noise_for_all_increments": Mistake(
        "one noise number per particle used for all three increments",
        ((_SAMPLE, "rng.standard_normal(pose.shape)", "rng.standard_normal((pose.shape[0], 1))"),),
        {"sample_motion_distribution"}, says=r"drawn independently of each other"),
    # ------------------------------------------------------------ ekf_update
    "unwrapped_bearing": Mistake(
        "the bearing innovation not wrapped to [-pi, pi)",
        ((_EKF, "nu[..., 1] = wrap_angle(nu[..., 1])\n    mu_new", "mu_new"),),
        {"ekf_update_wrap"}, says=r"innovation must be wrapped to \[-pi, pi\)"),
    "innovation_sign": Mistake(
        "the innovation as predicted minus measured (z_hat - z)",
        ((_EKF, "nu = np.asarray(z, dtype=float) - z_hat", "nu = z_hat - np.asarray(z, dtype=float)"),),
        {"ekf_update_mean"}, says=r"innovation is z - z_hat"),
    "jacobian_not_transposed": Mistake(
        "H used where H^T belongs (S = H Sigma H + Q, K = Sigma H S^-1)",
        ((_EKF, "Ht = np.swapaxes(H, -1, -2).copy()", "Ht = H.copy()"),),
        {"ekf_update_mean", "ekf_update_cov", "ekf_update_likelihood"}, says=r"not the Kalman update"),
    "covariance_order_swapped": Mistake(
        "the innovation covariance in the wrong order (H^T Sigma H instead of H Sigma H^T)",
        ((_EKF, "S = H @ Sigma_Ht + Q", "S = Ht @ Sigma @ H + Q"),),
        {"ekf_update_mean", "ekf_update_cov", "ekf_update_likelihood"}, says=r"not the Kalman update"),
    "gain_without_inverse": Mistake(
        "the Kalman gain multiplied by S instead of its inverse",
        ((_EKF, "K = Sigma_Ht @ S_inv", "K = Sigma_Ht @ S"),),
        {"ekf_update_mean", "ekf_update_cov"}, says=r"not the Kalman update|Sigma grew|not positive definite"),
    "covariance_grows": Mistake(
        "the covariance update with the wrong sign (Sigma + K S K^T)",
        ((_EKF, "Sigma_new = Sigma - K @ (S @ np.swapaxes(K, -1, -2))", "Sigma_new = Sigma + K @ (S @ np.swapaxes(K, -1, -2))"),),
        {"ekf_update_cov"}, says=r"Sigma grew"),
    "non_symmetric_covariance": Mistake(
        "K S K without the transpose, not symmetrised",
        ((_EKF, "Sigma_new = Sigma - K @ (S @ np.swapaxes(K, -1, -2))\n    Sigma_new = 0.5 * (Sigma_new + np.swapaxes(Sigma_new, -1, -2))",
          "Sigma_new = Sigma - K @ (S @ K)"),),
        {"ekf_update_cov"}, says=r"not symmetric"),
    "missing_log_2pi": Mistake(
        "the Gaussian's normalisation -log(2 pi) left out",
        ((_EKF, "log_lik = -0.5 * d2 - 0.5 * np.log(det_S) - np.log(2.0 * np.pi)", "log_lik = -0.5 * d2 - 0.5 * np.log(det_S)"),),
        {"ekf_update_likelihood"}, says=r"-log\(2 pi\)"),
    "likelihood_not_log": Mistake(
        "the likelihood returned instead of its logarithm",
        ((_EKF, "log_lik = -0.5 * d2 - 0.5 * np.log(det_S) - np.log(2.0 * np.pi)",
          "log_lik = np.exp(-0.5 * d2) / (2.0 * np.pi * np.sqrt(det_S))"),),
        {"ekf_update_likelihood"}, says=r"density .* itself"),
    "log_det_without_half": Mistake(
        "-log(det S) instead of -log(det S) / 2 in the log-likelihood",
        ((_EKF, "- 0.5 * np.log(det_S) -", "- np.log(det_S) -"),),
        {"ekf_update_likelihood"}, says=r"log\(det S\) term"),
    "mahalanobis_without_half": Mistake(
        "the squared Mahalanobis distance not halved in the log-likelihood",
        ((_EKF, "log_lik = -0.5 * d2", "log_lik = -d2"),),
        {"ekf_update_likelihood"}, says=r"not log N\(z; z_hat, S\)"),
    "mean_changed_in_place": Mistake(
        "the landmark means updated in place (mu += ...)",
        ((_EKF, "mu_new = mu + (K @ nu[..., None])[..., 0]", "mu += (K @ nu[..., None])[..., 0]\n    mu_new = mu"),),
        {"ekf_update_mean"}, says=r"changed its input arrays"),
    # ------------------------------------------------- low_variance_resample
    "resampling_ignores_weights": Mistake(
        "random indices that ignore the weights",
        ((_LVR, 'return np.searchsorted(cumulative, pointers, side="right").astype(np.intp)', "return np.sort(rng.integers(0, M, M))"),),
        {"resample_basic", "resample_follows_weights", "resample_low_variance"}, says=r"every pick should be particle 1"),
    "multinomial_resampling": Mistake(
        "M independent pointers (multinomial resampling) instead of equally spaced ones",
        ((_LVR, "pointers = (rng.uniform(0.0, 1.0 / M) + np.arange(M) / M)", "pointers = np.sort(rng.uniform(0.0, 1.0, M))"),),
        {"resample_basic", "resample_low_variance"}, says=r"floor\(M w\) or ceil\(M w\)"),
    "pointers_start_at_one_over_m": Mistake(
        "pointers r + i/M for i = 1..M (off by one: the last pointer passes 1)",
        ((_LVR, "np.arange(M) / M)", "np.arange(1, M + 1) / M)"),),
        {"resample_basic", "resample_follows_weights", "resample_low_variance"}, says=r"all of them must lie in \[0, 1\)"),
    "start_drawn_from_zero_to_one": Mistake(
        "the random start drawn from U[0, 1) instead of U[0, 1/M)",
        ((_LVR, "rng.uniform(0.0, 1.0 / M)", "rng.uniform(0.0, 1.0)"),),
        {"resample_basic", "resample_follows_weights", "resample_low_variance"}, says=r"all of them must lie in \[0, 1\)"),
    "weights_not_normalised": Mistake(
        "exp(log_w) used as probabilities without normalising",
        ((_LVR, "w = np.exp(normalize_log_weights(log_w))", "w = np.exp(log_w)"),),
        {"resample_basic", "resample_follows_weights"}, says=r"unnormalised log-weights"),
    # --------------------------------------------------------- fastslam_step
    "weights_overwritten": Mistake(
        "the old weights replaced by this step's likelihood",
        ((_STEP, "log_w = log_w + log_lik", "log_w = log_lik"),),
        {"step_weights"}, says=r"forget the old ones"),
    "log_weights_multiplied": Mistake(
        "log-weights multiplied by the log-likelihood instead of added",
        ((_STEP, "log_w = log_w + log_lik", "log_w = log_w * log_lik"),),
        {"step_weights"}, says=r"not log_w \* log_lik"),
    "likelihood_subtracted": Mistake(
        "the log-likelihood subtracted from the log-weights",
        ((_STEP, "log_w = log_w + log_lik", "log_w = log_w - log_lik"),),
        {"step_weights"}, says=r"do not subtract it"),
    "weights_not_normalised_in_step": Mistake(
        "the log-weights not normalised after the update",
        ((_STEP, "    log_w = normalize_log_weights(log_w)\n", ""),),
        {"step_weights"}, says=r"normalised log-weights"),
    "map_not_written_back": Mistake(
        "the updated landmarks not written back into the particles' maps",
        ((_STEP, "mu[:, slots], Sigma[:, slots], exists[:, slots] = mu_k, Sigma_k, True", "exists[:, slots] = True"),),
        {"step_map"}, says=r"write update_landmarks' results back"),
    "exists_not_set": Mistake(
        "the observed landmarks not marked as mapped",
        ((_STEP, "mu[:, slots], Sigma[:, slots], exists[:, slots] = mu_k, Sigma_k, True", "mu[:, slots], Sigma[:, slots] = mu_k, Sigma_k"),),
        {"step_map"}, says=r"exactly those should exist"),
    "inputs_changed_in_place": Mistake(
        "the map arrays changed in place (no copy before writing into them)",
        ((_STEP, "    mu, Sigma, exists = mu.copy(), Sigma.copy(), exists.copy()\n", ""),),
        {"step_map"}, says=r"changed its input arrays"),
    "weights_not_reset": Mistake(
        "the weights kept after resampling instead of reset to 1/M",
        ((_STEP, "        log_w = np.full(M, -np.log(M))\n", ""),),
        {"step_resampling"}, says=r"all weights are equal"),
    "map_not_resampled": Mistake(
        "only the poses resampled, not the maps with them",
        ((_STEP, _RESAMPLE_LINE, "pose = pose[idx]"),),
        {"step_resampling"}, says=r"pose together with its own map"),
    "always_resampling": Mistake(
        "resampling in every step, whatever N_eff (even with resample_threshold 0, which the weight and map tests use)",
        ((_STEP, "if n_eff < resample_threshold * M:", "if True:"),),
        {"step_weights", "step_map", "step_resampling"}, says=r"resampled (with resample_threshold = 0|while N_eff was above)"),
    "threshold_not_times_m": Mistake(
        "N_eff compared with the threshold fraction instead of the threshold times M",
        ((_STEP, "if n_eff < resample_threshold * M:", "if n_eff < resample_threshold:"),),
        {"step_resampling"}, says=r"it should resample"),
}

_ALT_EDITS = {
    "motion_std_loop": ("motion_std written with a loop over the rows of u", ((_STD, """    r1, t, r2 = u[..., 0], u[..., 1], u[..., 2]
    return np.stack(
        [
            np.sqrt(a1 * r1**2 + a2 * t**2),
            np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2)),
            np.sqrt(a1 * r2**2 + a2 * t**2),
        ],
        axis=-1,
    )""", """    out = np.empty(u.shape)
    for i in np.ndindex(u.shape[:-1]):
        r1, t, r2 = u[i]
        out[i] = [np.sqrt(a1 * r1**2 + a2 * t**2), np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2)),
                  np.sqrt(a1 * r2**2 + a2 * t**2)]
    return out"""),)),
    "sample_motion_loop_over_particles": ("sample_motion written with a loop over particles", ((_SAMPLE, """    noisy = u + motion_std(u, alpha) * rng.standard_normal(pose.shape)
    return apply_motion(pose, noisy)""", """    sigma = motion_std(u, alpha)
    out = np.empty_like(pose)
    for m in range(len(pose)):
        noisy = u + sigma * rng.standard_normal(3)
        out[m] = apply_motion(pose[m], noisy)
    return out"""),)),
    "ekf_update_loop_over_landmarks": ("ekf_update written for one landmark at a time, in a loop over the stack", ((_EKF, """    Q = np.asarray(Q, dtype=float)
    z_hat = range_bearing(pose, mu)""", """    Q = np.asarray(Q, dtype=float)
    lead = np.broadcast_shapes(np.shape(mu)[:-1], np.shape(pose)[:-1], np.shape(z)[:-1])
    if gate is None:
        mu_b, Sigma_b = np.broadcast_to(mu, lead + (2,)), np.broadcast_to(Sigma, lead + (2, 2))
        pose_b, z_b = np.broadcast_to(pose, lead + (3,)), np.broadcast_to(z, lead + (2,))
        mu_new, Sigma_new, log_lik = np.empty(lead + (2,)), np.empty(lead + (2, 2)), np.empty(lead)
        for i in np.ndindex(lead):
            m, P = mu_b[i], Sigma_b[i]
            H = measurement_jacobians(pose_b[i], m)[0]
            S = H @ P @ H.T + Q
            S_inv = np.linalg.inv(S)
            K = P @ H.T @ S_inv
            nu = z_b[i] - range_bearing(pose_b[i], m)
            nu[1] = wrap_angle(nu[1])
            mu_new[i] = m + K @ nu
            P_new = (np.eye(2) - K @ H) @ P
            Sigma_new[i] = 0.5 * (P_new + P_new.T)
            log_lik[i] = -0.5 * nu @ S_inv @ nu - 0.5 * np.log(np.linalg.det(S)) - np.log(2 * np.pi)
        return mu_new, Sigma_new, log_lik
    z_hat = range_bearing(pose, mu)"""),)),
    "resample_pointer_loop": ("low_variance_resample as the pointer walk of Probabilistic Robotics, table 4.4", ((_LVR, """    pointers = (rng.uniform(0.0, 1.0 / M) + np.arange(M) / M)
    cumulative = np.cumsum(w)
    cumulative[-1] = 1.0  # guard against round-off leaving the last pointer unmatched
    return np.searchsorted(cumulative, pointers, side="right").astype(np.intp)""", """    r = rng.uniform(0.0, 1.0 / M)
    idx = []
    c, i = w[0], 0
    for m in range(M):
        pointer = r + m / M
        while pointer > c and i < M - 1:
            i += 1
            c += w[i]
        idx.append(i)
    return np.array(idx)"""),)),
    "step_loop_over_particles_and_observations": ("fastslam_step with loops over particles and observations, landmark_init and ekf_update per landmark", ((_STEP, """    if len(slots):
        mu_k, Sigma_k, log_lik = update_landmarks(pose, mu[:, slots], Sigma[:, slots], exists[:, slots], z, Q, gate, tail)
        mu[:, slots], Sigma[:, slots], exists[:, slots] = mu_k, Sigma_k, True
        log_w = log_w + log_lik  # weights multiply: log-weights add""", """    log_w = np.array(log_w, dtype=float)
    for m in range(len(pose)):
        for k, n in enumerate(slots):
            if exists[m, n]:
                mu[m, n], Sigma[m, n], ll = ekf_update(mu[m, n], Sigma[m, n], pose[m], z[k], Q)
                log_w[m] += ll
            else:
                mu[m, n], Sigma[m, n] = landmark_init(pose[m], z[k], Q)
                exists[m, n] = True"""), (_STEP, _RESAMPLE_LINE, """pose, mu, Sigma, exists = (np.array([a[i] for i in idx]) for a in (pose, mu, Sigma, exists))"""))),
}

ALTERNATIVES = {name: Alternative(what, edits) for name, (what, edits) in _ALT_EDITS.items()}
