# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lesson 3: Data association (unknown correspondences, clutter and ambiguity)
#
# In lesson 1 every measurement came with the id of the landmark it belonged to. Real sensors do not
# say which landmark they saw: a laser sees *a* tree, a camera *a* corner. Worse, some detections are
# **clutter** (a pedestrian, a reflection, a bush), some real landmarks are **missed**, and some
# landmarks stand so close together that a measurement could belong to either.
#
# The filter must then decide, for every observation, which landmark it came from, or whether it is
# a new one: **data association**. One wrong decision corrupts the map and, through the map, the pose.
#
# FastSLAM has an elegant answer (Montemerlo et al. 2002; Nieto, Guivant, Nebot 2003): **every particle
# decides for itself**, given its own pose and its own map. A particle that makes a wrong decision
# explains the following measurements badly, loses weight and dies out at the next resampling;
# the particles that decided right survive. The filter thus keeps several association hypotheses at
# once, for free.
#
# You implement three functions, one at a time (about 40 lines in all):
# 1. the **likelihood** of every observation against every landmark of every particle, with the
#    **Mahalanobis distance** and a **gate**;
# 2. the **decision**: the most likely landmark, or a **new landmark** when none is likely enough,
#    each landmark used at most once per scan (**mutual exclusion**);
# 3. the **existence estimate** that removes landmarks created by clutter.
#
# The **filter step** that puts them together on top of lesson 1's pieces is provided (step 4: read
# it); you then run your filter in the ambiguous PyBullet world and look at *which particle believed what*.
#
# **Time:** about 90 minutes for the graded part: three functions (about 40 lines, 12 points) and
# three short questions (3 points, graded by hand). The closing experiment and "Going further" are
# optional.
#
# The notebook works like lesson 1: a task, a self-check (`[ok]`), a picture, graded cells.
# A plain Python loop over the particles is a fine way to write every task (the checks accept it);
# inside it, let NumPy work on all observations and landmarks of the particle at once: the filter
# calls each function at every step, and Python loops over every single pair make a run of the
# filter minutes long.
#
# ### Notation (as in lesson 1, plus)
# | symbol | meaning | array |
# |---|---|---|
# | $\nu = z - \hat z$ | innovation (bearing wrapped) | `nu (..., 2)` |
# | $S = H \Sigma H^T + Q$ | innovation covariance | `S (..., 2, 2)` |
# | $d^2 = \nu^T S^{-1} \nu$ | squared Mahalanobis distance | `d2 (M, K, N)` |
# | $\gamma$ | gate on $d^2$ | `gate` |
# | $p_0$ | new-landmark likelihood (threshold) | `new_log_likelihood` ($\log p_0$) |
# | $\ell$ | a landmark's existence log-odds | `log_odds (M, N)` |
# | | the slot each particle gave each observation | `slots (M, K)` |
#
# With unknown association the map slots are **each particle's own**: slot 3 of particle 0 and slot 3
# of particle 1 may hold different landmarks.

# %%
import numpy as np
import matplotlib.pyplot as plt
from dataclasses import dataclass, replace
from typing import Callable

from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from sim.course.checks import lesson3 as checks3
from sim.course import checks
from sim.course.association_plots import (plot_association_panels, plot_association_regions, plot_association_run,
                                          plot_existence_history, plot_new_landmark_regions, plot_scan_overview)
from sim.geometry import apply_motion, point_from_range_bearing, range_bearing, wrap_angle
from sim.linalg import inv2
from sim.log import Log, load_log
from sim.metrics import association_metrics, ate, map_error, particle_mean_cov
from sim.course.notebook import demo, grading
from sim.plotting import new_figure

NEW = -1  # the association of an observation that starts a new landmark

log = load_log("data/ambiguous.npz")
print(f"{log.source}: {log.n_steps} steps, {log.n_observations} observations, "
      f"{np.mean(log.obs_id < 0):.0%} of them clutter, {len(log.landmark_id)} landmarks")
print(f"sensor: range {log.max_range:g} m, field of view {np.degrees(log.fov):.0f} deg, Q = diag", np.diag(log.Q))

# %% [markdown]
# **The ambiguous world.** Most posts stand in close pairs (0.6 to 1.5 m apart: 16 pairs and a few single
# posts) along the robot's two laps. The sensor misses a post in view 15 % of the time and reports about
# 1.5 false detections per scan. Left: every
# observation placed where it was made from the *true* pose, coloured by what it really was; this
# is information the filter does **not** get (the recorded ids are for grading and plots only).
# Right: a close-up of one scan.

# %%
fig, axes = new_figure(1, 2, figsize=(12, 5))
plot_scan_overview(axes, log, int(np.argmax(np.diff(log.obs_index))))  # right: the busiest scan
plt.show()

# %% [markdown]
# ### Lesson 1's pieces, provided
#
# The filter step at the end of this lesson is lesson 1's, with association added. The cell below
# holds lesson 1's reference functions (motion sampling, landmark EKF, weights, resampling), so that
# everything works even if your lesson 1 had a bug. Read it, run it, do not change it.

# %% kind="provided" grade_id="provided_lesson1" source="solutions.models.motion_std solutions.models.sample_motion solutions.models.measurement_jacobians solutions.models.measurement_model solutions.models.innovation solutions.models.mahalanobis2 solutions.models.landmark_init solutions.models.ekf_update solutions.models.update_landmarks solutions.models.normalize_log_weights solutions.models.effective_sample_size solutions.models.low_variance_resample"
# Lesson 1's reference functions (provided).

# %% [markdown]
# ### The settings, provided
#
# The settings of this lesson's filter are the kit's own (the reference filter `solutions.fastslam`
# uses the same classes, with the same defaults): `AssociationConfig` for the association (the gate,
# the new-landmark threshold, mutual exclusion; the other fields are the kit filter's refinements,
# unused here) and `ExistenceConfig` for the existence estimate of step 3. `chi2_gate` turns a
# probability into a gate (step 1). The cell also holds `make_room`, which grows the map arrays
# (step 4).

# %% kind="provided" grade_id="provided_lesson3" source="solutions.association.chi2_gate solutions.association.AssociationConfig solutions.association.ExistenceConfig solutions.lesson3.make_room"
# The settings of the filter, and the growth of the map arrays (provided).

# %%
da, existence = AssociationConfig(), ExistenceConfig()
print(da)
print(existence)

# %% [markdown]
# ## Step 1: How likely is an observation to come from a landmark?
#
# A particle with pose $x$ has mapped landmark $n$ with mean $\mu_n$ and covariance $\Sigma_n$. If an
# observation $z$ came from that landmark, it would be distributed like the EKF's *predicted
# measurement* (lesson 1, step 4):
#
# $$ z \sim \mathcal N\big(\hat z_n,\ S_n\big), \qquad \hat z_n = h(x, \mu_n), \qquad
#    S_n = H_n \Sigma_n H_n^T + Q, \qquad H_n = \frac{\partial h}{\partial \mu}(x, \mu_n) . $$
#
# So the likelihood of the pairing is the Gaussian density
#
# $$ \log p(z \mid n) = -\tfrac12 d_n^2 - \tfrac12 \log\det S_n - \log 2\pi , \qquad
#    d_n^2 = \nu_n^T S_n^{-1} \nu_n, \quad \nu_n = z - \hat z_n \ \text{(bearing wrapped)} . $$
#
# $d_n^2$ is the **squared Mahalanobis distance**: the distance measured in standard deviations of
# $S_n$. Plain Euclidean distance in $(r, \phi)$ adds metres to radians (0.05 rad of bearing is half a
# metre sideways at 10 m, but would count like 5 cm of range), and it ignores how well each landmark
# is known: an uncertain landmark may be farther away and still be the more likely one.
#
# **Gating.** If $z$ really came from landmark $n$, $d_n^2$ is $\chi^2$-distributed with 2 degrees of
# freedom: $d^2 > 13.8$ (`chi2_gate(0.999)`, the default `da.gate`) happens in only 0.1 % of the cases.
# Pairs beyond such a **gate** $\gamma$ are treated as impossible: their log-likelihood is $-\infty$. This
# saves work and protects against absurd pairings.
#
# **Task 1.** Implement `association_log_likelihoods`: for every particle $m$, observation $k$ and
# map slot $n$ return $\log p(z_k \mid n)$ and $d^2$, shape `(M, K, N)`. Unmapped slots
# (`exists` False) hold garbage: they get $-\infty$ and $d^2 = \infty$, without warnings or NaN (replace
# their mean by any harmless point first). A loop over the particles is fine; to let broadcasting do
# the loops instead: `pose[:, None, None, :]` is `(M, 1, 1, 3)`, `mu[:, None, :, :]` is `(M, 1, N, 2)`,
# `z[None, :, None, :]` is `(1, K, 1, 2)`.
# Lesson 1's pieces do the algebra: `measurement_model` ($\hat z$), `measurement_jacobians` ($H$),
# `innovation(z, z_hat)` ($\nu$, bearing wrapped), `inv2(S)` ($S^{-1}$ and $\det S$) and
# `mahalanobis2(nu, S_inv)` ($\nu^T S^{-1} \nu$ for stacks). Leave `pose_cov` alone: the kit's
# FastSLAM 2.0 (session 5) uses it, the checks of this lesson never pass it.

# %% kind="solution" grade_id="association_log_likelihoods" source="solutions.association.association_log_likelihoods"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks3.check_association_log_likelihoods, association_log_likelihoods, gate=da.gate)

# %% [markdown]
# **Mahalanobis against Euclidean.** Two mapped landmarks 1.2 m apart: a well-known one (small
# ellipse) and an uncertain one (large ellipse). Every point of the plane is coloured by the landmark
# that *your* likelihood prefers for an observation there (white: outside both gates). The boundary
# is not the perpendicular bisector of the two landmarks: the uncertain landmark claims more space.

# %%
with demo("association_log_likelihoods", association_log_likelihoods):
    Q_demo = np.diag([0.1**2, 0.02**2])
    lm = np.array([[[5.0, -0.6], [5.0, 0.6]]])
    Sig = np.array([[np.eye(2) * 0.02**2, np.diag([0.3**2, 0.5**2])]])
    gx, gy = np.meshgrid(np.linspace(3.5, 6.5, 121), np.linspace(-1.8, 2.2, 161))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    z_grid = range_bearing(np.zeros(3), pts)
    ll_grid, _ = association_log_likelihoods(np.zeros((1, 3)), lm, Sig, np.ones((1, 2), bool), z_grid, Q_demo, da.gate)
    pick = np.where(np.isfinite(ll_grid[0]).any(axis=1), np.argmax(ll_grid[0], axis=1), -1).reshape(gx.shape)
    fig, ax = new_figure(figsize=(6, 5))
    plot_association_regions(ax, gx, gy, pick, lm[0], Sig[0])
    plt.show()

# %% kind="tests" grade_id="likelihood_values" points=1
# Graded: log-likelihoods and Mahalanobis distances for random particles, maps and scans (1 point).

# %% kind="tests" grade_id="likelihood_mahalanobis" points=1
# Graded: a measurement between two landmarks of different uncertainty goes where the likelihood says (1 point).

# %% kind="tests" grade_id="likelihood_gate" points=1
# Graded: pairs outside the gate and unmapped slots are impossible, the others are not (1 point).

# %% kind="tests" grade_id="likelihood_wrap" points=1
# Graded: landmarks behind the robot, where bearings cross +-pi (1 point).

# %% [markdown]
# ## Step 2: The decision: a known landmark, or a new one?
#
# Each particle now picks, for each observation, the landmark with the largest likelihood
# (**maximum likelihood** association). Two more rules make this work:
#
# * **The new-landmark threshold.** An observation far from every mapped landmark (all $-\infty$ after
#   the gate), or whose best likelihood is below a threshold $p_0$, starts a **new landmark**. The
#   particle's weight is multiplied by $p_0$ for it: "an unexplained observation is as likely as $p_0$".
#   With $p_0$ too small the filter merges distinct landmarks; with $p_0$ too large it maps one landmark
#   many times.
# * **Mutual exclusion.** One landmark produces at most one detection per scan. When two observations
#   of a scan want the same landmark, deciding one by one is wrong; the best **joint** decision
#   maximises the product of the likelihoods (each new landmark counting $p_0$):
#
# $$ \max_{\text{assignments}} \ \prod_k p(z_k \mid n_k), \qquad n_k \ne n_j \text{ for } k \ne j \text{ (except "new")} . $$
#
# This is an **assignment problem**: with a cost matrix of $-\log p$ (rows: observations; columns:
# the landmarks plus one "new landmark" column per observation, cost $-\log p_0$ on its own row and
# impossible elsewhere), `scipy.optimize.linear_sum_assignment(cost)` finds the optimum. An impossible
# pair may cost `np.inf` (the solver never picks it; the "new landmark" columns always leave a possible
# assignment) or a large finite cost such as `1e6`; a NaN cost is an error.
#
# **Task 2.** Implement `associate(log_lik, new_log_likelihood, mutual_exclusion=True)`: for every
# particle and observation, the chosen slot or `NEW` (-1), shape `(M, K)`. A Python loop over the
# particles is fine here (the likelihoods are already computed for all of them at once); the fast
# reference solves the assignment only for particles where two observations want the same landmark.

# %% kind="solution" grade_id="associate" source="solutions.association.associate"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks3.check_associate, associate)

# %% [markdown]
# **Your decisions around a pair of landmarks.** One observation somewhere near two mapped posts 1 m
# apart: which landmark does your `associate` choose, for three thresholds $p_0$? Grey: a new landmark.
# A larger $p_0$ shrinks the region in which the particle trusts its map.

# %%
with demo("association_log_likelihoods and associate", association_log_likelihoods, associate):
    lm = np.array([[[6.0, -0.5], [6.0, 0.5]]])
    Sig = np.tile(np.eye(2) * 0.1**2, (1, 2, 1, 1))
    gx, gy = np.meshgrid(np.linspace(4.5, 7.5, 121), np.linspace(-1.6, 1.6, 129))
    z_grid = range_bearing(np.zeros(3), np.column_stack([gx.ravel(), gy.ravel()]))
    ll_grid, _ = association_log_likelihoods(np.zeros((1, 3)), lm, Sig, np.ones((1, 2), bool), z_grid, Q_demo, da.gate)
    log_p0s = (-12.0, -4.0, 0.0)
    # every grid point on its own: one "scan" of one observation each
    picks = [associate(ll_grid.reshape(-1, 1, 2), lp0)[:, 0].reshape(gx.shape) for lp0 in log_p0s]
    fig, axes = new_figure(1, 3, figsize=(12, 4))
    plot_new_landmark_regions(axes, gx, gy, picks, lm[0], log_p0s)
    plt.show()

# %% kind="tests" grade_id="associate_threshold" points=1
# Graded: the most likely landmark, or a new one below the threshold, on random likelihoods (1 point).

# %% kind="tests" grade_id="associate_exclusion" points=1
# Graded: no landmark is used twice in a scan; observations without conflict keep their choice (1 point).

# %% kind="tests" grade_id="associate_joint" points=1
# Graded: the joint decision maximises the product of likelihoods, checked against all possibilities (1 point).

# %% [markdown]
# ## Step 3: Clutter and the existence estimate
#
# Every clutter detection that is far from the map starts a new landmark: after a few minutes a
# particle's map is full of phantoms. They cost time, and worse, later observations may associate
# with them. But a phantom is seen once, while a real landmark is seen again and again whenever the
# robot passes. So each particle keeps, for each of its landmarks, the **log-odds** that it exists:
#
# $$ \ell \leftarrow \ell + \begin{cases} \ell_{hit} > 0 & \text{observed in this scan} \\
#    \ell_{miss} < 0 & \text{in view (within range and field of view) but not observed} \\
#    0 & \text{out of view: no evidence either way} \end{cases} $$
#
# A new landmark starts at $\ell = 0$ and gets its first hit at once. The log-odds are capped at
# $\ell_{max}$ (`max_odds`: a landmark that really disappears is then forgotten in bounded time), and a
# landmark whose log-odds fall below `remove_below` is **removed** from the particle's map. With the
# settings' $\ell_{hit} = 1$, $\ell_{miss} = -0.25$: a phantom seen once is gone after five scans in view;
# a real post detected with probability $0.85$ gains $0.85 \cdot 1 - 0.15 \cdot 0.25 \approx 0.8$ per scan.
#
# "In view" means: the landmark's predicted range is at most `view_range` and its predicted bearing
# within $\pm$ `fov`/2. The filter passes a view range a bit below the sensor's maximum range
# (`existence.range_fraction` of it): near the limit, a real landmark that the particle places slightly
# too close would count as missed.
#
# **Task 3.** Implement `update_existence`. Return new arrays: the updated log-odds, and `exists`
# without the removed landmarks (their log-odds reset to 0).

# %% kind="solution" grade_id="update_existence" source="solutions.association.update_existence"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks3.check_update_existence, update_existence)

# %% [markdown]
# **Your existence estimate at work.** A robot stands still in front of a real post (detected in
# 85 % of the scans) and of a phantom seen in a single scan. Both start at $\ell = 0$ with a hit.

# %%
with demo("update_existence", update_existence):
    rng = np.random.default_rng(7)
    mu_e = np.array([[[5.0, 1.0], [4.0, -1.5]]])
    ex_e, lo_e = np.array([[True, True]]), np.zeros((1, 2))
    history = []
    for k in range(40):
        seen = np.array([[rng.random() < 0.85, k == 0]])
        lo_e, ex_e = update_existence(np.zeros((1, 3)), mu_e, ex_e, lo_e, seen & ex_e, 9.0, np.pi, existence.hit,
                                      existence.miss, existence.remove_below, existence.max_odds)
        history.append(np.where(ex_e[0], lo_e[0], np.nan))
    history = np.array(history)
    fig, ax = new_figure(figsize=(6, 3.5))
    plot_existence_history(ax, history, existence.remove_below, ["real post (p = 0.85)", "phantom (seen once)"])
    plt.show()

# %% kind="tests" grade_id="existence_hit_miss" points=1
# Graded: hits, misses and the cap on random maps (1 point).

# %% kind="tests" grade_id="existence_in_view" points=1
# Graded: only landmarks in range and field of view can be missed (1 point).

# %% kind="tests" grade_id="existence_clutter_removed" points=1
# Graded: over a sequence of scans, landmarks created by clutter are removed while real ones stay (1 point).

# %% [markdown]
# ## Step 4: The filter step with unknown association (provided)
#
# The cell below puts your three functions together: one step of FastSLAM 1.0 with unknown
# association, for the scan `z (K, 2)`. Read it, run it, do not change it; it does:
# 1. sample every particle's new pose (`sample_motion`);
# 2. make sure every particle has at least $K$ free slots (`make_room`, provided above);
# 3. your `association_log_likelihoods` against each particle's own map, then your `associate`
#    (settings `da`);
# 4. observations that start a new landmark get the particle's **free slots** (`exists` False), in
#    order: `np.argsort(exists, axis=1, kind="stable")` lists each particle's free slots first;
# 5. gather each particle's chosen slots (`mu[rows, slots]` with `rows = np.arange(M)[:, None]`),
#    `update_landmarks` (lesson 1: initialises the new ones, EKF-updates the others), write them back;
#    the new landmarks exist now, with log-odds 0;
# 6. the weight factor: the matches' log-likelihoods (from `update_landmarks`) plus $\log p_0$ for
#    every new landmark; add it to `log_w` and normalise;
# 7. your `update_existence` with the slots observed in this scan (settings `existence`, the view range
#    `existence.range_fraction * max_range`, the field of view `fov`).
#
# It returns the new particle set and `slots (M, K)`, the slot each particle gave each observation.
# Resampling stays in the loop (`run_filter`, also provided): it is lesson 1's `run_filter` with the
# existence log-odds and each particle's association history `assoc (M, K_total)` carried along
# (and resampled).

# %% kind="provided" grade_id="provided_step" source="solutions.lesson3.fastslam_step_unknown solutions.lesson3.run_filter"
# The filter step and its loop (provided).

# %% kind="tests" grade_id="filter_accuracy" points=2
# Graded (task 2): this filter with your associate on held-out recordings of the ambiguous world: association and trajectory accuracy (2 points).

# %% [markdown]
# ## Your filter in the ambiguous world
#
# 30 particles, the ids of the log ignored. We score every association decision of the best particle
# against the truth: **correct**, **wrong** (another landmark's slot), or a **duplicate** new landmark
# (see `sim.metrics.association_metrics`). The reported map holds the landmarks the particle is
# confident about ($\ell \ge$ `existence.confirm`).

# %%
result = None
if not grading():  # the grader runs your filter on other recordings
    with demo("the filter with your association_log_likelihoods, associate and update_existence",
              association_log_likelihoods, associate, update_existence, seconds=60):
        result = run_filter(log, 30, np.random.default_rng(0), da, existence)
        estimate, n_eff, (pose_T, log_w_T, mu_T, Sigma_T, exists_T, odds_T), assoc = result
        best = int(np.argmax(log_w_T))
        confident = exists_T[best] & (odds_T[best] >= existence.confirm)
        am = association_metrics(log.obs_id, assoc[best])
        err, err_dr = ate(estimate, log.truth).rmse_xy, ate(log.dead_reckoning(), log.truth).rmse_xy
        seen = np.unique(log.obs_id[log.obs_id >= 0])
        merr = map_error(mu_T[best][confident], log.landmark_xy[np.isin(log.landmark_id, seen)], max_distance=1.0)
        print(f"trajectory error (ATE RMSE): your filter {err:.3f} m, dead reckoning {err_dr:.3f} m")
        print(f"associations of the best particle: {am.correct:.1%} correct, {am.wrong:.1%} wrong, "
              f"{am.false_new:.1%} duplicates; {am.clutter_absorbed:.1%} of the clutter merged into landmarks")
        print(f"map: {confident.sum()} confident landmarks for {len(seen)} real ones seen "
              f"({merr.n_matched} matched within 1 m, error {merr.rmse:.3f} m); "
              f"{exists_T[best].sum() - confident.sum()} tentative ones")
        fig, axes = new_figure(1, 2, figsize=(12, 5))
        plot_association_run(axes, log, estimate, mu_T[best][confident], Sigma_T[best][confident], assoc[best],
                             title="FastSLAM, unknown association (your code)")
        plt.show()

# %% [markdown]
# **Which particle believed what.** Each row is one final particle's association history (its own
# decisions and those of its ancestors), each column an observation of a real landmark, coloured
# against that particle's own map. Over the whole run (top) all rows are the same: resampling copies
# whole histories, so the decisions of particles that died out have disappeared, and the survivors
# share one ancestor for all but the last seconds. Only in the last 5 s (middle) do the particles
# still disagree: these are the hypotheses the filter is weighing *now*.
# Bottom: the best particle's observations of each true landmark (rows) by the slot it gave them
# (columns). A perfect association is a diagonal; two entries in a row are a duplicated landmark,
# two in a column a merge.

# %%
if result is not None:
    fig, axes = new_figure(3, 1, figsize=(12, 10), height_ratios=[1, 1, 1.1])
    plot_association_panels(axes, log, assoc, log_w_T, best, recent=5.0)
    plt.show()

# %% [markdown]
# ## Closing experiment: the threshold, mutual exclusion and the existence estimate
#
# The same filter (20 particles, the first 70 s) with one rule changed at a time. Watch the share of
# correct associations, the duplicates, and the number of landmarks in the best particle's map
# (confident ones, $\ell \ge$ `existence.confirm`, and all, tentative ones included). (Skipped while grading.)

# %%
if result is not None and not grading():
    short = log.head(min(700, log.n_steps))
    variants = {  # (association settings, existence settings)
        "as above": (da, existence),
        "log p0 = -20": (replace(da, new_log_likelihood=-20.0), existence),
        "log p0 = 0": (replace(da, new_log_likelihood=0.0), existence),
        "no mutual exclusion": (replace(da, mutual_exclusion=False), existence),
        "no existence (miss = 0)": (da, replace(existence, miss=0.0)),
    }
    rows = []
    for name, (da_v, existence_v) in variants.items():
        est_v, _, final_v, assoc_v = run_filter(short, 20, np.random.default_rng(1), da_v, existence_v)
        b = int(np.argmax(final_v[1]))
        m = association_metrics(short.obs_id, assoc_v[b])
        n_conf = int((final_v[4][b] & (final_v[5][b] >= existence_v.confirm)).sum())
        rows.append((name, m.correct, m.wrong, m.false_new, n_conf, int(final_v[4][b].sum()), ate(est_v, short.truth).rmse_xy))
    print(f"{'variant':<26}{'correct':>9}{'wrong':>8}{'dupl.':>8}{'confident':>11}{'all':>6}{'ATE [m]':>9}")
    for name, c, w, f, n, n_all, e in rows:
        print(f"{name:<26}{c:>9.1%}{w:>8.1%}{f:>8.1%}{n:>11d}{n_all:>6d}{e:>9.3f}")
    print(f"(true landmarks seen in this part: {len(np.unique(short.obs_id[short.obs_id >= 0]))})")

# %% [markdown]
# ## Questions (graded by hand)
#
# Answer briefly (two to four sentences each) in the cells below.
#
# **Q1.** Why does FastSLAM make the association decision *per particle* rather than once for the
# whole filter (as EKF-SLAM must)? What happens to a particle that makes a wrong decision?

# %% [markdown] kind="answer" grade_id="q1_per_particle" points=1
# Each particle has its own pose and map, so the most likely association differs between particles;
# deciding per particle keeps many association hypotheses at once (a mixture), instead of committing
# the whole filter to one decision that can never be undone. A particle that associates wrongly
# corrupts its own map only; the wrongly paired measurement (and later ones, against its corrupted map)
# fit badly, its weight drops and it is removed at resampling, while particles that decided right
# survive: forced to make one wrong decision, even the best particle of this lesson's filter falls to
# the bottom of the weights at once and leaves no descendant a few seconds later. (Enough particles
# must have decided right.)

# %% [markdown]
# **Q2.** What goes wrong when the new-landmark threshold $p_0$ is much too small, and when it is much
# too large? Use your closing experiment.

# %% [markdown] kind="answer" grade_id="q2_threshold" points=1
# With $p_0$ too large ($\log p_0 = 0$), correct but slightly unlikely matches are rejected and the same
# post is mapped several times: the duplicates grow from a few percent to about a fifth of the
# observations, the correct associations drop, the map holds more landmarks than with $\log p_0 = -8$,
# the duplicates compete for later observations, and the pose is corrected less (the trajectory error
# grows). With $p_0$ too small ($\log p_0 = -20$) the experiment barely changes: every pairing inside the
# gate is already more likely than $\log p_0 = -8$ (its log-likelihood is at least
# $-\gamma/2 - \tfrac12\log\det S - \log 2\pi$, about $-4$ here), so the gate, not $p_0$, decides
# which matches are possible. Where $p_0$ does decide (a much wider gate), a too small $p_0$ lets poor
# matches beat "new landmark": clutter is merged into existing landmarks, pulling them off, and the
# map is too small.

# %% [markdown]
# **Q3.** Why must the existence estimate count a *miss* only for landmarks that are in view, and why
# is a new landmark not removed right after one missed scan?

# %% [markdown] kind="answer" grade_id="q3_existence" points=1
# A landmark outside the sensor's range or field of view cannot be detected, so not seeing it says
# nothing about whether it exists; counting it as missed would delete the real map behind the robot.
# Real landmarks are missed too (detection probability 0.85, occlusions), so one missed scan is weak
# evidence: the log-odds accumulate evidence over several scans, so that phantoms seen once disappear
# after a few scans while real landmarks, seen most of the time, grow more certain. (Removing a new
# landmark after one miss loses real posts; counting misses out of view leaves the best particle
# with only a handful of the posts; without misses the phantoms stay, and the best particle's map,
# tentative landmarks included, grows to more than three times its size.)

# %% [markdown]
# ## Going further (optional, not graded)
#
# * If you wrote `association_log_likelihoods` or `update_existence` with a loop over the particles,
#   write them again with broadcasting (the hints of task 1) and time `run_filter` on the log with both
#   versions (`%time`). Where does the filter spend its time now?
# * If your `associate` solves the assignment problem for every particle, make it solve it only for the
#   particles where two observations want the same landmark (the others keep their independent choice).
#   How often does that happen on this log? Count it with a counter in your `associate`.
